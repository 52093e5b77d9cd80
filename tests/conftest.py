"""Shared test fixtures and the markers of missing engines.

Markers (pyproject.toml registers them): ``needs_lammps`` skips a test, with the reason,
when the ``lammps`` Python module cannot be imported; ``needs_liggghts`` when there is no
``liggghts`` binary (``$TAPSUITE_LIGGGHTS``, else PATH, as ``validation.liggghts_engine.find_liggghts``). Fixtures: ``tiny_scene_text`` / ``tiny_scene`` (the CLI
tests' 20-sphere scene of tests/tiny_scene.py), ``demo_scene`` (scenes/demo.toml).
"""

from __future__ import annotations

import importlib.util
import os
import shutil
from pathlib import Path

import pytest

from edmd.scene import Scene
from tiny_scene import cli_scene

ROOT = Path(__file__).resolve().parents[1]

def _executable(path: str | None) -> bool:
    return bool(path) and os.access(path, os.X_OK)


_MISSING = {
    "needs_lammps": (lambda: importlib.util.find_spec("lammps") is None,
                     "the lammps Python module is not installed: pip install -e '.[lammps]' (setup.sh does)"),
    "needs_liggghts": (lambda: not _executable(os.environ.get("TAPSUITE_LIGGGHTS") or shutil.which("liggghts")),
                       "LIGGGHTS is not installed: apt-get install -y liggghts (setup.sh does as root)"),
}


def pytest_collection_modifyitems(config, items):
    missing = {name: reason for name, (absent, reason) in _MISSING.items() if absent()}
    for item in items:
        for name, reason in missing.items():
            if item.get_closest_marker(name) is not None:
                item.add_marker(pytest.mark.skip(reason=reason))


@pytest.fixture
def tiny_scene_text() -> str:
    """The CLI tests' tiny scene: 20 spheres, 2 replicas x 3 taps, a 4-tap trajectory."""
    return cli_scene("tiny")


@pytest.fixture
def tiny_scene(tiny_scene_text) -> Scene:
    return Scene.loads(tiny_scene_text, source="tiny.toml")


@pytest.fixture
def demo_scene() -> Scene:
    return Scene.load(ROOT / "scenes" / "demo.toml")
