"""The HDF5 results store: schema, round trip, errors, and crash safety under SIGKILL."""

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from analysis.store import ResultsStore, StoreError, amplitude_key, open_results

REPO = Path(__file__).resolve().parents[1]
SCENE = "[system]\nn_particles = 10\n\n[tapping]\namplitudes = [4.5, 6.5]\n"


def _create(path, **kw):
    args = dict(
        scene_text=SCENE, engine="edmd", engine_version="0.1.0", amplitudes=[6.5, 4.5],
        replicas=4, taps=5, seeds=np.arange(4, dtype=np.uint64) + 100, n_particles=10,
        box_lengths=(4.0, 5.0), trajectories={6.5: 20}, extra_per_tap=("pressure",),
        metadata={"note": "test"},
    )
    args.update(kw)
    return ResultsStore.create(path, **args)


def _row(rep, taps=5):
    t = np.arange(taps + 1, dtype=np.float64)
    return dict(volumes=100.0 + rep + t, bulk_volumes=90.0 + rep + t,
                kinetic_energy=1e-7 * (t + 1), events=(1000 * rep + t).astype(np.int64),
                pressure=2.0 + t)


def _ckpt(value, n=10):
    return dict(positions=np.full((n, 3), value), velocities=np.full((n, 3), -value),
                last_collision=np.full(n, value), time=np.array(float(value)))


def test_round_trip(tmp_path):
    p = tmp_path / "r.h5"
    with _create(p) as s:
        assert s.amplitudes == [4.5, 6.5]
        assert not s.completed(6.5).any()
        s.write_replica(6.5, 2, **_row(2))
        assert s.completed(6.5).tolist() == [False, False, True, False]
        assert s.trajectory_checkpoint(6.5) is None and s.trajectory_progress(6.5) == 0
        t = _row(0, taps=6)
        t.pop("pressure")
        s.write_trajectory_chunk(6.5, 0, **t, checkpoint=_ckpt(1.0))
        assert s.trajectory_rows(6.5) == 7 and s.trajectory_progress(6.5) == 6
        s.write_trajectory_chunk(6.5, 7, **{k: v[:3] for k, v in t.items()}, checkpoint=_ckpt(2.0))
        assert s.trajectory_progress(6.5) == 9
        assert s.trajectory_checkpoint(6.5)["time"] == 2.0
    r = open_results(p)
    assert r.scene_text == SCENE and r.engine == "edmd" and r.engine_version == "0.1.0"
    assert r.amplitudes == [4.5, 6.5] and r.trajectory_amplitudes == [6.5]
    assert r.n_particles == 10 and r.box_lengths == (4.0, 5.0) and r.replicas == 4 and r.taps == 5
    assert r.seeds.dtype == np.uint64 and r.seeds.tolist() == [100, 101, 102, 103]
    assert r.metadata == {"note": "test"} and "T" in r.created
    v = r.volumes(6.5)
    assert v.shape == (4, 6)
    np.testing.assert_array_equal(v[2], _row(2)["volumes"])  # exact: stored float64 bits
    assert np.isnan(v[[0, 1, 3]]).all() and np.isnan(r.volumes(4.5)).all()
    np.testing.assert_array_equal(r.events(6.5)[2], _row(2)["events"])
    np.testing.assert_array_equal(r.extra(6.5, "pressure")[2], _row(2)["pressure"])
    tr = r.trajectory(6.5)
    assert tr["volumes"].shape == (10,)
    with pytest.raises(KeyError, match="4.5"):
        r.trajectory(4.5)
    with pytest.raises(KeyError, match="7.0"):
        r.volumes(7.0)
    np.testing.assert_allclose(r.packing_fraction(np.array([10 * np.pi / 6])), [1.0], rtol=1e-15)


def test_group_names_are_exact_reprs(tmp_path):
    p = tmp_path / "r.h5"
    _create(p, amplitudes=[0.1 + 0.2, 6.5], trajectories=None).close()
    with h5py.File(p, "r") as h5:
        assert sorted(h5["ensemble"]) == ["A=0.30000000000000004", "A=6.5"]
        assert h5["ensemble"]["A=6.5"].attrs["amplitude"] == 6.5
        assert h5["ensemble"]["A=6.5"]["volumes"].chunks is None  # contiguous
    assert amplitude_key(6) == "A=6.0"
    assert open_results(p).amplitudes == [0.1 + 0.2, 6.5]


def test_errors_name_the_problem(tmp_path):
    p = tmp_path / "r.h5"
    s = _create(p)
    with pytest.raises(StoreError, match=str(p)):
        _create(p)
    with pytest.raises(StoreError, match="volumes must have shape"):
        s.write_replica(6.5, 0, **{**_row(0), "volumes": np.ones(3)})
    with pytest.raises(StoreError, match="volumes is not finite at row 2"):
        s.write_replica(6.5, 0, **{**_row(0), "volumes": np.array([1, 1, np.nan, 1, 1, 1.0])})
    with pytest.raises(StoreError, match="replica out of range"):
        s.write_replica(6.5, 4, **_row(0))
    with pytest.raises(StoreError, match="exactly"):
        s.write_replica(6.5, 0, **{k: v for k, v in _row(0).items() if k != "pressure"})
    with pytest.raises(StoreError, match="no ensemble group for amplitude 7.0"):
        s.completed(7.0)
    t = {k: v for k, v in _row(0).items() if k != "pressure"}
    with pytest.raises(StoreError, match="must start at row 0"):
        s.write_trajectory_chunk(6.5, 3, **t, checkpoint=_ckpt(1))
    with pytest.raises(StoreError, match="checkpoint positions must have shape"):
        s.write_trajectory_chunk(6.5, 0, **t, checkpoint={**_ckpt(1), "positions": np.zeros((3, 3))})
    s.close()
    with pytest.raises(StoreError, match="first difference at line 5"):
        ResultsStore.open_for_resume(p, scene_text=SCENE.replace("6.5]", "6.0]"))
    with pytest.raises(StoreError, match="does not exist"):
        ResultsStore.open_for_resume(tmp_path / "nope.h5", scene_text=SCENE)
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as h5:
        h5["x"] = 1
    with pytest.raises(StoreError, match="not a tapsuite results file"):
        open_results(other)
    with h5py.File(other, "w") as h5:  # claims the schema but lacks the groups
        h5.attrs["schema"] = "tapsuite-results"
        h5.attrs["schema_version"] = 1
        h5.create_group("ensemble")
    with pytest.raises(StoreError, match=r"other.h5: missing required object /trajectory"):
        open_results(other)
    (tmp_path / "junk.h5").write_text("not hdf5")
    with pytest.raises(StoreError, match="junk.h5"):
        open_results(tmp_path / "junk.h5")


def test_force_replaces_atomically(tmp_path):
    p = tmp_path / "r.h5"
    with _create(p) as s:
        s.write_replica(6.5, 0, **_row(0))
    with pytest.raises(StoreError):  # bad arguments: the old file must survive untouched
        _create(p, force=True, seeds=np.arange(3, dtype=np.uint64))
    assert open_results(p).completed(6.5)[0]
    _create(p, force=True, replicas=2, seeds=np.arange(2, dtype=np.uint64)).close()
    r = open_results(p)
    assert r.replicas == 2 and not r.completed(6.5).any()
    assert [f.name for f in tmp_path.iterdir()] == ["r.h5"]  # no temp files left


WRITER = textwrap.dedent(
    """
    import sys, numpy as np
    sys.path.insert(0, {repo!r})
    from analysis.store import ResultsStore
    s = ResultsStore.open_for_resume({path!r}, scene_text={scene!r})
    mode = sys.argv[1]
    if mode == "ensemble":
        t = np.arange({taps} + 1, dtype=np.float64)
        for rep in np.flatnonzero(~s.completed(6.5)):
            s.write_replica(6.5, int(rep), volumes=1000.0 + rep + t, bulk_volumes=t,
                            kinetic_energy=t, events=t.astype(np.int64))
            print(rep, flush=True)
    else:
        n = {n}
        while True:
            start = s.trajectory_rows(6.5)
            if start >= {traj_taps} + 1:
                break
            m = min(7, {traj_taps} + 1 - start)
            rows = np.arange(start, start + m, dtype=np.float64)
            c = float(start + m)
            s.write_trajectory_chunk(6.5, start, volumes=rows, bulk_volumes=rows,
                kinetic_energy=rows, events=rows.astype(np.int64),
                checkpoint=dict(positions=np.full((n, 3), c), velocities=np.full((n, 3), -c),
                                last_collision=np.full(n, c), time=np.array(c)))
            print(start + m, flush=True)
    """
)


def _kill_after(script, mode, lines, delay):
    """Start the writer, wait for ``lines`` progress lines plus ``delay`` s, SIGKILL it."""
    proc = subprocess.Popen([sys.executable, "-c", script, mode], stdout=subprocess.PIPE, text=True)
    try:
        for _ in range(lines):
            if not proc.stdout.readline():
                break
        time.sleep(delay)
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
        proc.stdout.close()
    return proc.returncode


def test_sigkill_while_writing_leaves_a_readable_resumable_file(tmp_path):
    p = tmp_path / "run.h5"
    replicas, taps, n, traj_taps = 3000, 200, 20000, 400
    ResultsStore.create(
        p, scene_text=SCENE, engine="edmd", engine_version="0", amplitudes=[6.5],
        replicas=replicas, taps=taps, seeds=np.arange(replicas, dtype=np.uint64),
        n_particles=n, box_lengths=(1.0, 1.0), trajectories={6.5: traj_taps},
    ).close()
    script = WRITER.format(repo=str(REPO), path=str(p), scene=SCENE, taps=taps, n=n,
                           traj_taps=traj_taps)
    t = np.arange(taps + 1, dtype=np.float64)
    # Kill the ensemble writer at a few points (line counts and sleeps vary where in the
    # write sequence the kill lands); each time the file must open and every flagged row
    # must be exactly the row that was written.
    previous = 0
    for lines, delay in [(5, 0.0), (20, 0.013), (40, 0.031)]:
        rc = _kill_after(script, "ensemble", lines, delay)
        if rc != -signal.SIGKILL:
            break  # the writer finished before the kill: nothing more to test
        r = open_results(p)
        done = r.completed(6.5)
        assert done.sum() >= previous + lines  # it printed `lines` rows after they were flagged
        previous = int(done.sum())
        v = r.volumes(6.5)
        np.testing.assert_array_equal(v[done], 1000.0 + np.flatnonzero(done)[:, None] + t)
        assert np.isnan(v[~done]).all()
    # Resume to the end: every row is there and identical to an uninterrupted run.
    subprocess.run([sys.executable, "-c", script, "ensemble"], check=True,
                   stdout=subprocess.DEVNULL, timeout=120)
    r = open_results(p)
    assert r.completed(6.5).all()
    np.testing.assert_array_equal(r.volumes(6.5), 1000.0 + np.arange(replicas)[:, None] + t)

    # Trajectory: kill during chunk + checkpoint writes (20000-particle checkpoints take
    # long enough that kills land mid-write), then check the commit is consistent.
    for lines, delay in [(3, 0.0), (10, 0.007), (20, 0.019)]:
        rc = _kill_after(script, "trajectory", lines, delay)
        r = open_results(p)
        tr = r.trajectory(6.5)
        rows = tr["volumes"].shape[0]
        assert rows >= 7 * lines or rc == 0
        np.testing.assert_array_equal(tr["volumes"], np.arange(rows, dtype=np.float64))
        with ResultsStore.open_for_resume(p, scene_text=SCENE) as s:
            ck = s.trajectory_checkpoint(6.5)
            assert s.trajectory_rows(6.5) == rows
        assert float(ck["time"]) == rows  # the checkpoint belongs to exactly these rows
        assert (ck["positions"] == rows).all() and (ck["velocities"] == -rows).all()
        if rc == 0:
            break
    subprocess.run([sys.executable, "-c", script, "trajectory"], check=True,
                   stdout=subprocess.DEVNULL, timeout=120)
    tr = open_results(p).trajectory(6.5)
    np.testing.assert_array_equal(tr["volumes"], np.arange(traj_taps + 1, dtype=np.float64))
