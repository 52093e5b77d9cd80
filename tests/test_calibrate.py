"""tapsuite calibrate lammps: e(u) of the scene's DEM contact measured into a [restitution]
table that the EDMD engine runs. The shipped contact (Hertz, damping coeff_restitution) has
one e at every speed, so the measured table must be flat at the requested e."""
import json

import numpy as np
import pytest

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from edmd.restitution import Restitution
from tapsuite.cli import main

pytestmark = pytest.mark.needs_lammps

SPEEDS = "0.01,0.3,8"


def test_the_measured_table_is_the_requested_constant_e_and_runs_in_edmd(tmp_path):
    out = tmp_path / "cal"
    assert main(["calibrate", "lammps", "scenes/validation.toml", "-o", str(out), "--speeds", SPEEDS, "-q"]) == 0
    doc = json.loads((out / "calibration.json").read_text())
    curve = doc["curve"]
    requested = curve["restitution_requested"]
    # coeff_restitution makes e independent of the impact speed; the measured e is within 2 %
    # of it at every speed (the bound the leg's own calibration test uses), pair and wall alike
    for e in curve["pair"] + curve["wall"]:
        assert e == pytest.approx(requested, rel=0.02)
    # halving dt moves e by < 8e-3 and the step grid's phase by up to 0.015 (pair, u = 8,
    # measured): together within the 2 % that the leg's own calibration bound allows
    assert doc["timestep_error_max"] < 0.02
    # the error covers the step grid's phase too: the same collision half a step later on the grid
    for g in ("pair", "wall"):
        assert len(curve[g + "_phase"]) == len(curve["speeds"])
        assert any(ph != e for e, ph in zip(curve[g], curve[g + "_phase"]))   # the shift moved the grid
    text = (out / "law.toml").read_text()
    table = tomllib.loads(text)["restitution"]
    law = Restitution.from_mapping(table)
    for u, e in zip(table["u"], table["e"]):
        assert law.coefficient(u) == pytest.approx(e, rel=1e-12)   # PCHIP passes through its knots
    assert (out / "calibration.png").stat().st_size > 10_000


def test_bad_speeds_are_named(tmp_path, capsys):
    assert main(["calibrate", "lammps", "scenes/validation.toml", "-o", str(tmp_path / "c"), "--speeds", "1,0.1"]) == 2
    assert "--speeds" in capsys.readouterr().err
    assert not (tmp_path / "c").exists()                # nothing written


def _viscoelastic_scene(tmp_path, extra='damping_coefficient = 3000.0\n', model="hertz"):
    text = open("scenes/validation.toml").read().replace("[lammps]\n", '[lammps]\ndamping = "viscoelastic"\n' + extra, 1)
    text = text.replace('contact_model = "hertz"', f'contact_model = "{model}"')
    path = tmp_path / "visco.toml"
    path.write_text(text)
    return path


def test_a_viscoelastic_contact_has_e_rising_to_one_at_low_speed_and_is_flagged_for_edmd(tmp_path, capsys):
    # Hertz with viscoelastic damping (eta_n = eta_n0 a m_eff): 1 - e grows as u^(1/5), so e
    # falls with the impact speed and approaches 1 only slowly as u -> 0 (Brilliantov et al.)
    out = tmp_path / "cal"
    path = _viscoelastic_scene(tmp_path)
    assert main(["calibrate", "lammps", str(path), "-o", str(out), "--speeds", "0.01,0.3,8", "-q"]) == 0
    doc = json.loads((out / "calibration.json").read_text())
    e = doc["curve"]["pair"]
    assert e[0] > e[1] > e[2] and e[0] - e[2] > 0.2
    slope = (np.log(1 - e[2]) - np.log(1 - e[0])) / (np.log(8) - np.log(0.01))
    assert 0.1 < slope < 0.3                                   # the viscoelastic exponent 1/5
    assert "collapse inelastically" in doc["edmd_note"] and "collapse" in capsys.readouterr().err


@pytest.mark.parametrize("extra, model, words", [
    ("", "hertz", "needs damping_coefficient"),
    ("damping_coefficient = 3000.0\n", "hooke", "Hertz damping"),
])
def test_a_viscoelastic_table_without_its_coefficient_or_on_hooke_is_named(tmp_path, capsys, extra, model, words):
    path = _viscoelastic_scene(tmp_path, extra, model)
    assert main(["scene", str(path)]) == 2
    assert words in capsys.readouterr().err


def test_the_default_wall_coefficient_gives_the_wall_the_pairs_e_at_every_speed(tmp_path):
    # e of a viscoelastic Hertz contact depends on eta_n0 R_eff^(1/5) m_eff^(3/5) only (the
    # equation of motion is self-similar), and a sphere on the wall has twice a pair's R_eff
    # and m_eff: eta_wall = eta 2^(-4/5) must give the same e(u) to the timestep error
    # (|e(dt) - e(dt/2)| up to 3.2e-3 here, dt = t_c / 20; the two curves differ by 1.4e-3).
    # Without it the wall is more dissipative (e lower by 0.07).
    out = tmp_path / "cal"
    assert main(["calibrate", "lammps", str(_viscoelastic_scene(tmp_path)), "-o", str(out),
                 "--speeds", SPEEDS, "-q"]) == 0
    curve = json.loads((out / "calibration.json").read_text())["curve"]
    assert curve["wall_damping_coefficient"] == pytest.approx(3000.0 * 2 ** -0.8, rel=1e-12)
    assert np.max(np.abs(np.subtract(curve["wall"], curve["pair"]))) < 3e-3
    same = tmp_path / "same"
    scene = _viscoelastic_scene(tmp_path, 'damping_coefficient = 3000.0\nwall_damping_coefficient = 3000.0\n')
    assert main(["calibrate", "lammps", str(scene), "-o", str(same), "--speeds", SPEEDS, "-q"]) == 0
    c2 = json.loads((same / "calibration.json").read_text())["curve"]
    assert np.all(np.subtract(c2["pair"], c2["wall"]) > 0.05)


def test_damping_contact_time_keeps_e_of_u_along_a_contact_time_series(tmp_path):
    # eta_n0 k^(-3/5) fixed keeps the viscoelastic e(u), and k ~ t_c^(-5/2): the coefficient
    # given at t_c = 1e-2 and scaled to t_c = 3e-3 must measure the same e(u) to the timestep
    # error (at u = 0.01 and 0.3 they agree to 1e-11; at u = 8 the step grid's phase against
    # the contact moves e by up to 7e-3 at dt = t_c / 20, measured, so dt = t_c / 80 here,
    # where it is below 1e-3); the unscaled coefficient at 3e-3 is a far less dissipative law
    curves = {}
    for name, extra, tc in (("ref", "", "1e-2"), ("scaled", "damping_contact_time = 1e-2\n", "3e-3"),
                            ("unscaled", "", "3e-3")):
        scene = _viscoelastic_scene(tmp_path, "damping_coefficient = 3000.0\n" + extra)
        text = scene.read_text()
        assert "\ncontact_time = 1e-2\n" in text and "\ntimestep_fraction = 0.05\n" in text
        text = text.replace("\ntimestep_fraction = 0.05\n", "\ntimestep_fraction = 0.0125\n", 1)
        scene.write_text(text.replace("\ncontact_time = 1e-2\n", f"\ncontact_time = {tc}\n", 1))
        assert main(["calibrate", "lammps", str(scene), "-o", str(tmp_path / name), "--speeds", SPEEDS, "-q"]) == 0
        curves[name] = json.loads((tmp_path / name / "calibration.json").read_text())["curve"]
    assert curves["scaled"]["damping_coefficient"] == pytest.approx(3000.0 * (1e-2 / 3e-3) ** 1.5, rel=1e-12)
    assert np.max(np.abs(np.subtract(curves["scaled"]["pair"], curves["ref"]["pair"]))) < 2e-3
    assert np.all(np.subtract(curves["unscaled"]["pair"], curves["ref"]["pair"]) > 0.03)


def test_a_wall_coefficient_without_the_viscoelastic_damping_is_named(tmp_path, capsys):
    text = open("scenes/validation.toml").read().replace("[lammps]\n", "[lammps]\nwall_damping_coefficient = 1.0\n", 1)
    (tmp_path / "s.toml").write_text(text)
    assert main(["scene", str(tmp_path / "s.toml")]) == 2
    assert "wall_damping_coefficient" in capsys.readouterr().err


def test_elastic_below_writes_a_table_that_rises_to_one_and_is_not_flagged(tmp_path, capsys):
    # the closest law an event-driven bed runs to rest: e = 1 at and below U, the measured
    # viscoelastic e(u) above; the EDMD engine reads it back with e(U / 10) = 1 exactly
    out = tmp_path / "cal"
    assert main(["calibrate", "lammps", str(_viscoelastic_scene(tmp_path)), "-o", str(out),
                 "--speeds", "0.01,0.03,0.3,8", "--elastic-below", "0.02", "-q"]) == 0
    doc = json.loads((out / "calibration.json").read_text())
    table = tomllib.loads((out / "law.toml").read_text())["restitution"]
    assert table["u"][0] == 0.02 and table["e"][0] == 1.0 and table["u"][1:] == doc["curve"]["speeds"][1:]
    assert table["e"][1:] == doc["curve"]["pair"][1:]
    law = Restitution.from_mapping(table)
    assert law.coefficient(0.002) == 1.0 and law.coefficient(8.0) == pytest.approx(doc["curve"]["pair"][-1])
    assert doc["edmd_note"] == "" and "WARNING" not in capsys.readouterr().err


def test_a_bad_elastic_below_is_named_before_any_collision(tmp_path, capsys):
    assert main(["calibrate", "lammps", str(_viscoelastic_scene(tmp_path)), "-o", str(tmp_path / "c"),
                 "--speeds", "0.01,0.3,8", "--elastic-below", "5"]) == 2
    assert "--elastic-below" in capsys.readouterr().err and not (tmp_path / "c").exists()


def _series_params(tmp_path, contact_time: str):
    from edmd.scene import Scene
    from validation.lammps_scene import lammps_setup
    scene = _viscoelastic_scene(tmp_path, "damping_coefficient = 3000.0\ndamping_contact_time = 1e-2\n")
    text = scene.read_text()
    assert "\ncontact_time = 1e-2\n" in text
    scene.write_text(text.replace("\ncontact_time = 1e-2\n", f"\ncontact_time = {contact_time}\n", 1))
    return lammps_setup(Scene.load(scene)).params


def test_a_touching_chain_in_dem_is_the_same_at_every_contact_time_and_not_the_binary_sequence(tmp_path):
    # Hertz contacts without preload have no length but the overlap: with eta_n0 ~ t_c^(-3/2) and
    # dt / t_c fixed the struck chain's outcome is t_c-independent to rounding (measured 1e-12),
    # so stiffer contacts cannot bring it to EDMD's binary sequence under the calibrated law:
    # a chain of 5 struck at 4.5 keeps 50 % of its energy in LAMMPS against 32 % in EDMD
    # (studies/same-physics/pulse.py); one binary collision (k = 2) is the calibration itself
    from validation.calibration import edmd_chain, lammps_chain
    soft, stiff = _series_params(tmp_path, "1e-2"), _series_params(tmp_path, "1e-3")
    assert stiff.stiffness == pytest.approx(soft.stiffness * 10 ** 2.5, rel=1e-12)
    for k in (2, 5):
        a, b = lammps_chain(soft, k, 4.5), lammps_chain(stiff, k, 4.5)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
        assert np.sum(a * a) < 4.5 ** 2                          # energy is lost, never made
    pair = lammps_chain(soft, 2, 4.5)
    e = (pair[1] - pair[0]) / 4.5
    law = Restitution("table", u=[0.01, 4.0, 5.0], e=[0.9, e, e])  # the DEM pair's e at this speed
    ed2 = edmd_chain(law, 2, 4.5)
    np.testing.assert_allclose(ed2, pair, rtol=0, atol=1e-12 * 4.5 + 1e-9)
    kept_dem = float(np.sum(lammps_chain(soft, 5, 4.5) ** 2)) / 4.5 ** 2
    kept_ed = float(np.sum(edmd_chain(law, 5, 4.5) ** 2)) / 4.5 ** 2
    assert kept_dem - kept_ed > 0.1
