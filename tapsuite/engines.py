"""Every engine tapsuite can run, by name: the registry the command line and the conformance
suite (tests/test_engine_conformance.py) read. An engine is an :class:`edmd.engines.Engine`
adapter; adding one is one line here (docs/architecture.md, "Adding an engine")."""
from __future__ import annotations

import importlib

__all__ = ["ENGINES", "get_engine"]

#: name -> (adapter module, attribute): imported only when the engine is asked for.
ENGINES = {
    "edmd": ("edmd.ensemble", "EDMD"),
    "lammps": ("validation.lammps_adapter", "LAMMPS"),
    "liggghts": ("validation.liggghts_adapter", "LIGGGHTS"),
}


def get_engine(name: str):
    """The :class:`edmd.engines.Engine` called ``name``; a RuntimeError when this build lacks it."""
    if name not in ENGINES:
        raise ValueError(f"unknown engine {name!r}; engines: {', '.join(ENGINES)}")
    module, attr = ENGINES[name]
    # edmd's import checks that analysis and validation are this installation's (a user's own
    # validation/ would otherwise read as a missing engine); its ShadowedPackageError says so
    importlib.import_module("edmd")
    try:
        return getattr(importlib.import_module(module), attr)
    except ImportError as exc:
        raise RuntimeError(f"the {name} engine is not available in this build ({exc})") from None
