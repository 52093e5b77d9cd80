"""Snapshots: LAMMPS dump text that MDAnalysis reads back (positions, velocities, box, steps)."""

import io

import numpy as np
import pytest

from edmd.snapshots import bed_box, snapshot_path, write_dump, write_dump_frame
from tiny_scene import TINY_PHYSICS

mda = pytest.importorskip("MDAnalysis")
pytestmark = pytest.mark.filterwarnings("ignore:Guessed all Masses:UserWarning",
                                        "ignore:Reader has no dt information:UserWarning")

# MDAnalysis keeps coordinates as float32: compare to ~1e-6 relative (float32 has 24 bits).
F32 = dict(rtol=2e-7, atol=1e-6)


def frames(n=7, k=3, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for t in range(k):
        pos = rng.uniform([0, 0, 0.5], [5, 6, 4], size=(n, 3))
        vel = rng.normal(size=(n, 3))
        out.append((10 * t, pos, (0.0, 0.0, 0.0), (5.0, 6.0, float(pos[:, 2].max() + 0.5)), vel))
    return out


def test_frame_text_layout():
    fh = io.StringIO()
    write_dump_frame(fh, 4, np.array([[0.5, 1.0, 0.75]]), (0, 0, 0), (2.0, 3.0, 1.25))
    assert fh.getvalue().splitlines() == [
        "ITEM: TIMESTEP", "4", "ITEM: NUMBER OF ATOMS", "1", "ITEM: BOX BOUNDS pp pp fm",
        "0.0 2.0", "0.0 3.0", "0.0 1.25", "ITEM: ATOMS id type x y z diameter", "1 1 0.5 1 0.75 1",
    ]


def test_mdanalysis_reads_positions_velocities_box_and_steps(tmp_path):
    path = tmp_path / "r.dump"
    fr = frames()
    write_dump(path, fr)
    u = mda.Universe(str(path), format="LAMMPSDUMP")
    assert len(u.atoms) == 7 and u.trajectory.n_frames == 3
    for ts, (step, pos, lo, hi, vel) in zip(u.trajectory, fr):
        np.testing.assert_allclose(ts.positions, pos, **F32)
        np.testing.assert_allclose(ts.velocities, vel, **F32)
        np.testing.assert_allclose(ts.dimensions, [hi[0], hi[1], hi[2], 90, 90, 90], **F32)
        assert ts.data["step"] == step


def test_full_precision_text_reproduces_the_floats(tmp_path):
    path = tmp_path / "r.dump"
    fr = frames(n=4, k=1)
    write_dump(path, fr)
    lines = path.read_text().splitlines()
    rows = np.array([[float(x) for x in line.split()[2:5]] for line in lines[9:]])
    assert np.array_equal(rows, fr[0][1])  # %.17g round-trips float64 exactly


def test_write_is_atomic_and_validates_shapes(tmp_path):
    path = tmp_path / "r.dump"
    write_dump(path, frames(k=1))
    assert [p.name for p in tmp_path.iterdir()] == ["r.dump"]  # no temporary left behind
    with pytest.raises(ValueError, match=r"positions must have shape \(N, 3\)"):
        write_dump_frame(io.StringIO(), 0, np.zeros((3, 2)), (0, 0, 0), (1, 1, 1))
    with pytest.raises(ValueError, match="velocities must have shape"):
        write_dump_frame(io.StringIO(), 0, np.zeros((3, 3)), (0, 0, 0), (1, 1, 1), velocities=np.zeros((2, 3)))


def test_bed_box_shrink_wraps_the_open_top():
    lo, hi = bed_box((4.0, 5.0, None), np.array([[1, 1, 0.5], [2, 2, 3.25]]))
    assert lo == (0.0, 0.0, 0.0) and hi == (4.0, 5.0, 3.75)
    assert snapshot_path("d", 6, 3).endswith("A6.0_r000003.dump")


def test_ensemble_snapshots_match_the_stored_volumes_and_do_not_change_results(tmp_path):
    """Snapshot replicas run in chunks of `every` taps; their volumes must be bitwise those of a
    run without snapshots, and each frame's shrink-wrapped box is the stored volume's height."""
    from analysis.store import open_results
    from edmd.ensemble import run_ensemble
    from edmd.snapshots import snapshot_dir_for
    from edmd.scene import Scene

    text = """
[system]
n_particles = 20
phi_initial = 0.2
""" + TINY_PHYSICS + """taps = 5
[ensemble]
replicas = 2
seed = 5
"""
    plain = Scene.loads(text)
    snap = Scene.loads(text + "[snapshots]\nevery = 2\nreplicas = [1]\namplitudes = [4.0]\n")
    q = dict(quiet=True, log=lambda m: None)
    run_ensemble(plain, tmp_path / "plain.h5", **q)
    summary = run_ensemble(snap, tmp_path / "snap.h5", **q)
    a, b = open_results(tmp_path / "plain.h5"), open_results(tmp_path / "snap.h5")
    for amp in (2.0, 4.0):
        for f in ("volumes", "bulk_volumes", "kinetic_energy", "events"):
            assert np.array_equal(getattr(a, f)(amp), getattr(b, f)(amp)), (amp, f)
    d = snapshot_dir_for(tmp_path / "snap.h5")
    files = sorted(p.name for p in d.iterdir())
    assert files == ["A4.0_r000001.dump"] and summary.snapshot_files == [str(d / files[0])]
    u = mda.Universe(str(d / files[0]), format="LAMMPSDUMP")
    steps = [ts.data["step"] for ts in u.trajectory]
    assert steps == [0, 2, 4, 5]  # every 2 taps, and the last tap
    lx, ly = b.box_lengths
    vols = b.volumes(4.0)[1]
    for ts in u.trajectory:
        assert ts.dimensions[0] == pytest.approx(lx, rel=1e-6)
        assert lx * ly * ts.dimensions[2] == pytest.approx(vols[ts.data["step"]], rel=1e-6)
        assert len(ts.positions) == 20 and np.all(ts.positions[:, 2] >= 0.5 - 1e-6)
