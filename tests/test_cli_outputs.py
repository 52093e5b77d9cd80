"""`tapsuite analyze` options (--bins, --min-count, --edwards-pairs, --c-method), the output
folders of analyze/compare/sweep/settle (--force, staged replacement, -q), and bad input that
exits 2 on every subcommand (docs/running.md, "Output folders" and "Exit status")."""
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from analysis.io import VolumeData
from tapsuite.cli import main
from tapsuite.folders import OutputLocationError, StagedFolder
from tiny_scene import cli_scene

SCENE = cli_scene("outputs")


def rc_err(capsys, *argv):
    rc = main([str(a) for a in argv])
    cap = capsys.readouterr()
    assert "Traceback" not in cap.err
    return rc, cap.err


def hidden(d: Path) -> list[str]:
    return sorted(p.name for p in d.iterdir() if p.name.startswith("."))


def snapshot(d: Path) -> dict:
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def npz(tmp_path_factory):
    """Three amplitudes of overlapping Gaussian volumes, 3000 replicas x 4 taps: Edwards runs."""
    d = tmp_path_factory.mktemp("outputs")
    rng = np.random.default_rng(11)
    ens = {a: 100.0 + 0.4 * a + rng.normal(size=(3000, 4)) for a in (1.0, 2.0, 3.0)}
    p = d / "data.npz"
    VolumeData(source=str(p), measure="volume", amplitudes=[1.0, 2.0, 3.0], ensembles=ens,
               n_particles=100).to_npz(p)
    return p


@pytest.fixture(scope="module")
def run_h5(tmp_path_factory):
    d = tmp_path_factory.mktemp("outputs-run")
    sc = d / "scene.toml"
    sc.write_text(SCENE)
    assert main(["run", "edmd", str(sc), "-o", str(d / "run.h5"), "--workers", "0", "-q"]) == 0
    return d


# ------------------------------------------------------------------ analyze options
def test_analyze_options_reach_the_analysis(npz, tmp_path, capsys):
    rc, err = rc_err(capsys, "analyze", npz, "-o", tmp_path / "a", "-K", 2)
    assert rc == 0, err
    default = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert default["settings"] == {"K": 2, "alpha": 0.01, "c_method": "paper", "bins": "fd", "min_count": 20,
                                   "replica_burn_in": None, "fig1_amplitude": 2.0}
    assert [e["amplitudes"] for e in default["edwards"]] == [[1.0, 2.0], [2.0, 3.0]]  # neighbours

    rc, err = rc_err(capsys, "analyze", npz, "-o", tmp_path / "b", "-K", 2, "--bins", 12, "--min-count", 200,
                     "--edwards-pairs", "all", "--c-method", "asymptotic", "--alpha", 0.02, "--replica-burn-in", 5,
                     "--fig1-amplitude", 3)
    assert rc == 0, err
    s = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert s["settings"] == {"K": 2, "alpha": 0.02, "c_method": "asymptotic", "bins": 12, "min_count": 200,
                             "replica_burn_in": 5, "fig1_amplitude": 3.0}
    tested = [e["amplitudes"] for e in s["edwards"]] + [e["amplitudes"] for e in s["edwards_skipped"]]
    assert sorted(tested) == [[1.0, 2.0], [1.0, 3.0], [2.0, 3.0]]  # 'all': every pair
    for e in s["edwards"]:
        assert e["n_bins"] <= 12 and f">= 200 counts" in e["criterion"]
    # the c method changes eps*: asymptotic at alpha 0.02 is sqrt(-ln(0.01)/2) = 1.517, not 1.63
    assert default["convergence"]["1.0"]["eps_star"] == pytest.approx(1.63 * np.sqrt(2 / 3000), rel=1e-9)
    assert s["convergence"]["1.0"]["eps_star"] == pytest.approx(np.sqrt(-np.log(0.01) / 2) * np.sqrt(2 / 3000),
                                                               rel=1e-9)

    rc, err = rc_err(capsys, "analyze", npz, "-o", tmp_path / "c", "-K", 2, "--edwards-pairs", "3:1")
    assert rc == 0, err
    s = json.loads((tmp_path / "c" / "summary.json").read_text())
    assert [e["amplitudes"] for e in s["edwards"] + s["edwards_skipped"]] == [[3.0, 1.0]]
    # a smaller --min-count admits more bins of the same data
    rc, err = rc_err(capsys, "analyze", npz, "-o", tmp_path / "d", "-K", 2, "--edwards-pairs", "1:2",
                     "--bins", 40, "--min-count", 2)
    rc2, err2 = rc_err(capsys, "analyze", npz, "-o", tmp_path / "e", "-K", 2, "--edwards-pairs", "1:2",
                       "--bins", 40, "--min-count", 100)
    lo = json.loads((tmp_path / "d" / "summary.json").read_text())["edwards"][0]["n_bins"]
    hi = json.loads((tmp_path / "e" / "summary.json").read_text())["edwards"][0]["n_bins"]
    assert rc == rc2 == 0 and lo > hi


BAD_ANALYZE = [
    (["--bins", "0"], r"--bins.*0"),
    (["--bins", "often"], r"--bins.*'often'"),
    (["--min-count", "0"], r"--min-count.*0"),
    (["--min-count", "many"], r"--min-count.*'many'"),
    (["--edwards-pairs", "1-2"], r"--edwards-pairs.*'1-2'"),
    (["--edwards-pairs", "2:2"], r"--edwards-pairs.*'2:2'"),
    (["--edwards-pairs", "1:7"], r"--edwards-pairs 1:7: .*amplitude 7"),
    (["--c-method", "exact"], r"--c-method.*'exact'"),
    (["--alpha", "0.02"], r"--alpha 0.02 is not in the paper's table.*--c-method asymptotic"),
    (["--alpha", "1.5", "--c-method", "kolmogorov"], r"--alpha must lie in \(0, 1\), got 1.5"),
    (["--replica-burn-in", "-3"], r"--replica-burn-in must be >= 0 taps, got -3"),
    (["--fig1-amplitude", "9"], r"--fig1-amplitude 9: the data have no such amplitude \(they have 1, 2, 3\)"),
    (["-K", "0"], r"-K must be >= 1, got 0"),
]


@pytest.mark.parametrize("extra,expect", BAD_ANALYZE, ids=[" ".join(b[0]) for b in BAD_ANALYZE])
def test_bad_analyze_options_exit_2_naming_option_and_value(npz, tmp_path, capsys, extra, expect):
    out = tmp_path / "r"
    try:
        rc = main(["analyze", str(npz), "-o", str(out), *extra])
    except SystemExit as exc:  # argparse's own refusals (type=, choices=) exit 2 too
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == 2 and re.search(expect, err), err
    assert not out.exists() and hidden(tmp_path) == []


# ------------------------------------------------------------------ output folders
def test_existing_report_is_refused_without_force_and_replaced_with_it(npz, tmp_path, capsys):
    out = tmp_path / "rep"
    out.mkdir()
    (out / "mine.txt").write_text("precious")
    rc, err = rc_err(capsys, "analyze", npz, "-o", out, "-K", 2)
    assert rc == 2 and f"-o {out}: the folder exists and is not empty; pass --force" in err
    assert snapshot(out) == {"mine.txt": b"precious"}
    rc, err = rc_err(capsys, "analyze", npz, "-o", out, "-K", 2, "--force")
    assert rc == 0, err
    assert (out / "report.html").is_file() and not (out / "mine.txt").exists()
    assert hidden(tmp_path) == []  # no staging or old folder left beside it
    # an existing empty folder is used without --force
    empty = tmp_path / "empty"
    empty.mkdir()
    assert rc_err(capsys, "analyze", npz, "-o", empty, "-K", 2)[0] == 0 and (empty / "summary.json").is_file()


def test_force_keeps_the_old_folder_bitwise_when_the_new_one_fails(npz, tmp_path, capsys, monkeypatch):
    out = tmp_path / "rep"
    assert rc_err(capsys, "analyze", npz, "-o", out, "-K", 2)[0] == 0
    before = snapshot(out)
    bad = tmp_path / "bad.csv"
    bad.write_text("amp,rep,tap,vol\n1,0,0,100\n")
    rc, err = rc_err(capsys, "analyze", bad, "-o", out, "--force")
    assert rc == 2 and "bad.csv" in err
    assert snapshot(out) == before and hidden(tmp_path) == []

    import analysis.report

    def interrupted(*a, **k):
        Path(a[1], "half-written.md").write_text("x")  # the staging folder gets something first
        raise KeyboardInterrupt

    monkeypatch.setattr(analysis.report, "write_report", interrupted)
    rc, err = rc_err(capsys, "analyze", npz, "-o", out, "--force", "-K", 2)
    assert rc == 130 and "interrupted" in err
    assert snapshot(out) == before and hidden(tmp_path) == []


def test_compare_and_sweep_refuse_a_non_empty_folder_and_force_replaces(run_h5, tmp_path, capsys, monkeypatch):
    h5 = run_h5 / "run.h5"
    out = tmp_path / "cmp"
    out.mkdir()
    (out / "old.json").write_text("{}")
    rc, err = rc_err(capsys, "compare", h5, h5, "-o", out)
    assert rc == 2 and str(out) in err and "--force" in err and snapshot(out) == {"old.json": b"{}"}
    rc, err = rc_err(capsys, "compare", h5, h5, "-o", out, "--force", "-q")
    assert rc == 0, err
    assert (out / "comparison.json").is_file() and not (out / "old.json").exists()
    assert err.strip().splitlines() == [f"tapsuite: comparison written to {out}"]  # -q: the final line only
    rc, err = rc_err(capsys, "compare", h5, tmp_path / "none.h5", "-o", tmp_path / "c2")
    assert rc == 2 and "none.h5 does not exist" in err and not (tmp_path / "c2").exists()

    sc = run_h5 / "scene.toml"
    sw = tmp_path / "sweep"
    sw.mkdir()
    (sw / "keep").write_text("k")
    rc, err = rc_err(capsys, "sweep", sc, "-o", sw, "--replicas", 1, "--taps", 1)
    assert rc == 2 and str(sw) in err and "--force" in err and snapshot(sw) == {"keep": b"k"}

    import validation.sweep

    calls = []

    def fake_sweep(scene, outdir, log=print, **grid):  # the sweep's work, without its hour of LAMMPS
        calls.append(Path(outdir))
        log("tapsuite sweep: a point")
        (Path(outdir) / "sweep.md").write_text("new")
        if len(calls) == 1:
            raise RuntimeError("a point crashed the sweep")
        return [validation.sweep.SweepPoint("edmd-00", "edmd", {})]

    monkeypatch.setattr(validation.sweep, "run_sweep", fake_sweep)
    rc, err = rc_err(capsys, "sweep", sc, "-o", sw, "--force")
    assert rc == 1 and "a point crashed" in err and snapshot(sw) == {"keep": b"k"} and hidden(tmp_path) == []
    assert calls[0] != sw and calls[0].parent == sw.parent  # written beside it, not into it
    rc, err = rc_err(capsys, "sweep", sc, "-o", sw, "--force", "-q")
    assert rc == 0 and snapshot(sw) == {"sweep.md": b"new"} and hidden(tmp_path) == []
    assert "a point" not in err and "sweep written to" in err  # -q silences the per-point lines
    rc, err = rc_err(capsys, "sweep", sc, "-o", tmp_path / "sweep2")
    assert rc == 0 and "tapsuite sweep: a point" in err


def test_settle_refuses_a_folder_that_holds_no_study_and_force_starts_again(run_h5, tmp_path, capsys):
    sc = run_h5 / "scene.toml"
    out = tmp_path / "study"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    args = ["settle", sc, "-o", out, "--beds", 2, "--amplitudes", 2, "--warmup", 0, "-q"]
    rc, err = rc_err(capsys, *args)
    assert rc == 2 and "holds no settling study" in err and snapshot(out) == {"notes.txt": b"mine"}
    rc, err = rc_err(capsys, *args, "--force")
    assert rc == 0, err
    assert (out / "records.jsonl").is_file() and not (out / "notes.txt").exists() and hidden(tmp_path) == []
    recs = (out / "records.jsonl").read_text()
    rc, err = rc_err(capsys, *args)  # a study there: continued (nothing to do), not refused
    assert rc == 0 and (out / "records.jsonl").read_text() == recs
    # a third bed on a local pool of two workers continues the same study
    rc, err = rc_err(capsys, "settle", sc, "-o", out, "--beds", 3, "--amplitudes", 2, "--warmup", 0, "-q",
                     "--workers", 2)
    assert rc == 0, err
    lines = (out / "records.jsonl").read_text().splitlines()
    assert len(lines) == 3 and (out / "records.jsonl").read_text().startswith(recs)


def test_a_killed_commands_staging_folder_is_removed_by_the_next(tmp_path):
    out = tmp_path / "rep"
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True).stdout.strip()
    stale = tmp_path / f".rep.tmp-{dead}"
    stale.mkdir()
    (stale / "partial").write_text("x")
    mine_alive = tmp_path / f".rep.tmp-{os.getppid()}"  # a live process's: left alone
    mine_alive.mkdir()
    with StagedFolder(out) as work:
        (work / "f").write_text("y")
    assert not stale.exists() and mine_alive.exists() and (out / "f").read_text() == "y"
    # killed between moving the old folder aside and the new one in: the old one comes back
    mine_alive.rmdir()
    old = tmp_path / f".rep.old-{dead}"
    os.replace(out, old)
    StagedFolder(out, force=True).open()
    assert (out / "f").read_text() == "y" and not old.exists()


def test_staged_folder_refuses_files_and_names_them(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    for path, match in ((f, "exists and is not a directory"), (f / "sub", f"{f} is an existing file, not a folder")):
        with pytest.raises(OutputLocationError, match=re.escape(f"-o {path}") + ".*" + match):
            StagedFolder(path).open()
    assert f.read_text() == "x" and sorted(p.name for p in tmp_path.iterdir()) == ["file"]
    deep = tmp_path / "a" / "b" / "c"
    s = StagedFolder(deep)
    s.open()
    s.discard()  # a failure: the parents it created go too
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


# ------------------------------------------------------------------ exit 2 on every subcommand
def test_bad_input_exits_2_on_every_subcommand_and_leaves_nothing(run_h5, tmp_path, capsys):
    sc = run_h5 / "scene.toml"
    afile = tmp_path / "afile"
    afile.write_text("x")
    cases = [
        (["run", "edmd", sc, "-o", afile / "x.h5", "--workers", 0, "-q"], "is an existing file"),
        (["run", "edmd", sc, "-o", tmp_path / "p.h5", "--partitions", 0], "--partitions must be >= 1"),
        (["run", "lammps", sc, "-o", tmp_path / "l.h5", "--partitions", 0], "--partitions must be >= 1"),
        (["run", "edmd", sc, "-o", tmp_path / "w.h5", "--workers", -1], "--workers must be >= 0, got -1"),
        (["trajectory", "lammps", sc, "--amplitude", 2, "-o", tmp_path / "t.h5"], "edmd engine only"),
        (["trajectory", "edmd", sc, "--amplitude", 4.5, "-o", tmp_path / "t.h5"],
         "--amplitude 4.5: .* has no trajectory at this amplitude .*: 2, 4"),
        (["trajectory", "edmd", tmp_path / "nope.toml", "--amplitude", 2, "-o", tmp_path / "t.h5"],
         "nope.toml: cannot read scene file"),
        (["demo", "-o", afile, "--scene", sc, "--no-lammps"], "is an existing file"),
        (["demo", "-o", tmp_path / "d", "--scene", tmp_path / "nope.toml"], "nope.toml: cannot read"),
        (["demo", "-o", tmp_path / "d", "--scene", sc, "--workers", -2], "--workers must be >= 0"),
        (["sweep", sc, "-o", afile], "exists and is not a directory"),
        (["sweep", sc, "-o", tmp_path / "s", "--contact-times", "0,1e-3"], "--contact-times values must be > 0"),
        (["sweep", sc, "-o", tmp_path / "s", "--timestep-fractions", "2"], "--timestep-fractions values"),
        (["sweep", sc, "-o", tmp_path / "s", "--laws", '[{"law": "nope"}]'], "--laws .*nope"),
        (["settle", sc, "-o", afile], "exists and is not a directory"),
        (["settle", sc, "-o", tmp_path / "st", "--amplitudes", "nan"], r"amplitudes\[0\] = NaN: must be finite"),
        (["settle", sc, "-o", tmp_path / "st", "--workers", -1], "--workers must be >= 0, got -1"),
        (["settle", sc, "-o", tmp_path / "st", "--scheduler-file", tmp_path / "s.json", "--connect-timeout", 0],
         "--connect-timeout must be > 0"),
        (["analyze", tmp_path / "none.h5", "-o", tmp_path / "r"], "none.h5 does not exist"),
        (["compare", run_h5 / "run.h5", afile, "-o", tmp_path / "c"], "afile"),
        (["scene", tmp_path / "nope.toml"], "nope.toml"),
        (["verify", tmp_path / "none.h5"], "none.h5 does not exist"),
    ]
    for argv, expect in cases:
        rc, err = rc_err(capsys, *argv)
        assert rc == 2 and re.search(expect, err), (argv, err)
        assert "estimated" not in err, (argv, err)  # refused before the estimate, so before any work
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"], "bad input must leave nothing behind"
