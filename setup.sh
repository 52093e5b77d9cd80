#!/usr/bin/env bash
# One-step setup on a fresh machine: a project virtualenv in .venv with tapsuite, its
# compiled EDMD core, LAMMPS (with MPICH) and the test tools; headless Chromium and LIGGGHTS
# when we are root and they are missing.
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
# System packages, as root with apt only: headless Chromium (report screenshots) and
# LIGGGHTS 3.8 (the third engine). Elsewhere their tests skip and say how to install them.
want=""
command -v chromium >/dev/null 2>&1 || want="$want chromium"
command -v liggghts >/dev/null 2>&1 || want="$want liggghts"
if [ -n "$want" ] && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
  for pkg in $want; do
    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "$pkg" >/dev/null) \
      || echo "setup.sh: $pkg could not be installed; the tests that need it will be skipped" >&2
  done
fi
