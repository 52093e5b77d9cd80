"""The ``tapsuite`` command line: the composition root (docs/architecture.md).

::

    tapsuite run {edmd|lammps|liggghts} SCENE -o OUT.h5 [--workers N | --scheduler ADDR | --scheduler-file PATH
                                                  | --partitions W] [--resume | --force] [--reuse OTHER.h5]
                                      [--replicas R] [--taps T] [--amplitudes A1,A2,...] [-q]
    tapsuite trajectory edmd SCENE --amplitude A -o OUT.h5 [--resume | --force] [--trajectory-taps T]
                                   [--scheduler-file PATH] [-q]
    tapsuite demo [-o DIR] [--workers N] [--scene SCENE] [--no-lammps] [--force] [-q]
    tapsuite analyze RESULTS.h5 -o DIR [--force] [-q] [--bins B] [--min-count N] [--edwards-pairs P] [--c-method M]
                                [--common-replicas] [--replica-burn-in K] [--fig1-amplitude A]
    tapsuite compare A.h5 B.h5 [C.h5 ...] -o DIR [--force] [-q]   # engine-vs-engine report(s) (validation.compare)
    tapsuite sweep SCENE -o DIR [--force|--resume] [-q]  # speed/accuracy sweep (validation.sweep)
    tapsuite calibrate lammps SCENE -o DIR [--speeds U1,U2,...] [--elastic-below U]   # e(u) of the DEM contact -> law.toml
    tapsuite settle SCENE -o DIR [--beds B] [--amplitudes ...] [--warmup K] [--factors F1,F2] [--tune]
                                 [--workers W | --scheduler ADDR | --scheduler-file PATH] [--force] [-q]   # settling study
    tapsuite scene SCENE            # validate and print the effective (canonical) scene
    tapsuite verify RESULTS.h5 [--json]   # integrity (checksums) and completeness of a results file

Exit status: 0 done, 2 bad input (a missing or malformed scene, a bad scene key or option
value, an output that exists, resume against another scene, a corrupt input file, an
unusable output location), 1 a failure while running (including a disk that is full or
unwritable, and an output that another process is writing), 130 interrupted (Ctrl-C or
SIGTERM; everything finished is on disk and the message says how to resume). ``verify``:
0 intact and complete, 1 corrupt or incomplete, 2 no such file.

Every command that writes has ``--force`` (replace an existing output, only once the new
one is complete: tapsuite.folders for folders, analysis.store for results files) and
``-q`` (no progress bar or start lines: only the final line, warnings and errors); without
``--force`` it refuses an existing output, except where it continues one (``--resume``;
``settle`` and ``demo`` continue theirs by default).
"""

from __future__ import annotations

import argparse
import math
import os
import shlex
import sys
from pathlib import Path
from typing import Sequence

from tapsuite import __version__
from tapsuite.engines import ENGINES, get_engine
from tapsuite.folders import INPUT_ERRNOS as _INPUT_ERRNOS
from tapsuite.folders import OutputLocationError, StagedFolder
from tapsuite.folders import os_error_message as _os_error_message

# The layers below are imported by the command that runs them, inside its function (by
# design: tests/test_layers.py, LAZY_BY_DESIGN): `tapsuite --help`, `--version` and a bad
# argument then load none of numpy, h5py, scipy, matplotlib or LAMMPS, and start in ~0.1 s
# instead of ~1.5 s; each command pays only for what it uses.

EXIT_OK, EXIT_FAILURE, EXIT_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130


def _output_file(path: str, flag: str = "-o") -> None:
    """A results file's folder must be writable: a named error (exit 2) before any work."""
    parent = Path(path).absolute().parent
    for p in (parent, *parent.parents):
        if p.exists():
            if not p.is_dir():
                raise OutputLocationError(f"{flag} {path}: {p} is an existing file, not a folder: "
                                          "choose another name")
            break
    if parent.is_dir() and not os.access(parent, os.W_OK):
        raise OutputLocationError(f"{flag} {path}: cannot write into {parent} (read-only or no permission): "
                                  "choose a writable location")


def _numbers(flag: str):
    """An argparse type for FLAG's comma-separated list of numbers."""
    def parse(text: str) -> list[float]:
        try:
            vals = [float(x) for x in text.split(",") if x.strip()]
        except ValueError:
            raise argparse.ArgumentTypeError(f"{flag} must be comma-separated numbers, got {text!r}") from None
        if not vals:
            raise argparse.ArgumentTypeError(f"{flag} must list at least one number")
        return vals
    return parse


_amplitude_list = _numbers("--amplitudes")

SCHEDULER_FILE_HELP = ("Dask scheduler file (JSON), as dask-jobqueue, dask-mpi and cluster/slurm_cluster.py write "
                       "it; waited for up to --connect-timeout")
QUIET_HELP = "quiet: no progress bar or start lines; the final line, warnings and errors still print"

#: c(alpha) determinations the whole analysis accepts (analysis.ks; "exact" is scalar-only, so
#: the ergodicity test's array of lags cannot use it)
C_METHODS = ("paper", "asymptotic", "kolmogorov")
#: numpy's histogram_bin_edges rules
BIN_RULES = ("fd", "auto", "doane", "scott", "stone", "rice", "sturges", "sqrt")


def _bins(text: str):
    """--bins: a positive bin count or one of numpy's rules."""
    t = text.strip()
    if t in BIN_RULES:
        return t
    try:
        n = int(t)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--bins must be a positive number of bins or one of "
                                         f"{', '.join(BIN_RULES)}, got {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"--bins must be >= 1 bins, got {n}")
    return n


def _pairs(text: str):
    """--edwards-pairs: 'neighbours' (None: the report's default), 'all', or A1:A2,A3:A4,..."""
    t = text.strip()
    if t in ("neighbours", "neighbors"):
        return None
    if t == "all":
        return "all"
    out = []
    for item in t.split(","):
        parts = item.split(":")
        try:
            if len(parts) != 2:
                raise ValueError
            a1, a2 = (float(x) for x in parts)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"--edwards-pairs must be A1:A2,A3:A4,... (or 'neighbours' or 'all'), got {text!r} "
                f"(bad pair {item!r})") from None
        if not (math.isfinite(a1) and math.isfinite(a2)) or a1 == a2:
            raise argparse.ArgumentTypeError(f"--edwards-pairs: a pair needs two different finite "
                                             f"amplitudes, got {item!r}")
        out.append((a1, a2))
    return out


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="tapsuite", description="Statistics of tapped granular packings "
                                "(Paillusson & Frenkel, 'Probing ergodicity in granular matter').")
    p.add_argument("--version", action="version", version=f"tapsuite {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def folder_flags(q, what):
        q.add_argument("--force", action="store_true",
                       help=f"replace an existing, non-empty folder; the old {what} stays as it is until the "
                            "new one is complete")
        q.add_argument("-q", "--quiet", action="store_true", help=QUIET_HELP)

    def common(q, *, ensemble_overrides=True):
        q.add_argument("engine", choices=tuple(ENGINES), help="simulation engine")
        q.add_argument("scene", help="scene file (TOML)")
        q.add_argument("-o", "--output", required=True, help="results file (HDF5)")
        g = q.add_mutually_exclusive_group()
        g.add_argument("--resume", action="store_true", help="continue an existing results file")
        g.add_argument("--force", action="store_true", help="replace an existing results file")
        if ensemble_overrides:
            q.add_argument("--replicas", type=int, help="override [ensemble] replicas")
            q.add_argument("--taps", type=int, help="override [tapping] taps")
            q.add_argument("--amplitudes", type=_amplitude_list, help="override [tapping] amplitudes: A1,A2,...")
        q.add_argument("-q", "--quiet", action="store_true", help=QUIET_HELP)

    r = sub.add_parser("run", help="run an ensemble: every replica at every amplitude")
    common(r)
    g = r.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int, default=None,
                   help="local worker processes (default: all CPUs; 0 = in this process)")
    g.add_argument("--scheduler", metavar="ADDRESS", help="Dask scheduler address, e.g. tcp://host:8786")
    g.add_argument("--scheduler-file", metavar="PATH", help=SCHEDULER_FILE_HELP)
    r.add_argument("--connect-timeout", type=float, default=30.0, metavar="SECONDS",
                   help="how long to wait for the Dask scheduler (default 30)")
    g.add_argument("--partitions", type=int, default=None,
                   help="lammps only: run W units at a time as LAMMPS -partition worlds of one mpirun job")
    r.add_argument("--reuse", metavar="OTHER.h5",
                   help="copy the finished units of another run of this scene (the same engine and version; "
                        "it may differ in [ensemble] replicas, name and description) instead of computing them: "
                        "grows an ensemble")

    t = sub.add_parser("trajectory", help="run the long single trajectory at one amplitude")
    common(t)
    t.add_argument("--amplitude", type=float, required=True, help="tapping amplitude A")
    t.add_argument("--trajectory-taps", type=int, help="override [trajectory] taps")
    t.add_argument("--scheduler-file", metavar="PATH",
                   help=SCHEDULER_FILE_HELP + "; the chunks run there one at a time (one system: no speed-up)")
    t.add_argument("--connect-timeout", type=float, default=30.0, metavar="SECONDS",
                   help="with --scheduler-file: how long to wait for the scheduler (default 30)")

    d = sub.add_parser("demo", help="run scenes/demo.toml end to end into a folder")
    d.add_argument("-o", "--output", default="demo_output", help="output folder (default ./demo_output)")
    d.add_argument("--workers", type=int, default=None, help="local worker processes (default: all CPUs)")
    d.add_argument("--scene", default=None, help="scene to run instead of scenes/demo.toml")
    d.add_argument("--force", action="store_true", help="start again instead of resuming a previous demo")
    d.add_argument("--no-lammps", action="store_true", help="skip the LAMMPS cross-check leg")
    d.add_argument("-q", "--quiet", action="store_true", help=QUIET_HELP)

    a = sub.add_parser("analyze", help="write the analysis report of a results file or external data")
    a.add_argument("results", help="the HDF5 results store, or external data: CSV (amplitude, replica, "
                                   "tap, volume) or NPZ (docs/analysis.md)")
    a.add_argument("-o", "--output", required=True, help="report folder (refused if it exists and is not "
                                                         "empty, unless --force)")
    folder_flags(a, "report")
    a.add_argument("--measure", choices=("volume", "bulk_volume"), default="volume",
                   help="the paper's V = Lx Ly (max z + 1/2), Lx Ly the floor area, or the bulk measure "
                        "Lx Ly 2<z> (HDF5 only)")
    a.add_argument("--common-replicas", action="store_true",
                   help="use only the replicas complete at every amplitude (HDF5 only), so that every "
                        "amplitude's equilibrium step I(A) is found at the same n")
    a.add_argument("--trajectory-csv", default=None,
                   help="long trajectories for the ergodicity test (CSV: amplitude, tap, volume)")
    a.add_argument("--n-particles", type=int, default=None,
                   help="spheres per packing, for <phi> from CSV/NPZ volumes")
    a.add_argument("--burn-in", type=int, default=None,
                   help="trajectory taps to skip (default: the stored scene's, else I(A) + 1)")
    a.add_argument("--fig1-amplitude", type=float, default=None, metavar="A",
                   help="the amplitude of Fig. 1's histograms (default: the middle one of the data's)")
    a.add_argument("--replica-burn-in", type=int, default=None, metavar="K",
                   help="the test across replicas starts at tap K, or at I(A) + 1 if that is later "
                        "(default: I(A) + 1); fix it before the data where I(A) is found coarsely")
    a.add_argument("-K", type=int, default=25, help="largest tap lag k of the convergence test")
    a.add_argument("--alpha", type=float, default=0.01, help="KS significance level (default 0.01)")
    a.add_argument("--c-method", choices=C_METHODS, default="paper",
                   help="c(alpha) of eps* = c(alpha) sqrt((n1+n2)/(n1 n2)): paper (the tabulated 1.63 at "
                        "alpha = 0.01; tabulated alphas only), asymptotic, kolmogorov (analysis.ks; "
                        "default paper)")
    a.add_argument("--bins", type=_bins, default="fd",
                   help="Edwards test histogram bins: a count, or a numpy rule (" + ", ".join(BIN_RULES)
                        + "; default fd, at most 400 bins)")
    a.add_argument("--min-count", type=int, default=20,
                   help="Edwards test: a bin enters the fit when both histograms have at least this many "
                        "counts in it (default 20)")
    a.add_argument("--edwards-pairs", type=_pairs, default=None, metavar="PAIRS",
                   help="amplitude pairs of the Edwards test: A1:A2,A3:A4,... or 'neighbours' "
                        "(default: neighbouring amplitudes) or 'all'")

    c = sub.add_parser("compare", help="compare results files (e.g. edmd vs lammps vs liggghts): two, or the "
                                       "first against each of the others; validation.compare")
    c.add_argument("a", help="results file A (HDF5); with more than two files, the reference")
    c.add_argument("b", help="results file B (HDF5)")
    c.add_argument("more", nargs="*", metavar="C", help="further results files, each compared with A")
    c.add_argument("-o", "--output", required=True, help="comparison folder (refused if it exists and is "
                                                         "not empty, unless --force)")
    folder_flags(c, "comparison")
    c.add_argument("--tail", type=int, default=None, help="compare the last TAIL taps (default: the module's)")
    c.add_argument("--alpha", type=float, default=0.01, help="KS significance level")
    c.add_argument("--allow-different", action="store_true",
                   help="compare stores of different scenes anyway (warns; by default they are refused)")

    w = sub.add_parser("sweep", help="speed/accuracy sweep of both engines on a (small) scene, validation.sweep")
    w.add_argument("scene", help="scene file (TOML); use a small ensemble")
    w.add_argument("-o", "--output", required=True, help="sweep folder (refused if it exists and is not "
                                                         "empty, unless --force)")
    folder_flags(w, "sweep")
    w.add_argument("--resume", action="store_true",
                   help="continue the sweep in -o: run only the points missing from its timings.json")
    w.add_argument("--replicas", type=int)
    w.add_argument("--taps", type=int)
    w.add_argument("--amplitudes", type=_amplitude_list)
    w.add_argument("--intervals", type=_numbers("--intervals"), default=None,
                   help="EDMD tap intervals to sweep, e.g. 30,15,10 (default: the scene's)")
    w.add_argument("--rules", default=None,
                   help="EDMD settling rules to sweep, e.g. fixed,converged,sleep (default: all three)")
    w.add_argument("--laws", default=None,
                   help='EDMD restitution laws to sweep, as JSON: \'[{"law": "power", "e0": 0.5, "u0": 1, "p": 3}]\'')
    w.add_argument("--contact-times", type=_numbers("--contact-times"), default=None,
                   help="LAMMPS contact times (default 1e-2,3e-3,1e-3)")
    w.add_argument("--timestep-fractions", type=_numbers("--timestep-fractions"), default=None,
                   help="LAMMPS dt / t_c (default 0.1,0.05,0.02)")

    ca = sub.add_parser("calibrate", help="measure e(u) of the scene's DEM contact by head-on collisions and "
                                          "write it as a [restitution] table (law.toml) the EDMD engine runs")
    ca.add_argument("engine", choices=["lammps"], help="the DEM engine whose contact is measured")
    ca.add_argument("scene", help="scene file (TOML) with the [lammps] contact")
    ca.add_argument("-o", "--output", required=True, help="folder for law.toml, calibration.json, calibration.png")
    ca.add_argument("--speeds", type=_numbers("--speeds"), default=None,
                    help="impact speeds in sqrt(g a), increasing (default: 13 from 0.01 to twice the largest "
                         "amplitude, log-spaced)")
    ca.add_argument("--elastic-below", type=float, default=None, metavar="U",
                    help="write the table with e = 1 at and below impact speed U (sqrt(g a)) and the measured "
                         "e(u) above it: the closest law an event-driven bed can run to rest (a viscoelastic "
                         "e < 1 at every speed makes it collapse inelastically)")
    ca.add_argument("--force", action="store_true", help="replace a non-empty output folder")
    ca.add_argument("-q", "--quiet", action="store_true", help="quiet: only the final line, warnings and errors")

    st = sub.add_parser("settle", help="settling study: the scene's settling rule against long plain waits "
                                       "(docs/settling.md); resumable")
    st.add_argument("scene", help="scene file (TOML)")
    st.add_argument("-o", "--output", required=True, help="study folder (records.jsonl, settling.md/.json/.png)")
    st.add_argument("--beds", type=int, default=None,
                    help="beds per amplitude (default: the scene's replicas, at most 64)")
    st.add_argument("--amplitudes", type=_amplitude_list, help="amplitudes (default: the scene's)")
    st.add_argument("--warmup", type=int, default=2, help="taps under the rule before the measured one (default 2)")
    st.add_argument("--factors", type=_numbers("--factors"), default=[2.0, 5.0],
                    help="plain waits as multiples of the rule's time (default 2,5)")
    st.add_argument("--tune", action="store_true",
                    help="no simulation: replay converged rules of other windows and tolerances on the "
                         "folder's records and write tuning.md/.json (cost against accuracy)")
    sg = st.add_mutually_exclusive_group()
    sg.add_argument("--workers", type=int, default=None,
                    help="run the records in W local worker processes (default: one after the other, "
                         "in this process)")
    sg.add_argument("--scheduler", metavar="ADDRESS", help="run the records on a Dask scheduler, e.g. tcp://host:8786")
    sg.add_argument("--scheduler-file", metavar="PATH", help=SCHEDULER_FILE_HELP)
    st.add_argument("--connect-timeout", type=float, default=30.0, metavar="SECONDS",
                    help="how long to wait for the Dask scheduler (default 30)")
    st.add_argument("--force", action="store_true",
                    help="start the study again (default: continue the study in the folder); the old "
                         "folder is replaced only when the new study is complete")
    st.add_argument("-q", "--quiet", action="store_true", help=QUIET_HELP)
    v = sub.add_parser("verify", help="check a results file's checksums and completeness "
                                      "(exit 0 intact and complete, 1 corrupt or incomplete)")
    v.add_argument("results", help="the HDF5 results store")
    v.add_argument("--json", action="store_true", help="print the report as JSON")

    s = sub.add_parser("scene", help="validate a scene and print its effective canonical TOML")
    s.add_argument("scene")
    s.add_argument("--replicas", type=int)
    s.add_argument("--taps", type=int)
    s.add_argument("--amplitudes", type=_amplitude_list)
    return p


def _load_scene(args, *, trajectory_taps=None):
    from edmd.scene import Scene

    scene = Scene.load(args.scene)
    over = dict(replicas=getattr(args, "replicas", None), taps=getattr(args, "taps", None),
                amplitudes=getattr(args, "amplitudes", None), trajectory_taps=trajectory_taps)
    if any(v is not None for v in over.values()):
        scene = scene.with_overrides(**over)
    return scene


def _resume_hint(argv: Sequence[str]) -> str:
    rest = [a for a in argv if a not in ("--force", "--resume")]
    return "tapsuite " + " ".join(shlex.quote(a) for a in rest) + " --resume"


def _log(quiet: bool):
    def log(msg: str) -> None:
        if not quiet:
            print(msg, file=sys.stderr, flush=True)
    return log


def _final(msg: str) -> None:
    """The one line every finished command prints, --quiet or not (what was written, how fast)."""
    print(msg, file=sys.stderr, flush=True)


def _announce_estimate(scene, args, log, *, layout: str, engine: str) -> None:
    """Print the run's estimate (edmd.budget) before it starts; a run estimated above one
    CPU-hour is warned about even with --quiet. Refusals are raised by the runners."""
    from edmd.budget import WARN_CPU_SECONDS, estimate_run

    est = estimate_run(scene, layout=layout, engine=engine, output=args.output, resume=args.resume)
    if est.problems:
        return  # the runner refuses it, naming the scene key
    if engine != "edmd":  # the event estimate is the hard-sphere engine's, not a DEM leg's
        log(f"tapsuite: {est.describe(events=False)} (its CPU cost: benchmarks/bench_engines.py)")
        return
    if est.cpu_seconds > WARN_CPU_SECONDS:
        print(f"tapsuite: warning: a long run: {est.describe()}; the events are a lower bound "
              "(a chattering restitution law needs more)", file=sys.stderr, flush=True)
    else:
        log(f"tapsuite: {est.describe()}")


def _cmd_run(args, argv) -> int:
    from edmd.ensemble import run_ensemble
    from edmd.executors import make_executor

    scene = _load_scene(args)
    _output_file(args.output)
    log = _log(args.quiet)
    if args.workers is not None and args.workers < 0:
        raise ValueError(f"--workers must be >= 0, got {args.workers}")
    if args.partitions is not None and args.partitions < 1:
        raise ValueError(f"--partitions must be >= 1 LAMMPS worlds, got {args.partitions}")
    if args.connect_timeout is not None and not args.connect_timeout > 0:
        raise ValueError(f"--connect-timeout must be > 0 seconds, got {args.connect_timeout}")
    if args.partitions is not None and args.engine != "lammps":
        raise ValueError("--partitions is for the lammps engine only")
    engine = get_engine(args.engine)
    if engine.check is not None:
        engine.check(scene)  # the engine's own scene table: errors name file and key
    _announce_estimate(scene, args, log, layout="ensemble", engine=engine.name)
    _note_unchecked(scene, engine.name, log)
    if args.partitions is not None:
        from validation.lammps_partition import PartitionExecutor

        executor = PartitionExecutor(args.partitions)
    else:
        executor = make_executor(workers=args.workers, scheduler=args.scheduler, timeout=args.connect_timeout,
                                 scheduler_file=args.scheduler_file)
    with executor as ex:
        summary = run_ensemble(scene, args.output, engine=engine, executor=ex, resume=args.resume,
                               force=args.force, quiet=args.quiet, log=log, resume_hint=_resume_hint(argv),
                               reuse=args.reuse)
    overlap = (f", largest overlap {summary.max_overlap:.3g} diameters"
               if summary.units_run and math.isfinite(summary.max_overlap) else "")
    reused = f" ({summary.units_reused} more reused from {args.reuse})" if summary.units_reused else ""
    _final(f"tapsuite: wrote {summary.output}: {summary.units_run} {engine.name} units{reused} in "
           f"{summary.wall_seconds:.1f} s ({summary.taps_per_second:.3g} taps/s, "
           f"{summary.events_per_second:.3g} {summary.counts}/s{overlap})")
    _warn_unsettled(summary, scene)
    return EXIT_OK


def _note_unchecked(scene, engine: str, log) -> None:
    """The fixed rule records every tap settled without looking (it is the plain reference and
    the runner tests' rule): say so before the run, beside the estimate."""
    if engine == "edmd" and scene.settling.rule == "fixed":
        log(f"tapsuite: note: [settling] rule = \"fixed\": every tap is measured at the end of "
            f"{scene.tapping.interval:g} time units without checking that the bed has settled (the store "
            "marks these taps settled); at the old 15-20 units the beds were still compacting "
            "(docs/settling.md): use the converged rule for measurements")


def _warn_unsettled(summary, scene) -> None:
    """Say loudly (stderr, even with -q) when measurements were made on unsettled beds."""
    if summary.unsettled:
        print(f"tapsuite: WARNING: {summary.unsettled} of {summary.measured} measurements in this run reached "
              f"the interval cap ([tapping] interval = {scene.tapping.interval:g}) with spheres still awake: "
              "those beds were measured unsettled (the store's 'settled' field says which); raise the "
              "interval or see docs/settling.md", file=sys.stderr)


def _cmd_trajectory(args, argv) -> int:
    from edmd.trajectory import run_trajectory

    scene = _load_scene(args, trajectory_taps=args.trajectory_taps)
    _output_file(args.output)
    log = _log(args.quiet)
    if args.engine != "edmd":  # bad input (exit 2), like any other unusable argument
        raise ValueError(f"the long trajectory runs on the edmd engine only, not {args.engine!r}: "
                         "use `tapsuite trajectory edmd ...`")
    if scene.trajectory is not None:
        amps = scene.trajectory_amplitudes()
        if float(args.amplitude) not in amps:  # before the estimate: nothing would run
            raise ValueError(f"--amplitude {args.amplitude:g}: {scene.source} has no trajectory at this "
                             f"amplitude (its [trajectory] amplitudes: {', '.join(f'{a:g}' for a in amps)}); "
                             "choose one of them, or add it to [trajectory] amplitudes")
        _announce_estimate(scene, args, log, layout="trajectory", engine="edmd")
    if args.scheduler_file is None:
        summary = run_trajectory(scene, args.output, args.amplitude, resume=args.resume, force=args.force,
                                 quiet=args.quiet, log=log, resume_hint=_resume_hint(argv))
    else:
        from edmd.executors import SchedulerFileExecutor

        if not args.connect_timeout > 0:
            raise ValueError(f"--connect-timeout must be > 0 seconds, got {args.connect_timeout}")
        with SchedulerFileExecutor(args.scheduler_file, timeout=args.connect_timeout) as ex:
            summary = run_trajectory(scene, args.output, args.amplitude, resume=args.resume, force=args.force,
                                     quiet=args.quiet, log=log, resume_hint=_resume_hint(argv), executor=ex)
    _final(f"tapsuite: wrote {summary.output}: {summary.taps} taps in {summary.wall_seconds:.1f} s "
        f"({summary.taps_per_second:.3g} taps/s)")
    _warn_unsettled(summary, scene)
    return EXIT_OK


def _cmd_demo(args, argv) -> int:
    from tapsuite.demo import run_demo

    if args.workers is not None and args.workers < 0:
        raise ValueError(f"--workers must be >= 0, got {args.workers}")
    out = Path(args.output)
    for p in (out, *out.parents):
        if p.exists():
            if not p.is_dir():
                raise OutputLocationError(f"-o {out}: {p} is an existing file, not a folder; -o names the "
                                          "demo's output folder: choose another name")
            break
    run_demo(args.output, workers=args.workers, scene_path=args.scene, force=args.force, quiet=args.quiet,
             lammps=not args.no_lammps)
    return EXIT_OK


def _check_alpha(alpha: float, c_method: str = "paper") -> None:
    if not 0 < alpha < 1:
        raise ValueError(f"--alpha must lie in (0, 1), got {alpha:g}")
    if c_method == "paper":
        from analysis.ks import SMIRNOV_TABLE

        if not any(math.isclose(alpha, a, rel_tol=1e-9) for a in SMIRNOV_TABLE):
            raise ValueError(f"--alpha {alpha:g} is not in the paper's table of c(alpha) (alpha = "
                             f"{', '.join(f'{a:g}' for a in sorted(SMIRNOV_TABLE))}); choose one of those, or "
                             "pass --c-method asymptotic or --c-method kolmogorov")


def _cmd_analyze(args, argv) -> int:
    try:
        from analysis.io import load_volumes
        from analysis.report import write_report
    except ImportError as exc:
        raise RuntimeError(f"analysis.report is not available in this build ({exc})") from None
    if args.n_particles is not None and args.n_particles < 1:
        raise ValueError(f"--n-particles must be a positive number of spheres, got {args.n_particles}")
    if args.burn_in is not None and args.burn_in < 0:
        raise ValueError(f"--burn-in must be >= 0 taps, got {args.burn_in}")
    if args.replica_burn_in is not None and args.replica_burn_in < 0:
        raise ValueError(f"--replica-burn-in must be >= 0 taps, got {args.replica_burn_in}")
    if args.K < 1:
        raise ValueError(f"-K must be >= 1, got {args.K}")
    _check_alpha(args.alpha, args.c_method)
    if args.min_count < 1:
        raise ValueError(f"--min-count must be >= 1 counts per bin, got {args.min_count}")
    log = _log(args.quiet)
    with StagedFolder(args.output, force=args.force, what="the report") as work:
        log(f"tapsuite: analysing {args.results} into {args.output}")
        # without --burn-in the loader supplies the stored scene's [trajectory] burn_in (or the
        # NPZ's trajectory_burn_in), so a partial trajectory shorter than it is skipped with a
        # note; only an explicit --burn-in beyond the data is an error
        data = load_volumes(args.results, measure=args.measure, trajectory_csv=args.trajectory_csv,
                            n_particles=args.n_particles, common_replicas=args.common_replicas)
        pairs = _edwards_pairs(args.edwards_pairs, data.amplitudes)
        summary = write_report(data, work, burn_in=args.burn_in, K=args.K, alpha=args.alpha,
                               c_method=args.c_method, bins=args.bins, min_count=args.min_count,
                               edwards_pairs=pairs, replica_burn_in=args.replica_burn_in,
                               fig1_amplitude=args.fig1_amplitude)
    for w in summary.get("warnings", ()):
        print(f"tapsuite: WARNING: {w}", file=sys.stderr)
    _final(f"tapsuite: report written to {Path(args.output) / 'report.html'}")
    return EXIT_OK


def _edwards_pairs(pairs, amplitudes):
    """--edwards-pairs against the data's amplitudes: None (neighbours), every pair, or the
    given pairs, each amplitude one the data has (bad input naming the option otherwise)."""
    amps = sorted(float(a) for a in amplitudes)
    if pairs is None:
        return None
    if pairs == "all":
        return [(a1, a2) for i, a1 in enumerate(amps) for a2 in amps[i + 1:]]
    for a1, a2 in pairs:
        for a in (a1, a2):
            if a not in amps:
                raise ValueError(f"--edwards-pairs {a1:g}:{a2:g}: the data have no ensemble at amplitude "
                                 f"{a:g} (amplitudes: {', '.join(f'{x:g}' for x in amps)})")
    return list(pairs)


def _cmd_compare(args, argv) -> int:
    try:
        from validation.compare import write_comparisons
    except ImportError as exc:
        raise RuntimeError(f"validation.compare is not available in this build ({exc})") from None
    if args.tail is not None and args.tail < 1:
        raise ValueError(f"--tail must be >= 1 taps, got {args.tail}")
    if not 0 < args.alpha < 1:
        raise ValueError(f"--alpha must lie in (0, 1), got {args.alpha:g}")
    paths = [args.a, args.b, *args.more]
    for i, path in enumerate(paths):
        flag = chr(ord("A") + i) if i < 26 else str(i + 1)
        if not Path(path).is_file():
            raise ValueError(f"results file {flag} {path} does not exist" if not Path(path).exists()
                             else f"results file {flag} {path} is not a file")
    log = _log(args.quiet)
    with StagedFolder(args.output, force=args.force, what="the comparison") as work:
        log(f"tapsuite: comparing {args.a} with {', '.join(paths[1:])} into {args.output}")
        res = write_comparisons(paths, work, tail=args.tail, alpha=args.alpha,
                                allow_different=args.allow_different)
    for w in res.get("warnings", ()):
        print(f"tapsuite: WARNING: {w}", file=sys.stderr)
    _final(f"tapsuite: comparison written to {args.output}")
    return EXIT_OK


def _positive(flag: str, values, *, upper: float | None = None) -> None:
    for v in values or ():
        if not (math.isfinite(v) and v > 0 and (upper is None or v <= upper)):
            rng = f"in (0, {upper:g}]" if upper is not None else "> 0"
            raise ValueError(f"{flag} values must be {rng}, got {v:g}")


def _cmd_sweep(args, argv) -> int:
    try:
        from validation.sweep import run_sweep
    except ImportError as exc:
        raise RuntimeError(f"validation.sweep is not available in this build ({exc})") from None
    grid = {}
    _positive("--intervals", args.intervals)
    _positive("--contact-times", args.contact_times)
    _positive("--timestep-fractions", args.timestep_fractions, upper=1.0)
    if args.intervals:
        grid["intervals"] = args.intervals
    if args.rules:
        rules = [r.strip() for r in args.rules.split(",") if r.strip()]
        bad = [r for r in rules if r not in ("fixed", "converged", "sleep")]
        if bad or not rules:
            raise ValueError(f"--rules must list settling rules among fixed, converged, sleep; got {args.rules!r}")
        grid["rules"] = rules
    if args.contact_times:
        grid["contact_times"] = args.contact_times
    if args.timestep_fractions:
        grid["fractions"] = args.timestep_fractions
    if args.laws:
        import json

        try:
            laws = json.loads(args.laws)
        except json.JSONDecodeError as exc:
            raise ValueError(f"--laws is not valid JSON ({exc}): {args.laws!r}") from None
        if not isinstance(laws, list) or not all(isinstance(x, dict) for x in laws):
            raise ValueError(f"--laws must be a JSON list of restitution tables, got {args.laws!r}")
        from edmd import Restitution

        for table in laws:  # fail before any point runs, naming the bad table
            try:
                Restitution.from_mapping(table)
            except ValueError as exc:
                raise ValueError(f"--laws {json.dumps(table)}: {exc}") from None
        grid["laws"] = laws
    scene = _load_scene(args)
    if args.resume:
        if args.force:
            raise ValueError("--resume and --force exclude each other")
        # in place: each finished point is checkpointed there, so an interrupted sweep continues
        points = run_sweep(scene, args.output, log=_log(args.quiet), **grid)
    else:
        with StagedFolder(args.output, force=args.force, what="the sweep") as work:
            points = run_sweep(scene, work, log=_log(args.quiet), **grid)
    failed = sum(p.error is not None for p in points)
    _final(f"tapsuite: sweep written to {Path(args.output) / 'sweep.md'} ({len(points)} points"
           + (f", {failed} failed: see the table)" if failed else ")"))
    return EXIT_OK


def _cmd_calibrate(args, argv) -> int:
    from validation.calibration import calibrate

    if args.speeds is not None and (len(args.speeds) < 2 or min(args.speeds) <= 0
                                    or any(b <= a for a, b in zip(args.speeds, args.speeds[1:]))):
        raise ValueError(f"--speeds must be two or more increasing positive speeds, got {args.speeds}")
    scene = _load_scene(args)
    log = _log(args.quiet)
    with StagedFolder(args.output, force=args.force, what="the calibration") as work:
        log(f"tapsuite: measuring e(u) of {args.scene}'s [lammps] contact into {args.output}")
        doc = calibrate(scene, work, speeds=args.speeds, elastic_below=args.elastic_below)
    e = doc["restitution_table"]["e"]
    if doc["edmd_note"]:
        print(f"tapsuite: WARNING: {doc['edmd_note']}", file=sys.stderr)
    _final(f"tapsuite: calibration written to {Path(args.output) / 'law.toml'}: e(u) from {min(e):.3g} to {max(e):.3g} over "
           f"u = {doc['restitution_table']['u'][0]:g}-{doc['restitution_table']['u'][-1]:g}; wall - pair up to "
           f"{doc['wall_minus_pair_max']:.2g}, timestep error up to {doc['timestep_error_max']:.2g}")
    return EXIT_OK


def _cmd_settle(args, argv) -> int:
    from edmd.settle_study import run_study, summarise, tune

    scene = _load_scene(args)
    if args.tune:
        result = tune(args.output, scene)
        keep = [r for r in result["candidates"] if r["all_pass_where_scene_passes"]]
        best = min(keep, key=lambda r: r["cpu_per_tap"]) if keep else None
        full = [r for r in result["candidates"] if r["all_pass"]]
        every = min(full, key=lambda r: r["cpu_per_tap"]) if full else None

        def rule(r):
            return f"window {r['window']:g}, tolerance {r['tolerance']:g}, {r['cpu_ratio']:.2f}x the scene rule's CPU"
        print(f"tapsuite: tuning written to {args.output}/tuning.md ({len(result['candidates'])} rules"
              + (f"; the cheapest that keeps every pass: {rule(best)}" if best else "")
              + (f"; the cheapest that passes every verdict: {rule(every)}" if every and every is not best else "")
              + ")")
        return EXIT_OK
    beds = args.beds if args.beds is not None else min(scene.ensemble.replicas, 64)
    if beds < 2:
        raise ValueError(f"--beds must be >= 2 (a paired comparison needs two beds), got {beds}")
    if args.warmup < 0:
        raise ValueError(f"--warmup must be >= 0, got {args.warmup}")
    if any(f <= 1 for f in args.factors):
        raise ValueError(f"--factors must all be > 1 (a plain wait longer than the rule's), got {args.factors}")
    amps = args.amplitudes or scene.tapping.amplitudes
    bad = [a for a in amps if not (math.isfinite(a) and a >= 0)]
    if bad:
        raise ValueError(f"--amplitudes must be >= 0, got {bad[0]:g}")
    if args.workers is not None and args.workers < 0:
        raise ValueError(f"--workers must be >= 0, got {args.workers}")
    if not args.connect_timeout > 0:
        raise ValueError(f"--connect-timeout must be > 0 seconds, got {args.connect_timeout}")
    out = Path(args.output)
    if out.exists() and not out.is_dir():
        raise OutputLocationError(f"-o {out}: exists and is not a directory; -o names the study folder "
                                  "(created if missing): choose another name or remove the file")
    log = _log(args.quiet)

    def study(folder):
        from edmd.executors import make_executor

        # no flag: the records one after the other here, as before (--workers 0 the same)
        serial = args.workers is None and not (args.scheduler or args.scheduler_file)
        with make_executor(workers=args.workers, scheduler=args.scheduler, serial=serial,
                           timeout=args.connect_timeout, scheduler_file=args.scheduler_file) as ex:
            run_study(scene, folder, beds=beds, amplitudes=amps, warmup=args.warmup,
                      factors=tuple(args.factors), log=log, quiet=args.quiet, executor=ex)
        return summarise(folder, scene)

    nonempty = out.is_dir() and any(out.iterdir())
    if args.force and nonempty:
        # start again: the new study is built beside the old folder and replaces it only when
        # complete (an interrupted --force study is discarded; write to a new -o to keep one)
        with StagedFolder(out, force=True, what="the study") as work:
            result = study(work)
    else:
        if nonempty and not (out / "records.jsonl").exists():
            raise OutputLocationError(f"-o {out}: the folder exists, is not empty and holds no settling "
                                      "study (no records.jsonl); pass --force to replace it, or choose "
                                      "another -o")
        result = study(out)  # a new study, or continue the one in the folder (its scene is checked)
    verdicts = [c[m]["verdict"] for e in result["amplitudes"].values() for c in e["comparisons"].values()
                for m in c]
    _final(f"tapsuite: settling study written to {out / 'settling.md'} "
           f"({verdicts.count('passes')} pass, {verdicts.count('fails')} fail, "
           f"{verdicts.count('cannot tell')} cannot tell)")
    return EXIT_OK


def _cmd_verify(args, argv) -> int:
    import json
    import os

    from analysis.store import verify

    if not os.path.exists(args.results):
        print(f"tapsuite: error: {args.results} does not exist", file=sys.stderr)
        return EXIT_INPUT
    rep = verify(args.results)
    if args.json:
        def keys(d):
            return {str(k): (keys(v) if isinstance(v, dict) else v) for k, v in d.items()}
        print(json.dumps(keys(rep), indent=1, sort_keys=True))
    else:
        sums = "checksums" if rep["checksums"] else "no checksums (schema 1: only finiteness is checked)"
        print(f"{rep['path']}: schema {rep['schema_version']}, {sums}")
        for a, e in rep["ensemble"].items():
            bad = f", {len(e['corrupt'])} CORRUPT" if e["corrupt"] else ""
            print(f"  ensemble A={a:g}: {e['done']} of {e['total']} replicas verified{bad}")
            for r, why in sorted(e["corrupt"].items())[:20]:
                print(f"    replica {r}: {why}")
        for a, t in rep["trajectories"].items():
            state = f"CORRUPT: {t['corrupt']}" if t["corrupt"] else "verified"
            print(f"  trajectory A={a:g}: {max(t['rows'] - 1, 0)} of {t['total'] - 1} taps, {state}")
        for p in rep["problems"]:
            print(f"  problem: {p}")
        print(f"status: {rep['status']}")
    return EXIT_OK if rep["status"] == "ok" else EXIT_FAILURE


def _cmd_scene(args, argv) -> int:
    sys.stdout.write(_load_scene(args).to_toml())
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = _parser().parse_args(argv)
    try:  # first: edmd's import checks that analysis and validation are this installation's
        import edmd  # noqa: F401 (edmd._layout: a user's own analysis/ in the working directory)
    except ImportError as exc:
        print(f"tapsuite: error: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    rc = _main(args, argv)
    from analysis.store import unclosed_files

    if unclosed_files():  # HDF5 could not close a file (disk full): its exit handler could crash
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(rc)
    return rc


def _main(args, argv) -> int:
    from analysis.store import StoreBusy, StoreError, StoreIOError
    from edmd.ensemble import EnsembleError, Interrupted, OutputExistsError
    from edmd.interrupts import sigterm_as_interrupt
    from edmd.scene import SceneError

    sigterm_as_interrupt()
    handler = {"run": _cmd_run, "trajectory": _cmd_trajectory, "demo": _cmd_demo,
               "analyze": _cmd_analyze, "compare": _cmd_compare, "sweep": _cmd_sweep,
               "settle": _cmd_settle, "calibrate": _cmd_calibrate, "scene": _cmd_scene, "verify": _cmd_verify}[args.command]
    try:
        return handler(args, argv)
    except (StoreBusy, StoreIOError) as exc:  # the system, not the command: a failure
        print(f"tapsuite: error: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    except Interrupted as exc:
        print(f"tapsuite: {exc}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except KeyboardInterrupt:
        print("tapsuite: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except (SceneError, StoreError, OutputExistsError, ValueError) as exc:
        print(f"tapsuite: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except (EnsembleError, RuntimeError) as exc:
        print(f"tapsuite: error: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    except OSError as exc:  # the runners name their own (store creation, disk full); the rest here
        print(f"tapsuite: error: {_os_error_message(exc)}", file=sys.stderr)
        return EXIT_INPUT if exc.errno in _INPUT_ERRNOS else EXIT_FAILURE


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
