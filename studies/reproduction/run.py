"""Continue a reproduction store and log what it cost: ``python studies/reproduction/run.py n250``.

Runs ``tapsuite run edmd SCENE -o STORE --workers W --resume`` (the store and scene of the
named part, below) and appends one JSON line to ``logs/runs.jsonl``: when, the units and
events in the store before and after, and the CPU seconds the run's processes used
(``resource.getrusage(RUSAGE_CHILDREN)``: every worker, whatever else loads the machine).
A SIGTERM is passed on to tapsuite (a Ctrl-C reaches it from the terminal itself), which
stops at once: the finished units are safe in the store, the units in flight are lost and
their CPU is logged with the run (so a rate from interrupted runs is low by up to one unit
per run per worker). The line is written either way, also when the store cannot be read.
``benchmarks/bench_reproduction.py`` reads these lines beside the stores for the study's
measured taps per CPU second.
"""
from __future__ import annotations

import argparse
import json
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

from analysis.io import ensemble_progress
from analysis.store import open_results

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
LOG = HERE / "logs" / "runs.jsonl"
#: The study's parts: (scene, store, the core-hours projected when the study was sized:
#: README.md, docs/performance-ensemble.md), paths relative to the repository root.
PARTS = {"n250": ("scenes/reproduction.toml", "studies/reproduction/n250.h5", 17.0),
         "n1000": ("scenes/reproduction-1000.toml", "studies/reproduction/n1000.h5", 3.7)}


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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("part", choices=sorted(PARTS), help="which store to continue")
    ap.add_argument("--workers", type=int, default=1)
    args = ap.parse_args(argv)
    scene, store, _ = PARTS[args.part]
    before = store_state(ROOT / store)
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
    rc = proc.wait()
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    after = store_state(ROOT / store)
    line = {"part": args.part, "scene": scene, "store": store, "start": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(start)),
            "wall_seconds": round(time.time() - start, 1), "cpu_seconds": round(usage.ru_utime + usage.ru_stime, 2),
            "workers": args.workers, "returncode": rc, "before": before, "after": after}
    LOG.parent.mkdir(parents=True, exist_ok=True)
    with LOG.open("a") as f:
        f.write(json.dumps(line) + "\n")
    print(f"run.py: {after['units'] - before['units']} units in {line['cpu_seconds']:.0f} CPU s "
          f"(logged in {LOG.relative_to(ROOT)})", file=sys.stderr)
    return rc if rc >= 0 else 128 - rc      # killed by signal -rc: the shell's convention


if __name__ == "__main__":
    sys.exit(main())
