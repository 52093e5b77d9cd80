"""The report: report.html / report.md / summary.json from a results file (acceptance 7)."""

import base64
import json
import re
import shutil
from html import escape

import numpy as np
import pytest

from analysis.io import VolumeData
from analysis.render import label
from analysis.report import FIGURES, analyze, write_report
from analysis.store import ResultsStore
from report_browser import layout, screenshot
from tiny_scene import ar1

AMPS = [6.0, 7.5, 8.0]
N = 1000


_ar = ar1


SCENE = """\
name = "synthetic"
description = "three amplitudes; 7.5 drifts without relaxing"

[system]
n_particles = 1000
phi_initial = 0.2
gravity = 1.0

[restitution]
law = "power"
e0 = 0.5
u0 = 1.0
p = 2.0

[settling]
rule = "converged"
check_every = 5.0
window = 20.0
tolerance = 1e-3
kinetic_energy = 5e-3

[tapping]
amplitudes = [6.0, 7.5, 8.0]
interval = 150.0
taps = 70

[ensemble]
replicas = 600
seed = 2012

[trajectory]
taps = 1500
amplitudes = [6.0, 8.0]
"""


def _make_store(path, R=600, T=70, L=1500):
    rng = np.random.default_rng(42)
    s = ResultsStore.create(path, scene_text=SCENE, engine="synthetic",
                            engine_version="0", amplitudes=AMPS, replicas=R, taps=T,
                            seeds=np.arange(R, dtype=np.uint64), n_particles=N, box_lengths=(10.0, 10.0),
                            trajectories={6.0: L, 8.0: L})
    # (A, relaxation amplitude, time constant, drift per tap): 7.5 drifts without relaxing
    for a, amp, tau, drift in ((6.0, 40.0, 6.0, 0.0), (7.5, 0.0, 1.0, 0.1), (8.0, 40.0, 3.0, 0.0)):
        i = np.arange(T + 1)
        mu = 1800 + 2 * a + amp * np.exp(-i / tau) + drift * (i - T / 2)
        v = mu + 6.0 * _ar(rng, (R, T + 1), 0.7)
        for r in range(R - 2):  # two incomplete replicas per amplitude
            s.write_replica(a, r, volumes=v[r], bulk_volumes=v[r] - 20, kinetic_energy=np.full(T + 1, 1e-9),
                            events=np.full(T + 1, 1000))
        if a in (6.0, 8.0):
            x = 1800 + 2 * a + 6.0 * _ar(rng, (L + 1,), 0.8) + (4.0 if a == 6.0 else 0.0)
            s.write_trajectory_chunk(a, 0, volumes=x, bulk_volumes=x - 20, kinetic_energy=np.zeros(L + 1),
                                     events=np.zeros(L + 1, int),
                                     checkpoint=dict(positions=np.zeros((N, 3)), velocities=np.zeros((N, 3)),
                                                     last_collision=np.zeros(N), time=np.array(1.0)))
    s.close()


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    d = tmp_path_factory.mktemp("report")
    _make_store(d / "run.h5")
    summary = write_report(d / "run.h5", d / "out")
    return d / "out", summary


def _shown_keys(d, context, path=""):
    """(path, label) of every entry of a result dict the report must show (errors ride with
    their values; nested dicts by their entries)."""
    from analysis.render import _is_error_key
    for k, v in d.items():
        if _is_error_key(k, d):
            continue
        if isinstance(v, dict) and v:
            yield from _shown_keys(v, f"{context}.{k}", f"{path}.{k}")
        else:
            yield f"{path}.{k}", label(k, context)


def test_report_files_figures_and_labels(report):
    out, summary = report
    for name in ("report.html", "report.md", "summary.json"):
        assert (out / name).stat().st_size > 0
    assert json.loads((out / "summary.json").read_text()) == summary
    html = (out / "report.html").read_text(encoding="utf-8")
    md = (out / "report.md").read_text(encoding="utf-8")
    # every figure, PNG and SVG, embedded in the HTML (self-contained: the bytes themselves)
    assert set(summary["figures"]) == set(FIGURES)
    for name in FIGURES:
        assert (out / f"{name}.svg").read_text().lstrip().startswith("<?xml")
        png = (out / f"{name}.png").read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n"
        assert base64.b64encode(png).decode() in html
        assert f"({name}.png)" in md
    # no link out of the page: every image a data: URI, every link an anchor of the page
    srcs = re.findall(r"<img[^>]*\ssrc=\"([^\"]*)\"", html)
    assert len(srcs) == len(FIGURES) and all(s.startswith("data:image/png;base64,") for s in srcs)
    hrefs = re.findall(r"href=\"([^\"]*)\"", html)
    ids = set(re.findall(r"\sid=\"([^\"]*)\"", html))
    assert hrefs and all(h.startswith("#") and h[1:] in ids for h in hrefs)
    assert "<link" not in html and "@import" not in html and "url(" not in html
    # every quantity of every verdict is shown under its label, and no raw snake_case key heads a row
    lhtml, lmd = html.lower(), md.lower()  # row headings are in sentence case
    for section, context in (("convergence", "convergence"), ("ergodicity", "ergodicity")):
        for amp, res in summary[section].items():
            for where, lab in _shown_keys(res, context, f"{section}[{amp}]"):
                assert escape(lab.lower(), quote=False) in lhtml and lab.lower() in lmd, (where, lab)
    for e in summary["edwards"]:
        for where, lab in _shown_keys(e, "edwards", "edwards"):
            assert escape(lab.lower(), quote=False) in lhtml, (where, lab)
            assert lab.lower().replace("|", "\\|") in lmd, (where, lab)
    for row_head in re.findall(r"<th scope=\"row\"[^>]*>([^<]*)</th>", html):
        assert not re.fullmatch(r"[a-z0-9]+(_[a-z0-9]+)+", row_head), row_head


def test_report_has_contents_scene_and_rounded_numbers(report):
    out, summary = report
    html = (out / "report.html").read_text(encoding="utf-8")
    md = (out / "report.md").read_text(encoding="utf-8")
    # a contents list of the sections, in order, linking their headings
    nav = html[html.index("<nav class=\"contents\""):html.index("</nav>")]
    for sid in ("overview", "scene", "convergence", "ergodicity", "edwards", "fig1_histograms",
                "convergence-results"):
        assert f"href=\"#{sid}\"" in nav, sid
    for sid, text in re.findall(r'<li><a href="#([^"]+)">(\d+\. [^<]+)</a>', nav):  # numbered as headed
        assert re.search(f'<h2 id="{sid}">{re.escape(text)}</h2>', html), (sid, text)
    assert "**Contents**" in md and "[4. Ergodicity](#ergodicity)" in md and "<a id=\"ergodicity\"></a>" in md
    # the scene: the law and its parameters, the interval cap, the settling rule, N, replicas x taps, seed
    for text in ("power (e0 = 0.5, u0 = 1, p = 2)", "Tap interval cap", "converged (checked every 5",
                 "600 × 70", "2012", "6, 7.5, 8", "1500 taps at A = 6, 8"):
        assert text in html and text in md, text
    # the numbers of the Markdown overview are rounded to their errors
    rows = re.findall(r"^\| (\d+(?:\.\d+)?) \| [^|]+ \| ([-\d.]+) ± ([\d.]+) \| ([-\d.]+) ± ([\d.]+) \|", md, re.M)
    assert len(rows) == 3
    for a, v, dv, phi, dphi in rows:
        c = summary["convergence"][repr(float(a))]
        for text, err, x, xerr in ((v, dv, c["mean_volume"], c["mean_volume_se"]),
                                   (phi, dphi, c["mean_phi"], c["mean_phi_se"])):
            sig = err.replace(".", "").lstrip("0")
            assert 1 <= len(sig) <= 2, err                              # the error: 1-2 figures
            dec = len(err.split(".")[1]) if "." in err else 0
            assert (len(text.split(".")[1]) if "." in text else 0) == dec  # the value: the same place
            assert float(text) == pytest.approx(x, abs=0.51 * 10 ** -dec)
            assert float(err) == pytest.approx(xerr, abs=0.51 * 10 ** -dec)
    # the 6-figure noise of the old report is gone: no error printed beyond two figures
    for err in re.findall(r"± ([\d.]+)", md + html):
        assert len(err.replace(".", "").lstrip("0")) <= 2, err


def test_report_contents_are_right(report):
    _, s = report
    c = s["convergence"]
    assert c["6.0"]["converged"] and c["8.0"]["converged"]
    assert not c["7.5"]["converged"] and c["7.5"]["I"] is None  # drifting: never converges
    assert c["8.0"]["I"] < c["6.0"]["I"]  # tau 3 relaxes before tau 6
    assert all(c[k]["n_dropped_replicas"] == 2 and c[k]["n_replicas"] == 598 for k in c)
    assert c["6.0"]["mean_phi"] == pytest.approx(N * np.pi / 6 / c["6.0"]["mean_volume"], rel=1e-3)
    e = s["ergodicity"]
    assert e["6.0"]["verdict"] == "nonergodic" and e["6.0"]["ergodicity_gap"] > 0  # offset by 2/3 sigma
    assert e["8.0"]["outcome"] == "consistent with ergodic"
    assert e["8.0"]["verdict"].startswith("consistent with ergodic (could detect gaps >= ")
    assert 0 < e["8.0"]["detectable_distance"] <= e["8.0"]["max_detectable_distance"]
    assert e["6.0"]["burn_in"] == c["6.0"]["I"] + 1
    assert {tuple(x["amplitudes"]) for x in s["edwards"]} | {tuple(x["amplitudes"]) for x in s["edwards_skipped"]} \
        == {(6.0, 7.5), (7.5, 8.0)}
    assert any("never converges" in n for n in s["notes"])


def test_report_from_npz_without_n_particles_has_no_phi(tmp_path):
    rng = np.random.default_rng(0)
    d = VolumeData(source="exp.npz", measure="volume", amplitudes=[1.0, 2.0],
                   ensembles={1.0: 50 + _ar(rng, (300, 40), 0.5), 2.0: 50.5 + _ar(rng, (300, 40), 0.5)})
    d.to_npz(tmp_path / "exp.npz")
    s = write_report(tmp_path / "exp.npz", tmp_path / "out", K=10)
    assert s["convergence"]["1.0"]["mean_phi"] is None and s["ergodicity"] == {}
    assert "n/a (N unknown)" in (tmp_path / "out" / "report.html").read_text(encoding="utf-8")
    assert "fig4_ergodicity" not in s["figures"]


def test_report_renders_in_headless_chromium(report, tmp_path):
    out, _ = report
    img = screenshot(out / "report.html", tmp_path / "report.png", tmp_path, size=(1280, 2000))
    assert img.shape[:2] == (2000, 1280)
    # rendered, not blank: a white page has no spread; text and figures give plenty
    assert img[..., :3].std() > 0.05
    # the page fits a 1280-px window: no table wider than its box, every figure decoded
    lay = layout(out / "report.html", tmp_path, width=1280)
    assert lay["page"] <= lay["window"] and lay["tables"] == [], lay
    assert len(lay["images"]) == len(FIGURES) and all(lay["images"])
    shutil.copy(tmp_path / "report.png", out / "screenshot.png")  # kept beside the report for a human look


def test_amplitudes_without_completed_replicas_are_skipped_with_a_note(tmp_path):
    rng = np.random.default_rng(1)
    d = VolumeData(source="partial", measure="volume", amplitudes=[1.0, 2.0],
                   ensembles={1.0: 50 + _ar(rng, (300, 30), 0.5), 2.0: np.full((4, 30), np.nan)},
                   trajectories={1.0: 50 + _ar(rng, (3000,), 0.5)}, trajectory_burn_in=13)
    s = write_report(d, tmp_path / "out", K=5)
    assert list(s["convergence"]) == ["1.0"] and any("no completed replica" in n for n in s["notes"])
    assert s["ergodicity"]["1.0"]["burn_in"] == 13  # the scene's burn-in wins over I(A) + 1
    from analysis.io import DataError
    with pytest.raises(DataError, match="no amplitude has a completed replica"):
        write_report(VolumeData(source="empty", measure="volume", amplitudes=[1.0],
                                ensembles={1.0: np.full((2, 3), np.nan)}), tmp_path / "o2")


def test_write_figures_alone(tmp_path):
    from analysis.report import write_figures
    rng = np.random.default_rng(3)
    d = VolumeData(source="f", measure="volume", amplitudes=[1.0, 2.0],
                   ensembles={1.0: 50 + _ar(rng, (400, 30), 0.5), 2.0: 50.3 + _ar(rng, (400, 30), 0.5)})
    paths = write_figures(d, tmp_path, K=5)
    assert set(paths) == {"fig1_histograms", "fig2_ks_distances", "fig3_invariant", "fig5_edwards"}
    assert all(p["png"].exists() and p["svg"].exists() for p in paths.values())


def test_warnings_lead_the_report_and_skip_reasons_are_stated_once(tmp_path):
    rng = np.random.default_rng(7)
    d = VolumeData(source="far.npz", measure="volume", amplitudes=[1.0, 2.0],
                   ensembles={1.0: 50 + _ar(rng, (300, 30), 0.5), 2.0: 80 + _ar(rng, (300, 30), 0.5)},
                   n_particles=100, settling={1.0: {"measured": 9000, "unsettled": 12},
                                              2.0: {"measured": 9000, "unsettled": 0}})
    s = write_report(d, tmp_path / "out", K=5)
    assert len(s["warnings"]) == 1 and "12 of 9000" in s["warnings"][0]
    assert len(s["edwards_skipped"]) == 1 and s["edwards"] == []   # disjoint histograms: no overlap
    reason = s["edwards_skipped"][0]["reason"]
    html = (tmp_path / "out" / "report.html").read_text(encoding="utf-8")
    md = (tmp_path / "out" / "report.md").read_text(encoding="utf-8")
    for text, contents in ((html, '<nav class="contents"'), (md, "**Contents**")):
        # the warning before everything else, the contents list after it
        assert text.index("12 of 9000") < text.index(contents) < text.index("Verdicts at a glance", text.index(contents))
    assert 'class="alert warnings" role="alert"' in html and "> **Warnings**" in md
    # the skip reason once, in the Edwards section; the overview only says "skipped"
    assert html.count(escape(reason, quote=False)) == 1 and md.count(reason) == 1
    assert html.index(escape(reason, quote=False)) > html.index('id="edwards"')
    assert not any(reason in n for n in s["notes"])
    # the settling counts in a table of their own, the unsettled one marked
    assert "Settling of the stored measurements" in html and '<td class="num bad">12</td>' in html


def test_replicas_that_keep_their_own_averages_are_reported_as_disagreeing(tmp_path):
    # A = 1: every replica fluctuates about the same mean; A = 2: each about its own (an
    # offset of 1 sd per replica). 200 replicas x 400 taps, tau_int ~ 3: the test across
    # replicas must tell them apart, in the summary, the overview and the scope notes.
    rng = np.random.default_rng(5)
    same = 50 + _ar(rng, (200, 400), 0.5)
    own = 50 + _ar(rng, (200, 400), 0.5) + rng.normal(size=(200, 1))
    d = VolumeData(source="replicas.npz", measure="volume", amplitudes=[1.0, 2.0], ensembles={1.0: same, 2.0: own})
    d.to_npz(tmp_path / "replicas.npz")
    s = write_report(tmp_path / "replicas.npz", tmp_path / "out", K=10, bootstrap=0)
    rep = s["replica_ergodicity"]
    assert rep["1.0"]["verdict"].startswith("consistent with ergodic"), rep["1.0"]
    assert rep["2.0"]["verdict"].startswith("replica averages disagree"), rep["2.0"]
    assert rep["2.0"]["between_fraction"] > 0.5
    md = (tmp_path / "out" / "report.md").read_text(encoding="utf-8")
    assert "| replica averages disagree (F = " in md and "Across the ensemble's replicas" in md
    assert not any(n.startswith("Fig. 4") for n in s["notes"])   # shown: no "too small" note


def test_a_replica_burn_in_fixed_in_advance_moves_the_test_past_a_transient(tmp_path):
    """Replicas that relax for 150 taps (a drift the coarse convergence test at 40 replicas
    does not resolve) and are stationary after: from I(A) + 1 the test sees the drift, from a
    burn-in of 200 fixed in advance it sees the stationary part only; a burn-in earlier than
    I(A) + 1 leaves I(A) + 1 in charge, and the summary records which rule set the start."""
    rng = np.random.default_rng(11)
    taps = np.arange(401)
    relax = 3.0 * np.exp(-taps / 50.0)  # every replica still compacting over the first ~150 taps
    v = 50 + relax + _ar(rng, (40, 401), 0.5)
    d = VolumeData(source="relax.npz", measure="volume", amplitudes=[1.0], ensembles={1.0: v})
    late = analyze(d, K=10, bootstrap=0, replica_burn_in=200)[0]
    r = late["replica_ergodicity"]["1.0"]
    assert r["burn_in"] == 200 and r["burn_in_from"] == "--replica-burn-in" and r["taps"] == 201
    assert late["settings"]["replica_burn_in"] == 200
    default = analyze(d, K=10, bootstrap=0)[0]["replica_ergodicity"]["1.0"]
    assert default["burn_in_from"] == "I(A) + 1" and default["burn_in"] < 200
    early = analyze(d, K=10, bootstrap=0, replica_burn_in=0)[0]["replica_ergodicity"]["1.0"]
    assert early["burn_in"] == default["burn_in"] and "later than --replica-burn-in 0" in early["burn_in_from"]
