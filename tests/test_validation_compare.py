"""Engine-vs-engine comparison reports (validation.compare)."""

import base64
import json
import math
import re
import shutil
from html import escape
from pathlib import Path

import numpy as np
import pytest

from analysis.store import ResultsStore
from report_browser import layout, screenshot
from tiny_scene import soft_scene
from validation.compare import EngineComparison, SceneMismatch, write_comparison

SCENE = (Path(__file__).parents[1] / "scenes" / "validation.toml").read_text()


def make_store(path, volumes_by_amp, *, engine, seeds=None, n=30, box=(4.0, 4.0), scene_text="# test\n"):
    amps = sorted(volumes_by_amp)
    reps, taps1 = next(iter(volumes_by_amp.values())).shape
    seeds = np.arange(reps, dtype=np.uint64) if seeds is None else seeds
    with ResultsStore.create(path, scene_text=scene_text, engine=engine, engine_version="0",
                             amplitudes=amps, replicas=reps, taps=taps1 - 1, seeds=seeds,
                             n_particles=n, box_lengths=box) as st:
        for a in amps:
            for r in range(reps):
                v = volumes_by_amp[a][r]
                st.write_replica(a, r, volumes=v, bulk_volumes=0.9 * v,
                                 kinetic_energy=np.zeros(taps1), events=np.zeros(taps1, np.int64))
    return path


def test_known_numbers(tmp_path):
    rng = np.random.default_rng(3)
    va = {a: 40.0 + a + rng.normal(0, 0.5, (20, 5)) for a in (1.0, 2.0, 3.0)}
    vb = {a: v + 5.0 for a, v in va.items()}  # B: every volume 5 larger
    a = make_store(tmp_path / "a.h5", va, engine="edmd")
    b = make_store(tmp_path / "b.h5", vb, engine="lammps")
    c = EngineComparison(a, b, tail=2).run().results
    assert c["paired"] and c["taps_compared"] == [3, 4]
    r = next(x for x in c["rows"] if x["amplitude"] == 2.0 and x["measure"] == "volume")
    per_rep = va[2.0][:, 3:].mean(axis=1)
    assert r["mean_volume_a"] == pytest.approx(per_rep.mean(), rel=1e-14)
    assert r["se_volume_a"] == pytest.approx(per_rep.std(ddof=1) / math.sqrt(20), rel=1e-12)
    assert r["mean_volume_b"] - r["mean_volume_a"] == pytest.approx(5.0, rel=1e-12)
    phi = 30 * math.pi / 6 / va[2.0][:, 3:]
    assert r["mean_phi_a"] == pytest.approx(phi.mean(axis=1).mean(), rel=1e-14)
    assert r["ks_distance"] == 1.0  # shifted by 10 sigma: disjoint final-tap samples
    status = {v["claim"]: v["status"] for v in c["verdicts"]}
    # means, histograms and paired differences disagree (a KS rejection stands even where the
    # test is weak); the ranking of the trend is right (a constant shift keeps the order of
    # <phi>(A)) but three amplitudes cannot show it: exact p = 1/3 for rho = 1
    assert all(st == ("no power" if "same ranking" in claim else "fails") for claim, st in status.items())
    assert c["spearman"]["volume"]["rho"] == 1.0 and c["spearman"]["volume"]["p"] == pytest.approx(1 / 3)
    assert all(v["holds"] is (None if v["status"] == "no power" else v["status"] == "holds")
               for v in c["verdicts"])
    # the same file against itself: nothing disagrees, but 20 replicas give the KS test no power
    same = EngineComparison(a, a, tail=2).run().results
    st = {v["claim"]: v["status"] for v in same["verdicts"]}
    assert all(s == ("no power" if ("KS" in claim or "same ranking" in claim) else "holds")
               for claim, s in st.items()), st
    assert all(x["ks_distance"] == 0.0 and x["ks_pvalue"] == 1.0 for x in same["rows"])
    assert all(x["ks_eps_star"] == 0.55 and not x["ks_has_power"] for x in same["rows"])  # exact, n = 20, 20
    assert same["spearman"]["volume"]["rho"] == pytest.approx(1.0)


def test_report_files(tmp_path):
    rng = np.random.default_rng(4)
    va = {a: 40.0 + a + rng.normal(0, 0.5, (10, 3)) for a in (1.0, 2.0)}
    a = make_store(tmp_path / "a.h5", va, engine="edmd")
    b = make_store(tmp_path / "b.h5", {k: v + 0.01 for k, v in va.items()}, engine="lammps")
    out = tmp_path / "report"
    res = write_comparison(a, b, out)
    for f in ("comparison.json", "comparison.md", "comparison.html", "histograms_volume.png",
              "phi_bulk_volume.png"):
        assert (out / f).is_file(), f
    doc = json.loads((out / "comparison.json").read_text())
    assert doc["a"]["engine"] == "edmd" and doc["b"]["engine"] == "lammps"
    assert "holds" in (out / "comparison.md").read_text()
    assert res["spearman"]["volume"] is None  # two amplitudes: no trend verdict


@pytest.fixture(scope="module")
def comparison(tmp_path_factory):
    """Four amplitudes, ten paired replicas: B a little denser at the two highest amplitudes."""
    d = tmp_path_factory.mktemp("comparison")
    rng = np.random.default_rng(8)
    va = {a: 260.0 + a + rng.normal(0, 1.5, (10, 21)) for a in (4.5, 6.0, 7.5, 8.0)}
    vb = {a: v + rng.normal(0, 1.0, v.shape) - (3.0 if a > 7 else 0.0) for a, v in va.items()}
    a = make_store(d / "edmd.h5", va, engine="edmd", n=250, scene_text=SCENE)
    b = make_store(d / "lammps.h5", vb, engine="lammps", n=250,
                   scene_text=SCENE.replace("replicas = 10", "replicas = 4"))
    # the scenes differ in one key (shown marked side by side): compared on purpose
    res = write_comparison(a, b, d / "cmp", allow_different=True)
    return d / "cmp", res


def test_comparison_html_is_self_contained_and_readable(comparison):
    out, res = comparison
    html = (out / "comparison.html").read_text(encoding="utf-8")
    md = (out / "comparison.md").read_text(encoding="utf-8")
    # the figures embedded, not linked: every image a data: URI of a PNG written beside the page
    srcs = re.findall(r"<img[^>]*\ssrc=\"([^\"]*)\"", html)
    assert len(srcs) == len(res["figures"]) == 4
    assert all(s.startswith("data:image/png;base64,") for s in srcs)
    for name in res["figures"].values():
        assert base64.b64encode((out / name).read_bytes()).decode() in html
        assert f"({name})" in md
    hrefs = re.findall(r"href=\"([^\"]*)\"", html)
    ids = set(re.findall(r"\sid=\"([^\"]*)\"", html))
    assert hrefs and all(h.startswith("#") and h[1:] in ids for h in hrefs)
    # a contents list; the scenes of both files, their difference marked
    nav = html[html.index('<nav class="contents"'):html.index("</nav>")]
    for sid in ("verdicts", "files", "measure-volume", "measure-bulk-volume"):
        assert f'href="#{sid}"' in nav
    assert "power (e0 = 0.5, u0 = 1, p = 2)" in html and "20261212" in html
    assert re.search(r'<td class="differs[^"]*">10 × 20</td><td class="differs[^"]*">4 × 20</td>', html)
    assert "**10 × 20**" in md
    # the old 15-column table is two tables per measure, values with their errors in one cell
    heads = re.findall(r"<thead><tr>(.*?)</tr></thead>", html)
    assert max(h.count("<th") for h in heads) <= 9
    # rounded to their errors: the Markdown's <phi> cells
    cells = re.findall(r"\| (0\.\d+) ± (0\.\d+) \|", md)
    assert len(cells) >= 16
    for v, e in cells:
        assert 1 <= len(e.replace(".", "").lstrip("0")) <= 2 and len(v) == len(e)
    rows = {(r["amplitude"], r["measure"]): r for r in res["rows"]}
    r = rows[(6.0, "volume")]
    from analysis.render import format_value
    assert format_value(r["mean_phi_a"], r["se_phi_a"]) in md and escape(format_value(r["mean_phi_b"], r["se_phi_b"])) in html
    # every verdict once, as a badge, in the HTML; in the Markdown as a list
    for v in res["verdicts"]:
        assert html.count(escape(v["claim"], quote=False)) == 1
        word = {"holds": "holds", "fails": "FAILS", "no power": "NO POWER"}[v["status"]]
        assert f"**{word}**: {v['claim']}" in md
    assert "<phi>" not in html and "sigma" not in md


def test_comparison_renders_in_headless_chromium(comparison, tmp_path):
    out, _ = comparison
    img = screenshot(out / "comparison.html", tmp_path / "comparison.png", tmp_path, size=(1280, 2000))
    assert img.shape[:2] == (2000, 1280) and img[..., :3].std() > 0.05
    lay = layout(out / "comparison.html", tmp_path, width=1280)
    assert lay["page"] <= lay["window"] and lay["tables"] == [], lay  # every table fits 1280 px
    assert len(lay["images"]) == 4 and all(lay["images"])
    shutil.copy(tmp_path / "comparison.png", out / "screenshot.png")  # kept for a human look


def test_different_systems_refused(tmp_path):
    v = {1.0: np.full((3, 2), 40.0)}
    a = make_store(tmp_path / "a.h5", v, engine="edmd", n=30)
    b = make_store(tmp_path / "b.h5", v, engine="lammps", n=31)
    with pytest.raises(SceneMismatch, match=r"different scenes: store N: 30 vs 31"):
        EngineComparison(a, b).run()


def _scene(n=30, taps=4, replicas=20, amps=(1.0, 2.0, 3.0), law="constant", seed=1, lammps=None, extra=""):
    text = (f'name = "t"\n[system]\nn_particles = {n}\nphi_initial = 0.2\n'
            f'[restitution]\nlaw = "{law}"\ne = 0.8\n' + ("u_c = 0.05\n" if law == "threshold" else "")
            + f"[tapping]\namplitudes = {list(amps)}\ninterval = 4.0\ntaps = {taps}\n"
            f"[ensemble]\nreplicas = {replicas}\nseed = {seed}\n" + extra)
    if lammps:
        text += "[lammps]\n" + "".join(f"{k} = {v!r}\n" for k, v in lammps.items())
    return text


def _vols(rng, amps=(1.0, 2.0, 3.0), reps=20, taps=4):
    return {a: 40.0 + a + rng.normal(0, 0.5, (reps, taps + 1)) for a in amps}


def _scene_warnings(res):
    """The warnings but the one about paired seeds with different beds (these stores' volumes
    are independent draws on the same seeds)."""
    return [w for w in res["warnings"] if "pairs differ (tap 0" not in w]


def test_different_scenes_refused_naming_every_difference(tmp_path):
    rng = np.random.default_rng(20)
    a = make_store(tmp_path / "a.h5", _vols(rng), engine="edmd", scene_text=_scene())
    cases = {
        "n": (dict(n=40), r"\[system\] n_particles: 30 vs 40"),
        "taps": (dict(taps=6), r"\[tapping\] taps: 4 vs 6"),
        "replicas": (dict(replicas=8), r"\[ensemble\] replicas: 20 vs 8"),
        "amplitudes": (dict(amps=(1.0, 2.0)), r"\[tapping\] amplitudes: \[1.0, 2.0, 3.0\] vs \[1.0, 2.0\]"),
        "law": (dict(law="threshold"), r"\[restitution\] law: 'constant' vs 'threshold'.*"
                                        r"\[restitution\] u_c: \(absent\) vs 0.05"),
    }
    for what, (kw, msg) in cases.items():
        amps = kw.get("amps", (1.0, 2.0, 3.0))
        vols = _vols(rng, amps=amps, reps=kw.get("replicas", 20), taps=kw.get("taps", 4))
        b = make_store(tmp_path / f"b_{what}.h5", vols, engine="lammps", n=kw.get("n", 30),
                       scene_text=_scene(**kw))
        with pytest.raises(SceneMismatch, match=msg):
            EngineComparison(a, b).run()
        with pytest.raises(ValueError, match="--allow-different compares them anyway"):
            write_comparison(a, b, tmp_path / f"out_{what}")
        assert not (tmp_path / f"out_{what}" / "comparison.json").exists()
        if what != "law":
            res = EngineComparison(a, b, allow_different=True).run().results
            assert res["scene_differences"] and len(_scene_warnings(res)) == 1
            continue
        # allowed: compared, with the differences as warnings in the results and both reports
        res = write_comparison(a, b, tmp_path / f"out_{what}", allow_different=True)
        assert res["scene_differences"] and len(_scene_warnings(res)) == 1
        assert "different scenes, compared anyway" in res["warnings"][0]
        md = (tmp_path / f"out_{what}" / "comparison.md").read_text()
        html = (tmp_path / f"out_{what}" / "comparison.html").read_text()
        assert "> **Warnings**" in md and res["scene_differences"][0] in md
        assert '<h2 id="warnings">Warnings</h2>' in html


def test_engine_specific_tables_and_seed_are_not_the_protocol(tmp_path):
    rng = np.random.default_rng(21)
    a = make_store(tmp_path / "a.h5", _vols(rng), engine="edmd",
                   scene_text=_scene(extra="[snapshots]\nevery = 2\n[trajectory]\ntaps = 100\n"))
    b = make_store(tmp_path / "b.h5", _vols(rng), engine="lammps",
                   scene_text=_scene(seed=99, lammps={"contact_time": 0.01, "restitution": 0.8}))
    res = EngineComparison(a, b).run().results
    assert res["scene_differences"] == [] and _scene_warnings(res) == [] and res["scene_notes"] == []
    # a scene text that is not TOML, or has no protocol in it: the headers are still compared
    for name, text, why in (("c", "[system\nn = ", "not TOML"), ("d", "# test\n", "no protocol keys")):
        c = make_store(tmp_path / f"{name}.h5", _vols(rng), engine="lammps", scene_text=text)
        res = EngineComparison(a, c).run().results
        assert res["scene_differences"] == [] and why in res["scene_notes"][0]
    e = make_store(tmp_path / "e.h5", _vols(rng, reps=5), engine="lammps", scene_text="# test\n")
    with pytest.raises(SceneMismatch, match=r"different scenes: store replicas: 20 vs 5"):
        EngineComparison(a, e).run()


def test_ks_without_power_is_not_a_pass(tmp_path):
    """Same law in both stores: a pass at 2 or 4 replicas means nothing (eps* 1 and 0.77)."""
    rng = np.random.default_rng(22)
    big = _vols(rng, reps=64)
    a = make_store(tmp_path / "a.h5", big, engine="edmd", scene_text=_scene(replicas=64))
    for reps in (2, 4):
        small = {k: v[:reps] + 0.0 for k, v in _vols(rng, reps=reps).items()}
        b = make_store(tmp_path / f"b{reps}.h5", small, engine="lammps", scene_text=_scene(replicas=reps))
        res = EngineComparison(a, b, tail=2, allow_different=True).run().results
        ks = [v for v in res["verdicts"] if "KS" in v["claim"]]
        assert len(ks) == 2 and all(v["status"] == "no power" and v["holds"] is None for v in ks), ks
        assert all("eps* > 0.5" in v["detail"] for v in ks)
        assert all(not r["ks_has_power"] and r["ks_eps_star"] > 0.5 for r in res["rows"])
        assert all(r["ks_pvalue"] > 0.01 for r in res["rows"])
    # with 64 replicas on both sides the test has power (eps* = 0.30) and passes
    c = make_store(tmp_path / "c.h5", _vols(rng, reps=64), engine="lammps", scene_text=_scene(replicas=64))
    res = EngineComparison(a, c, tail=2).run().results
    ks = [v for v in res["verdicts"] if "KS" in v["claim"]]
    assert all(v["status"] == "holds" and v["holds"] is True for v in ks), ks
    # a rejection needs no power: 4 replicas shifted far beyond the 64 are a failure, not "no power"
    far = {k: v[:4] + 50.0 for k, v in _vols(rng, reps=4).items()}
    d = make_store(tmp_path / "d.h5", far, engine="lammps", scene_text=_scene(replicas=4))
    res = EngineComparison(a, d, tail=2, allow_different=True).run().results
    assert all(v["status"] == "fails" for v in res["verdicts"] if "KS" in v["claim"])


def test_spearman_p_values_are_exact(tmp_path):
    rng = np.random.default_rng(23)
    for amps, p_perfect in (((1.0, 2.0, 3.0), 1 / 3), ((1.0, 2.0, 3.0, 4.0), 1 / 12)):
        va = _vols(rng, amps=amps, reps=30)
        a = make_store(tmp_path / f"a{len(amps)}.h5", va, engine="edmd", scene_text=_scene(amps=amps, replicas=30))
        b = make_store(tmp_path / f"b{len(amps)}.h5", {k: v + 0.01 for k, v in va.items()}, engine="lammps",
                       scene_text=_scene(amps=amps, replicas=30))
        res = EngineComparison(a, b, tail=2).run().results
        sp = res["spearman"]["volume"]
        assert sp["rho"] == 1.0 and sp["p"] == pytest.approx(p_perfect, rel=1e-12)  # not the t test's 0
        assert sp["min_p"] == pytest.approx(p_perfect) and sp["method"].startswith("exact")
        v = next(v for v in res["verdicts"] if "same ranking" in v["claim"] and "(V)" in v["claim"])
        assert v["status"] == "no power" and "smallest attainable p" in v["detail"]


@pytest.mark.needs_lammps
def test_edmd_against_lammps_on_paired_beds(tmp_path):
    # a real, tiny cross-check: both engines from the same prepared beds
    from edmd.ensemble import run_ensemble
    from edmd.scene import Scene
    from validation.lammps_adapter import LAMMPS

    scene = Scene.loads(soft_scene(amplitudes=[1.0, 2.0, 3.0], interval=4.0, replicas=4, seed=11,
                                   tables="[snapshots]\nevery = 1\nreplicas = [0, 1]\namplitudes = [1.0]\n"),
                        source="cross.toml")
    e_path, l_path = tmp_path / "edmd.h5", tmp_path / "lammps.h5"
    run_ensemble(scene, e_path, quiet=True, log=lambda *a: None)
    run_ensemble(scene, l_path, engine=LAMMPS, quiet=True, log=lambda *a: None)
    res = write_comparison(e_path, l_path, tmp_path / "cmp", tail=2)
    assert res["paired"]
    rows = [r for r in res["rows"] if r["measure"] == "volume"]
    assert len(rows) == 3 and all(np.isfinite(r["mean_phi_b"]) for r in rows)
    # the two engines are the same physics to within tens of percent on a 30-sphere bed
    assert all(abs(r["relative_difference_phi"]) < 0.3 for r in rows)
    # structure from the snapshots both runners wrote beside their stores
    st = res["structure"]["1.0"]
    assert st["replicas"] == 2
    # contact peak of g(r) near one diameter in both (soft spheres overlap slightly)
    assert 0.95 <= st["first_peak_a"] <= 1.05 and 0.95 <= st["first_peak_b"] <= 1.05
    assert (tmp_path / "cmp" / "structure_A1.0.png").is_file()
    assert any("contact peaks" in v["claim"] for v in res["verdicts"])


def test_cli_compare_refuses_different_scenes_exit_2_unless_allowed(tmp_path, capsys):
    from tapsuite.cli import main

    rng = np.random.default_rng(24)
    a = make_store(tmp_path / "a.h5", _vols(rng), engine="edmd", scene_text=_scene())
    b = make_store(tmp_path / "b.h5", _vols(rng, reps=8), engine="lammps", scene_text=_scene(replicas=8))
    out = tmp_path / "cmp"
    rc = main(["compare", str(a), str(b), "-o", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and "different scenes: [ensemble] replicas: 20 vs 8" in err and "--allow-different" in err
    assert not (out / "comparison.json").exists()
    rc = main(["compare", str(a), str(b), "-o", str(out), "--allow-different"])
    err = capsys.readouterr().err
    assert rc == 0 and "tapsuite: WARNING:" in err and "[ensemble] replicas: 20 vs 8" in err
    doc = json.loads((out / "comparison.json").read_text())
    assert doc["scene_differences"] == ["[ensemble] replicas: 20 vs 8"] and doc["warnings"]
    assert "**Warnings**" in (out / "comparison.md").read_text()


def test_compare_takes_any_number_of_stores_the_first_against_each_other(tmp_path, capsys):
    from tapsuite.cli import main

    rng = np.random.default_rng(31)
    va = {a: 40.0 + a + rng.normal(0, 0.5, (12, 4)) for a in (1.0, 2.0)}
    a = make_store(tmp_path / "edmd.h5", va, engine="edmd")
    b = make_store(tmp_path / "lammps.h5", {k: v + 0.01 for k, v in va.items()}, engine="lammps")
    c = make_store(tmp_path / "liggghts.h5", {k: v + 3.0 for k, v in va.items()}, engine="liggghts")
    # two stores: exactly the two-store report, content unchanged
    assert main(["compare", str(a), str(b), "-o", str(tmp_path / "two"), "-q"]) == 0
    write_comparison(a, b, tmp_path / "direct")
    two, direct = (json.loads((tmp_path / d / "comparison.json").read_text()) for d in ("two", "direct"))
    assert two == direct and not (tmp_path / "two" / "comparisons.json").exists()
    # three: a full report per pair and the reference-vs-others table
    out = tmp_path / "three"
    assert main(["compare", str(a), str(b), str(c), "-o", str(out), "-q"]) == 0
    capsys.readouterr()
    for k, stem in ((1, "lammps"), (2, "liggghts")):
        pair = json.loads((out / f"{k}-{stem}" / "comparison.json").read_text())
        assert pair["a"]["engine"] == "edmd" and pair["b"]["engine"] == stem
    doc = json.loads((out / "comparisons.json").read_text())
    assert doc["reference"]["engine"] == "edmd" and [p["engine"] for p in doc["comparisons"]] == ["lammps", "liggghts"]
    assert doc["comparisons"][0]["verdicts"]["fails"] < doc["comparisons"][1]["verdicts"]["fails"]
    md = (out / "comparisons.md").read_text()
    assert "[1-lammps](1-lammps/comparison.md)" in md and "liggghts" in md and "Δφ / φ" in md
    # the paired table: each file's paired difference per amplitude and pooled pair by pair,
    # the same numbers as the pair's own report
    assert "Paired Δφ / φ from V" in md and "| pooled, pair by pair |" in md and "same seeds, other beds" in md
    pair = json.loads((out / "1-lammps" / "comparison.json").read_text())
    r = next(x for x in pair["rows"] if x["measure"] == "volume" and x["amplitude"] == 1.0)
    cell = f"{100 * r['paired_phi_difference'] / r['mean_phi_a']:+.2f} ± {100 * r['paired_phi_difference_se'] / r['mean_phi_a']:.2f} %"
    assert cell in md
    # and the robustness check beside it: the median and the signed-rank p of the same pairs
    robust = f"{100 * r['paired_phi_difference_median'] / r['mean_phi_a']:+.2f} %, p = {r['paired_signed_rank_p']:.2g}"
    assert "Wilcoxon signed-rank p" in md and robust in md
    # every file is checked before any work
    rc = main(["compare", str(a), str(b), str(tmp_path / "none.h5"), "-o", str(tmp_path / "bad")])
    assert rc == 2 and "results file C" in capsys.readouterr().err and not (tmp_path / "bad").exists()


def _row(amplitude, n, d, se, phi=0.6):
    from validation.compare import MeasureComparison
    nan = float("nan")
    return MeasureComparison(amplitude=amplitude, measure="volume", n_a=n, n_b=n, mean_volume_a=nan,
                             se_volume_a=nan, mean_volume_b=nan, se_volume_b=nan, mean_phi_a=phi,
                             se_phi_a=nan, mean_phi_b=phi + d, se_phi_b=nan, relative_difference_volume=nan,
                             relative_difference_phi=nan, phi_difference_sigma=nan, ks_distance=nan,
                             ks_eps_star=nan, paired_n=n, paired_phi_difference=d, paired_phi_difference_se=se)


def test_the_paired_equivalence_verdict_holds_fails_or_says_how_many_pairs_would_tell():
    """0.3 % of phi = 0.6 is 0.0018: |d| + t se below it holds, |d| - t_B se above it fails,
    between them (or with fewer than 10 pairs) no power, with the pairs for 80 % power."""
    from scipy import stats
    from validation.compare import _paired_equivalence
    from validation.contact_series import replicas_for_power
    t70 = stats.t.ppf(0.975, 69)
    assert _paired_equivalence([_row(4.5, 70, 0.0005, 0.0012 / t70), _row(6, 70, -0.0002, 0.0004)])[0] == "holds"
    status, detail = _paired_equivalence([_row(4.5, 70, 0.0005, 0.0004), _row(6, 70, 0.006, 0.001)])
    assert status == "fails" and detail.startswith("beyond at A = 6: +1.00 ± 0.17 %")
    status, detail = _paired_equivalence([_row(4.5, 10, 0.0010, 0.0012)])
    assert status == "no power" and f"~{replicas_for_power(10, 0.0012, 0.0018)} pairs for 80 % power" in detail
    status, detail = _paired_equivalence([_row(4.5, 9, 0.0, 1e-5), _row(6, 70, 0.0, 1e-5)])
    assert status == "no power" and "fewer than 10 pairs at A = 4.5 (9 pairs)" in detail and "equivalent at A = 6" in detail
    # beyond is decided at any number of pairs (5 pairs, 3.3 % at 200 standard errors)
    assert _paired_equivalence([_row(4.5, 5, 0.02, 1e-4)])[0] == "fails"
    # a difference near the margin that more pairs would not resolve is said to be one
    status, detail = _paired_equivalence([_row(4.5, 40, 0.0015, 0.0002)])
    assert status == "no power" and "near the margin" in detail and "(differs from 0)" in detail


def test_pairs_on_the_same_seeds_are_called_the_same_beds_only_when_tap_0_agrees(tmp_path):
    """A DEM leg loads the EDMD bed (tap 0 equal): same beds. A run whose law also acts in the
    preparation starts from another bed on the same seed: named, and warned about."""
    rng = np.random.default_rng(5)
    va = {a: 40.0 + rng.normal(0, 0.5, (12, 4)) for a in (1.0, 2.0)}
    vb = {a: np.column_stack([v[:, 0], v[:, 1:] + 0.1]) for a, v in va.items()}    # the same tap 0
    vc = {a: v + 0.1 for a, v in va.items()}                                         # another bed
    a = make_store(tmp_path / "a.h5", va, engine="edmd")
    same = EngineComparison(a, make_store(tmp_path / "b.h5", vb, engine="lammps"), tail=2).run().results
    other = EngineComparison(a, make_store(tmp_path / "c.h5", vc, engine="lammps"), tail=2).run().results
    assert same["same_beds"] and not any("pairs differ (tap 0" in w for w in same["warnings"])
    assert any(v["claim"].startswith("paired replicas (same beds)") for v in same["verdicts"])
    assert not other["same_beds"] and any("pairs differ (tap 0" in w for w in other["warnings"])
    claims = [v["claim"] for v in other["verdicts"] if v["claim"].startswith("paired")]
    assert len(claims) == 6 and all(c.startswith("paired replicas (same seeds, different beds)") for c in claims)


def test_pooling_over_amplitudes_is_per_pair_with_a_hotelling_test_of_a_common_offset():
    from scipy import stats

    from validation.compare import _pooled_over_amplitudes
    rng = np.random.default_rng(12)
    bed = rng.normal(0, 1e-3, 16)                      # one bed per pair: correlated across A
    d = [bed + rng.normal(0, 3e-4, 16) + off for off in (0.004, 0.002, 0.0)]
    phi = [np.full(16, 0.6)] * 3
    p = _pooled_over_amplitudes(d, phi)
    per_pair = np.mean(d, axis=0)
    assert p["n"] == 16 and p["difference"] == pytest.approx(per_pair.mean())
    assert p["se"] == pytest.approx(per_pair.std(ddof=1) / 4.0)      # the bed's spread is in it
    assert p["dependence_p"] < 1e-6                                   # offsets 4e-3 apart
    # the contrasts chosen do not matter: the last two instead of the first two
    assert _pooled_over_amplitudes(d[::-1], phi)["dependence_F"] == pytest.approx(p["dependence_F"], rel=1e-9)
    # two amplitudes: Hotelling's F is the paired t statistic squared (scipy)
    two = _pooled_over_amplitudes(d[:2], phi[:2])
    ref = stats.ttest_rel(d[0], d[1])
    assert two["dependence_F"] == pytest.approx(ref.statistic ** 2, rel=1e-9)
    assert two["dependence_p"] == pytest.approx(ref.pvalue, rel=1e-9)
    # a pair incomplete at one amplitude is left out of the pooled value
    d[1] = d[1].copy()
    d[1][3] = np.nan
    assert _pooled_over_amplitudes(d, phi)["n"] == 15


def test_the_robust_check_is_scipys_signed_rank_test_and_not_carried_by_one_bed_far_out():
    from scipy import stats

    from validation.compare import robust_paired
    rng = np.random.default_rng(5)
    x = rng.normal(0.002, 0.004, 30)
    med, p = robust_paired(np.append(x, np.nan))             # a missing pair is left out
    assert med == pytest.approx(np.median(x)) and p == pytest.approx(stats.wilcoxon(x).pvalue)
    # one bed far out drags the mean below zero; the median and the ranks stay with the rest
    y = np.append(np.full(19, 0.001) + rng.normal(0, 1e-4, 19), -1.0)
    assert y.mean() < 0 < robust_paired(y)[0]
    assert robust_paired(y)[1] < 0.01
    assert math.isnan(robust_paired([0.0, 0.0, 0.0])[1]) and robust_paired([0.0, 0.0])[0] == 0.0
    assert all(math.isnan(v) for v in robust_paired([0.3]))
