"""What every benchmark shares: timing, the ratio against its in-process baseline, the JSON
header (machine, load, commit, time) and writing the results file.

Each ``benchmarks/bench_*.py`` imports this first (it is beside them, so ``python
benchmarks/bench_x.py`` finds it); importing it also puts the source tree first on
``sys.path``, so a benchmark measures this checkout's code. Every benchmark prints
machine-readable JSON whose ratios are against a baseline run in the same process (so a
loaded machine shifts both sides alike), starts its document with :func:`header`, and
writes it with :func:`write_json` when given ``--json PATH`` (the committed results live in
``benchmarks/results/<name>.json``).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from analysis.resources import cpu_model  # noqa: E402 - after the source tree is on sys.path

__all__ = ["ROOT", "RESULTS", "Timing", "timed", "ratio", "header", "add_json_argument", "write_json",
           "dump", "cpu_with_children"]


@dataclass
class Timing:
    """CPU seconds (``time.process_time``: what this process used, whatever the load) and wall
    seconds (``time.perf_counter``) of one :func:`timed` block."""

    cpu: float = math.nan
    wall: float = math.nan


@contextmanager
def timed() -> Iterator[Timing]:
    """``with timed() as t: ...``: then ``t.cpu`` and ``t.wall`` hold the block's seconds."""
    t = Timing()
    c0, w0 = time.process_time(), time.perf_counter()
    try:
        yield t
    finally:
        t.cpu, t.wall = time.process_time() - c0, time.perf_counter() - w0


def cpu_with_children() -> float:
    """This process's CPU seconds plus those of its finished children (a LIGGGHTS subprocess,
    a pool's workers)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def ratio(value: float, baseline: float) -> float:
    """``value / baseline`` (the benchmark's in-process baseline); NaN when the baseline is not > 0."""
    return value / baseline if baseline > 0 else math.nan


def _commit() -> str | None:
    """This checkout's commit, with ``+dirty`` when the work tree has changes; None outside git."""
    try:
        sha = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=30, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return sha + ("+dirty" if dirty else "")


def header(name: str, **more: Any) -> dict:
    """The head of a benchmark's JSON document: ``benchmark`` (its name), ``machine`` (python,
    platform, processor, cpu_model, node, cpus), ``python``, ``cpus``, ``load_average`` (1, 5
    and 15 min at the start: the machine is shared), ``commit`` and ``time`` (UTC), then
    ``more``."""
    machine = {"python": platform.python_version(), "platform": platform.platform(),
               "processor": platform.processor() or platform.machine(), "cpu_model": cpu_model(),
               "node": platform.node(), "cpus": os.cpu_count()}
    try:
        load = [round(x, 2) for x in os.getloadavg()]
    except OSError:  # pragma: no cover - no load average on this platform
        load = None
    return {"benchmark": name, "machine": machine, "python": machine["python"], "cpus": machine["cpus"],
            "load_average": load, "commit": _commit(),
            "time": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), **more}


def add_json_argument(ap: argparse.ArgumentParser, name: str) -> None:
    """``--json PATH``: where to write the document (the committed one: benchmarks/results/NAME.json)."""
    ap.add_argument("--json", type=Path, default=None, metavar="PATH",
                    help=f"also write the JSON document here (committed: benchmarks/results/{name}.json)")


def dump(doc: Any, indent: int | None = 1) -> str:
    return json.dumps(doc, indent=indent)


def write_json(doc: Any, path: str | os.PathLike | None, indent: int | None = 1) -> Path | None:
    """Write ``doc`` to ``path`` (folders created); nothing when ``path`` is None."""
    if path is None:
        return None
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(dump(doc, indent) + "\n")
    return path
