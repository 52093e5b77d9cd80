"""The generic package names: a user's own `analysis` or `validation` first on sys.path (the
script's folder, or the working directory for python -c / -m) is named, with the fix, instead
of failing far away (edmd/_layout.py; docs/architecture.md).

Each case runs in a fresh interpreter without site-packages (-S) and with the source tree on
PYTHONPATH, the layout of an installed (non-editable) copy, whose packages the working
directory's shadow."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from edmd._layout import HOME, check_packages

ROOT = Path(__file__).resolve().parents[1]


def run(tmp_path, *args):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-S", *args], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=120)


@pytest.mark.parametrize("name", ["analysis", "validation"])
def test_a_shadowing_package_is_named_with_the_fix_when_edmd_is_imported(tmp_path, name):
    (tmp_path / name).mkdir()
    (tmp_path / name / "__init__.py").write_text("# the user's own\n")
    res = run(tmp_path, "-c", "import edmd")
    assert res.returncode != 0
    last = res.stderr.strip().splitlines()[-1]
    assert last.startswith(f"edmd._layout.ShadowedPackageError: `import {name}` finds "
                           f"{tmp_path / name / '__init__.py'}, not tapsuite's package {ROOT / name}")
    assert f"({tmp_path / name}) shadows it" in last and "Rename that folder or module" in last


def test_a_shadowing_module_stops_the_command_line_with_the_message(tmp_path):
    (tmp_path / "analysis.py").write_text("# a script of the user's called analysis.py\n")
    res = run(tmp_path, "-m", "tapsuite", "scene", str(ROOT / "scenes" / "demo.toml"))
    assert res.returncode == 1, res.stderr
    assert res.stderr.startswith(f"tapsuite: error: `import analysis` finds {tmp_path / 'analysis.py'}, not "
                                 f"tapsuite's package {ROOT / 'analysis'}")
    assert "Traceback" not in res.stderr


def test_this_installation_passes():
    check_packages()
    assert HOME == ROOT
