"""Are ``analysis`` and ``validation`` this installation's packages? (docs/architecture.md)

The project's lower layers have generic top-level names. Python puts the script's folder
(or, for ``python -c`` and ``python -m``, the working directory) first on ``sys.path``, so
a user's own ``analysis/`` or ``validation/`` there would be imported instead of ours, and
fail far from the cause. :func:`check_packages` runs first thing when ``edmd`` is imported
(before ``edmd`` imports ``analysis``, and before a scene loads the ``validation`` tables),
and at the start of every ``tapsuite`` command: it raises :class:`ShadowedPackageError`
naming the shadowing path and the fix. Standard library only, so it runs before anything of
ours that could be shadowed.
"""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

__all__ = ["ShadowedPackageError", "check_packages", "PACKAGES", "HOME"]

#: The folder that holds this installation's top-level packages (edmd and its siblings).
HOME = Path(__file__).resolve().parent.parent
#: The generic names edmd depends on: analysis (imported), validation (its scene tables).
PACKAGES = ("analysis", "validation")


class ShadowedPackageError(ImportError):
    """A top-level package of this installation resolves to another file."""


def _origin(name: str) -> tuple[str | None, list[str]]:
    """Where ``import name`` does (or would) come from: (file, search locations)."""
    mod = sys.modules.get(name)
    if mod is not None:
        return getattr(mod, "__file__", None), list(getattr(mod, "__path__", None) or [])
    try:
        spec = importlib.util.find_spec(name)
    except (ImportError, ValueError):
        spec = None
    if spec is None:
        return None, []
    return spec.origin, list(spec.submodule_search_locations or [])


def check_packages(names=PACKAGES) -> None:
    """Raise :class:`ShadowedPackageError` unless every package of ``names`` is the one
    beside ``edmd`` in this installation."""
    for name in names:
        want = HOME / name / "__init__.py"
        origin, locations = _origin(name)
        if origin is not None and origin not in ("namespace", "built-in", "frozen"):
            try:
                if Path(origin).resolve() == want:
                    continue
            except OSError:  # pragma: no cover - an unreadable path is not ours either
                pass
            found = origin
        elif origin is None and not locations:
            raise ShadowedPackageError(
                f"tapsuite's package {name!r} cannot be found (expected {want}): the installation is "
                "incomplete; reinstall it (bash setup.sh, or pip install -e .)")
        else:
            found = f"the folder {locations[0]} (a namespace package)" if locations else str(origin)
        shadow = Path(found).parent if found.endswith("__init__.py") else found
        raise ShadowedPackageError(
            f"`import {name}` finds {found}, not tapsuite's package {want.parent}: a package or module "
            f"named {name!r} earlier on sys.path ({shadow}) shadows it (Python puts the script's folder, "
            "or the working directory for python -c and python -m, first). Rename that folder or module, "
            "or run from another directory.")
