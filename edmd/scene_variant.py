"""A scene with some of its tables replaced, re-validated: the one way a study derives scenes.

The sweep's grid points (``validation.sweep``) and the demo's cut-down LAMMPS leg
(``validation.demo``) are variants of a scene. :func:`scene_variant` replaces fields of the
frozen :class:`edmd.scene.Scene` and parses the result's canonical TOML again, so a variant
is validated exactly as a scene file is (errors name ``<source> [<label>]``) and its stored
scene text is what it runs. (Command-line overrides are :meth:`Scene.with_overrides`.)
"""
from __future__ import annotations

import dataclasses

__all__ = ["scene_variant"]


def scene_variant(scene, label: str, **fields):
    """``scene`` with ``fields`` (Scene attributes: ``tapping=``, ``lammps=``, ...) replaced,
    re-validated, its source ``"<scene source> [<label>]"``."""
    from edmd.scene import Scene

    changed = dataclasses.replace(scene, **fields)
    return Scene.loads(changed.to_toml(), source=f"{scene.source} [{label}]")
