"""The results store labels its datasets with units (docs/results-store.md, "Units"), and the
labels say what the numbers are: kinetic_energy is the total over all spheres, volumes are
Lx Ly (max z + 1/2)."""
import json

import h5py
import numpy as np
import pytest

from analysis.store import ATTRIBUTE_UNITS, UNITS, ResultsStore, open_results
from tiny_scene import TINY_PHYSICS

EXPECTED = {"volumes": "a^3", "bulk_volumes": "a^3", "kinetic_energy": "m g a", "events": "1",
            "settle_times": "sqrt(a/g)", "settled": "1", "positions": "a", "velocities": "sqrt(g a)",
            "time": "sqrt(a/g)", "last_collision": "sqrt(a/g)"}


def make(path, **kw):
    return ResultsStore.create(path, scene_text="x = 1\n", engine="edmd", engine_version="t", amplitudes=[2.0],
                               replicas=2, taps=3, seeds=np.arange(2, dtype=np.uint64), n_particles=5,
                               box_lengths=(3.0, 4.0), trajectories={2.0: 4},
                               extra_per_tap=("settle_times", "settled"), **kw)


def test_every_dataset_of_a_new_file_carries_its_units(tmp_path):
    p = tmp_path / "u.h5"
    make(p).close()
    with h5py.File(p, "r") as h5:
        for kind in ("ensemble", "trajectory"):
            g = h5[kind]["A=2.0"]
            for name in ("volumes", "bulk_volumes", "kinetic_energy", "events"):
                assert g[name].attrs["units"] == EXPECTED[name], (kind, name)
                assert g[name].attrs["description"]
        ens = h5["ensemble"]["A=2.0"]
        for name in ("settle_times", "settled"):
            assert ens["extra"][name].attrs["units"] == EXPECTED[name]
        ck = h5["trajectory"]["A=2.0"]["checkpoint"]
        for name in ("positions", "velocities", "time", "last_collision"):
            assert ck[name].attrs["units"] == EXPECTED[name]
        assert "total" in h5["ensemble"]["A=2.0"]["kinetic_energy"].attrs["description"]
        assert json.loads(h5.attrs["units_json"])["amplitudes"] == "sqrt(g a)"
        assert "canonical" in h5["scene_text"].attrs["description"]
    r = open_results(p)
    assert {k: r.units[k] for k in EXPECTED} == EXPECTED
    assert r.units["box_lengths"] == "a" and r.units["amplitude"] == ATTRIBUTE_UNITS["amplitude"]
    assert UNITS["kinetic_energy"][0] == "m g a"


def test_a_file_without_unit_attributes_still_opens(tmp_path):
    """Files written before the attributes existed: readable, and their units are empty."""
    p = tmp_path / "old.h5"
    make(p).close()
    with h5py.File(p, "r+") as h5:  # strip them (metadata only; checksums cover no dataset attribute)
        def strip(name, obj):  # (returns None: visititems stops at the first non-None)
            for k in ("units", "description"):
                if isinstance(obj, h5py.Dataset) and k in obj.attrs:
                    del obj.attrs[k]

        h5.visititems(strip)
        del h5.attrs["units_json"]
    r = open_results(p)
    assert r.units == {} and r.volumes(2.0).shape == (2, 4)


def test_stored_units_describe_the_stored_numbers(tmp_path):
    """kinetic_energy is the total 1/2 sum m v^2 of the measured state (not per sphere) and the
    volume is Lx Ly (max z + 1/2): checked against the snapshot of the same measurements."""
    from edmd.ensemble import run_ensemble
    from edmd.snapshots import snapshot_dir_for
    from edmd.scene import Scene
    from validation.structure import load_dump

    scene = Scene.loads("""
[system]
n_particles = 20
phi_initial = 0.2
""" + TINY_PHYSICS + """taps = 2
[ensemble]
replicas = 1
seed = 3
[snapshots]
every = 1
replicas = [0]
amplitudes = [4.0]
""")
    out = tmp_path / "k.h5"
    run_ensemble(scene, out, quiet=True, log=lambda m: None)
    r = open_results(out)
    ke, vol = r.kinetic_energy(4.0)[0], r.volumes(4.0)[0]
    lx, ly = r.box_lengths
    u = load_dump(snapshot_dir_for(out) / "A4.0_r000000.dump")
    assert u.trajectory.n_frames == 3
    for ts in u.trajectory:
        tap = int(ts.data["step"])
        v = np.asarray(ts.velocities, dtype=np.float64)
        z = np.asarray(ts.positions, dtype=np.float64)[:, 2]
        assert ke[tap] == pytest.approx(0.5 * np.sum(v * v), rel=1e-5, abs=1e-9)  # float32 in MDAnalysis
        assert ke[tap] != pytest.approx(0.5 * np.sum(v * v) / 20, rel=1e-3) or ke[tap] == 0
        assert vol[tap] == pytest.approx(lx * ly * (z.max() + 0.5), rel=1e-6)
