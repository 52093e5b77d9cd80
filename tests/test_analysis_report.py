"""The report: report.html / report.md / summary.json from a results file (acceptance 7)."""

import base64
import json
import shutil
import subprocess

import numpy as np
import pytest

from analysis.io import VolumeData
from analysis.report import FIGURES, format_number, write_report
from analysis.store import ResultsStore

AMPS = [6.0, 7.5, 8.0]
N = 1000


def _ar(rng, shape, phi):
    z = np.empty(shape)
    z[..., 0] = rng.normal(size=shape[:-1])
    for t in range(1, shape[-1]):
        z[..., t] = phi * z[..., t - 1] + np.sqrt(1 - phi * phi) * rng.normal(size=shape[:-1])
    return z


def _make_store(path, R=600, T=70, L=1500):
    rng = np.random.default_rng(42)
    s = ResultsStore.create(path, scene_text="[system]\nn_particles = 1000\n", engine="synthetic",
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


def _numbers(o, path=""):
    if isinstance(o, dict):
        for k, v in o.items():
            yield from _numbers(v, f"{path}.{k}")
    elif isinstance(o, list):
        for i, v in enumerate(o):
            yield from _numbers(v, f"{path}[{i}]")
    elif isinstance(o, (int, float)) and not isinstance(o, bool):
        yield path, o


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    d = tmp_path_factory.mktemp("report")
    _make_store(d / "run.h5")
    summary = write_report(d / "run.h5", d / "out")
    return d / "out", summary


def test_report_files_figures_and_numbers(report):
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
        assert f"{name}.png" in md
    assert "src='file:" not in html and "http" not in html.split("<style>")[0]
    # every number of the summary is written in the HTML (and the Markdown)
    nums = list(_numbers({k: v for k, v in summary.items() if k != "figures"}))
    assert len(nums) > 100
    for where, x in nums:
        assert format_number(x) in html, where
        assert format_number(x) in md, where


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
    exe = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")
    if exe is None:
        pytest.skip("chromium is not installed (setup.sh installs it via apt when run as root)")
    out, _ = report
    shot = tmp_path / "report.png"
    cmd = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           f"--user-data-dir={tmp_path / 'profile'}", f"--screenshot={shot}", "--window-size=1200,2000",
           (out / "report.html").resolve().as_uri()]
    subprocess.run(cmd, check=True, timeout=120, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    import matplotlib.image as mpimg
    img = mpimg.imread(shot)
    assert img.shape[:2] == (2000, 1200)
    # rendered, not blank: a white page has no spread; text and figures give plenty
    assert img[..., :3].std() > 0.05
    shutil.copy(shot, out / "screenshot.png")  # kept beside the report for a human look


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
