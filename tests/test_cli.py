"""The `tapsuite` command: run, resume after SIGKILL, bad input, trajectory, scene, demo."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from analysis.store import open_results
from edmd.scene import Scene
from tapsuite.cli import main
from tiny_scene import TINY_PHYSICS

ROOT = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))

SCENE = """\
name = "cli"
[system]
n_particles = 24
phi_initial = 0.2
""" + TINY_PHYSICS + """taps = 4
[ensemble]
replicas = 3
seed = 21
[trajectory]
taps = 6
chunk_taps = 4
"""
FIELDS = ("volumes", "bulk_volumes", "kinetic_energy", "events")


def write_scene(tmp_path, text=SCENE, name="scene.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def fingerprint(path):
    st = os.stat(path)
    return Path(path).read_bytes(), st.st_mtime_ns


def all_arrays(path):
    r = open_results(path)
    return {(a, f): getattr(r, f)(a) for a in r.amplitudes for f in FIELDS}


def assert_same(x, y):
    assert x.keys() == y.keys()
    for k in x:
        assert np.array_equal(x[k], y[k]), k


def tapsuite(*args, cwd, timeout=300):
    return subprocess.run([sys.executable, "-m", "tapsuite", *map(str, args)], cwd=cwd, env=ENV,
                          capture_output=True, text=True, timeout=timeout)


# ---------------------------------------------------------------- run, overrides, scene
def test_run_with_overrides_records_them_in_the_stored_scene(tmp_path, capsys):
    sc = write_scene(tmp_path)
    out = tmp_path / "o.h5"
    rc = main(["run", "edmd", str(sc), "-o", str(out), "--workers", "0", "--quiet",
               "--replicas", "2", "--taps", "2", "--amplitudes", "3,5.5"])
    assert rc == 0
    r = open_results(out)
    stored = Scene.loads(r.scene_text)
    assert (stored.ensemble.replicas, stored.tapping.taps, stored.tapping.amplitudes) == (2, 2, (3.0, 5.5))
    assert r.amplitudes == [3.0, 5.5] and r.volumes(3.0).shape == (2, 3) and r.completed(5.5).all()
    assert r.trajectory_amplitudes == [3.0, 5.5]  # preallocated for `tapsuite trajectory --resume`
    # `tapsuite scene` prints the same canonical text for the same overrides
    assert main(["scene", str(sc), "--replicas", "2", "--taps", "2", "--amplitudes", "3,5.5"]) == 0
    assert capsys.readouterr().out == r.scene_text


def test_trajectory_command_into_the_run_file(tmp_path):
    sc = write_scene(tmp_path)
    out = tmp_path / "o.h5"
    assert main(["run", "edmd", str(sc), "-o", str(out), "--workers", "0", "--quiet"]) == 0
    assert main(["trajectory", "edmd", str(sc), "--amplitude", "4", "-o", str(out), "--quiet"]) == 2  # exists
    assert main(["trajectory", "edmd", str(sc), "--amplitude", "4", "-o", str(out), "--quiet", "--resume"]) == 0
    r = open_results(out)
    assert r.trajectory_rows(4.0) == 7 and r.trajectory_rows(2.0) == 0
    assert np.array_equal(r.trajectory(4.0)["volumes"][:5], r.volumes(4.0)[0])


# ---------------------------------------------------------------- acceptance 2: SIGKILL, then --resume
def test_sigkilled_run_leaves_a_readable_file_and_resume_is_bitwise_uninterrupted(tmp_path):
    # enough units (~10 ms each) that the interrupt lands mid-run, not in the last few
    sc = write_scene(tmp_path, SCENE.replace("replicas = 3", "replicas = 400"))
    out, ref = tmp_path / "killed.h5", tmp_path / "ref.h5"
    cmd = [sys.executable, "-m", "tapsuite", "run", "edmd", str(sc), "-o", str(out), "--workers", "1", "--quiet"]
    proc = subprocess.Popen(cmd, cwd=tmp_path, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)
    total = 80
    done = 0
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if out.exists():
                r = open_results(out)
                done = int(sum(r.completed(a).sum() for a in r.amplitudes))
                if done >= 3:
                    break
            time.sleep(0.01)
        assert proc.poll() is None, f"run ended before the kill ({done} done): {proc.stderr.read().decode()}"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        time.sleep(0.5)
        try:  # the orphaned pool worker (same session) must not outlive the test
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    assert proc.returncode == -signal.SIGKILL
    r = open_results(out)  # the killed file opens without error
    done = int(sum(r.completed(a).sum() for a in r.amplitudes))
    assert 3 <= done < total
    partial = all_arrays(out)
    flags = {a: r.completed(a) for a in r.amplitudes}

    res = tapsuite("run", "edmd", sc, "-o", out, "--workers", "2", "--quiet", "--resume", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    res = tapsuite("run", "edmd", sc, "-o", ref, "--workers", "0", "--quiet", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    want, got = all_arrays(ref), all_arrays(out)
    assert_same(got, want)
    # rows completed before the kill were kept, not recomputed differently
    for (a, f), v in partial.items():
        rows = flags[a]
        assert np.array_equal(v[rows], want[(a, f)][rows])
        assert (np.isnan(v[~rows]).all() if v.dtype.kind == "f" else (v[~rows] == 0).all())


# ---------------------------------------------------------------- acceptance 3: bad input
BAD = [
    ("malformed", SCENE.replace("[tapping]", "[tapping"), [], r"bad\.toml: malformed TOML"),
    ("unknown key", SCENE.replace("taps = 4", "taps = 4\namplitude = 3"), [], r"bad\.toml: \[tapping\] amplitude: unknown key"),
    ("negative replicas", SCENE.replace("replicas = 3", "replicas = -3"), [], r"bad\.toml: \[ensemble\] replicas = -3: must be >= 1"),
    ("negative amplitude", SCENE.replace("[2.0, 4.0]", "[2.0, -4.0]"), [], r"bad\.toml: \[tapping\] amplitudes\[1\] = -4.0: must be >= 0"),
    ("negative --replicas", SCENE, ["--replicas", "-2"], r"\[ensemble\] replicas = -2: must be >= 1"),
    ("negative --amplitudes", SCENE, ["--amplitudes=-1,2"], r"\[tapping\] amplitudes\[0\] = -1.0: must be >= 0"),
    ("engine cannot prepare", SCENE.replace("phi_initial = 0.2", "phi_initial = 0.45"), [],
     r"bad\.toml: \[system\] phi_initial: the engine cannot prepare"),
]


@pytest.mark.parametrize("what,text,extra,expect", BAD, ids=[b[0] for b in BAD])
def test_bad_input_is_a_clear_error_and_touches_no_file(tmp_path, capsys, what, text, extra, expect):
    sc = write_scene(tmp_path, text, "bad.toml")
    existing = tmp_path / "existing.h5"
    existing.write_bytes(b"precious")
    before = fingerprint(existing), fingerprint(sc)
    for args in (["-o", str(tmp_path / "new.h5")], ["-o", str(existing), "--force"], ["-o", str(existing), "--resume"]):
        rc = main(["run", "edmd", str(sc), *args, "--workers", "0", "--quiet", *extra])
        err = capsys.readouterr().err
        assert rc == 2, err
        import re

        assert re.search(expect, err), err
        assert err.startswith("tapsuite: error: ") and "Traceback" not in err
    assert (fingerprint(existing), fingerprint(sc)) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml", "existing.h5"]


def test_existing_output_without_resume_or_force_is_refused(tmp_path, capsys):
    sc = write_scene(tmp_path)
    out = tmp_path / "o.h5"
    assert main(["run", "edmd", str(sc), "-o", str(out), "--workers", "0", "--quiet"]) == 0
    before = fingerprint(out)
    assert main(["run", "edmd", str(sc), "-o", str(out), "--workers", "0", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert f"tapsuite: error: {out} already exists; pass --resume to continue it or --force to replace it" in err
    assert fingerprint(out) == before


def test_resume_against_a_different_scene_is_refused(tmp_path, capsys):
    sc = write_scene(tmp_path)
    out = tmp_path / "o.h5"
    assert main(["run", "edmd", str(sc), "-o", str(out), "--workers", "0", "--quiet"]) == 0
    before = fingerprint(out)
    for extra in (["--taps", "5"], ["--amplitudes", "2,4,6"]):
        assert main(["run", "edmd", str(sc), "-o", str(out), "--workers", "0", "--quiet", "--resume", *extra]) == 2
        err = capsys.readouterr().err
        assert f"cannot resume {out}: it holds a different scene" in err, err
    other = write_scene(tmp_path, SCENE.replace("seed = 21", "seed = 22"), "other.toml")
    assert main(["run", "edmd", str(other), "-o", str(out), "--quiet", "--resume"]) == 2
    assert "stored 'seed = 21', given 'seed = 22'" in capsys.readouterr().err
    assert fingerprint(out) == before


def test_resume_and_force_together_is_a_usage_error(tmp_path, capsys):
    sc = write_scene(tmp_path)
    with pytest.raises(SystemExit) as info:
        main(["run", "edmd", str(sc), "-o", str(tmp_path / "o.h5"), "--resume", "--force"])
    assert info.value.code == 2
    assert "not allowed with argument" in capsys.readouterr().err
    assert not (tmp_path / "o.h5").exists()


def test_missing_scene_file(tmp_path, capsys):
    assert main(["run", "edmd", str(tmp_path / "nope.toml"), "-o", str(tmp_path / "o.h5")]) == 2
    assert "nope.toml: cannot read scene file" in capsys.readouterr().err


# ---------------------------------------------------------------- demo (tiny scene)
def test_demo_runs_a_scene_end_to_end_into_its_folder(tmp_path):
    sc = write_scene(tmp_path, SCENE.replace("burn_in", "#") + "[snapshots]\nevery = 2\nreplicas = [0]\n")
    res = tapsuite("demo", "-o", tmp_path / "demo", "--scene", sc, "--workers", "2", "--quiet", "--no-lammps",
                   cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    d = tmp_path / "demo"
    assert "results" in res.stdout and str(d / "results.h5") in res.stdout
    r = open_results(d / "results.h5")
    assert all(r.completed(a).all() for a in r.amplitudes)
    assert r.trajectory_rows(2.0) == 7 and r.trajectory_rows(4.0) == 7
    assert (d / "results.snapshots" / "A2.0_r000000.dump").is_file()
    assert (d / "OUTPUTS.txt").is_file()
    # running it again continues (nothing to do) instead of refusing or clobbering
    before = fingerprint(d / "results.h5")
    res = tapsuite("demo", "-o", d, "--scene", sc, "--workers", "1", "--quiet", "--no-lammps", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert fingerprint(d / "results.h5")[0] == before[0]


def test_ctrl_c_stops_cleanly_prints_how_to_resume_and_resume_finishes(tmp_path):
    # enough units (~10 ms each) that the interrupt lands mid-run, not in the last few
    sc = write_scene(tmp_path, SCENE.replace("replicas = 3", "replicas = 400"))
    out = tmp_path / "int.h5"
    cmd = [sys.executable, "-m", "tapsuite", "run", "edmd", str(sc), "-o", str(out), "--workers", "2"]
    # Ctrl-C as in a terminal: a shell starts background jobs (CI may run us as one) with
    # SIGINT ignored, which the child would inherit
    proc = subprocess.Popen(cmd, cwd=tmp_path, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if out.exists() and sum(open_results(out).completed(2.0)) >= 2:
                break
            time.sleep(0.01)
        assert proc.poll() is None
        os.kill(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    assert proc.returncode == 130, err
    assert "interrupted: " in err and f"units are safely in {out}" in err
    assert "--resume" in err and "Traceback" not in err
    hint = err.split("to finish: ", 1)[1].strip().splitlines()[0]
    assert hint.startswith("tapsuite run edmd ") and hint.endswith("--resume")
    time.sleep(0.5)  # no worker outlives the interrupted run (zombies awaiting a reaper do not count)
    ps = subprocess.run(["ps", "-o", "stat=,pid=,cmd=", "-g", str(proc.pid)], capture_output=True, text=True).stdout
    assert [line for line in ps.splitlines() if line.strip() and not line.strip().startswith("Z")] == []
    res = tapsuite(*hint.split()[1:], "--quiet", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    r = open_results(out)
    assert all(r.completed(a).all() for a in r.amplitudes)


def test_scheduler_flag_runs_on_a_dask_cluster_with_the_serial_numbers(tmp_path):
    distributed = pytest.importorskip("distributed")
    sc = write_scene(tmp_path)
    assert main(["run", "edmd", str(sc), "-o", str(tmp_path / "serial.h5"), "--workers", "0", "--quiet"]) == 0
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        rc = main(["run", "edmd", str(sc), "-o", str(tmp_path / "dask.h5"), "--scheduler",
                   cluster.scheduler_address, "--quiet"])
    assert rc == 0
    assert_same(all_arrays(tmp_path / "dask.h5"), all_arrays(tmp_path / "serial.h5"))


def test_unreachable_scheduler_is_a_clear_error(tmp_path, capsys):
    sc = write_scene(tmp_path)
    rc = main(["run", "edmd", str(sc), "-o", str(tmp_path / "o.h5"), "--scheduler", "tcp://127.0.0.1:9",
               "--connect-timeout", "2", "--quiet"])
    assert rc == 1
    assert "cannot connect to the Dask scheduler at tcp://127.0.0.1:9" in capsys.readouterr().err
    assert not (tmp_path / "o.h5").exists()


def _run_in_pty(args, cwd):
    """Run `python -m tapsuite ARGS` on a 100-column pseudo-terminal; return what it printed."""
    import fcntl
    import pty
    import struct
    import termios

    pid, fd = pty.fork()
    if pid == 0:  # child: a terminal of known width, then the command
        try:
            fcntl.ioctl(1, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
            os.chdir(cwd)
            os.execve(sys.executable, [sys.executable, "-m", "tapsuite", *map(str, args)], ENV)
        finally:
            os._exit(127)
    data = b""
    while True:
        try:
            chunk = os.read(fd, 4096)
        except OSError:
            break
        if not chunk:
            break
        data += chunk
    _, status = os.waitpid(pid, 0)
    os.close(fd)
    return os.waitstatus_to_exitcode(status), data.decode(errors="replace")


def test_progress_bar_on_a_terminal_shows_units_eta_and_events_per_second(tmp_path):
    sc = write_scene(tmp_path, SCENE.replace("replicas = 3", "replicas = 10"))
    rc, text = _run_in_pty(["run", "edmd", sc, "-o", tmp_path / "t.h5", "--workers", "1"], tmp_path)
    assert rc == 0, text
    final = [line for line in text.replace("\r", "\n").splitlines() if "20/20" in line]
    assert final, text
    assert "unit/s" in final[-1] and "events/s" in final[-1] and "00:00" in final[-1]  # rate, ETA/elapsed
    rc, text = _run_in_pty(["run", "edmd", sc, "-o", tmp_path / "q.h5", "--workers", "1", "--quiet"], tmp_path)
    lines = text.strip().splitlines()
    assert rc == 0 and len(lines) == 1 and lines[0].startswith("tapsuite: wrote "), text  # --quiet: the final line only


def test_no_progress_bar_when_not_on_a_terminal(tmp_path):
    sc = write_scene(tmp_path)
    res = tapsuite("run", "edmd", sc, "-o", tmp_path / "o.h5", "--workers", "0", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "unit/s" not in res.stderr and "\r" not in res.stderr
    assert "units to run" in res.stderr and "wrote" in res.stderr  # the plain start/finish lines


@pytest.mark.slow
def test_the_shipped_demo_runs_to_completion_within_budget(tmp_path):
    """Acceptance 4's second half (the README's `tapsuite demo`) runs to completion (~6-13
    minutes on 2 cores, by host and load: docs/running.md)."""
    t0 = time.monotonic()
    # the timeout only guards against a hang: ~13 min measured on a slow host beside other jobs
    res = tapsuite("demo", "-o", tmp_path / "demo_output", "--quiet", cwd=tmp_path, timeout=2400)
    wall = time.monotonic() - t0
    assert res.returncode == 0, res.stderr
    d = tmp_path / "demo_output"
    r = open_results(d / "results.h5")
    assert all(r.completed(a).all() for a in r.amplitudes)
    assert all(r.trajectory_rows(a) == Scene.loads(r.scene_text).trajectory.taps + 1 for a in r.trajectory_amplitudes)
    assert (d / "report" / "report.html").is_file()
    # its time is measured, not asserted (performance lives in benchmarks; docs/running.md
    # records it): a loaded machine must not turn a correct demo red
    print(f"the shipped demo took {wall:.0f} s")
