"""Continue a reproduction store and log what it cost: ``python studies/reproduction/run.py n250``.

Runs ``tapsuite run edmd SCENE -o STORE --workers W --resume`` (the store and scene of the
named part, below) and appends one JSON line to ``logs/runs.jsonl``: when, the units and
events in the store before and after, and the CPU seconds the run's processes used
(``resource.getrusage(RUSAGE_CHILDREN)``: every worker, whatever else loads the machine).
A SIGTERM is passed on to tapsuite (a Ctrl-C reaches it from the terminal itself), which
stops at once: the finished units are safe in the store, the units in flight are lost and
their CPU is logged with the run (so a rate from interrupted runs is low by up to one unit
per run per worker). The line is written either way, also when the store cannot be read (not when the
planned replicas were already in: then nothing runs and nothing is logged).
``benchmarks/bench_reproduction.py`` reads these lines beside the stores for the study's
measured taps per CPU second.

``--replicas R`` (default: the part's planned count, below) ends the run once replicas
0..R-1 are complete at every amplitude: the store is read every ``POLL`` seconds and tapsuite
is stopped as by a SIGTERM (at most one unit per worker beyond them is lost in flight). The
N = 250 part stops at 40 of its scene's 96 replicas, the N = 1000 part at 6 of 12 (README, "Design"). A unit below R that
fails (a failing unit does not stop tapsuite) stops the run once replica R is complete at every
amplitude, with exit status 1 and the failed units named and logged: a run never goes more than
one replica past its plan.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from analysis.io import ensemble_progress
from analysis.resources import cpu_model
from analysis.store import open_results
from edmd._core import Engine

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
LOG = HERE / "logs" / "runs.jsonl"
#: The study's parts: (scene, store, the core-hours projected when the study was sized, the
#: replicas to run: README.md, docs/performance-ensemble.md), paths relative to the repository root.
#: Re-sized on 2026-12-18 at this host's measured 0.87 CPU s per settled tap (README, "Design");
#: N = 250 then x 0.82 for the rest window read in one event loop (README, eleventh session).
PARTS = {"n250": ("scenes/reproduction.toml", "studies/reproduction/n250.h5", 11.9, 40),
         "n1000": ("scenes/reproduction-1000.toml", "studies/reproduction/n1000.h5", 3.2, 6)}
POLL = 60.0


def store_state(path: Path) -> dict:
    """Units completed, taps and events in the store, and its creation time (which names the
    store: a store recreated with --force is another); zeros when it does not exist yet, and
    the error when it cannot be read."""
    if not path.exists():
        return {"units": 0, "taps": 0, "events": 0, "created": None}
    try:
        r = open_results(path)
    except Exception as exc:  # noqa: BLE001 - the log line must be written whatever the store says
        return {"units": 0, "taps": 0, "events": 0, "created": None, "error": f"{type(exc).__name__}: {exc}"}
    return ensemble_progress(r)


def host() -> dict:
    """What the run's CPU seconds are seconds of: the CPU model, the commit, and whether the
    engine runs the paired pair kernel (docs/performance.md); the shared machine's host and
    the engine have both changed during the study."""
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                                check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        commit = None
    return {"cpu_model": cpu_model(), "commit": commit, "paired_kernel": bool(Engine.paired_available())}


def first_replicas_done(path: Path, replicas: int) -> bool:
    """Whether replicas 0..replicas-1 are complete at every amplitude of the store (False while
    it cannot be read, e.g. mid-write)."""
    try:
        r = open_results(path)
        return all(bool(r.completed(a)[:replicas].all()) for a in r.amplitudes)
    except Exception:  # noqa: BLE001 - a store being written may be unreadable for a moment
        return False


def failed_below(path: Path, replicas: int) -> list[tuple[float, int]]:
    """The (amplitude, replica) units below ``replicas`` still missing once replica ``replicas``
    (the first beyond the plan) is complete at every amplitude; empty before that, or while the
    store cannot be read. tapsuite runs the units replica-major and a failing unit does not stop
    the others, so a unit missing a whole replica later has failed: without this check a unit
    that fails every time would keep the run going to the scene's last replica."""
    try:
        r = open_results(path)
        if not all(replicas < len(r.completed(a)) and bool(r.completed(a)[replicas]) for a in r.amplitudes):
            return []
        return [(float(a), int(i)) for a in r.amplitudes for i in np.flatnonzero(~r.completed(a)[:replicas])]
    except Exception:  # noqa: BLE001 - a store being written may be unreadable for a moment
        return []


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("part", choices=sorted(PARTS), help="which store to continue")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--replicas", type=int, default=None,
                    help="stop once replicas 0..R-1 are complete at every amplitude (default: the part's plan)")
    args = ap.parse_args(argv)
    scene, store, _, planned = PARTS[args.part]
    target = planned if args.replicas is None else args.replicas
    if target < 1:
        ap.error(f"--replicas must be >= 1, got {target}")
    os.environ.setdefault("HDF5_USE_FILE_LOCKING", "FALSE")   # read the store while tapsuite writes it
    before = store_state(ROOT / store)
    if first_replicas_done(ROOT / store, target):
        print(f"run.py: replicas 0-{target - 1} are complete at every amplitude of {store}: nothing to run",
              file=sys.stderr)
        return 0
    cmd = [str(Path(sys.executable).with_name("tapsuite")), "run", "edmd", scene, "-o", store,
           "--workers", str(args.workers), "--resume"]
    proc = None

    def forward(sig, _frame):
        if proc is not None:
            proc.send_signal(sig)

    # before the child starts, so that no signal finds run.py without its log line; SIGINT is
    # not forwarded (the terminal sends it to the child too) but must not kill run.py either
    signal.signal(signal.SIGTERM, forward)
    signal.signal(signal.SIGINT, lambda *_: None)
    start = time.time()
    proc = subprocess.Popen(cmd, cwd=ROOT)
    at_target, failed = False, []
    while True:
        try:
            rc = proc.wait(timeout=POLL)
            break
        except subprocess.TimeoutExpired:
            if first_replicas_done(ROOT / store, target):
                proc.send_signal(signal.SIGTERM)     # the planned replicas are in: stop here
                proc.wait()
                rc, at_target = 0, True              # a planned stop, not an interruption
                break
            failed = failed_below(ROOT / store, target)
            if failed:                               # gone a replica past the plan: stop, loudly
                proc.send_signal(signal.SIGTERM)
                proc.wait()
                rc = 1
                print(f"run.py: stopped one replica past the plan: {len(failed)} unit(s) below replica {target} "
                      f"failed (tapsuite's errors above): "
                      + ", ".join(f"A={a:g} replica {i}" for a, i in failed), file=sys.stderr)
                break
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    after = store_state(ROOT / store)
    line = {"part": args.part, "scene": scene, "store": store, "start": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(start)),
            "wall_seconds": round(time.time() - start, 1), "cpu_seconds": round(usage.ru_utime + usage.ru_stime, 2),
            "workers": args.workers, "replicas_planned": target, "stopped_at_target": at_target,
            "returncode": rc, "failed_below_target": [list(u) for u in failed], "before": before, "after": after,
            **host()}
    LOG.parent.mkdir(parents=True, exist_ok=True)
    with LOG.open("a") as f:
        f.write(json.dumps(line) + "\n")
    print(f"run.py: {after['units'] - before['units']} units in {line['cpu_seconds']:.0f} CPU s "
          f"(logged in {LOG.relative_to(ROOT)})", file=sys.stderr)
    return rc if rc >= 0 else 128 - rc      # killed by signal -rc: the shell's convention


if __name__ == "__main__":
    sys.exit(main())
