"""Growing an ensemble: `tapsuite run ... --reuse OTHER.h5` copies the units another run of
the same scene finished (edmd.ensemble.reuse_units) and computes only the rest, giving the
file an uninterrupted run of the larger ensemble gives."""

import re

import numpy as np
import pytest

from analysis.store import ResultsStore, open_results
from tapsuite.cli import main
from tiny_scene import cli_scene

FIELDS = ("volumes", "bulk_volumes", "kinetic_energy", "events")


def _rows(path):
    r = open_results(path)
    return {(a, f): getattr(r, f)(a) for a in r.amplitudes for f in FIELDS}


def test_a_grown_ensemble_is_bitwise_the_ensemble_run_at_once(tmp_path, capsys):
    small, big = tmp_path / "small.toml", tmp_path / "big.toml"
    small.write_text(cli_scene("ten"))
    big.write_text(cli_scene("forty").replace('name = "forty"', 'name = "forty"\ndescription = "grown"')
                   .replace("replicas = 2", "replicas = 4"))
    assert main(["run", "edmd", str(small), "-o", str(tmp_path / "small.h5"), "--workers", "0", "-q"]) == 0
    assert main(["run", "edmd", str(big), "-o", str(tmp_path / "whole.h5"), "--workers", "0", "-q"]) == 0
    capsys.readouterr()
    assert main(["run", "edmd", str(big), "-o", str(tmp_path / "grown.h5"), "--workers", "0", "-q",
                 "--reuse", str(tmp_path / "small.h5")]) == 0
    said = capsys.readouterr()
    out = said.out + said.err
    amps = open_results(tmp_path / "whole.h5").amplitudes
    assert f"units ({2 * len(amps)} more reused from" in out     # 2 of 4 replicas at every amplitude
    whole, grown = _rows(tmp_path / "whole.h5"), _rows(tmp_path / "grown.h5")
    assert whole.keys() == grown.keys()
    assert all(np.array_equal(whole[k], grown[k]) for k in whole)
    # the grown file keeps its own scene (replicas, name, description), not the reused one's
    assert open_results(tmp_path / "grown.h5").scene_text == open_results(tmp_path / "whole.h5").scene_text
    assert open_results(tmp_path / "grown.h5").scene_text != open_results(tmp_path / "small.h5").scene_text


@pytest.mark.parametrize("change, why", [
    (lambda t: t.replace("seed = 5", "seed = 6"), r"another scene .*'seed = 6' there, 'seed = 5' here"),
    (lambda t: t.replace("taps = 3", "taps = 2", 1), r"another scene .*'taps = 2' there, 'taps = 3' here"),
])
def test_a_run_of_another_scene_is_refused_before_any_file_is_written(tmp_path, capsys, change, why):
    scene, other = tmp_path / "a.toml", tmp_path / "b.toml"
    scene.write_text(cli_scene("a"))
    other.write_text(change(cli_scene("a")))
    assert main(["run", "edmd", str(other), "-o", str(tmp_path / "other.h5"), "--workers", "0", "-q"]) == 0
    capsys.readouterr()
    assert main(["run", "edmd", str(scene), "-o", str(tmp_path / "new.h5"), "--workers", "0", "-q",
                 "--reuse", str(tmp_path / "other.h5")]) == 2
    err = capsys.readouterr().err
    assert "--reuse" in err and "cannot reuse its units" in err
    assert re.search(why, err), err
    assert not (tmp_path / "new.h5").exists()


def test_units_this_code_does_not_reproduce_are_refused_and_nothing_is_copied(tmp_path, capsys):
    """The recomputed first unit must equal the source's bitwise: a source row changed in its
    last digit (as another version of the code would) is caught, and no unit is copied."""
    scene = tmp_path / "a.toml"
    scene.write_text(cli_scene("a"))
    src = tmp_path / "src.h5"
    assert main(["run", "edmd", str(scene), "-o", str(src), "--workers", "0", "-q"]) == 0
    r = open_results(src)
    a0 = r.amplitudes[0]
    rows = {f: getattr(r, f)(a0)[0] for f in FIELDS}
    rows["volumes"] = np.nextafter(rows["volumes"], np.inf)
    with ResultsStore.open_for_resume(src, scene_text=r.scene_text) as st:
        st.write_replica(a0, 0, **rows)
    capsys.readouterr()
    assert main(["run", "edmd", str(scene), "-o", str(tmp_path / "new.h5"), "--workers", "0", "-q",
                 "--reuse", str(src)]) == 2
    err = capsys.readouterr().err
    assert f"unit A={a0:g} replica 0, recomputed here, differs in volumes" in err and "nothing was copied" in err
    assert not (tmp_path / "new.h5").exists()          # the file this run created is gone


def test_the_output_itself_is_refused_as_its_own_source(tmp_path, capsys):
    scene = tmp_path / "a.toml"
    scene.write_text(cli_scene("a"))
    out = tmp_path / "a.h5"
    assert main(["run", "edmd", str(scene), "-o", str(out), "--workers", "0", "-q"]) == 0
    before = _rows(out)
    capsys.readouterr()
    assert main(["run", "edmd", str(scene), "-o", str(out), "--workers", "0", "-q", "--force",
                 "--reuse", str(out)]) == 2
    assert "that is the output file itself" in capsys.readouterr().err
    after = _rows(out)
    assert all(np.array_equal(before[k], after[k], equal_nan=True) for k in before)


def test_a_missing_reuse_file_is_named(tmp_path, capsys):
    scene = tmp_path / "a.toml"
    scene.write_text(cli_scene("a"))
    assert main(["run", "edmd", str(scene), "-o", str(tmp_path / "new.h5"), "--workers", "0", "-q",
                 "--reuse", str(tmp_path / "nope.h5")]) != 0
    assert "nope.h5: no such results file" in capsys.readouterr().err


def test_snapshots_of_reused_units_are_copied_and_a_unit_without_its_file_is_run(tmp_path, capsys):
    """A scene with [snapshots]: the reused units' frame files come from the other run's
    folder; a unit whose file is missing there is run (and writes it); every file and row is
    the one a single run writes."""
    snap = "[snapshots]\nevery = 1\nreplicas = [1]\n"
    small, big = tmp_path / "small.toml", tmp_path / "big.toml"
    small.write_text(cli_scene("s") + snap)
    big.write_text(cli_scene("s").replace("replicas = 2", "replicas = 3") + snap)
    for scene, out in ((small, "small.h5"), (big, "whole.h5")):
        assert main(["run", "edmd", str(scene), "-o", str(tmp_path / out), "--workers", "0", "-q"]) == 0
    files = sorted((tmp_path / "small.snapshots").iterdir())
    assert len(files) == 2                      # replica 1 at both amplitudes
    files[0].unlink()
    capsys.readouterr()
    assert main(["run", "edmd", str(big), "-o", str(tmp_path / "grown.h5"), "--workers", "0", "-q",
                 "--reuse", str(tmp_path / "small.h5")]) == 0
    said = capsys.readouterr()
    assert "3 edmd units (3 more reused from" in said.out + said.err    # 2 x 2 reusable, less the one without its file
    whole = sorted(p.name for p in (tmp_path / "whole.snapshots").iterdir())
    assert whole == sorted(p.name for p in (tmp_path / "grown.snapshots").iterdir())
    for name in whole:
        assert (tmp_path / "whole.snapshots" / name).read_bytes() == (tmp_path / "grown.snapshots" / name).read_bytes()
    w, g = _rows(tmp_path / "whole.h5"), _rows(tmp_path / "grown.h5")
    assert all(np.array_equal(w[k], g[k]) for k in w)


def test_a_table_the_engine_does_not_read_may_differ(tmp_path, capsys):
    """An EDMD run's [lammps] table is not its physics (as --resume allows): its units are reused."""
    small, big = tmp_path / "small.toml", tmp_path / "big.toml"
    small.write_text(cli_scene("s") + "[lammps]\ncontact_time = 1e-2\nrestitution = 0.8\n")
    big.write_text(cli_scene("s").replace("replicas = 2", "replicas = 3")
                   + "[lammps]\ncontact_time = 1e-3\nrestitution = 0.8\n")
    assert main(["run", "edmd", str(small), "-o", str(tmp_path / "small.h5"), "--workers", "0", "-q"]) == 0
    capsys.readouterr()
    assert main(["run", "edmd", str(big), "-o", str(tmp_path / "grown.h5"), "--workers", "0", "-q",
                 "--reuse", str(tmp_path / "small.h5")]) == 0
    said = capsys.readouterr()
    n = len(open_results(tmp_path / "small.h5").amplitudes)
    assert f"({2 * n} more reused from" in said.out + said.err
