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
