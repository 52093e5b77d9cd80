"""The report renderer (analysis.render): numbers rounded to their errors, labels, tables, templates."""

import math
import re

import numpy as np
import pytest

from analysis.labels import LABELS
from analysis.render import (Table, columns_table, error_key, format_quantity, format_value, humanize, kv_table,
                             label, render, scene_view)


@pytest.mark.parametrize("x, err, text", [
    # the example: the error to one figure (leading 5), the value to its decimal place
    (122.314, 0.0532114, "122.31 ± 0.05"),
    # leading digit 1 or 2: two figures
    (122.314, 0.025, "122.314 ± 0.025"),
    (1812.3, 0.14, "1812.30 ± 0.14"),
    (1, 0.0296, "1.00 ± 0.03"),            # 2.96 rounds to 3: one figure
    (122.314, 0.0996, "122.31 ± 0.10"),    # 9.96 rounds up to 10: two figures, "0.10"
    (5.55, 0.95, "5.6 ± 1.0"),
    (-3.14159, 0.00314, "-3.142 ± 0.003"),
    (0.288917, 1.27362e-05, "0.288917 ± 0.000013"),
    (0.3, 12, "0 ± 12"),                   # the error larger than the value
    (1234, 560, "1200 ± 600"),             # rounding left of the decimal point
    (-0.0001, 0.5, "0.0 ± 0.5"),           # no "-0.0"
    (0.0, 0.004, "0.000 ± 0.004"),
    (7, -0.25, "7.00 ± 0.25"),             # the sign of an error is dropped
    # very large and very small magnitudes share one power of ten
    (123456, 2300, "(1.235 ± 0.023) × 10⁵"),
    (1.23456e6, 1234, "(1.2346 ± 0.0012) × 10⁶"),
    (1.5e-7, 3e-9, "(1.50 ± 0.03) × 10⁻⁷"),
    (-4.2e-5, 1.1e-6, "(-4.20 ± 0.11) × 10⁻⁵"),
    (9.9996e5, 30, "(9.9996 ± 0.0003) × 10⁵"),
    (1e20, 1e18, "(1.000 ± 0.010) × 10²⁰"),
    # no usable error
    (5, 0, "5 ± 0"),
    (2.5, 0.0, "2.5 ± 0"),
    (5, math.nan, "5 ± n/a"),
    (5, math.inf, "5 ± inf"),
    (math.nan, 1.0, "NaN"),
    (math.inf, 1.0, "inf"),
    (-math.inf, None, "-inf"),
])
def test_format_value_with_errors(x, err, text):
    assert format_value(x, err) == text


@pytest.mark.parametrize("x, text", [
    (None, "n/a"), (True, "yes"), (False, "no"), (np.bool_(True), "yes"),
    (20261212, "20261212"),         # integers exactly, however large
    (np.int64(-3), "-3"),
    (6.0, "6"), (7.5, "7.5"), (0.09427, "0.09427"), (0.0942712, "0.09427"),
    (122.314, "122.3"), (12345.67, "12346"), (0.0, "0"),
    (2e6, "2 × 10⁶"), (1.23456e-9, "1.235 × 10⁻⁹"), (-0.000012345, "-1.235 × 10⁻⁵"),
    (9.99996e5, "1 × 10⁶"),          # the mantissa carries to 10
    (math.nan, "NaN"), (np.float32(0.5), "0.5"),
    ("text", "text"),
])
def test_format_value_without_errors(x, text):
    assert format_value(x) == text


def test_format_value_rounding_is_consistent():
    """Whatever the numbers: the error keeps 1-2 significant figures and the value has the
    same number of decimals."""
    rng = np.random.default_rng(5)
    for _ in range(2000):
        x = rng.normal() * 10 ** rng.uniform(-3, 4.9)
        err = 10 ** rng.uniform(-3.9, 3)
        if max(abs(x), err) < 1e-4 or max(abs(x), err) >= 1e5:
            continue
        v, e = format_value(x, err).split(" ± ")
        sig = e.replace(".", "").lstrip("0") if "." in e else e.rstrip("0")
        assert 1 <= len(sig) <= 2, (x, err, e)
        dec = len(e.split(".")[1]) if "." in e else 0
        assert (len(v.split(".")[1]) if "." in v else 0) == dec, (x, err)
        half = 0.5 * 10 ** math.floor(math.log10(float(e))) * (1 + 1e-9)  # half the coarsest quantum
        assert abs(float(v) - x) <= half and abs(float(e) - err) <= half, (x, err, v, e)


def test_format_quantity_kinds():
    assert format_quantity("relative_difference_phi", -0.006391) == "-0.639 %"
    assert format_quantity("relative_difference_phi", 0.01234, 0.0021) == "1.23 ± 0.21 %"
    assert format_quantity("chi2_p_value", 0.312345) == "0.31"
    assert format_quantity("phi_difference_sigma", 2.8123) == "2.8"
    assert format_quantity("mean_volume", 122.314, 0.0532114) == "122.31 ± 0.05"


def test_labels_and_humanised_keys():
    assert label("fraction_of_later_taps_meeting_criterion") == LABELS["fraction_of_later_taps_meeting_criterion"]
    assert "_" not in label("fraction_of_later_taps_meeting_criterion")
    # qualified entries win; the scene's keys are qualified by their table
    assert label("interval", "scene.tapping").startswith("tap interval")
    assert label("bins", "edwards.tails.low_volume") == "bins"
    assert label("bins") == LABELS["bins"]
    # an unknown key (a field a result gains later) is humanised, never raw snake_case
    assert humanize("ergodicity_gap_power") == "ergodicity gap power"
    assert humanize("n_uncorrelated_samples") == "number of uncorrelated samples"
    assert humanize("ks_eps_star") == "KS ε*"
    assert label("some_new_p_value") == "some new p-value"


def test_error_keys_pair_with_their_values():
    d = {"mean_volume": 1.0, "mean_volume_se": 0.1, "slope": 2.0, "slope_err": 0.2,
         "inverse_compactivity_difference": 2.0, "mean_phi_a": 0.5, "se_phi_a": 0.01, "gap": 1.0}
    assert error_key("mean_volume", d) == "mean_volume_se"
    assert error_key("slope", d) == "slope_err"
    assert error_key("inverse_compactivity_difference", d) == "slope_err"
    assert error_key("mean_phi_a", d) == "se_phi_a"
    assert error_key("gap", d) is None
    t = kv_table({"mean_volume": 122.314, "mean_volume_se": 0.0532114, "power_of_test": 0.81234,
                  "nested": {"inner_value": 3}})
    rows = {r[0].text: r[1].text for r in t.rows}
    assert rows == {"⟨V⟩": "122.31 ± 0.05", "Power of test": "0.8123", "Nested · inner value": "3"}


def test_columns_table_keeps_every_key_and_states_long_texts_once():
    crit = "a criterion that is long enough to leave the table and be stated below it, once " * 2
    ladder = list(np.linspace(0.01, 0.5, 30))
    t = columns_table({"A = 1": {"verdict": "ergodic", "gap": 0.1, "criterion": crit, "new_field": 1,
                                 "power_ladder": ladder},
                       "A = 2": {"verdict": "nonergodic", "gap": 0.2, "criterion": crit}})
    assert t.columns == ["quantity", "A = 1", "A = 2"]
    assert [r[0].text for r in t.rows] == ["Verdict", "Gap", "New field"]
    assert t.rows[0][1].cls == "ok" and t.rows[0][2].cls == "bad"
    assert t.rows[2][2].text == "—"   # a key one record lacks
    assert t.notes[0] == ("Criterion", crit)                     # stated once for both
    assert t.notes[1][0] == "Power ladder (A = 1)" and t.notes[1][1].startswith("0.01, 0.02")


def test_scene_view_shows_the_scene_and_marks_differences():
    a = """[system]\nn_particles = 120\n[restitution]\nlaw = "power"\ne0 = 0.5\nu0 = 1.0\np = 2.0
[settling]\nrule = "converged"\nwindow = 20.0\n[tapping]\namplitudes = [1.0, 2.0]\ninterval = 150.0\ntaps = 16
[ensemble]\nreplicas = 24\nseed = 2012\n"""
    one = scene_view({"scene": a})
    glance = {r[0].text: r[1].text for r in one["glance"].rows}
    assert glance["Spheres N"] == "120" and glance["Restitution law"] == "power (e0 = 0.5, u0 = 1, p = 2)"
    assert glance["Settling rule"].startswith("converged") and glance["Tap interval cap"] == "150"
    assert glance["Replicas × taps"] == "24 × 16" and glance["Seed"] == "2012"
    assert glance["Amplitudes A"] == "1, 2"
    two = scene_view({"edmd": a, "lammps": a.replace("replicas = 24", "replicas = 4")})
    assert two["glance"].columns == ["parameter", "edmd", "lammps"]
    differs = [r[0].text for r in two["glance"].rows if r[1].cls == "differs"]
    assert differs == ["Replicas × taps"]
    assert scene_view({"x": "not = [toml"})["glance"] is None  # raw text only


def test_render_escapes_html_and_not_markdown(tmp_path):
    t = Table(["quantity", "value"], [["a < b", "x | y"]])
    (tmp_path / "t.html.j2").write_text("{% import '_macros.html.j2' as m %}{{ m.table(t) }}")
    (tmp_path / "t.md.j2").write_text("{% import '_macros.md.j2' as m %}{{ m.table(t) }}")
    html = render("t.html.j2", template_dirs=(tmp_path,), t=t)
    md = render("t.md.j2", template_dirs=(tmp_path,), t=t)
    assert "a &lt; b" in html and "a < b" not in html
    assert re.search(r"\| a < b \| x \\\| y \|", md)


def test_templates_ship_in_the_wheel():
    """scikit-build-core's wheel.packages copies every file of a package folder: the templates
    live inside the shipped packages, and nothing excludes them (an installed wheel was
    checked to render both reports from its own copies)."""
    from pathlib import Path

    try:
        import tomllib
    except ImportError:  # Python 3.10
        import tomli as tomllib
    from analysis.render import TEMPLATES
    from validation.compare import TEMPLATES as VALIDATION_TEMPLATES

    root = Path(__file__).resolve().parents[1]
    cfg = tomllib.loads((root / "pyproject.toml").read_text())
    skb = cfg["tool"]["scikit-build"]
    assert {"analysis", "validation"} <= set(skb["wheel.packages"] if "wheel.packages" in skb
                                            else skb["wheel"]["packages"])
    assert any(d.replace(" ", "").lower().startswith("jinja2>=3.1") for d in cfg["project"]["dependencies"])
    excluded = list(skb.get("wheel", {}).get("exclude", [])) + list(skb.get("wheel.exclude", []))
    assert not any("templates" in e or "j2" in e or "css" in e for e in excluded)
    for folder, names in ((TEMPLATES, ("_base.html.j2", "_macros.html.j2", "_macros.md.j2", "_style.css",
                                       "report.html.j2", "report.md.j2")),
                          (VALIDATION_TEMPLATES, ("comparison.html.j2", "comparison.md.j2"))):
        assert folder.parent.name in ("analysis", "validation") and folder.parent.joinpath("__init__.py").is_file()
        for n in names:
            assert (folder / n).is_file(), n
