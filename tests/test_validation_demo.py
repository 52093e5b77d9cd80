"""The demo's LAMMPS leg (validation.demo): a cut-down LAMMPS run beside an EDMD run."""

import pytest

SCENE = """
[system]
n_particles = 25
phi_initial = 0.2
[restitution]
law = "power"
e0 = 0.5
u0 = 1.0
p = 1.0
[preparation]
settle_time = 8.0
[settling]
rule = "fixed"
[tapping]
amplitudes = [2.0, 3.0]
interval = 3.0
taps = 4
[ensemble]
replicas = 4
seed = 8
[snapshots]
every = 2
replicas = [0, 1, 3]
amplitudes = [2.0]
"""


def test_lammps_leg_scene_cut_and_e():
    from edmd.scene import Scene
    from validation.demo import lammps_leg_scene

    s = Scene.loads(SCENE, source="demo-test.toml")
    leg = lammps_leg_scene(s, amplitudes=[2.0], replicas=2, taps=2)
    assert leg.tapping.amplitudes == (2.0,) and leg.ensemble.replicas == 2 and leg.tapping.taps == 2
    assert leg.lammps["restitution"] == 0.5            # the power law's high-speed e0
    assert leg.snapshots.replicas == (0, 1)            # replica 3 is not in the leg
    assert list(leg.replica_seeds()) == list(s.replica_seeds()[:2])  # the same beds
    with pytest.raises(ValueError, match="not in the scene"):
        lammps_leg_scene(s, amplitudes=[9.0])


@pytest.mark.needs_lammps
def test_lammps_leg_against_edmd(tmp_path):
    from edmd.ensemble import run_ensemble
    from edmd.scene import Scene
    from validation.demo import run_lammps_leg

    s = Scene.loads(SCENE, source="demo-test.toml")
    edmd = tmp_path / "edmd.h5"
    run_ensemble(s, edmd, quiet=True, log=lambda *a: None)
    res = run_lammps_leg(s, edmd, tmp_path / "leg", amplitudes=[2.0], replicas=3, taps=2,
                         log=lambda *a: None)
    assert res["paired"] and res["paired_replicas"] == 3
    assert res["taps_compared"] == [2, 2]
    assert "2.0" in res["structure"] and res["structure"]["2.0"]["replicas"] == 2
    assert (tmp_path / "leg" / "comparison" / "comparison.html").is_file()
    # the leg is a cut of the EDMD scene: compared anyway, and the report says what differs
    assert "[tapping] taps: 4 vs 2" in res["scene_differences"]
    assert "[ensemble] replicas: 4 vs 3" in res["scene_differences"]
    assert res["warnings"] and "**Warnings**" in (tmp_path / "leg" / "comparison" / "comparison.md").read_text()
