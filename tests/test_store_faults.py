"""Issue 14, items 1-4: nothing lost, one writer, faults, integrity.

--force replaces only at the end (failing units, kills, SIGTERM leave the old file bitwise),
one writer per file (lock, races, stale locks), a full disk, the pool dying with its parent,
and checksums that every reader, --resume and `tapsuite verify` check.
"""

import contextlib
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from analysis.store import (ResultsStore, StoreBusy, StoreCorrupt, StoreError, open_results,
                            verify)
from tapsuite.cli import main
from tiny_scene import TINY_PHYSICS, soft_scene

ROOT = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))

SCENE = """\
name = "faults"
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
# every unit collapses (a constant restitution law on a resting bed)
FAILING = SCENE.replace('law = "tc"', 'law = "constant"').replace("t_c = 0.001\n", "")
FIELDS = ("volumes", "bulk_volumes", "kinetic_energy", "events")


def write(tmp_path, text, name="scene.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def tapsuite(*args, cwd, timeout=300):
    return subprocess.run([sys.executable, "-m", "tapsuite", *map(str, args)], cwd=cwd, env=ENV,
                          capture_output=True, text=True, timeout=timeout)


def leftovers(folder):
    """Hidden temp and lock files a writer may leave."""
    return sorted(p.name for p in Path(folder).iterdir() if ".tmp-" in p.name or p.name.endswith(".lock"))


def all_arrays(path):
    r = open_results(path)
    out = {(a, f): getattr(r, f)(a) for a in r.amplitudes for f in FIELDS}
    for a in r.trajectory_amplitudes:
        for f, v in r.trajectory(a).items():
            out[("traj", a, f)] = v
    return out


def assert_same(x, y):
    assert x.keys() == y.keys()
    for k in x:
        assert np.array_equal(x[k], y[k], equal_nan=True), k


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    """A complete run (ensemble + trajectory A=4) and its scene."""
    d = tmp_path_factory.mktemp("good")
    sc = write(d, SCENE)
    out = d / "good.h5"
    assert main(["run", "edmd", str(sc), "-o", str(out), "--workers", "0", "--quiet"]) == 0
    assert main(["trajectory", "edmd", str(sc), "--amplitude", "4", "-o", str(out), "--resume", "--quiet"]) == 0
    return sc, out


def copy_of(good, tmp_path, name="o.h5"):
    p = tmp_path / name
    shutil.copyfile(good[1], p)
    return p


# ============================================================ 1. atomic replacement for --force
def test_force_with_failing_units_leaves_the_old_file_bitwise_intact(good, tmp_path, capsys):
    out = copy_of(good, tmp_path)
    before = out.read_bytes()
    bad = write(tmp_path, FAILING, "failing.toml")
    assert main(["run", "edmd", str(bad), "-o", str(out), "--workers", "0", "--quiet", "--force"]) == 1
    err = capsys.readouterr().err
    assert "CollapseError" in err and f"{out} is unchanged" in err
    assert out.read_bytes() == before
    assert leftovers(tmp_path) == []


def test_force_that_succeeds_replaces_the_file_at_its_end(good, tmp_path):
    out = copy_of(good, tmp_path)
    before = out.read_bytes()
    assert main(["run", "edmd", str(good[0]), "-o", str(out), "--workers", "0", "--quiet", "--force",
                 "--taps", "2"]) == 0
    assert out.read_bytes() != before and open_results(out).taps == 2
    assert leftovers(tmp_path) == []


def test_force_killed_at_random_moments_leaves_the_old_file_bitwise_intact(good, tmp_path):
    # 800 units of ~10 ms: the kills land at start-up, while the new file is built and while
    # it fills, never after the end (when the run would have replaced the file, as documented)
    sc = write(tmp_path, SCENE.replace("replicas = 3", "replicas = 400"))
    out = copy_of(good, tmp_path)
    before = out.read_bytes()
    rng = np.random.default_rng(14)
    moments = sorted(rng.uniform(0.3, 3.0, size=5))
    cmd = [sys.executable, "-m", "tapsuite", "run", "edmd", str(sc), "-o", str(out), "--workers", "1",
           "--quiet", "--force"]
    seen_temp = 0
    for i, t in enumerate(moments):
        sig = signal.SIGTERM if i == len(moments) - 1 else signal.SIGKILL
        proc = subprocess.Popen(cmd, cwd=tmp_path, env=ENV, stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE, text=True, start_new_session=True)
        time.sleep(t)
        seen_temp += any(".tmp-" in n for n in leftovers(tmp_path))
        os.kill(proc.pid, sig)
        _, err = proc.communicate(timeout=30)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        if proc.returncode == 0:  # finished before the kill: it replaced the file, as documented
            pytest.fail(f"the run finished within {t:.2f} s; make the scene larger")
        assert out.read_bytes() == before, f"kill #{i} at {t:.2f} s ({sig.name}) changed the old file"
        if sig == signal.SIGTERM:
            assert proc.returncode == 130, err
            assert "the --force run is discarded" in err and "Traceback" not in err
            assert leftovers(tmp_path) == []
    assert seen_temp >= 1  # some kills did land while the new file was being built
    # the next start cleans what SIGKILL left, and a completed --force replaces the file
    res = tapsuite("run", "edmd", good[0], "-o", out, "--workers", "0", "--quiet", "--force", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert leftovers(tmp_path) == []
    def ensemble(p):
        return {k: v for k, v in all_arrays(p).items() if k[0] != "traj"}
    assert_same(ensemble(out), ensemble(good[1]))


def test_trajectory_force_replaces_the_trajectory_only_never_the_ensemble(good, tmp_path, capsys):
    sc, ref = good
    out = copy_of(good, tmp_path)
    want = all_arrays(ref)
    assert main(["trajectory", "edmd", str(sc), "--amplitude", "4", "-o", str(out), "--force", "--quiet"]) == 0
    assert_same(all_arrays(out), want)  # ensemble kept bitwise, trajectory recomputed bitwise
    assert open_results(out).completed(2.0).all()
    # a trajectory --force with another scene on an ensemble file is refused, the file untouched
    before = out.read_bytes()
    assert main(["trajectory", "edmd", str(sc), "--amplitude", "4", "-o", str(out), "--force", "--quiet",
                 "--trajectory-taps", "3"]) == 2
    assert "never removes an ensemble" in capsys.readouterr().err
    assert out.read_bytes() == before and leftovers(tmp_path) == []


def test_trajectory_force_interrupted_keeps_the_old_file(good, tmp_path, monkeypatch):
    import edmd.trajectory as traj
    from edmd.ensemble import Interrupted
    from edmd.scene import Scene

    out = copy_of(good, tmp_path)
    before = out.read_bytes()
    real = traj.checkpoint_state

    def interrupt(sim):
        raise KeyboardInterrupt

    monkeypatch.setattr(traj, "checkpoint_state", interrupt)
    with pytest.raises(Interrupted, match="is unchanged"):
        traj.run_trajectory(Scene.load(good[0]), out, 4.0, force=True, quiet=True, log=lambda m: None)
    monkeypatch.setattr(traj, "checkpoint_state", real)
    assert out.read_bytes() == before and leftovers(tmp_path) == []


LAMMPS_SCENE = soft_scene()  # the LAMMPS ensemble tests' scene (tests/tiny_scene.py)


@pytest.mark.needs_lammps
@pytest.mark.parametrize("fault", ["unit fails", "interrupted"])
def test_lammps_force_with_a_fault_leaves_the_old_file_bitwise_intact(tmp_path, monkeypatch, fault):
    import dataclasses

    from edmd.ensemble import Interrupted, UnitsFailed, run_ensemble
    from edmd.scene import Scene
    from validation.lammps_adapter import LAMMPS

    calls = []

    def unit(text, a, r, seed, every, source):  # no LAMMPS: the runner's store handling is under test
        calls.append((a, r))
        if len(calls) == 3:
            if fault == "interrupted":
                raise KeyboardInterrupt
            raise RuntimeError("engine failure")
        t = np.arange(3.0)
        return {"frames": None, "volumes": 100 + t, "bulk_volumes": 90 + t, "kinetic_energy": t,
                "events": np.arange(3), "max_overlap": 0 * t, "tapped": t}

    out = tmp_path / "lammps.h5"
    out.write_bytes(b"the old results")
    with pytest.raises(Interrupted if fault == "interrupted" else UnitsFailed):
        run_ensemble(Scene.loads(LAMMPS_SCENE, source="l.toml"), out, engine=dataclasses.replace(LAMMPS, run_unit=unit),
                     force=True, quiet=True, log=lambda *a: None)
    assert out.read_bytes() == b"the old results" and leftovers(tmp_path) == []


# ============================================================ 2. one writer per file
def _create(path, **kw):
    args = dict(scene_text="s", engine="edmd", engine_version="0", amplitudes=[1.0], replicas=4, taps=3,
                seeds=np.arange(4, dtype=np.uint64), n_particles=10, box_lengths=(4.0, 4.0))
    args.update(kw)
    return ResultsStore.create(path, **args)


def test_a_second_writer_is_refused_naming_the_file_and_the_holder(tmp_path):
    p = tmp_path / "r.h5"
    first = _create(p)
    for attempt in (lambda: _create(p, force=True), lambda: ResultsStore.open_for_resume(p, scene_text="s")):
        with pytest.raises(StoreBusy, match=rf"{p} is being written by another process \(pid {os.getpid()} "):
            attempt()
    first.close()
    assert leftovers(tmp_path) == []
    ResultsStore.open_for_resume(p, scene_text="s").close()  # free again


def test_a_stale_lock_of_a_dead_process_is_taken_over(tmp_path):
    p = tmp_path / "r.h5"
    (tmp_path / ".r.h5.lock").write_text("pid 999999 on elsewhere since long ago\n")
    (tmp_path / ".r.h5.tmp-999999").write_bytes(b"x" * 1000)  # a killed writer's temp file
    _create(p).close()
    assert leftovers(tmp_path) == []


RACER = textwrap.dedent("""
    import sys, time, json, numpy as np
    sys.path.insert(0, {root!r})
    from analysis.store import ResultsStore, StoreError
    role, t0, offset, hold, folder, trials = sys.argv[1], float(sys.argv[2]), sys.argv[3], sys.argv[4], sys.argv[5], int(sys.argv[6])
    offsets, holds = [float(x) for x in offset.split(",")], [float(x) for x in hold.split(",")]
    out = []
    start = t0
    for i in range(trials):
        wait = start + (offsets[i] if role == "B" else 0.0) - time.time()
        if wait > 0:
            time.sleep(wait)
        try:
            s = ResultsStore.create(f"{{folder}}/race{{i}}.h5", scene_text=role, engine="edmd",
                                    engine_version="0", amplitudes=[1.0], replicas=2, taps=3,
                                    seeds=np.arange(2, dtype=np.uint64), n_particles=10, box_lengths=(4.0, 4.0))
            end = time.time() + holds[i]
            while time.time() < end:      # a writer writing rows for a while
                s.write_replica(1.0, 0, volumes=np.ones(4), bulk_volumes=np.ones(4),
                                kinetic_energy=np.ones(4), events=np.arange(4))
                time.sleep(0.01)
            s.close()
            out.append("ok")
        except StoreError as exc:
            out.append(type(exc).__name__)
        start += offsets[i] + holds[i] + 0.1
    print(json.dumps(out))
""")


def test_concurrent_writers_started_0_01_05_s_apart_never_both_succeed(tmp_path):
    import json

    script = tmp_path / "racer.py"
    script.write_text(RACER.format(root=str(ROOT)))
    t0 = time.time() + 2.5  # every racer has imported h5py by then
    procs = {}
    for offset in (0.0, 0.1, 0.5):  # one pair of processes per offset, the pairs side by side
        folder = tmp_path / f"offset{offset}"
        folder.mkdir()
        args = [str(t0), ",".join([str(offset)] * 10), ",".join([str(offset + 0.15)] * 10), str(folder), "10"]
        for role in "AB":  # B starts `offset` s after A, while A still writes rows
            procs[offset, role] = subprocess.Popen([sys.executable, str(script), role, *args],
                                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    res = {}
    for key, p in procs.items():
        o, e = p.communicate(timeout=120)
        assert p.returncode == 0, e
        res[key] = json.loads(o)
    for offset in (0.0, 0.1, 0.5):
        a, b = res[offset, "A"], res[offset, "B"]
        both = [i for i in range(10) if a[i] == "ok" and b[i] == "ok"]
        assert both == [], f"{offset} s apart: both writers succeeded in trials {both}"
        assert all("ok" in (a[i], b[i]) for i in range(10)), (offset, a, b)  # one of them always did
        losers = {a[i] if a[i] != "ok" else b[i] for i in range(10)}
        assert losers <= {"StoreBusy", "StoreError"}, losers
        assert leftovers(tmp_path / f"offset{offset}") == []


def test_a_second_run_or_resume_on_a_file_being_written_is_refused_with_a_message(good, tmp_path):
    sc = write(tmp_path, SCENE.replace("replicas = 3", "replicas = 400"))
    out = tmp_path / "busy.h5"
    cmd = [sys.executable, "-m", "tapsuite", "run", "edmd", str(sc), "-o", str(out), "--workers", "0", "--quiet"]
    proc = subprocess.Popen(cmd, cwd=tmp_path, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while not out.exists() and time.monotonic() < deadline:
            time.sleep(0.02)
        for extra in (["--resume"], ["--force"]):
            res = tapsuite("run", "edmd", sc, "-o", out, "--workers", "0", "--quiet", *extra, cwd=tmp_path)
            assert res.returncode == 1, res.stderr
            assert f"{out} is being written by another process (pid {proc.pid} " in res.stderr
            assert "Traceback" not in res.stderr and "BlockingIOError" not in res.stderr
        assert proc.poll() is None
    finally:
        proc.kill()
        proc.wait(10)
    res = tapsuite("run", "edmd", sc, "-o", out, "--workers", "0", "--quiet", "--resume", "--replicas", "3",
                   cwd=tmp_path)
    assert res.returncode == 2 and "different scene" in res.stderr  # the lock of the dead run is gone


# ============================================================ 3. faults
@contextlib.contextmanager
def small_tmpfs(path: Path, size: str):
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("mounting a tmpfs needs root")
    path.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], check=False)


def test_disk_full_is_exit_1_with_a_message_and_leaves_no_temp_file(good, tmp_path):
    big = write(tmp_path, SCENE.replace("replicas = 3", "replicas = 3000"))
    # a 4 MiB disk with 256 KiB left: the file (~1.2 MiB) fits the disk, not its free space,
    # so the run starts and the store meets the full disk at creation
    with small_tmpfs(tmp_path / "disk", "4m") as disk:
        filler = disk / "filler"
        filler.write_bytes(b"\0" * (4 * 1024 * 1024 - 256 * 1024))
        out = disk / "o.h5"
        res = tapsuite("run", "edmd", big, "-o", out, "--workers", "0", "--quiet", cwd=tmp_path)
        assert res.returncode == 1, res.stderr
        assert f"{out}: cannot create it" in res.stderr and "no space left on the device" in res.stderr
        assert "Traceback" not in res.stderr and "Exception ignored" not in res.stderr
        assert sorted(p.name for p in disk.iterdir()) == ["filler"]
        # --force over a good file on the full disk: exit 1, the old file survives bitwise
        shutil.copyfile(good[1], out)
        before = out.read_bytes()
        res = tapsuite("run", "edmd", big, "-o", out, "--workers", "0", "--quiet", "--force", cwd=tmp_path)
        assert res.returncode == 1, res.stderr
        assert out.read_bytes() == before and leftovers(disk) == []
        # HDF5 itself hitting the full disk (no space reserved first) is no crash either
        script = tmp_path / "noreserve.py"
        script.write_text(f"import sys; sys.path.insert(0, {str(ROOT)!r})\n"
                          "import analysis.store as st\nst._estimate_bytes = lambda *a: 0\n"
                          "from tapsuite.cli import main\nsys.exit(main(sys.argv[1:]))\n")
        out.unlink()
        res = subprocess.run([sys.executable, str(script), "run", "edmd", str(big), "-o", str(out), "--workers",
                              "0", "--quiet"], capture_output=True, text=True, env=ENV, timeout=120)
        assert res.returncode == 1, (res.returncode, res.stderr[-2000:])
        assert "no space left on the device" in res.stderr and "Traceback (most recent call last)" not in res.stderr
        assert sorted(p.name for p in disk.iterdir()) == ["filler"]


def test_a_write_error_mid_run_is_exit_1_naming_the_file_and_resume_continues(good, tmp_path, capsys,
                                                                              monkeypatch):
    import errno

    sc = good[0]
    out = tmp_path / "o.h5"
    real_write, real_flush = ResultsStore.write_replica, h5py.File.flush
    state = {"writes": 0}

    def write(self, *a, **k):
        state["writes"] += 1
        return real_write(self, *a, **k)

    def flush(self):
        if state["writes"] >= 3:  # the disk fills while the third unit is written
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_flush(self)

    monkeypatch.setattr(ResultsStore, "write_replica", write)
    monkeypatch.setattr(h5py.File, "flush", flush)
    assert main(["run", "edmd", str(sc), "-o", str(out), "--workers", "0", "--quiet"]) == 1
    err = capsys.readouterr().err
    assert f"{out}: cannot write replica" in err and "no space left on the device" in err and "--resume" in err
    monkeypatch.undo()
    assert leftovers(tmp_path) == []
    assert sum(open_results(out).completed(a).sum() for a in (2.0, 4.0)) == 2  # the rows before are safe
    assert main(["run", "edmd", str(sc), "-o", str(out), "--workers", "0", "--quiet", "--resume"]) == 0
    ens = {k: v for k, v in all_arrays(good[1]).items() if k[0] != "traj"}
    assert_same({k: v for k, v in all_arrays(out).items() if k[0] != "traj"}, ens)


def _session_processes(sid):
    ps = subprocess.run(["ps", "-e", "-o", "stat=,pid=,sid=,cmd="], capture_output=True, text=True).stdout
    out = []
    for line in ps.splitlines():
        parts = line.split(None, 3)
        if len(parts) >= 3 and parts[2] == str(sid) and not parts[0].startswith("Z"):
            out.append(line.strip())
    return out


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_no_process_of_a_run_outlives_its_parent(tmp_path, sig):
    sc = write(tmp_path, SCENE.replace("replicas = 3", "replicas = 400"))
    out = tmp_path / "pool.h5"
    cmd = [sys.executable, "-m", "tapsuite", "run", "edmd", str(sc), "-o", str(out), "--workers", "2", "--quiet"]
    proc = subprocess.Popen(cmd, cwd=tmp_path, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if out.exists() and open_results(out).completed(2.0).sum() >= 2:
                break
            time.sleep(0.02)
        assert proc.poll() is None
        assert len(_session_processes(proc.pid)) >= 3  # parent + 2 workers (+ resource tracker)
        os.kill(proc.pid, sig)
        t_kill = time.monotonic()
        _, err = proc.communicate(timeout=30)
        left = _session_processes(proc.pid)
        while left and time.monotonic() - t_kill < 5:
            time.sleep(0.1)
            left = _session_processes(proc.pid)
        gone_after = time.monotonic() - t_kill
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
    assert left == [], f"still alive {gone_after:.1f} s after {sig.name}: {left}"
    print(f"{sig.name}: every process of the run gone {gone_after:.2f} s after the signal")
    if sig == signal.SIGTERM:  # like Ctrl-C: message, exit 130, resumable
        assert proc.returncode == 130, err
        assert "interrupted: " in err and "--resume" in err and "Traceback" not in err
    r = open_results(out)
    assert 2 <= sum(r.completed(a).sum() for a in r.amplitudes) < 800


# ============================================================ 4. integrity
def flip_bit(path, dataset, index, bit):
    """Flip one bit of element ``index`` of a contiguous dataset, in the file's bytes."""
    with h5py.File(path, "r") as f:
        ds = f[dataset]
        off = ds.id.get_offset() + int(np.ravel_multi_index(index, ds.shape)) * ds.dtype.itemsize
    with open(path, "r+b") as fh:
        fh.seek(off + bit // 8)
        b = fh.read(1)[0]
        fh.seek(off + bit // 8)
        fh.write(bytes([b ^ (1 << (bit % 8))]))


def test_a_flipped_bit_in_a_stored_volume_is_reported_by_every_reader(good, tmp_path, capsys):
    sc, ref = good
    out = copy_of(good, tmp_path)
    v = open_results(out).volumes(4.0)[1, 2]
    flip_bit(out, "ensemble/A=4.0/volumes", (1, 2), 50)  # an exponent-adjacent mantissa bit
    with h5py.File(out, "r") as f:
        assert f["ensemble/A=4.0/volumes"][1, 2] != v  # the stored number changed ...
    with pytest.raises(StoreCorrupt, match=r"A=4.0: 1 stored row\(s\) are corrupt: replica 1: volumes fails"):
        open_results(out).volumes(4.0)  # ... and the reader says so
    capsys.readouterr()
    # verify: exit 1, names the row
    assert main(["verify", str(out)]) == 1
    o = capsys.readouterr().out
    assert "replica 1: volumes fails its checksum" in o and "status: corrupt" in o
    # analyze and compare: refused (exit 2), naming the file and the row
    assert main(["analyze", str(out), "-o", str(tmp_path / "rep")]) == 2
    assert "replica 1: volumes fails its checksum" in capsys.readouterr().err
    assert main(["compare", str(ref), str(out), "-o", str(tmp_path / "cmp")]) == 2
    assert "replica 1: volumes fails its checksum" in capsys.readouterr().err
    # --resume: reports the row and recomputes it; the file is then bitwise the good one
    assert main(["run", "edmd", str(sc), "-o", str(out), "--workers", "0", "--resume"]) == 0
    err = capsys.readouterr().err
    assert "warning:" in err and "A=4.0 replica 1: volumes fails its checksum; it will be recomputed" in err
    assert "1 of 6 units to run" in err
    assert_same(all_arrays(out), all_arrays(ref))
    assert main(["verify", str(out)]) == 0


def test_a_flipped_bit_in_a_trajectory_is_reported_and_resume_runs_it_again(good, tmp_path, capsys):
    sc, ref = good
    out = copy_of(good, tmp_path)
    flip_bit(out, "trajectory/A=4.0/volumes", (3,), 7)
    with pytest.raises(StoreCorrupt, match="trajectory A=4.0: committed row 3 fails its checksum"):
        open_results(out).trajectory(4.0)
    assert main(["verify", str(out)]) == 1
    capsys.readouterr()
    assert main(["trajectory", "edmd", str(sc), "--amplitude", "4", "-o", str(out), "--resume"]) == 0
    assert "will be run again from its start" in capsys.readouterr().err
    assert_same(all_arrays(out), all_arrays(ref))


def test_a_completed_flag_on_an_unwritten_row_is_not_trusted_by_resume(tmp_path):
    p = tmp_path / "r.h5"
    with _create(p) as s:
        s.write_replica(1.0, 0, volumes=np.ones(4), bulk_volumes=np.ones(4), kinetic_energy=np.ones(4),
                        events=np.arange(4))
    with h5py.File(p, "r+") as f:
        f["ensemble/A=1.0/completed"][2] = True  # flagged, but the row is NaN and has no checksum
    with pytest.raises(StoreCorrupt, match="replica 2: volumes is flagged complete but not finite"):
        open_results(p).volumes(1.0)
    assert verify(p)["status"] == "corrupt"
    s = ResultsStore.open_for_resume(p, scene_text="s")
    assert s.completed(1.0).tolist() == [True, False, False, False]
    assert len(s.repaired) == 1 and "replica 2" in s.repaired[0]
    s.close()
    assert verify(p)["status"] == "incomplete"


def test_a_corrupt_header_is_refused_by_open_results(tmp_path):
    p = tmp_path / "r.h5"
    _create(p).close()
    flip_bit(p, "seeds", (1,), 0)
    with pytest.raises(StoreCorrupt, match="header .* fails its checksum"):
        open_results(p)
    assert verify(p)["status"] == "corrupt"


def test_schema_1_files_stay_readable_with_finiteness_checks_only(tmp_path):
    p = tmp_path / "v1.h5"
    with _create(p) as s:
        s.write_replica(1.0, 0, volumes=np.full(4, 2.0), bulk_volumes=np.ones(4), kinetic_energy=np.ones(4),
                        events=np.arange(4))
    with h5py.File(p, "r+") as f:  # what a schema 1 writer left: no checksums
        f.attrs["schema_version"] = 1
        del f["header_checksum"], f["ensemble/A=1.0/checksums"]
    r = open_results(p)
    assert r.schema_version == 1 and r.volumes(1.0)[0].tolist() == [2.0] * 4
    rep = verify(p)
    assert rep["checksums"] is False and rep["status"] == "incomplete"
    with ResultsStore.open_for_resume(p, scene_text="s") as s:  # resume writes it as schema 1
        s.write_replica(1.0, 1, volumes=np.ones(4), bulk_volumes=np.ones(4), kinetic_energy=np.ones(4),
                        events=np.arange(4))
    assert open_results(p).completed(1.0).tolist() == [True, True, False, False]
    with h5py.File(p, "r+") as f:
        f["ensemble/A=1.0/volumes"][1, 1] = np.nan
    with pytest.raises(StoreCorrupt, match="replica 1: volumes is flagged complete but not finite"):
        open_results(p).volumes(1.0)


def test_verify_reports_complete_and_incomplete_files(good, tmp_path, capsys):
    assert main(["verify", str(good[1])]) == 0
    o = capsys.readouterr().out
    assert "ensemble A=2: 3 of 3 replicas verified" in o and "trajectory A=4: 6 of 6 taps, verified" in o
    assert o.strip().endswith("status: ok")
    p = tmp_path / "r.h5"
    _create(p).close()
    assert main(["verify", str(p)]) == 1
    assert "status: incomplete" in capsys.readouterr().out
    assert main(["verify", str(tmp_path / "missing.h5")]) == 2
    (tmp_path / "junk.h5").write_text("not hdf5")
    assert main(["verify", str(tmp_path / "junk.h5"), "--json"]) == 1
    assert '"status": "corrupt"' in capsys.readouterr().out
