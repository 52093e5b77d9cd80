"""The [liggghts] table (validation/liggghts_scene.py): declared and registered as [lammps] is,
its errors in the scene's one message style, the fallback on [lammps], the timeout. No
LIGGGHTS binary is needed: nothing here runs one."""

import pytest

from edmd import schema
from edmd.scene import Scene
from validation.lammps_scene import LammpsSceneError, TimestepGuardError
from validation.liggghts_adapter import LIGGGHTS, unit_timeout
from validation.liggghts_scene import POISSON_RATIO, TIMEOUT, LiggghtsSceneError, liggghts_setup

BASE = """\
[system]
n_particles = 40
phi_initial = 0.2
[restitution]
law = "constant"
e = 0.8
[tapping]
amplitudes = [2.0, 6.0]
interval = 20.0
taps = 3
[settling]
rule = "fixed"
[ensemble]
replicas = 2
seed = 5
"""
LAMMPS = '[lammps]\ncontact_time = 1e-2\ntimestep_fraction = 0.02\n'


def scene(liggghts: str | None = "contact_time = 1e-2", lammps: str | None = None, source="x.toml") -> Scene:
    text = BASE + ("" if lammps is None else lammps) + ("" if liggghts is None else f"[liggghts]\n{liggghts}\n")
    return Scene.loads(text, source=source)


def test_the_table_is_registered_for_its_engine_and_shares_lammps_contact_keys():
    t, lammps = schema.table("liggghts"), schema.table("lammps")
    assert t.engine == "liggghts" and t.canonical == "given" and not t.required
    for name in ("contact_time", "stiffness", "timestep_fraction", "max_overlap_fraction", "settle",
                 "settle_kinetic_energy", "settle_check_interval", "reference_speed", "neighbor_skin"):
        k = t.key(name)
        assert (k.kind, k.default, k.gt, k.ge, k.lt, k.le) == (lambda j: (j.kind, j.default, j.gt, j.ge, j.lt, j.le))(
            lammps.key(name)), name
    assert t.key("poisson_ratio").default == POISSON_RATIO and t.key("timeout").default == TIMEOUT
    assert t.key("contact_model").choices == ("hertz",)


# one message style for every table of a scene: "<file>: [table] key = value: why"
@pytest.mark.parametrize("body, match", [
    ("contact_time = 1e-2\ndt = 1e-4", r"^x\.toml: \[liggghts\] dt: unknown key \(value 0\.0001\); known keys: "),
    ("contact_time = 1e-2\nintegrator = \"nve\"", r"^x\.toml: \[liggghts\] integrator: unknown key"),
    ("timeout = 60.0", r"^x\.toml: \[liggghts\] must give exactly one of contact_time and stiffness \(neither"),
    ("contact_time = 1e-2\nstiffness = 1e6", r"exactly one of contact_time and stiffness \(both"),
    ("contact_time = 1e-2\ncontact_model = \"hooke\"",
     r"^x\.toml: \[liggghts\] contact_model = \"hooke\": must be one of \"hertz\""),
    ("contact_time = 1e-2\ntimeout = 0", r"^x\.toml: \[liggghts\] timeout = 0: must be > 0"),
    ("contact_time = 1e-2\ntimeout = \"1h\"", r"^x\.toml: \[liggghts\] timeout = \"1h\": must be a number"),
    ("contact_time = 1e-2\npoisson_ratio = 0.5", r"^x\.toml: \[liggghts\] poisson_ratio = 0\.5: must be < 0\.5"),
    ("contact_time = 1e-2\npoisson_ratio = -0.1", r"\[liggghts\] poisson_ratio = -0\.1: must be >= 0"),
    ("contact_time = 1e-2\ntimestep_fraction = 2", r"^x\.toml: \[liggghts\] timestep_fraction = 2: must be <= 1"),
    ("contact_time = 1e-2\nsettle_kinetic_energy = 1e-6",
     r"\[liggghts\] settle_kinetic_energy: applies to settle = \"kinetic_energy\" only"),
])
def test_a_bad_table_is_refused_when_the_scene_loads_naming_file_table_and_key(body, match):
    with pytest.raises(LiggghtsSceneError, match=match):
        scene(body)


def test_setup_reads_the_liggghts_table():
    s = liggghts_setup(scene("contact_time = 1e-2\ntimestep_fraction = 0.02\npoisson_ratio = 0.25\n"
                             "timeout = 90.0\nrestitution = 0.8"))
    assert s.table == "liggghts" and s.poisson_ratio == 0.25 and s.timeout == 90.0
    assert s.params.table == "liggghts" and s.params.timestep == pytest.approx(2e-4)
    assert s.soft.restitution == 0.8 and s.soft.amplitudes == (2.0, 6.0)
    d = s.to_dict()
    assert d["poisson_ratio"] == 0.25 and d["timeout"] == 90.0 and d["table"] == "liggghts"


def test_guards_and_restitution_errors_name_the_liggghts_table():
    with pytest.raises(TimestepGuardError, match=r"^x\.toml: \[liggghts\] timestep_fraction = 0\.2: gives dt"):
        liggghts_setup(scene("contact_time = 1e-2\ntimestep_fraction = 0.2"))
    power = scene("contact_time = 1e-2").varied(
        replace={"restitution": {"law": "power", "e0": 0.5, "u0": 1.0, "p": 2.0}}, source="x.toml")
    with pytest.raises(LammpsSceneError, match=r"has no LIGGGHTS counterpart .*as \[liggghts\] restitution"):
        liggghts_setup(power)


def test_a_scene_without_liggghts_falls_back_on_lammps():
    s = liggghts_setup(scene(None, LAMMPS))
    assert s.table == "lammps" and s.params.table == "lammps"
    assert s.poisson_ratio == POISSON_RATIO and s.timeout == TIMEOUT
    assert s.params.timestep == pytest.approx(2e-4)
    # with both tables, [liggghts] alone is read
    both = liggghts_setup(scene("contact_time = 2e-2\ntimestep_fraction = 0.02", LAMMPS))
    assert both.table == "liggghts" and both.params.contact_time == pytest.approx(2e-2)
    with pytest.raises(LiggghtsSceneError, match=r"^x\.toml: \[lammps\] contact_model = \"hooke\": the LIGGGHTS leg"):
        liggghts_setup(scene(None, LAMMPS + 'contact_model = "hooke"\n'))
    with pytest.raises(LiggghtsSceneError, match=r"^x\.toml: no \[liggghts\] table \(nor a \[lammps\] one"):
        liggghts_setup(scene(None))


def test_the_timeout_is_the_scenes_and_the_environment_overrides_it(monkeypatch):
    monkeypatch.delenv("TAPSUITE_LIGGGHTS_TIMEOUT", raising=False)
    s = liggghts_setup(scene("contact_time = 1e-2\ntimestep_fraction = 0.02\ntimeout = 90.0"))
    assert unit_timeout(s) == 90.0 and unit_timeout() == TIMEOUT
    monkeypatch.setenv("TAPSUITE_LIGGGHTS_TIMEOUT", "12.5")
    assert unit_timeout(s) == 12.5
    monkeypatch.setenv("TAPSUITE_LIGGGHTS_TIMEOUT", "-1")
    with pytest.raises(ValueError, match=r"\$TAPSUITE_LIGGGHTS_TIMEOUT must be a number of seconds > 0"):
        unit_timeout(s)


def test_the_store_metadata_names_the_table_read(monkeypatch):
    monkeypatch.delenv("TAPSUITE_LIGGGHTS_TIMEOUT", raising=False)
    own = LIGGGHTS.metadata(scene("contact_time = 1e-2\ntimestep_fraction = 0.02\ntimeout = 90.0"))["liggghts"]
    assert own["scene_table"] == "[liggghts]" and own["timeout_seconds"] == 90.0
    assert own["poisson_ratio"] == POISSON_RATIO and own["youngs_modulus"] > 0
    fallback = LIGGGHTS.metadata(scene(None, LAMMPS))["liggghts"]
    assert fallback["scene_table"] == "[lammps]" and fallback["timeout_seconds"] == TIMEOUT


def test_the_table_is_kept_as_written_after_lammps_in_canonical_text():
    s = scene("timeout = 90.0\ncontact_time = 1e-2", LAMMPS)
    text = s.to_toml()
    assert text.index("[lammps]") < text.index("[liggghts]")
    assert "[liggghts]\ntimeout = 90.0\ncontact_time = 0.01\n" in text
    assert Scene.loads(text) == s and Scene.loads(text).to_toml() == text
