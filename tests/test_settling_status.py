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


def test_the_cost_is_the_mean_over_amplitudes_of_the_records_events(tmp_path, monkeypatch):
    # two amplitudes, one twice as dear and with three times the beds: the scene runs every
    # amplitude alike, so its cost per tap is the mean of the two means (3e6), not the beds' (3.5e6)
    import json

    def rec(a, ev):
        plain = [{"t": 20.0, "events": 1e6}]
        return {"amplitude": a, "bed": 0, "design": "continued", "rule_events": ev, "rule_time": 50.0, "rule_settled": ev < 4e6,
                "plain": plain, "reference": {"5x": {"events": 4e8, "cpu": 200.0}}}
    folder = tmp_path / "paper"
    folder.mkdir()
    recs = [rec(4.5, 2e6), rec(4.5, 2e6)] + [rec(8.0, 4e6)] * 6
    (folder / "records.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    (folder / "study.json").write_text(json.dumps({"design": "continued"}))
    monkeypatch.setattr(status_mod, "HERE", tmp_path)
    text = "\n".join(status_mod.cost_lines())
    assert "**3e6 ± 0e0 events per settled tap**, the mean over 2 amplitudes" in text
    assert "**3.0x** the events" in text
    # 4e8 events in 200 s: 2e6 per s, so 1.5 s per tap and 3e6 x 1.25e8 taps / 2e6 / 3600 core-hours
    assert "| 2e6 | the study's latest 8 records' 5x waits (shared host, loaded) | 1.5 | 5.21e4 |" in text
    # the six dear taps reached the cap: 6 of 8, with its Clopper-Pearson interval
    assert "unsettled: 6 of 8 records, 75.0 % (95 % interval 35-97 %)" in text
