"""The [lammps] table: validation, closed-form contact physics, the timestep guard (acceptance 3)."""

import math

import pytest

from validation import contact
from validation.lammps_scene import (LammpsSceneError, TimestepGuardError, check_timestep,
                                     lammps_setup, resolve_restitution, validate_lammps_table)

SRC = "scenes/test.toml"


def table(**kw):
    return {"contact_time": 1e-2, **kw}


def test_defaults_and_derived_stiffness():
    p = validate_lammps_table(table(), source=SRC)
    assert p.contact_model == "hertz" and p.timestep_fraction == 0.05
    assert p.timestep == pytest.approx(5e-4, rel=1e-15)
    # round trip stiffness <-> contact time (closed form, float rounding only)
    assert p.contact_time_at(1.0) == pytest.approx(1e-2, rel=1e-12)
    q = validate_lammps_table({"stiffness": p.stiffness}, source=SRC)
    assert q.contact_time == pytest.approx(1e-2, rel=1e-12)


def test_hertz_contact_time_scales_as_v_to_minus_one_fifth():
    k = contact.stiffness_from_contact_time("hertz", 1e-2)
    ratio = contact.contact_time("hertz", k, speed=32.0) / contact.contact_time("hertz", k, speed=1.0)
    assert ratio == pytest.approx(32.0 ** -0.2, rel=1e-12)
    # Hooke: independent of speed, t_c = pi sqrt(m_eff / k)
    kh = contact.stiffness_from_contact_time("hooke", 1e-2)
    assert contact.contact_time("hooke", kh, speed=5.0) == pytest.approx(1e-2, rel=1e-12)


def test_impact_speed_bound():
    # A + sqrt(2 g (A^2 / 2g + h)) = A + sqrt(A^2 + 2 g h)
    assert contact.impact_speed_bound(8.0, layer_height=1.0) == pytest.approx(8 + math.sqrt(66))


# one message style for every table of a scene: "<file>: [table] key = value: why"
@pytest.mark.parametrize("bad, match", [
    ({"contact_time": 1e-2, "timestep": 1e-4},
     r"^scenes/test\.toml: \[lammps\] timestep: unknown key \(value 0\.0001\); known keys: contact_model, "),
    ({}, r"^scenes/test\.toml: \[lammps\] must give exactly one of contact_time and stiffness \(neither"),
    ({"contact_time": 1e-2, "stiffness": 1e6}, "exactly one of contact_time and stiffness \\(both"),
    ({"contact_time": "fast"}, r"^scenes/test\.toml: \[lammps\] contact_time = \"fast\": must be a number"),
    ({"contact_time": -1.0}, r"\[lammps\] contact_time = -1\.0: must be > 0"),
    ({"contact_time": True}, r"\[lammps\] contact_time = true: must be a number"),
    (table(contact_model="hookean"), r"\[lammps\] contact_model = \"hookean\": must be one of \"hertz\", \"hooke\""),
    (table(timestep_fraction=1.5), r"\[lammps\] timestep_fraction = 1\.5: must be <= 1"),
    (table(timestep_fraction=0), r"\[lammps\] timestep_fraction = 0: must be > 0"),
    (table(max_overlap_fraction=0.5), r"\[lammps\] max_overlap_fraction = 0\.5: must be < 0\.5"),
    (table(overlap_check_every=2.5), r"\[lammps\] overlap_check_every = 2\.5: must be an integer"),
    (table(settle="never"), r"\[lammps\] settle = \"never\": must be one of"),
    (table(settle_kinetic_energy=1e-6), r"\[lammps\] settle_kinetic_energy: applies to settle = \"kinetic_energy\" only"),
    (table(contact_model="hooke", reference_speed=2.0),
     r"\[lammps\] reference_speed: applies to contact_model = \"hertz\" only \(contact_model is \"hooke\"\)"),
    (table(restitution=0.0), r"\[lammps\] restitution = 0\.0: must be > 0"),
    (table(integrator="verlet"), r"\[lammps\] integrator = \"verlet\""),
    (table(contact_time=float("nan")), "must be finite"),
])
def test_malformed_table_errors_name_key_and_file(bad, match):
    with pytest.raises(LammpsSceneError, match=match):
        validate_lammps_table(bad, source=SRC)


def test_missing_table_and_non_table():
    with pytest.raises(LammpsSceneError, match="scenes/test.toml: no \\[lammps\\] table"):
        validate_lammps_table(None, source=SRC)
    with pytest.raises(LammpsSceneError, match="must be a table"):
        validate_lammps_table([1, 2], source=SRC)


def test_timestep_guard():
    # A_max = 8, h = 1: v_max = 8 + sqrt(66) = 16.1; t_c(v_max) = 1e-2 * 16.1^-0.2 = 5.74e-3
    ok = validate_lammps_table(table(timestep_fraction=0.05), source=SRC)  # dt = 5e-4 < 5.74e-4
    v = check_timestep(ok, amplitude_max=8.0, layer_height=1.0)
    assert v == pytest.approx(8 + math.sqrt(66))
    bad = validate_lammps_table(table(timestep_fraction=0.1), source=SRC)   # dt = 1e-3
    with pytest.raises(TimestepGuardError) as info:
        check_timestep(bad, amplitude_max=8.0, layer_height=1.0)
    msg = str(info.value)
    assert msg.startswith("scenes/test.toml: [lammps] timestep_fraction = 0.1: gives dt = 0.001")
    assert "Set [lammps] timestep_fraction <= 0.0573" in msg
    # the suggested fraction passes
    fixed = validate_lammps_table(table(timestep_fraction=0.0573), source=SRC)
    check_timestep(fixed, amplitude_max=8.0, layer_height=1.0)


def test_restitution_mapping_is_honest():
    p = validate_lammps_table(table(), source=SRC)
    assert resolve_restitution({"law": "constant", "e": 0.8}, p) == 0.8
    with pytest.raises(LammpsSceneError, match='scenes/test.toml: \\[restitution\\] law = "power": has no LAMMPS counterpart'):
        resolve_restitution({"law": "power", "e0": 0.5, "u0": 1.0, "p": 1.0}, p)
    q = validate_lammps_table(table(restitution=0.7), source=SRC)
    assert resolve_restitution({"law": "power", "e0": 0.5, "u0": 1.0, "p": 1.0}, q) == 0.7
    with pytest.raises(LammpsSceneError, match="contradicts"):
        resolve_restitution({"law": "constant", "e": 0.8}, q)


SCENE = """
[system]
n_particles = 40
phi_initial = 0.2
[restitution]
law = "threshold"
e = 0.8
u_c = 0.05
[tapping]
amplitudes = [2.0, 6.0]
interval = 20.0
taps = 3
[settling]
rule = "{settle}"
[ensemble]
replicas = 2
seed = 5
[lammps]
contact_time = 1e-2
restitution = 0.8
{extra}
"""


def test_setup_from_a_scene_file():
    from edmd.scene import Scene

    s = Scene.loads(SCENE.format(settle="fixed", extra=""), source="demo.toml")
    setup = lammps_setup(s)
    assert setup.restitution == 0.8 and setup.amplitudes == (2.0, 6.0)
    assert setup.params.settle == "interval"
    assert setup.impact_speed_max == pytest.approx(6 + math.sqrt(38))
    # EDMD's settled measurement carries over (LAMMPS: at rest) when the table does not say otherwise
    s2 = Scene.loads(SCENE.format(settle="sleep", extra=""), source="demo.toml")
    assert lammps_setup(s2).params.settle == "kinetic_energy"
    with pytest.raises(TimestepGuardError, match="demo.toml"):
        lammps_setup(Scene.loads(SCENE.format(settle="fixed", extra="timestep_fraction = 0.2"),
                                 source="demo.toml"))
    # a typo in [lammps] is refused when the scene loads (a SceneError), whoever loads it
    with pytest.raises(LammpsSceneError, match=r"^demo\.toml: \[lammps\] dt: unknown key"):
        Scene.loads(SCENE.format(settle="fixed", extra="dt = 1e-4"), source="demo.toml")



@pytest.mark.parametrize("amplitude, fraction, every", [(8.0, 0.05, 2), (4.5, 0.05, 3), (1.0, 0.05, 4),
                                                         (8.0, 0.02, 7)])
def test_overlap_checks_default_to_a_quarter_of_the_fastest_contact(amplitude, fraction, every):
    from edmd.scene import Scene
    from tiny_scene import soft_scene
    from validation.lammps_scene import lammps_setup
    text = soft_scene(n_particles=20, amplitudes=[amplitude], interval=8.0, taps=1, seed=1, settle_time=20.0)
    scene = Scene.loads(text, source="t.toml").varied({"lammps": {"timestep_fraction": fraction}}, source="t")
    setup = lammps_setup(scene)
    p = setup.params
    assert p.overlap_check_every == every
    # the samples lie at most a quarter of the fastest contact apart, and no closer than needed
    t_fast = p.contact_time_at(setup.impact_speed_max)
    assert every * p.timestep <= t_fast / 4 * (1 + 1e-9)
    assert (every + 1) * p.timestep > t_fast / 4
    assert every >= 2             # the timestep guard (dt <= t_fast / 10) leaves at least 2
    given = lammps_setup(scene.varied({"lammps": {"overlap_check_every": 5}}, source="t")).params
    assert given.overlap_check_every == 5
    assert validate_lammps_table({"contact_time": 1e-2}, source="t").overlap_steps == 1   # bare: every step
