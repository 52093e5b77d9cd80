"""Loading volume data: HDF5 store, CSV, NPZ, and clear errors for bad input (acceptance 6)."""

import numpy as np
import pytest

from analysis.io import DataError, VolumeData, load_volumes
from analysis.store import ResultsStore


def _store(path, R=5, T=4):
    s = ResultsStore.create(path, scene_text="x = 1\n", engine="edmd", engine_version="1", amplitudes=[6.5, 4.5],
                            replicas=R, taps=T, seeds=np.arange(R, dtype=np.uint64), n_particles=100,
                            box_lengths=(3.0, 3.0), trajectories={6.5: 9})
    t = np.arange(T + 1.0)
    for a in (4.5, 6.5):
        for r in range(R - 1):  # last replica incomplete
            s.write_replica(a, r, volumes=100 + a + r + t, bulk_volumes=50 + r + t, kinetic_energy=t, events=t)
    s.write_trajectory_chunk(6.5, 0, volumes=np.arange(6.0) + 7, bulk_volumes=np.arange(6.0), kinetic_energy=np.zeros(6),
                             events=np.zeros(6, int), checkpoint=dict(positions=np.zeros((100, 3)),
                             velocities=np.zeros((100, 3)), last_collision=np.zeros(100), time=np.array(0.0)))
    s.close()


def test_store(tmp_path):
    _store(tmp_path / "r.h5")
    d = load_volumes(tmp_path / "r.h5")
    assert d.amplitudes == [4.5, 6.5] and d.n_particles == 100 and d.engine == "edmd"
    assert d.ensembles[6.5].shape == (5, 5) and np.isnan(d.ensembles[6.5][4]).all()
    assert d.ensembles[6.5][1, 2] == 100 + 6.5 + 1 + 2
    np.testing.assert_array_equal(d.trajectories[6.5], np.arange(6.0) + 7)  # committed rows only
    b = load_volumes(tmp_path / "r.h5", measure="bulk_volume")
    assert b.ensembles[4.5][0, 0] == 50 and b.trajectories[6.5][0] == 0


def test_csv_and_trajectory_csv(tmp_path):
    rows = ["amplitude,replica,tap,volume"]
    for a in (6.0, 7.5):
        for r in range(3):
            for t in range(4):
                if (a, r, t) != (7.5, 2, 3):  # one missing cell: replica 2 at 7.5 incomplete
                    rows.append(f"{a},{r},{t},{100 + r + t + a}")
    (tmp_path / "e.csv").write_text("\n".join(rows) + "\n")
    (tmp_path / "t.csv").write_text("amplitude,tap,volume\n" + "".join(f"6.0,{t},{200 + t}\n" for t in (2, 0, 1)))
    d = load_volumes(tmp_path / "e.csv", trajectory_csv=tmp_path / "t.csv", n_particles=50)
    assert d.amplitudes == [6.0, 7.5] and d.n_particles == 50
    assert d.ensembles[6.0][2, 3] == 100 + 2 + 3 + 6.0
    assert np.isnan(d.ensembles[7.5][2]).all() and np.isfinite(d.ensembles[7.5][:2]).all()
    np.testing.assert_array_equal(d.trajectories[6.0], [200, 201, 202])


def test_npz_round_trip(tmp_path):
    d = VolumeData(source="x", measure="volume", amplitudes=[1.0, 2.0],
                   ensembles={1.0: np.ones((3, 4)), 2.0: 2 * np.ones((3, 4))},
                   trajectories={2.0: np.arange(7.0)}, n_particles=10, box_lengths=(1.0, 2.0))
    d.to_npz(tmp_path / "d.npz")
    e = load_volumes(tmp_path / "d.npz")
    assert e.amplitudes == [1.0, 2.0] and e.n_particles == 10 and e.box_lengths == (1.0, 2.0)
    np.testing.assert_array_equal(e.ensembles[2.0], d.ensembles[2.0])
    np.testing.assert_array_equal(e.trajectories[2.0], np.arange(7.0))


def test_bad_inputs_are_named(tmp_path):
    with pytest.raises(DataError, match="does not exist"):
        load_volumes(tmp_path / "missing.csv")
    (tmp_path / "w.csv").write_text("amp,replica,tap,vol\n1,0,0,1\n")
    with pytest.raises(DataError, match=r"w.csv: CSV is missing column\(s\) \['amplitude', 'volume'\]"):
        load_volumes(tmp_path / "w.csv")
    (tmp_path / "h.csv").write_text("amplitude,replica,tap,volume\n")
    with pytest.raises(DataError, match="header but no rows"):
        load_volumes(tmp_path / "h.csv")
    (tmp_path / "n.csv").write_text("amplitude,replica,tap,volume\n1,0,0,nan\n")
    with pytest.raises(DataError, match="'volume' is not finite at row 2"):
        load_volumes(tmp_path / "n.csv")
    (tmp_path / "f.csv").write_text("amplitude,replica,tap,volume\n1,0.5,0,3\n")
    with pytest.raises(DataError, match="'replica' must hold non-negative integers"):
        load_volumes(tmp_path / "f.csv")
    (tmp_path / "d.csv").write_text("amplitude,replica,tap,volume\n1,0,0,3\n1,0,0,4\n")
    with pytest.raises(DataError, match="duplicate row for amplitude 1.0, replica 0, tap 0"):
        load_volumes(tmp_path / "d.csv")
    np.savez(tmp_path / "x.npz", amplitudes=np.array([1.0]))
    with pytest.raises(DataError, match="no array 'volumes'"):
        load_volumes(tmp_path / "x.npz")
    np.savez(tmp_path / "y.npz", amplitudes=np.array([1.0, 2.0]), volumes=np.ones((3, 2, 2)))
    with pytest.raises(DataError, match="must have shape"):
        load_volumes(tmp_path / "y.npz")
    import h5py
    with h5py.File(tmp_path / "g.h5", "w") as h5:
        h5.create_group("something")
    with pytest.raises(DataError, match="g.h5 is not a tapsuite results file"):
        load_volumes(tmp_path / "g.h5")
    (tmp_path / "z.bin").write_bytes(b"\x00\x01")
    with pytest.raises(DataError, match="unknown data format"):
        load_volumes(tmp_path / "z.bin")
    with pytest.raises(DataError, match="measure"):
        load_volumes(tmp_path / "z.bin", measure="mass")


def test_scene_burn_in_is_read_from_the_store(tmp_path):
    p = tmp_path / "b.h5"
    ResultsStore.create(p, scene_text="[trajectory]\ntaps = 10\nburn_in = 7\n", engine="e", engine_version="1",
                        amplitudes=[1.0], replicas=1, taps=1, seeds=np.zeros(1, np.uint64), n_particles=1,
                        box_lengths=(1.0, 1.0)).close()
    assert load_volumes(p).trajectory_burn_in == 7
    _store(tmp_path / "r.h5")  # scene text "x = 1": no [trajectory] table
    assert load_volumes(tmp_path / "r.h5").trajectory_burn_in is None


def test_a_dem_tap_that_hit_the_cap_is_counted_unsettled(tmp_path):
    # a soft-sphere leg ends each interval once the kinetic energy per sphere falls below its
    # table's settle_kinetic_energy; a tap still above it was measured at the cap, and the
    # store's kinetic energy says so even without a settled flag (tap 0, the prepared bed,
    # is not the leg's measurement)
    from analysis.io import settling_counts, unsettled_warnings
    from analysis.store import open_results

    n = 10
    meta = {"lammps": {"settle": "kinetic_energy", "settle_kinetic_energy": 1e-8}}
    with ResultsStore.create(tmp_path / "l.h5", scene_text="# t\n", engine="lammps", engine_version="0",
                             amplitudes=[6.0], replicas=2, taps=3, seeds=np.arange(2, dtype=np.uint64),
                             n_particles=n, box_lengths=(4.0, 4.0), metadata=meta) as st:
        for r, ke in enumerate(([1.0, 5e-9 * n, 2e-8 * n, 9e-9 * n], [1.0, 1e-9 * n, 1e-9 * n, 1e-8 * n])):
            st.write_replica(6.0, r, volumes=np.full(4, 40.0), bulk_volumes=np.full(4, 36.0),
                             kinetic_energy=np.array(ke), events=np.zeros(4, np.int64))
    counts = settling_counts(open_results(tmp_path / "l.h5"))
    assert counts == {6.0: {"measured": 6, "unsettled": 2}}      # 2e-8 above, 1e-8 at the bound
    assert "2 of 6 measurements" in unsettled_warnings(counts, "lammps")[0]


def test_common_replicas_keep_only_the_replicas_complete_at_every_amplitude(tmp_path):
    import numpy as np

    from analysis.io import DataError, load_volumes
    from analysis.store import ResultsStore
    p = tmp_path / "s.h5"
    with ResultsStore.create(p, scene_text="# t\n", engine="edmd", engine_version="0", amplitudes=[1.0, 2.0],
                             replicas=3, taps=2, seeds=np.arange(3, dtype=np.uint64), n_particles=10,
                             box_lengths=(3.0, 3.0)) as st:
        for a, r in [(1.0, 0), (2.0, 0), (1.0, 1), (2.0, 2), (1.0, 2)]:   # replica 1 missing at A = 2
            v = np.array([10.0, 9.0, 9.5]) + r
            st.write_replica(a, r, volumes=v, bulk_volumes=0.9 * v, kinetic_energy=np.zeros(3),
                             events=np.zeros(3, np.int64))
    every = load_volumes(p).ensembles[1.0]
    common = load_volumes(p, common_replicas=True).ensembles[1.0]
    assert np.isfinite(every).all(axis=1).sum() == 3 and np.isfinite(common).all(axis=1).sum() == 2
    assert np.isnan(common[1]).all() and np.array_equal(common[2], every[2])
    csv = tmp_path / "e.csv"
    csv.write_text("amplitude,replica,tap,volume\n1,0,0,10\n1,0,1,9\n")
    with pytest.raises(DataError, match="common-replicas needs an HDF5"):
        load_volumes(csv, common_replicas=True)
