"""Issue 14, items 7 and 8: analyses that cannot fail say "cannot tell", and every OS or
format error of `analyze`/`compare` (and bad input elsewhere) is named, exit 2 for bad
input and 1 for failures (docs/running.md), never a traceback or a confident word."""
import contextlib
import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from analysis.convergence import Convergence
from analysis.ergodicity import MIN_UNCORRELATED, Ergodicity
from analysis.io import DataError, VolumeData, load_volumes
from analysis.report import analyze
from analysis.store import StoreError, open_results
from tapsuite.cli import main
from tiny_scene import cli_scene

ROOT = Path(__file__).resolve().parents[1]
SCENE = cli_scene("bad-input")


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad-input")
    sc = d / "scene.toml"
    sc.write_text(SCENE)
    assert main(["run", "edmd", str(sc), "-o", str(d / "run.h5"), "--workers", "0", "-q"]) == 0
    assert main(["trajectory", "edmd", str(sc), "--amplitude", "2", "-o", str(d / "traj.h5"), "-q"]) == 0
    return d


def rc_err(capsys, *argv):
    rc = main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return rc, err


def ar(rng, shape, s=1.0, phi=0.7):
    x = np.empty(shape)
    x[..., 0] = rng.normal(size=shape[:-1])
    for t in range(1, shape[-1]):
        x[..., t] = phi * x[..., t - 1] + np.sqrt(1 - phi ** 2) * rng.normal(size=shape[:-1])
    return s * x


# ------------------------------------------------------------------ item 7: cannot tell
def test_one_replica_is_cannot_tell_not_converged_at_zero():
    v = 100 + ar(np.random.default_rng(1), (1, 30))
    c = Convergence(v, K=3).run().results
    assert c.verdict == "cannot tell" and not c.converged and c.I is None and not c.testable
    assert "eps* = 2.3" in c.reason and "cannot fail" in c.reason
    s = c.summary()
    assert s["verdict"] == "cannot tell" and s["I"] is None
    # with enough replicas the same kind of data does converge: the rule only removes powerless tests
    many = Convergence(100 + ar(np.random.default_rng(1), (400, 30)), K=3).run().results
    assert many.converged and many.verdict == "converged" and many.testable


def test_fewer_taps_than_k_is_cannot_tell():
    c = Convergence(100 + ar(np.random.default_rng(2), (200, 5)), K=10).run().results
    assert c.verdict == "cannot tell" and "only 4 taps" in c.reason


def test_a_three_tap_trajectory_is_not_ergodic():
    rng = np.random.default_rng(3)
    ens = 100 + rng.normal(size=500)
    r = Ergodicity(100 + rng.normal(size=3), ens).run().results
    assert r.outcome == "inconclusive" and r.verdict.startswith("inconclusive: too few independent samples")
    assert "fewer than 10 uncorrelated values" in r.verdict
    # a long trajectory from the same distribution is ergodic: the verdict is not always inconclusive
    long = Ergodicity(100 + rng.normal(size=3000), ens).run().results
    assert long.n_uncorrelated >= MIN_UNCORRELATED and long.outcome == "consistent with ergodic"


def test_report_with_one_replica_says_cannot_tell_in_every_format(tmp_path, capsys):
    rng = np.random.default_rng(4)
    ens = tmp_path / "one.csv"
    with open(ens, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["amplitude", "replica", "tap", "volume"])
        for t in range(30):
            w.writerow([2.0, 0, t, 100 + rng.normal()])
    rc, err = rc_err(capsys, "analyze", ens, "-o", tmp_path / "rep", "-K", 3)
    assert rc == 0, err
    s = json.loads((tmp_path / "rep" / "summary.json").read_text())
    assert s["convergence"]["2.0"]["verdict"] == "cannot tell" and s["convergence"]["2.0"]["I"] is None
    html = (tmp_path / "rep" / "report.html").read_text(encoding="utf-8")
    md = (tmp_path / "rep" / "report.md").read_text(encoding="utf-8")
    assert "cannot tell" in html and "cannot tell" in md
    assert "I = 0" not in html


def test_burn_in_beyond_the_trajectory_is_a_named_error_not_a_silent_cut(tmp_path):
    rng = np.random.default_rng(5)
    d = VolumeData(source="x.npz", measure="volume", amplitudes=[2.0],
                   ensembles={2.0: 100 + ar(rng, (300, 12))}, trajectories={2.0: 100 + ar(rng, (601,))})
    with pytest.raises(DataError, match=r"burn-in 100000 .* 601 taps"):
        analyze(d, K=3, burn_in=100000)
    s, _ = analyze(d, K=3, burn_in=599)  # the largest that leaves 2 taps: kept as given
    assert s["ergodicity"]["2.0"]["burn_in"] == 599
    assert s["ergodicity"]["2.0"]["verdict"].startswith("inconclusive: too few independent samples")
    # a scene's burn-in longer than a partial trajectory: skipped with a note, not cut
    d.trajectory_burn_in = 1000
    s, _ = analyze(d, K=3)
    assert s["ergodicity"] == {} and any("burn-in 1000" in n and "skipped" in n for n in s["notes"])


def test_cli_burn_in_beyond_the_data_and_negative_numbers_are_named(tmp_path, capsys):
    rng = np.random.default_rng(6)
    ens, traj = tmp_path / "e.csv", tmp_path / "t.csv"
    with open(ens, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["amplitude", "replica", "tap", "volume"])
        for r in range(50):
            for t in range(8):
                w.writerow([2.0, r, t, 100 + rng.normal()])
    with open(traj, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["amplitude", "tap", "volume"])
        for t in range(601):
            w.writerow([2.0, t, 100 + rng.normal()])
    rc, err = rc_err(capsys, "analyze", ens, "--trajectory-csv", traj, "-o", tmp_path / "r", "-K", 3,
                     "--burn-in", 100000)
    assert rc == 2 and "burn-in 100000" in err and "601 taps" in err
    assert not (tmp_path / "r").exists()  # no empty report folder left behind
    rc, err = rc_err(capsys, "analyze", ens, "-o", tmp_path / "r", "--n-particles", -5)
    assert rc == 2 and "--n-particles" in err and "-5" in err
    with pytest.raises(DataError, match="n_particles must be a positive integer"):
        load_volumes(ens, n_particles=-5)
    rc, err = rc_err(capsys, "analyze", ens, "-o", tmp_path / "r", "--burn-in", -1)
    assert rc == 2 and "--burn-in" in err


# ------------------------------------------------------------------ item 8: named errors
def test_analyze_and_compare_refuse_an_output_that_is_a_regular_file(files, tmp_path, capsys):
    f = tmp_path / "taken"
    f.write_text("keep me")
    for argv in (["analyze", files / "run.h5", "-o", f], ["compare", files / "run.h5", files / "run.h5", "-o", f]):
        rc, err = rc_err(capsys, *argv)
        assert rc == 2 and str(f) in err and "not a directory" in err
    assert f.read_text() == "keep me"


@contextlib.contextmanager
def read_only_dir(tmp_path):
    d = tmp_path / "ro"
    d.mkdir()
    if os.geteuid() == 0:
        if subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=1m", "tmpfs", str(d)],
                          capture_output=True).returncode != 0:
            pytest.skip("root, but cannot mount a read-only tmpfs here")
        try:
            yield d
        finally:
            subprocess.run(["umount", str(d)], check=True)
    else:
        d.chmod(0o555)
        try:
            yield d
        finally:
            d.chmod(0o755)


def test_analyze_and_compare_into_a_read_only_location_are_named(files, tmp_path, capsys):
    with read_only_dir(tmp_path) as ro:
        for out in (ro, ro / "report"):
            rc, err = rc_err(capsys, "analyze", files / "run.h5", "-o", out)
            assert rc == 2 and str(out) in err and ("Read-only" in err or "Permission" in err)
            rc, err = rc_err(capsys, "compare", files / "run.h5", files / "run.h5", "-o", out)
            assert rc == 2 and str(out) in err


def test_run_and_trajectory_into_a_read_only_location_are_bad_input(files, tmp_path, capsys):
    with read_only_dir(tmp_path) as ro:
        out = ro / "x.h5"
        for extra in ((), ("--force",), ("--resume",)):
            rc, err = rc_err(capsys, "run", "edmd", files / "scene.toml", "-o", out, "-q", *extra)
            assert rc == 2 and str(out) in err and "writable location" in err, err
        rc, err = rc_err(capsys, "trajectory", "edmd", files / "scene.toml", "--amplitude", "2", "-o", out, "-q")
        assert rc == 2 and "writable location" in err
        assert list(ro.iterdir()) == []


def test_run_force_onto_a_directory_is_bad_input(files, tmp_path, capsys):
    d = tmp_path / "adir"
    d.mkdir()
    rc, err = rc_err(capsys, "run", "edmd", files / "scene.toml", "-o", d, "--force", "-q")
    assert rc == 2 and f"{d} is a directory" in err
    assert d.is_dir() and list(d.iterdir()) == []


def test_compare_of_a_trajectory_only_file_is_named(files, tmp_path, capsys):
    rc, err = rc_err(capsys, "compare", files / "run.h5", files / "traj.h5", "-o", tmp_path / "c")
    assert rc == 2 and "traj.h5" in err and "trajectory-only" in err
    assert "tail must lie" not in err and not (tmp_path / "c").exists()


def test_a_corrupted_superblock_names_the_file(files, tmp_path, capsys):
    good = (files / "run.h5").read_bytes()
    for off in (24, 40):  # base address, end-of-file address of the superblock
        bad = tmp_path / f"super{off}.h5"
        b = bytearray(good)
        b[off:off + 8] = b"\xff" * 8
        bad.write_bytes(bytes(b))
        rc, err = rc_err(capsys, "analyze", bad, "-o", tmp_path / "r")
        assert rc == 2 and str(bad) in err
        rc, err = rc_err(capsys, "compare", bad, files / "run.h5", "-o", tmp_path / "c")
        assert rc == 2 and str(bad) in err


def test_damage_anywhere_in_the_metadata_is_a_store_error_naming_the_file(files, tmp_path):
    """Bytes past the superblock (object headers, B-trees): every reader error names the file."""
    good = (files / "run.h5").read_bytes()
    seen = 0
    for off in range(96, 1200, 24):
        b = bytearray(good)
        b[off:off + 8] = b"\xff" * 8
        p = tmp_path / "d.h5"
        p.write_bytes(bytes(b))
        try:
            r = open_results(p)
            for a in r.amplitudes:
                r.volumes(a), r.completed(a)
            for a in r.trajectory_amplitudes:
                r.trajectory(a)
        except StoreError as exc:
            assert str(p) in str(exc)
            seen += 1
        except KeyError:
            pass  # a name the damage changed: the documented KeyError of a missing amplitude
    assert seen > 0


def test_csv_with_only_tap_0_is_named(tmp_path, capsys):
    p = tmp_path / "tap0.csv"
    p.write_text("amplitude,replica,tap,volume\n" + "".join(f"2.0,{r},0,{100 + r}\n" for r in range(5)))
    rc, err = rc_err(capsys, "analyze", p, "-o", tmp_path / "r")
    assert rc == 2 and "tap0.csv" in err and "only tap 0" in err
    assert "log-scaled" not in err


def test_csv_with_one_huge_replica_index_is_refused_with_the_estimate(tmp_path, capsys):
    p = tmp_path / "huge.csv"
    p.write_text("amplitude,replica,tap,volume\n2.0,0,0,100\n2.0,0,1,99\n2.0,1000000000,0,100\n"
                 "2.0,1000000000,1,99\n")
    rc, err = rc_err(capsys, "analyze", p, "-o", tmp_path / "r")
    assert rc == 2 and "huge.csv" in err and "1000000001 replicas" in err and "GiB" in err


@pytest.mark.parametrize("amps, match", [
    (np.array(["a", "b"]), "must hold numbers"),
    (np.array([1.0, np.nan]), "finite"),
])
def test_npz_with_string_or_nan_amplitudes_is_named(tmp_path, capsys, amps, match):
    p = tmp_path / "bad.npz"
    np.savez(p, amplitudes=amps, volumes=100 + np.random.default_rng(0).normal(size=(2, 20, 6)))
    rc, err = rc_err(capsys, "analyze", p, "-o", tmp_path / "r")
    assert rc == 2 and "bad.npz" in err and "amplitudes" in err and match in err


def test_trajectory_lammps_is_bad_input_exit_2(files, tmp_path, capsys):
    rc, err = rc_err(capsys, "trajectory", "lammps", files / "scene.toml", "--amplitude", "2",
                     "-o", tmp_path / "t.h5")
    assert rc == 2 and "edmd engine only" in err and not (tmp_path / "t.h5").exists()


def test_out_snapshots_existing_as_a_file_is_named_and_leaves_no_empty_h5(tmp_path, capsys):
    sc = tmp_path / "snap.toml"
    sc.write_text(SCENE + "[snapshots]\nevery = 2\nreplicas = [0]\n")
    (tmp_path / "out.snapshots").write_text("not a folder")
    rc, err = rc_err(capsys, "run", "edmd", sc, "-o", tmp_path / "out.h5", "--workers", "0", "-q")
    assert rc == 2 and "out.snapshots" in err and "not a directory" in err
    assert not (tmp_path / "out.h5").exists()
    assert (tmp_path / "out.snapshots").read_text() == "not a folder"


def test_run_resume_on_a_trajectory_only_file_is_bad_input_exit_2(files, tmp_path, capsys):
    import shutil

    t = tmp_path / "traj.h5"
    shutil.copy(files / "traj.h5", t)
    before = t.read_bytes()
    rc, err = rc_err(capsys, "run", "edmd", files / "scene.toml", "-o", t, "--workers", "0", "-q", "--resume")
    assert rc == 2 and "trajectory-only" in err and str(t) in err
    assert t.read_bytes() == before


def test_analyze_of_a_trajectory_only_file_is_named(files, tmp_path, capsys):
    rc, err = rc_err(capsys, "analyze", files / "traj.h5", "-o", tmp_path / "r")
    assert rc == 2 and "traj.h5" in err and "trajectory-only" in err and not (tmp_path / "r").exists()
