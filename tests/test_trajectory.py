"""The long trajectory: streamed in chunks, resumable bitwise, consistent with the ensemble."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from analysis.store import open_results
from edmd.ensemble import OutputExistsError, run_ensemble
from edmd.scene import Scene, SceneError
from edmd.trajectory import run_trajectory
from tiny_scene import TINY_PHYSICS

ROOT = Path(__file__).resolve().parents[1]

TEXT = """\
[system]
n_particles = 20
phi_initial = 0.2
""" + TINY_PHYSICS + """taps = 4
[ensemble]
replicas = 2
seed = 9
[trajectory]
taps = 23
burn_in = 3
amplitudes = [4.0]
chunk_taps = 5
"""
Q = dict(quiet=True, log=lambda m: None)
FIELDS = ("volumes", "bulk_volumes", "kinetic_energy", "events")


@pytest.fixture(scope="module")
def scene():
    return Scene.loads(TEXT, source="traj.toml")


@pytest.fixture(scope="module")
def reference(scene, tmp_path_factory):
    out = tmp_path_factory.mktemp("traj") / "ref.h5"
    s = run_trajectory(scene, out, 4.0, **Q)
    assert s.taps == 23
    return out


def test_trajectory_file_holds_every_tap_with_row_zero_the_prepared_bed(scene, reference):
    r = open_results(reference)
    assert r.trajectory_amplitudes == [4.0] and r.trajectory_rows(4.0) == 24
    t = r.trajectory(4.0)
    assert all(t[f].shape == (24,) for f in FIELDS)
    assert np.isfinite(t["volumes"]).all() and t["events"][0] > 0 and np.all(t["events"][1:] > 0)
    assert r.scene_text == scene.to_toml()
    assert r.metadata["layout"] == "trajectory"


def test_trajectory_starts_as_ensemble_replica_zero(scene, reference, tmp_path):
    """The trajectory system is replica 0's bed: its first taps are that replica's, bitwise
    (so chunking and rebuilding from state at chunk boundaries change nothing)."""
    run_ensemble(scene, tmp_path / "ens.h5", **Q)
    ens = open_results(tmp_path / "ens.h5")
    t = open_results(reference).trajectory(4.0)
    for f in FIELDS:
        assert np.array_equal(t[f][:5], ens.__getattribute__(f)(4.0)[0]), f


def test_interrupted_and_resumed_trajectory_is_bitwise_the_uninterrupted_one(scene, reference, tmp_path):
    out = tmp_path / "part.h5"
    run_trajectory(scene, out, 4.0, stop_after_chunks=2, **Q)
    r = open_results(out)
    assert r.trajectory_rows(4.0) == 11  # row 0 + two chunks of 5 taps
    part = r.trajectory(4.0)
    ref = open_results(reference).trajectory(4.0)
    for f in FIELDS:
        assert np.array_equal(part[f], ref[f][:11])
    with pytest.raises(OutputExistsError):
        run_trajectory(scene, out, 4.0, **Q)
    run_trajectory(scene, out, 4.0, resume=True, stop_after_chunks=1, **Q)
    s = run_trajectory(scene, out, 4.0, resume=True, **Q)
    assert s.units_done_before == 15 and s.taps == 8
    done = open_results(out).trajectory(4.0)
    for f in FIELDS:
        assert np.array_equal(done[f], ref[f]), f
    assert run_trajectory(scene, out, 4.0, resume=True, **Q).taps == 0


def test_trajectory_fills_an_ensemble_file_of_the_same_scene(scene, reference, tmp_path):
    out = tmp_path / "both.h5"
    run_ensemble(scene, out, **Q)
    run_trajectory(scene, out, 4.0, resume=True, **Q)
    r = open_results(out)
    assert r.completed(2.0).all() and r.trajectory_rows(4.0) == 24
    assert np.array_equal(r.trajectory(4.0)["volumes"], open_results(reference).trajectory(4.0)["volumes"])


def test_bad_trajectory_requests(scene, tmp_path):
    with pytest.raises(SceneError, match=r"traj\.toml: amplitude 2 is not a trajectory amplitude"):
        run_trajectory(scene, tmp_path / "x.h5", 2.0, **Q)
    bare = Scene.loads(TEXT.split("[trajectory]")[0], source="bare.toml")
    with pytest.raises(SceneError, match=r"bare\.toml: the scene has no \[trajectory\] table"):
        run_trajectory(bare, tmp_path / "x.h5", 4.0, **Q)
    assert list(tmp_path.iterdir()) == []


def test_sigkilled_trajectory_resumes_bitwise(scene, reference, tmp_path):
    """SIGKILL a `tapsuite trajectory` subprocess after a chunk has been committed."""
    sc = tmp_path / "traj.toml"
    sc.write_text(TEXT.replace("chunk_taps = 5", "chunk_taps = 1"))
    out = tmp_path / "k.h5"
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    cmd = [sys.executable, "-m", "tapsuite", "trajectory", "edmd", str(sc), "--amplitude", "4", "-o", str(out), "--quiet"]
    proc = subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        rows = 0
        while time.monotonic() < deadline and proc.poll() is None:
            if out.exists():
                try:
                    rows = open_results(out).trajectory_rows(4.0)
                except Exception:  # noqa: BLE001 - created atomically, but be tolerant while polling
                    rows = 0
                if rows >= 3:
                    break
            time.sleep(0.005)
        if proc.poll() is not None:
            pytest.skip(f"the trajectory finished before it could be killed (rows={rows})")
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    r = open_results(out)  # must open
    killed_rows = r.trajectory_rows(4.0)
    assert 3 <= killed_rows < 24
    res = subprocess.run(cmd + ["--resume"], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    # chunk size is part of the scene, so compare with an uninterrupted run of the same scene
    ref = tmp_path / "ref1.h5"
    run_trajectory(Scene.load(sc), ref, 4.0, **Q)
    a, b = open_results(out).trajectory(4.0), open_results(ref).trajectory(4.0)
    for f in FIELDS:
        assert np.array_equal(a[f], b[f]), f
    # and chunking does not change the trajectory itself
    assert np.array_equal(a["volumes"], open_results(reference).trajectory(4.0)["volumes"])
