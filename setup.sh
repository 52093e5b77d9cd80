#!/usr/bin/env bash
# One-step setup on a fresh machine: a project virtualenv in .venv with tapsuite, its
# compiled EDMD core, LAMMPS (with MPICH) and the test tools; headless Chromium for the
# report rendering test when we are root and it is missing.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")"
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
.venv/bin/python -m pip install --quiet --upgrade pip
# Build backend first, so the editable install can build without isolation (faster rebuilds).
.venv/bin/python -m pip install --quiet "scikit-build-core>=0.10" "nanobind>=2.0"
.venv/bin/python -m pip install --quiet --no-build-isolation -e ".[test,lammps]"
if ! command -v chromium >/dev/null 2>&1 && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null) \
    || echo "setup.sh: chromium could not be installed; the report screenshot test will be skipped" >&2
fi
