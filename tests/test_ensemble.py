"""Ensemble runner: bitwise-identical results across executors, resume, and files never clobbered."""

import os
from pathlib import Path

import numpy as np
import pytest

from analysis.store import StoreError, open_results
import dataclasses

from edmd.ensemble import EDMD, EnsembleError, OutputExistsError, UnitsFailed, run_ensemble, run_unit
from edmd.executors import PoolExecutor, SerialExecutor
from edmd.scene import Scene, SceneError
from tiny_scene import TINY_PHYSICS

# Tiny but real: 20 spheres, 3 taps, 3 replicas x 2 amplitudes (~0.1 s a unit).
TINY = """\
name = "tiny"
[system]
n_particles = 20
phi_initial = 0.2
""" + TINY_PHYSICS + """taps = 3
[ensemble]
replicas = 3
seed = 11
"""

FIELDS = ("volumes", "bulk_volumes", "kinetic_energy", "events")


def tiny(**over) -> Scene:
    s = Scene.loads(TINY, source="tiny.toml")
    return s.with_overrides(**over) if over else s


def arrays(path, scene):
    r = open_results(path)
    return {(a, f): getattr(r, f)(a) for a in scene.tapping.amplitudes for f in FIELDS}


def assert_same(x, y):
    assert x.keys() == y.keys()
    for k in x:
        assert x[k].dtype == y[k].dtype, k
        assert np.array_equal(x[k], y[k]), k  # bitwise: no tolerance, the work is a pure function


def fingerprint(path):
    st = os.stat(path)
    return Path(path).read_bytes(), st.st_mtime_ns, st.st_size


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted serial run of TINY."""
    out = tmp_path_factory.mktemp("ref") / "ref.h5"
    run_ensemble(tiny(), out, executor=SerialExecutor(), quiet=True, log=lambda m: None)
    return out


def test_run_unit_is_a_pure_function_of_plain_data():
    s = tiny()
    seed = int(s.replica_seeds()[1])
    a = run_unit(s.to_toml(), 4.0, 1, seed)
    b = run_unit(s.to_toml(), 4.0, 1, seed)
    for f in FIELDS:
        assert np.array_equal(a[f], b[f])
    assert a["volumes"].shape == (4,) and a["volumes"].dtype == np.float64
    assert a["events"].dtype == np.int64 and a["events"][0] > 0  # index 0: preparation events
    assert np.all(a["volumes"] > 0)


def test_reference_file_is_complete_and_records_the_scene(reference):
    s = tiny()
    r = open_results(reference)
    assert r.engine == "edmd"
    assert r.scene_text == s.to_toml()
    assert Scene.loads(r.scene_text) == s
    assert np.array_equal(r.seeds, s.replica_seeds())
    assert r.replicas == 3 and r.taps == 3 and r.n_particles == 20
    for a in s.tapping.amplitudes:
        assert r.completed(a).all()
        assert np.isfinite(r.volumes(a)).all()


def test_every_amplitude_starts_from_the_same_prepared_beds(reference):
    r = open_results(reference)
    v2, v4 = r.volumes(2.0), r.volumes(4.0)
    assert np.array_equal(v2[:, 0], v4[:, 0])  # rho_0 is shared
    assert not np.array_equal(v2[:, 1:], v4[:, 1:])  # the taps differ
    assert len(set(v2[:, 0].tolist())) == 3  # replicas differ


def test_process_pool_and_dask_cluster_give_bitwise_the_serial_numbers(reference, tmp_path):
    """Acceptance 1: serial, a 2-process pool and a Dask LocalCluster (2 worker processes
    behind a real scheduler on loopback) give identical arrays."""
    s = tiny()
    want = arrays(reference, s)
    with PoolExecutor(2) as ex:
        run_ensemble(s, tmp_path / "pool.h5", executor=ex, quiet=True, log=lambda m: None)
    assert_same(arrays(tmp_path / "pool.h5", s), want)

    distributed = pytest.importorskip("distributed")
    from edmd.executors import DaskExecutor

    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        with DaskExecutor(cluster.scheduler_address) as ex:
            assert ex.workers == 2
            run_ensemble(s, tmp_path / "dask.h5", executor=ex, quiet=True, log=lambda m: None)
    assert_same(arrays(tmp_path / "dask.h5", s), want)


def test_interrupted_then_resumed_run_is_bitwise_the_uninterrupted_one(reference, tmp_path):
    s = tiny()
    out = tmp_path / "part.h5"
    first = run_ensemble(s, out, quiet=True, stop_after=2, log=lambda m: None)
    assert first.units_run == 2
    r = open_results(out)
    assert sum(int(r.completed(a).sum()) for a in s.tapping.amplitudes) == 2
    with PoolExecutor(2) as ex:  # resume on another executor: still the same numbers
        second = run_ensemble(s, out, executor=ex, resume=True, quiet=True, log=lambda m: None)
    assert second.units_done_before == 2 and second.units_run == 4
    assert_same(arrays(out, s), arrays(reference, s))
    again = run_ensemble(s, out, resume=True, quiet=True, log=lambda m: None)
    assert again.units_run == 0


def test_existing_output_is_never_overwritten_without_resume_or_force(reference, tmp_path):
    out = tmp_path / "keep.h5"
    out.write_bytes(Path(reference).read_bytes())
    before = fingerprint(out)
    with pytest.raises(OutputExistsError, match=r"keep\.h5 already exists; pass --resume .* or --force"):
        run_ensemble(tiny(), out, quiet=True, log=lambda m: None)
    assert fingerprint(out) == before


def test_resume_against_a_different_scene_is_refused_and_leaves_the_file(reference, tmp_path):
    out = tmp_path / "other.h5"
    out.write_bytes(Path(reference).read_bytes())
    before = fingerprint(out)
    with pytest.raises(StoreError, match=r"cannot resume .*other\.h5.*replicas = 3.*replicas = 4"):
        run_ensemble(tiny(replicas=4), out, resume=True, quiet=True, log=lambda m: None)
    assert fingerprint(out) == before


def test_a_scene_changed_only_in_another_engines_table_resumes_the_edmd_run(reference, tmp_path):
    # an EDMD run does not read [lammps]: editing it (a DEM leg's settle bound) leaves the EDMD
    # run the same, so resume continues it under the stored scene and says so; a change in a
    # table EDMD reads is still refused
    s = tiny()
    out = tmp_path / "part.h5"
    run_ensemble(s, out, quiet=True, stop_after=2, log=lambda m: None)
    stored = open_results(out).scene_text
    edited = s.varied({"lammps": {"contact_time": 1e-2, "restitution": 0.5}})
    said = []
    run_ensemble(edited, out, resume=True, quiet=True, log=said.append)
    assert any("only in [lammps], which edmd does not read" in m for m in said)
    assert open_results(out).scene_text == stored
    assert_same(arrays(out, s), arrays(reference, s))
    with pytest.raises(StoreError, match="different scene"):
        run_ensemble(edited.varied({"ensemble": {"replicas": 4}}), out, resume=True, quiet=True, log=lambda m: None)



def test_tables_an_engine_reads_are_never_foreign_to_it():
    # LIGGGHTS falls back on [lammps]: an edit there changes a LIGGGHTS run, so its resume
    # must refuse it; EDMD reads neither DEM table
    from edmd import schema
    assert schema.foreign_tables("edmd") >= {"lammps", "liggghts"}
    assert "lammps" not in schema.foreign_tables("liggghts") and "liggghts" in schema.foreign_tables("lammps")
    a = "[lammps]\ncontact_time = 0.01\n"
    b = "[lammps]\ncontact_time = 0.003\n"
    assert schema.differs_only_in_foreign_tables(a, b, "edmd") == ["lammps"]
    assert schema.differs_only_in_foreign_tables(a, b, "liggghts") is None


def test_force_replaces_and_resume_and_force_exclude_each_other(reference, tmp_path):
    out = tmp_path / "f.h5"
    out.write_bytes(b"not a results file")
    with pytest.raises(EnsembleError, match="exclude each other"):
        run_ensemble(tiny(), out, resume=True, force=True, quiet=True, log=lambda m: None)
    assert out.read_bytes() == b"not a results file"
    run_ensemble(tiny(taps=2), out, force=True, quiet=True, log=lambda m: None)
    assert open_results(out).taps == 2


def test_engine_rejection_names_file_and_key_before_any_file_exists(tmp_path):
    s = Scene.loads(TINY.replace("phi_initial = 0.2", "phi_initial = 0.45"), source="dense.toml")
    out = tmp_path / "dense.h5"
    with pytest.raises(SceneError, match=r"dense\.toml: \[system\] phi_initial: the engine cannot prepare"):
        run_ensemble(s, out, quiet=True, log=lambda m: None)
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_the_settling_rule_stores_what_it_saw_per_tap(tmp_path):
    # the converged rule on the tiny bed: a window of 2 checks of 1, a cap of 5
    s = Scene.loads(TINY.replace("taps = 3", "taps = 2").replace(
        'rule = "fixed"', 'rule = "converged"\ncheck_every = 1.0\nwindow = 2.0\ntolerance = 0.05\nkinetic_energy = 1.0'))
    summary = run_ensemble(s, tmp_path / "s.h5", quiet=True, log=lambda m: None)
    r = open_results(tmp_path / "s.h5")
    t, ok = r.extra(2.0, "settle_times"), r.extra(2.0, "settled")
    assert t.shape == ok.shape == (3, 3) and set(np.unique(ok)) <= {0.0, 1.0}
    # a settled tap ended at a whole number of checks >= the window, an unsettled one at the cap
    assert np.all((t[ok == 1] >= 3.0) & (t[ok == 1] <= 5.0)) and np.all(t[ok == 0] == 5.0)
    assert np.all(t[ok == 1] == np.round(t[ok == 1]))
    assert summary.measured == 2 * 3 * 3
    assert summary.unsettled == int(np.sum(ok == 0)) + int(np.sum(r.extra(4.0, "settled") == 0))


def test_the_fixed_rule_stores_no_settling_fields(tmp_path):
    s = Scene.loads(TINY.replace("taps = 3", "taps = 2"))
    run_ensemble(s, tmp_path / "f.h5", quiet=True, log=lambda m: None)
    assert open_results(tmp_path / "f.h5").extra_names == ()


def test_a_failing_unit_does_not_stop_the_others_and_resume_retries_it(reference, tmp_path, monkeypatch):
    s = tiny()
    out = tmp_path / "fail.h5"

    def flaky(scene_text, amplitude, replica, seed, snapshot_every=0, source=""):
        if (amplitude, replica) == (4.0, 1):
            raise RuntimeError("engine trouble")
        return run_unit(scene_text, amplitude, replica, seed, snapshot_every, source)

    with pytest.raises(UnitsFailed, match=r"1 of 6 units failed .*A=4 replica 1: RuntimeError: engine trouble") as info:
        run_ensemble(s, out, engine=dataclasses.replace(EDMD, run_unit=flaky), quiet=True, log=lambda m: None)
    assert info.value.failures == [(4.0, 1, "RuntimeError: engine trouble")]
    r = open_results(out)
    assert r.completed(2.0).all() and r.completed(4.0).tolist() == [True, False, True]
    assert np.isnan(r.volumes(4.0)[1]).all()
    assert run_ensemble(s, out, resume=True, quiet=True, log=lambda m: None).units_run == 1
    assert_same(arrays(out, s), arrays(reference, s))
