"""The cluster path (docs/running.md, "On a cluster"): `--scheduler-file` for `run` and
`trajectory`, the SLURM launcher's generated job script (no SLURM needed), the driver batch
script run end to end on a LocalCluster, and the scheduler file's errors."""

import importlib.util
import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from analysis.store import open_results
from tapsuite.cli import main
from tiny_scene import cli_scene

ROOT = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
FIELDS = ("volumes", "bulk_volumes", "kinetic_energy", "events")


def volumes(path):
    """Every stored volume array: the ensemble's per amplitude, and the trajectories'."""
    r = open_results(path)
    out = {("ensemble", a, f): getattr(r, f)(a) for a in r.amplitudes for f in FIELDS}
    for a in r.trajectory_amplitudes:
        if r.trajectory_rows(a):
            for f, v in r.trajectory(a).items():
                out[("trajectory", a, f)] = v
    return out


def assert_same(x, y):
    assert x.keys() == y.keys() and x
    for k in x:
        assert np.array_equal(x[k], y[k], equal_nan=True), k


def _study_records(folder):
    """A settling study's records less their CPU timings, in (amplitude, bed) order."""
    out = []
    for line in (folder / "records.jsonl").read_text().splitlines():
        r = json.loads(line)
        r.pop("rule_cpu")
        for x in r["plain"] + list(r["reference"].values()):
            x.pop("cpu")
        out.append(r)
    return sorted(out, key=lambda r: (r["amplitude"], r["bed"]))


def launcher():
    spec = importlib.util.spec_from_file_location("slurm_cluster", ROOT / "cluster" / "slurm_cluster.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def documented_launcher_lines() -> list[list[str]]:
    """The `python cluster/slurm_cluster.py ...` lines of docs/running.md's bash blocks."""
    text = (ROOT / "docs" / "running.md").read_text(encoding="utf-8")
    out = []
    for block in re.findall(r"^```bash\n(.*?)^```", text, flags=re.S | re.M):
        for line in block.replace("\\\n", " ").splitlines():
            words = shlex.split(line, comments=True)
            if words[:2] == ["python", "cluster/slurm_cluster.py"]:
                out.append([w for w in words[2:] if w != "&"])
    return out


@pytest.fixture
def scene(tmp_path):
    p = tmp_path / "scenes" / "paper.toml"
    p.parent.mkdir()
    p.write_text(cli_scene("cluster"))
    return p


# ------------------------------------------------------------- (a) the SLURM job script
def test_the_slurm_job_script_asks_for_what_was_requested_and_starts_workers_on_the_scheduler(tmp_path, capsys):
    pytest.importorskip("dask_jobqueue")
    rc = launcher().main(["--scheduler-file", str(tmp_path / "unused.json"), "--jobs", "3", "--cores", "8",
                          "--memory", "16GB", "--walltime", "12:00:00", "--account", "granular", "--queue", "cpu",
                          "--job-extra=--constraint=amd", "--prologue", "module load gcc", "--lifetime", "11h",
                          "--python", "/opt/tapsuite/.venv/bin/python", "--host", "127.0.0.1",
                          "--dashboard", ":0", "--dry-run"])
    assert rc == 0
    script = capsys.readouterr().out
    lines = script.splitlines()
    for want in ("#SBATCH -A granular", "#SBATCH -p cpu", "#SBATCH --cpus-per-task=8", "#SBATCH -t 12:00:00",
                 "#SBATCH --constraint=amd", "module load gcc"):
        assert want in lines, (want, script)
    assert any(re.fullmatch(r"#SBATCH --mem=1[56]G", ln) for ln in lines), script  # 16 GB, in SLURM's units
    worker = [ln for ln in lines if "distributed.cli.dask_worker" in ln]
    assert len(worker) == 1, script
    w = worker[0].split()
    assert w[0] == "/opt/tapsuite/.venv/bin/python"
    assert re.fullmatch(r"tcp://127\.0\.0\.1:\d+", w[w.index("distributed.cli.dask_worker") + 1]), worker
    assert w[w.index("--nworkers") + 1] == "8" and w[w.index("--nthreads") + 1] == "1"  # one process per core
    assert w[w.index("--lifetime") + 1] == "11h"
    assert not (tmp_path / "unused.json").exists()  # a dry run writes nothing


def test_the_documented_launcher_commands_make_a_job_script(capsys):
    pytest.importorskip("dask_jobqueue")
    lines = [argv for argv in documented_launcher_lines() if "--local" not in argv]
    assert lines, "docs/running.md shows no `python cluster/slurm_cluster.py` command"
    for argv in lines:
        assert launcher().main(argv + ["--host", "127.0.0.1", "--dashboard", ":0", "--dry-run"]) == 0, argv
        assert "distributed.cli.dask_worker tcp://127.0.0.1:" in capsys.readouterr().out


# ------------------------------------------------ (b) a LocalCluster behind a scheduler file
def test_scheduler_file_run_and_trajectory_give_the_serial_numbers(tmp_path, scene):
    distributed = pytest.importorskip("distributed")
    serial, dask = tmp_path / "serial.h5", tmp_path / "dask.h5"
    assert main(["run", "edmd", str(scene), "-o", str(serial), "--workers", "0", "-q"]) == 0
    assert main(["trajectory", "edmd", str(scene), "--amplitude", "4", "-o", str(serial), "--resume", "-q"]) == 0
    sf = tmp_path / "scheduler.json"
    with distributed.LocalCluster(n_workers=1, processes=False, threads_per_worker=1, protocol="tcp",
                                  host="127.0.0.1", dashboard_address=":0",
                                  scheduler_kwargs={"scheduler_file": str(sf)}):
        assert json.loads(sf.read_text())["address"].startswith("tcp://127.0.0.1:")
        assert main(["run", "edmd", str(scene), "-o", str(dask), "--scheduler-file", str(sf), "-q"]) == 0
        assert main(["trajectory", "edmd", str(scene), "--amplitude", "4", "-o", str(dask), "--resume",
                     "--scheduler-file", str(sf), "-q"]) == 0
    assert_same(volumes(dask), volumes(serial))
    r = open_results(dask)
    assert r.trajectory_rows(4.0) == 5 and r.completed(2.0).all()


def test_a_settling_study_behind_a_scheduler_file_writes_the_serial_records(tmp_path, scene):
    distributed = pytest.importorskip("distributed")
    args = ["settle", str(scene), "--beds", "2", "--amplitudes", "2", "--warmup", "0", "-q"]
    assert main([*args, "-o", str(tmp_path / "serial")]) == 0
    sf = tmp_path / "scheduler.json"
    with distributed.LocalCluster(n_workers=1, processes=False, threads_per_worker=1, protocol="tcp",
                                  host="127.0.0.1", dashboard_address=":0",
                                  scheduler_kwargs={"scheduler_file": str(sf)}):
        assert main([*args, "-o", str(tmp_path / "dask"), "--scheduler-file", str(sf)]) == 0

    assert len(_study_records(tmp_path / "serial")) == 2
    assert _study_records(tmp_path / "dask") == _study_records(tmp_path / "serial")


def test_the_driver_batch_script_runs_the_paper_command_on_a_local_cluster(tmp_path, scene):
    """cluster/driver.sbatch as SLURM would run it, with the launcher's --local instead of
    SLURM jobs: the same launcher, scheduler file and `tapsuite run ... --scheduler-file
    --resume`; the store is bitwise the serial run's and nothing is left running."""
    assert main(["run", "edmd", str(scene), "-o", str(tmp_path / "serial.h5"), "--workers", "0", "-q"]) == 0
    env = dict(ENV, TAPSUITE_HOME=str(ROOT), TAPSUITE_PYTHON=sys.executable, SLURM_SUBMIT_DIR=str(tmp_path),
               SLURM_JOB_ID="4242", TAPSUITE_LAUNCHER_ARGS="--local 1 --dashboard :0")
    res = subprocess.run(["bash", str(ROOT / "cluster" / "driver.sbatch")], cwd="/", env=env,
                         capture_output=True, text=True, timeout=240, start_new_session=True)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "1 workers up; wrote" in res.stderr and "scheduler-4242.json" in res.stderr
    assert "Traceback" not in res.stderr
    assert_same(volumes(tmp_path / "paper.h5"), volumes(tmp_path / "serial.h5"))
    assert not (tmp_path / "scheduler-4242.json").exists()  # the launcher removed its file
    left = subprocess.run(["pgrep", "-f", "slurm_cluster.py .*scheduler-4242.json"], capture_output=True,
                          text=True).stdout
    assert left.strip() == "", "the launcher outlived its driver"


def test_the_driver_batch_script_runs_the_settling_study_on_a_local_cluster(tmp_path, scene):
    """TAPSUITE_STUDY=settle: the same job runs `tapsuite settle ... --scheduler-file`, whose
    records are the serial study's."""
    args = ["--beds", "2", "--amplitudes", "2", "--warmup", "0"]
    assert main(["settle", str(scene), "-o", str(tmp_path / "serial"), *args, "-q"]) == 0
    env = dict(ENV, TAPSUITE_HOME=str(ROOT), TAPSUITE_PYTHON=sys.executable, SLURM_SUBMIT_DIR=str(tmp_path),
               SLURM_JOB_ID="4343", TAPSUITE_LAUNCHER_ARGS="--local 1 --dashboard :0", TAPSUITE_STUDY="settle",
               TAPSUITE_OUTPUT="study", TAPSUITE_SETTLE_ARGS=" ".join(args))
    res = subprocess.run(["bash", str(ROOT / "cluster" / "driver.sbatch")], cwd="/", env=env,
                         capture_output=True, text=True, timeout=240, start_new_session=True)
    assert res.returncode == 0, res.stderr[-3000:]
    assert _study_records(tmp_path / "study") == _study_records(tmp_path / "serial")
    assert len(_study_records(tmp_path / "study")) == 2
    assert not (tmp_path / "scheduler-4343.json").exists()


def test_the_driver_batch_script_refuses_an_unknown_study(tmp_path):
    env = dict(ENV, TAPSUITE_HOME=str(ROOT), SLURM_SUBMIT_DIR=str(tmp_path), TAPSUITE_STUDY="sweep")
    res = subprocess.run(["bash", str(ROOT / "cluster" / "driver.sbatch")], env=env, capture_output=True,
                         text=True, timeout=60)
    assert res.returncode == 2 and "TAPSUITE_STUDY=sweep: must be run or settle" in res.stderr


def test_the_driver_batch_script_stops_when_the_launcher_cannot_start(tmp_path, scene):
    env = dict(ENV, TAPSUITE_HOME=str(ROOT), TAPSUITE_PYTHON=sys.executable, SLURM_SUBMIT_DIR=str(tmp_path),
               TAPSUITE_LAUNCHER_ARGS="--local 0")
    res = subprocess.run(["bash", str(ROOT / "cluster" / "driver.sbatch")], env=env, capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 1
    assert "--local must be >= 1" in res.stderr and "ended before writing" in res.stderr
    assert not (tmp_path / "paper.h5").exists()


# --------------------------------------------------------------------- (c) the errors
@pytest.mark.parametrize("content, why", [
    (None, "no such file (waited 0.5 s"),
    ("{not json", "not a Dask scheduler file (not JSON"),
    ('{"type": "Scheduler"}', 'no "address" in its JSON'),
    ("folder", "is a folder, not a Dask scheduler file"),
])
@pytest.mark.parametrize("command", ["run", "trajectory"])
def test_a_bad_scheduler_file_is_bad_input_naming_the_file(tmp_path, scene, capsys, content, why, command):
    sf = tmp_path / "sched.json"
    if content == "folder":
        sf.mkdir()
    elif content is not None:
        sf.write_text(content)
    out = tmp_path / "o.h5"
    extra = ["--amplitude", "4"] if command == "trajectory" else []
    rc = main([command, "edmd", str(scene), "-o", str(out), *extra, "--scheduler-file", str(sf),
               "--connect-timeout", "0.5", "-q"])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert f"tapsuite: error: --scheduler-file {sf}: " in err and why in err, err
    assert "Traceback" not in err and not out.exists()


def test_a_scheduler_file_naming_a_dead_scheduler_is_a_failure_naming_file_and_address(tmp_path, scene, capsys):
    sf = tmp_path / "sched.json"
    sf.write_text(json.dumps({"type": "Scheduler", "address": "tcp://127.0.0.1:9"}))
    rc = main(["run", "edmd", str(scene), "-o", str(tmp_path / "o.h5"), "--scheduler-file", str(sf),
               "--connect-timeout", "2", "-q"])
    err = capsys.readouterr().err
    assert rc == 1, err
    assert f"--scheduler-file {sf}: cannot connect to the Dask scheduler at tcp://127.0.0.1:9 that it names" in err
    assert not (tmp_path / "o.h5").exists()


def test_a_scheduler_without_workers_is_a_failure_after_the_timeout(tmp_path, scene, capsys):
    distributed = pytest.importorskip("distributed")
    sf = tmp_path / "sched.json"
    with distributed.LocalCluster(n_workers=0, protocol="tcp", host="127.0.0.1", dashboard_address=":0",
                                  scheduler_kwargs={"scheduler_file": str(sf)}) as cluster:
        rc = main(["run", "edmd", str(scene), "-o", str(tmp_path / "o.h5"), "--scheduler-file", str(sf),
                   "--connect-timeout", "1", "-q"])
        err = capsys.readouterr().err
        assert rc == 1, err
        assert f"--scheduler-file {sf}: the Dask scheduler at {cluster.scheduler_address} has no workers" in err
    assert not (tmp_path / "o.h5").exists()


def test_scheduler_file_excludes_the_other_executors(tmp_path, scene, capsys):
    for other in (["--workers", "2"], ["--scheduler", "tcp://127.0.0.1:9"], ["--partitions", "2"]):
        with pytest.raises(SystemExit) as e:
            main(["run", "edmd", str(scene), "-o", str(tmp_path / "o.h5"), "--scheduler-file", "s.json", *other])
        assert e.value.code == 2
        assert "not allowed with argument" in capsys.readouterr().err


# ------------------------------------------------ (c) the window of units in flight
def _slow_unit(x):
    import time

    time.sleep(0.3)
    return x


def test_the_dask_window_grows_to_twice_the_workers_that_join_during_the_run():
    # a driver that connects while worker jobs are still queued: one worker at connect time,
    # a second one joins after the first unit came back; from the next completion on, two
    # units per worker are in flight
    distributed = pytest.importorskip("distributed")
    from edmd.executors import DaskExecutor

    with distributed.LocalCluster(n_workers=1, processes=False, threads_per_worker=1, protocol="tcp",
                                  host="127.0.0.1", dashboard_address=":0") as cluster:
        with DaskExecutor(cluster.scheduler_address) as ex:
            assert ex.workers == 1 and ex.window == 2
            got, in_flight = [], []
            for key, result, exc in ex.imap_unordered(_slow_unit, [(k, (k,)) for k in range(12)]):
                assert exc is None and result == key
                got.append(key)
                in_flight.append(len(ex._live))
                if len(got) == 1:
                    cluster.scale(2)
                    ex._client.wait_for_workers(2, timeout=60)
            assert sorted(got) == list(range(12))
            assert in_flight[0] == 2          # the one worker's two units
            assert max(in_flight) == 4        # two per worker once the second has joined
            assert ex.workers == 2 and ex.window == 4
        with DaskExecutor(cluster.scheduler_address, window=3) as fixed:  # a window given is kept
            assert fixed.refresh_window() == 3 and fixed.window == 3
