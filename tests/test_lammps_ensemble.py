"""The LAMMPS ensemble into the results store: paired beds, resume, parallel processes."""

import numpy as np
import pytest

from analysis.store import open_results
from edmd.ensemble import OutputExistsError, prepare_scene_bed, run_ensemble
from edmd.executors import PoolExecutor
from edmd.scene import Scene, replica_seed
from validation.lammps_adapter import EXTRA_PER_TAP, LAMMPS
from validation.lammps_partition import PartitionExecutor
from validation.lammps_scene import TimestepGuardError
from tiny_scene import soft_scene

pytestmark = pytest.mark.needs_lammps  # tests/conftest.py skips these without LAMMPS

def run_lammps_ensemble(scene, out, **kw):
    return run_ensemble(scene, out, engine=LAMMPS, quiet=True, **kw)

SCENE = soft_scene(lammps="{extra}")  # 30 spheres, A = 2, 3, 2 replicas x 2 taps (tests/tiny_scene.py)


@pytest.fixture(scope="module")
def scene():
    return Scene.loads(SCENE.format(extra=""), source="ens.toml")


@pytest.fixture(scope="module")
def full_run(scene, tmp_path_factory):
    out = tmp_path_factory.mktemp("ens") / "lammps.h5"
    summary = run_lammps_ensemble(scene, out, log=lambda *a: None)
    return out, summary


def test_store_holds_the_lammps_ensemble(scene, full_run):
    out, summary = full_run
    assert summary.units_run == 4 and not summary.failures and summary.counts == "timesteps"
    assert 0 < summary.max_overlap < 0.05
    res = open_results(out)
    assert res.engine == "lammps" and res.engine_version.startswith("2025")
    assert set(EXTRA_PER_TAP) <= set(res.extra_names)
    meta = res.metadata["lammps"]
    assert meta["stiffness"] > 0 and meta["timestep"] == pytest.approx(5e-4)
    np.testing.assert_array_equal(res.seeds, scene.replica_seeds())
    for a in scene.tapping.amplitudes:
        assert res.completed(a).all()
        v = res.volumes(a)
        assert v.shape == (2, 3) and np.all(np.isfinite(v))
        assert np.all(res.extra(a, "max_overlap") < meta["max_overlap_fraction"])
        assert np.all(res.events(a)[:, 1:] == round(3.0 / 5e-4))
        # tap 0 is the EDMD prepared bed of the same replica seed
        for r in range(2):
            sim = prepare_scene_bed(scene, replica_seed(scene.ensemble.seed, r))
            assert v[r, 0] == pytest.approx(sim.volume, rel=1e-14)


def test_resume_gives_the_uninterrupted_numbers(scene, full_run, tmp_path):
    ref = open_results(full_run[0])
    out = tmp_path / "resumed.h5"
    s1 = run_lammps_ensemble(scene, out, stop_after=1, log=lambda *a: None)
    assert s1.units_run == 1
    with pytest.raises(OutputExistsError, match="already exists"):
        run_lammps_ensemble(scene, out, log=lambda *a: None)
    s2 = run_lammps_ensemble(scene, out, resume=True, log=lambda *a: None)
    assert s2.units_done_before == 1 and s2.units_run == 3
    res = open_results(out)
    for a in scene.tapping.amplitudes:
        np.testing.assert_array_equal(res.volumes(a), ref.volumes(a))
        np.testing.assert_array_equal(res.extra(a, "max_overlap"), ref.extra(a, "max_overlap"))


def test_parallel_processes_give_the_serial_numbers(scene, full_run, tmp_path):
    ref = open_results(full_run[0])
    out = tmp_path / "pool.h5"
    with PoolExecutor(2) as ex:
        run_lammps_ensemble(scene, out, executor=ex, log=lambda *a: None)
    res = open_results(out)
    for a in scene.tapping.amplitudes:
        np.testing.assert_array_equal(res.volumes(a), ref.volumes(a))


def test_guard_fails_before_any_work(tmp_path):
    bad = Scene.loads(SCENE.format(extra="timestep_fraction = 0.5"), source="bad.toml")
    out = tmp_path / "never.h5"
    with pytest.raises(TimestepGuardError, match="bad.toml"):
        run_lammps_ensemble(bad, out, log=lambda *a: None)
    assert not out.exists()


def test_partition_worlds_under_mpirun_give_the_in_process_numbers(scene, full_run, tmp_path):
    # 2 LAMMPS -partition worlds of one mpirun job; same inputs, printed with %.17g
    ref = open_results(full_run[0])
    out = tmp_path / "partitions.h5"
    s = run_lammps_ensemble(scene, out, executor=PartitionExecutor(2), log=lambda *a: None)
    assert s.units_run == 4
    res = open_results(out)
    for a in scene.tapping.amplitudes:
        # the same trajectory; the measures are evaluated by LAMMPS's variable parser here
        # and by numpy in-process (other operation and summation order): a few ulp apart
        np.testing.assert_allclose(res.volumes(a), ref.volumes(a), rtol=1e-14)
        np.testing.assert_allclose(res.bulk_volumes(a), ref.bulk_volumes(a), rtol=1e-13)
        np.testing.assert_allclose(res.kinetic_energy(a), ref.kinetic_energy(a), rtol=1e-12, atol=1e-15)
        np.testing.assert_array_equal(res.events(a), ref.events(a))
        np.testing.assert_array_equal(res.extra(a, "tapped"), ref.extra(a, "tapped"))
        np.testing.assert_allclose(res.extra(a, "max_overlap"), ref.extra(a, "max_overlap"), rtol=1e-15)


def test_an_error_in_one_partition_world_surfaces_and_does_not_hang(tmp_path):
    from validation.lammps_engine import OverlapGuardError

    soft = Scene.loads(SCENE.format(extra="max_overlap_fraction = 0.01").replace(
        "contact_time = 1e-2", "contact_time = 0.2"), source="soft.toml")
    with pytest.raises(OverlapGuardError, match=r"max_overlap_fraction = 0.01 \(soft.toml\)"):
        run_lammps_ensemble(soft, tmp_path / "soft.h5", executor=PartitionExecutor(2), log=lambda *a: None)


def test_overlap_guard_in_a_worker_names_the_scene_file(tmp_path):
    from validation.lammps_engine import OverlapGuardError

    soft = Scene.loads(SCENE.format(extra="max_overlap_fraction = 0.01").replace(
        "contact_time = 1e-2", "contact_time = 0.2"), source="soft.toml")
    with pytest.raises(OverlapGuardError, match=r"\(soft.toml\)"):
        run_lammps_ensemble(soft, tmp_path / "soft.h5", log=lambda *a: None)
