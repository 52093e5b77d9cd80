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
    assert doc["timestep_error_max"] < 0.01            # halving dt moves e by less than 1e-2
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
