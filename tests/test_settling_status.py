"""studies/settling/status.py: the shipped scenes' standing against the settled-state
acceptance, generated from the studies' summaries. Its rule on synthetic comparisons, and the
committed status.md is what the studies say now (a study that grew without it fails here)."""
import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("settling_status", ROOT / "studies" / "settling" / "status.py")
status_mod = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(status_mod)


def _cmp(verdict="passes", mean="within tolerance", ks_critical=0.29, beds_to_tell=None):
    c = {"verdict": verdict, "mean_verdict": mean, "ks_critical": ks_critical, "beds_to_tell": beds_to_tell}
    return {"volumes": dict(c), "bulk_volumes": dict(c)}


@pytest.mark.parametrize("c5, beds, asked, mean_beds, expected", [
    (_cmp(), 64, 64, 64, "holds"),
    (_cmp(), 12, 64, 8, "means hold at 12 beds; KS at 64 beds owed"),
    (_cmp(verdict="cannot tell", ks_critical=1.15), 4, 4, 4, "can reject nothing"),
    (_cmp(verdict="cannot tell", mean="cannot tell", ks_critical=1.03), 5, 64, 8, "cannot tell at 5 beds (needs 8)"),
    (_cmp(verdict="cannot tell", mean="cannot tell", beds_to_tell=40), 8, 64, 8, "~40 would tell"),
])
def test_status_of_one_amplitude(c5, beds, asked, mean_beds, expected):
    assert expected in status_mod.status(c5, beds, asked, mean_beds)


def test_one_failing_measure_fails_the_amplitude_whatever_the_size():
    c5 = _cmp()
    c5["volumes"]["verdict"] = "fails"
    assert status_mod.status(c5, 64, 64, 64) == "fails" and status_mod.status(c5, 3, 64, 8) == "fails"


def test_the_committed_status_is_the_studies_status_now():
    committed = (ROOT / "studies" / "settling" / "status.md").read_text()
    assert committed == status_mod.render(), "a study changed: python studies/settling/status.py"
