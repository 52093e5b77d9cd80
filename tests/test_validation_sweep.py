"""The speed/accuracy sweep (validation.sweep): a real, tiny grid and the Pareto logic."""

import json
import math

import pytest

from validation.sweep import SweepPoint, pareto_front, run_sweep
from tiny_scene import soft_scene

SCENE = soft_scene(n_particles=20, replicas=3, seed=5, settle_time=5.0)  # tests/tiny_scene.py


def test_pareto_front():
    pts = [SweepPoint("a", "edmd", {}, 1.0, deviation=0.0), SweepPoint("b", "lammps", {}, 2.0, deviation=0.1),
           SweepPoint("c", "lammps", {}, 0.5, deviation=0.2), SweepPoint("d", "lammps", {}, 0.5, deviation=0.3)]
    pareto_front(pts)
    assert [p.pareto for p in pts] == [True, False, True, False]


@pytest.mark.needs_lammps
def test_tiny_sweep(tmp_path):
    from edmd.scene import Scene

    scene = Scene.loads(SCENE, source="sweep.toml")
    pts = run_sweep(scene, tmp_path, contact_times=(1e-2,), fractions=(1 / 20, 1 / 2),
                    intervals=(3.0, 1.5), rules=("fixed",), log=lambda *a: None)
    names = {p.name: p for p in pts}
    ref = [p for p in pts if p.reference]
    assert len(ref) == 1 and ref[0].engine == "edmd" and ref[0].settings["interval"] == 3.0
    assert ref[0].deviation == 0.0
    lam = [p for p in pts if p.engine == "lammps"]
    # dt = t_c / 2 is far above the guard: the point is reported with the guard's message
    bad = next(p for p in lam if p.settings["timestep_fraction"] == 0.5)
    assert bad.error and "TimestepGuardError" in bad.error
    good = next(p for p in lam if p.settings["timestep_fraction"] == 1 / 20)
    assert good.error is None and math.isfinite(good.deviation) and good.seconds_per_tap > 0
    assert any(p.pareto for p in pts)
    doc = json.loads((tmp_path / "sweep.json").read_text())
    assert len(doc["points"]) == len(pts) == len(names)
    assert (tmp_path / "sweep.png").is_file() and "Pareto" in (tmp_path / "sweep.md").read_text()


def test_rules_that_end_a_tap_run_at_the_cap_and_deviations_are_paired(tmp_path):
    """EDMD only: the fixed rule runs at each interval, a converged table at the scene's cap
    (3.0, not in ``intervals``); every deviation is the paired replica mean with its error,
    recomputed here from the points' own stores; the converged point counts its unsettled taps."""
    import numpy as np

    from analysis.convergence import replica_means
    from analysis.store import open_results
    from edmd.scene import Scene

    scene = Scene.loads(SCENE, source="sweep.toml")
    loose = {"rule": "converged", "check_every": 1.0, "window": 2.0, "tolerance": 5e-2}
    pts = run_sweep(scene, tmp_path, contact_times=(), intervals=(2.0, 1.5), rules=("fixed", loose),
                    log=lambda *a: None)
    assert [(p.settings["settling"], p.settings["interval"]) for p in pts] == [
        ("fixed", 2.0), ("fixed", 1.5), (loose, 3.0)]
    assert [p.reference for p in pts] == [True, False, False] and all(p.error is None for p in pts)
    ref, short, conv = pts
    assert ref.deviation == 0.0 and ref.deviation_se == 0.0

    def replica_phi(p, a):
        res = open_results(tmp_path / "points" / f"{p.name}.h5")
        first = res.taps - res.taps // 2 + 1
        return replica_means(res.n_particles * np.pi / 6 / res.volumes(a), first, res.completed(a))

    for p in (short, conv):
        for a in scene.tapping.amplitudes:
            d = replica_phi(p, a) - replica_phi(ref, a)
            assert p.difference[repr(a)] == pytest.approx(d.mean(), rel=1e-12, abs=1e-15)
            assert p.difference_se[repr(a)] == pytest.approx(d.std(ddof=1) / np.sqrt(d.size), rel=1e-12)
        worst = max(p.difference, key=lambda k: abs(p.difference[k]))
        assert p.deviation == abs(p.difference[worst]) and p.deviation_se == p.difference_se[worst]
    assert ref.unsettled == {} and short.unsettled == {}  # the fixed rule checks nothing
    n = scene.ensemble.replicas * (scene.tapping.taps + 1)  # the prepared bed is settled by the rule too
    assert set(conv.unsettled) == {repr(a) for a in scene.tapping.amplitudes}
    assert all(measured == n and 0 <= k <= measured for k, measured in conv.unsettled.values())
    table = (tmp_path / "sweep.md").read_text()
    assert "converged check_every=1 window=2 tolerance=0.05" in table and "± " in table


def test_a_point_costs_its_taps_not_its_preparation(tmp_path):
    """The cost per tap leaves the preparation out (tap 0's events): a point's CPU per tap is
    its run's CPU per tap times the taps' share of its events, which the store gives."""
    import numpy as np

    from analysis.store import open_results
    from edmd.scene import Scene

    scene = Scene.loads(SCENE, source="sweep.toml")
    run_sweep(scene, tmp_path, contact_times=(), intervals=(2.0,), rules=("fixed",), log=lambda *a: None)
    t = next(iter(json.loads((tmp_path / "timings.json").read_text()).values()))
    res = open_results(tmp_path / "points" / "edmd-00.h5")
    ev = np.concatenate([res.events(a)[res.completed(a)] for a in res.amplitudes])
    assert 0 < t["tap_share"] < 1 and t["tap_share"] == pytest.approx(ev[:, 1:].sum() / ev.sum(), rel=1e-12)
    assert t["cpu"] == pytest.approx(t["cpu_with_preparation"] * t["tap_share"], rel=1e-12)
