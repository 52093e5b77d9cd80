"""tapsuite calibrate lammps: e(u) of the scene's DEM contact measured into a [restitution]
table that the EDMD engine runs. The shipped contact (Hertz, damping coeff_restitution) has
one e at every speed, so the measured table must be flat at the requested e."""
import json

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
