"""`tapsuite analyze` on external data (CSV), as an experimentalist would use it."""
import csv
import json

import numpy as np

from tapsuite.cli import main


def write_csvs(tmp_path):
    rng = np.random.default_rng(3)
    ens, traj = tmp_path / "ens.csv", tmp_path / "traj.csv"
    with open(ens, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["amplitude", "replica", "tap", "volume"])
        for a in (4.0, 6.0):
            for r in range(200):
                for t in range(12):
                    w.writerow([a, r, t, 100 + a + 3 * np.exp(-t / 2) * rng.normal() + 0.5 * rng.normal()])
    with open(traj, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["amplitude", "tap", "volume"])
        x = 0.0
        for t in range(2000):
            x = 0.8 * x + 0.3 * rng.normal()
            w.writerow([6.0, t, 106 + x])
    return ens, traj


def test_analyze_csv_with_trajectory_and_phi(tmp_path):
    ens, traj = write_csvs(tmp_path)
    out = tmp_path / "report"
    assert main(["analyze", str(ens), "-o", str(out), "--trajectory-csv", str(traj),
                 "--n-particles", "100", "-K", "5"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert sorted(summary["amplitudes"]) == [4.0, 6.0]
    assert "6.0" in summary["ergodicity"]
    assert summary["convergence"]["6.0"]["mean_phi"] is not None  # phi needs --n-particles
    assert (out / "report.html").is_file()


def test_analyze_csv_with_wrong_columns_is_a_clear_error(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("amp,rep,tap,vol\n1,0,0,100\n")
    assert main(["analyze", str(bad), "-o", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert "bad.csv" in err and "amplitude" in err
