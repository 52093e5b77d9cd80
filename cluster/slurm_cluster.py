#!/usr/bin/env python3
"""A Dask cluster on SLURM for `tapsuite run ... --scheduler-file` (docs/running.md, "On a cluster").

Starts a Dask scheduler in this process and K SLURM jobs of worker processes through
dask-jobqueue (``pip install -e .[cluster]``), waits until the workers are up, then writes
the scheduler file (JSON with the scheduler's ``address``, written atomically) that the
driver connects with. It keeps the cluster alive, replacing worker jobs that end (their
walltime), until it is stopped (Ctrl-C, SIGTERM, ``kill``, the end of the driver's job):
then it removes the scheduler file and cancels the worker jobs.

    python cluster/slurm_cluster.py --scheduler-file scheduler.json --jobs 10 --cores 32 \\
        --memory 64GB --walltime 24:00:00 --account ACCOUNT --queue PARTITION
    python cluster/slurm_cluster.py --scheduler-file scheduler.json --jobs 10 --dry-run   # print a job script
    python cluster/slurm_cluster.py --scheduler-file scheduler.json --local 2             # one machine

``--local N`` runs the same path on this machine (a ``distributed.LocalCluster`` of N
worker processes, no SLURM), which is how the test suite checks it. ``--dry-run`` prints
the job script dask-jobqueue would submit for one worker job and exits without submitting.

Each worker is one process with one thread (the work units are CPU-bound), started with
the Python that runs this script (``--python`` to change it): the workers need the same
tapsuite install, on a file system the compute nodes share, for results bitwise equal to a
local run. The alternative with MPI instead of a job queue is dask-mpi:
``mpirun -np N dask-mpi --scheduler-file scheduler.json --nthreads 1`` (rank 0 is the
scheduler, the others workers), with the same driver command.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description="A Dask cluster on SLURM (dask-jobqueue) that writes a scheduler "
                                            "file for `tapsuite run --scheduler-file`.")
    p.add_argument("--scheduler-file", required=True, metavar="PATH",
                   help="where to write the scheduler file (on a file system the driver can read)")
    p.add_argument("--jobs", type=int, default=10, help="K: SLURM worker jobs (default 10)")
    p.add_argument("--cores", type=int, default=32, help="cores per job (default 32)")
    p.add_argument("--processes", type=int, default=None,
                   help="worker processes per job, one thread each (default: --cores)")
    p.add_argument("--memory", default="64GB", help="memory per job (default 64GB; a unit of scenes/paper.toml "
                                                    "needs ~1 MB, a Dask worker process ~200 MB)")
    p.add_argument("--walltime", default="24:00:00", help="walltime per job, HH:MM:SS (default 24:00:00)")
    p.add_argument("--account", default=None, help="SLURM account (-A)")
    p.add_argument("--queue", default=None, help="SLURM partition (-p)")
    p.add_argument("--job-extra", action="append", default=[], metavar="DIRECTIVE",
                   help="an extra #SBATCH directive, e.g. --job-extra=--constraint=cpu (repeatable)")
    p.add_argument("--prologue", action="append", default=[], metavar="COMMAND",
                   help="a shell command run in each job before the workers start, e.g. 'module load gcc' "
                        "(repeatable)")
    p.add_argument("--lifetime", default=None, metavar="DURATION",
                   help="retire each worker after DURATION (e.g. 23h, a little under --walltime) so that its "
                        "job ends cleanly and is replaced; units in flight are rerun elsewhere")
    p.add_argument("--python", default=sys.executable, help="the Python of the workers (default: this one)")
    p.add_argument("--interface", default=None, help="network interface of the scheduler and workers (e.g. ib0)")
    p.add_argument("--host", default=None, help="address the scheduler listens on (default: Dask's choice)")
    p.add_argument("--dashboard", default=":8787", help="dashboard address (default :8787; :0 for any free port)")
    p.add_argument("--log-directory", default=None, help="folder for the worker jobs' SLURM logs")
    p.add_argument("--wait-workers", type=int, default=None, metavar="W",
                   help="write the scheduler file once W workers are up (default: all, jobs x processes; "
                        "the driver keeps two units in flight per worker connected, recounted after each unit, so "
                        "later workers get units too)")
    p.add_argument("--dry-run", action="store_true",
                   help="print the job script of one worker job and exit: nothing is submitted or written")
    p.add_argument("--local", type=int, default=None, metavar="N",
                   help="no SLURM: a LocalCluster of N worker processes on this machine (the same path)")
    args = p.parse_args(argv)
    for flag in ("jobs", "cores"):
        if getattr(args, flag) < 1:
            p.error(f"--{flag} must be >= 1, got {getattr(args, flag)}")
    args.processes = args.processes or args.cores
    if not 1 <= args.processes <= args.cores:
        p.error(f"--processes must lie in 1..--cores ({args.cores}), got {args.processes}")
    if args.local is not None and args.local < 1:
        p.error(f"--local must be >= 1 worker processes, got {args.local}")
    if args.local is not None and args.dry_run:
        p.error("--dry-run prints a SLURM job script: it does not go with --local")
    return args


def slurm_cluster(args):
    """The dask-jobqueue SLURMCluster the arguments describe (its scheduler starts here)."""
    from dask_jobqueue import SLURMCluster

    scheduler_options = {"dashboard_address": args.dashboard}
    if args.host:
        scheduler_options["host"] = args.host
    worker_args = []
    if args.lifetime:
        worker_args += ["--lifetime", args.lifetime, "--lifetime-stagger", "5m"]
    return SLURMCluster(
        cores=args.cores, processes=args.processes, memory=args.memory, walltime=args.walltime,
        account=args.account, queue=args.queue, job_extra_directives=list(args.job_extra),
        job_script_prologue=list(args.prologue), worker_extra_args=worker_args, python=args.python,
        interface=args.interface, log_directory=args.log_directory, scheduler_options=scheduler_options,
        job_name="tapsuite-worker")


def local_cluster(args):
    from distributed import LocalCluster

    return LocalCluster(n_workers=args.local, threads_per_worker=1, processes=True,
                        host=args.host or "127.0.0.1", dashboard_address=args.dashboard)


def write_scheduler_file(path: str, address: str) -> None:
    """The file `Client(scheduler_file=...)` reads, written atomically (a reader never sees half)."""
    tmp = f"{path}.tmp-{os.getpid()}"
    with open(tmp, "w", encoding="utf-8") as fh:
        json.dump({"type": "Scheduler", "address": address}, fh)
    os.replace(tmp, path)


def _stop(signum, frame):
    raise KeyboardInterrupt


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.dry_run:
        with slurm_cluster(args) as cluster:
            print(cluster.job_script())
        return 0
    from distributed import Client

    signal.signal(signal.SIGTERM, _stop)
    path = os.path.abspath(args.scheduler_file)
    cluster = None
    try:
        if args.local is not None:
            cluster = local_cluster(args)
            want = args.local
        else:
            cluster = slurm_cluster(args)
            cluster.adapt(minimum_jobs=args.jobs, maximum_jobs=args.jobs)  # replaces jobs that end
            want = args.jobs * args.processes
        want = min(args.wait_workers or want, want)
        print(f"slurm_cluster: scheduler at {cluster.scheduler_address}; waiting for {want} workers",
              file=sys.stderr, flush=True)
        with Client(cluster, set_as_default=False) as client:
            seen = -1
            while (n := len(client.nthreads())) < want:
                if n != seen:
                    print(f"slurm_cluster: {n} of {want} workers up", file=sys.stderr, flush=True)
                    seen = n
                time.sleep(2.0)
            write_scheduler_file(path, cluster.scheduler_address)
            print(f"slurm_cluster: {n} workers up; wrote {path}. Run the driver with --scheduler-file {path}; "
                  "stop this (Ctrl-C, SIGTERM) when it is done", file=sys.stderr, flush=True)
            while True:
                time.sleep(5.0)
    except KeyboardInterrupt:
        print("slurm_cluster: stopping the cluster", file=sys.stderr, flush=True)
        return 0
    finally:
        try:
            with open(path, encoding="utf-8") as fh:
                ours = cluster is not None and json.load(fh).get("address") == cluster.scheduler_address
        except (OSError, ValueError):
            ours = False
        if ours:
            os.remove(path)
        if cluster is not None:
            cluster.close()


if __name__ == "__main__":
    sys.exit(main())
