"""The engine conformance suite: every engine of tapsuite.engines.ENGINES keeps the same promises.

Run by the one runner (edmd.ensemble.run_ensemble) on one tiny scene that every engine can
run (a [lammps] table with a Hertz contact for the soft-sphere engines), each engine

* records itself in the store: its name, version and extra per-tap fields;
* never overwrites a file without --resume or --force (the file stays bitwise as it was);
* resumes bitwise: an interrupted run, continued, holds the numbers of an uninterrupted one;
* refuses to resume another scene's file or another engine's file, leaving it untouched;
* leaves, on Ctrl-C (a real SIGINT), a file that says how far it got and that resumes bitwise.

An engine that is not installed here is skipped with the reason (LIGGGHTS: apt-get install -y
liggghts; setup.sh does as root). Adding an engine to the registry adds it here.
"""
from __future__ import annotations

import dataclasses
import importlib.util
import os
import shutil
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from analysis.store import StoreError, open_results
from edmd.ensemble import Interrupted, OutputExistsError, run_ensemble
from edmd.scene import Scene
from tapsuite.engines import ENGINES, get_engine

# 20 spheres in one shallow layer, 2 amplitudes x 2 replicas x 2 taps: a few seconds per engine. The
# tc law (inelastic only in contacts shorter than t_c) keeps the hard spheres from inelastic collapse;
# the soft-sphere engines use its e as their one constant e.
SCENE = """\
name = "conformance"
[system]
n_particles = 20
phi_initial = 0.2
[restitution]
law = "tc"
e = 0.8
t_c = 0.001
[preparation]
equilibration_collisions_per_particle = 10
settle_time = 5.0
[settling]
rule = "fixed"
[tapping]
amplitudes = [2.0, 3.0]
interval = 2.0
taps = 2
[ensemble]
replicas = 2
seed = 31
[lammps]
contact_model = "hertz"
contact_time = 1e-2
timestep_fraction = 0.05
restitution = 0.8
"""


def _missing(name: str) -> str | None:
    """Why engine ``name`` cannot run here, or None."""
    if name in ("lammps", "liggghts") and importlib.util.find_spec("lammps") is None:
        return "the LAMMPS Python module is not installed (pip install 'tapsuite[lammps]'; setup.sh does)"
    if name == "liggghts" and not (os.environ.get("TAPSUITE_LIGGGHTS") or shutil.which("liggghts")):
        return "LIGGGHTS is not installed: apt-get install -y liggghts (setup.sh does as root)"
    return None


#: the markers of tests/conftest.py skip an engine that is not installed, saying how to install it
_NEEDS = {"lammps": (pytest.mark.needs_lammps,), "liggghts": (pytest.mark.needs_lammps, pytest.mark.needs_liggghts)}
ENGINE_PARAMS = [pytest.param(n, marks=_NEEDS.get(n, ())) for n in ENGINES]


def quiet(*_):
    pass


def scene(**over) -> Scene:
    s = Scene.loads(SCENE, source="conformance.toml")
    return s.with_overrides(**over) if over else s


def arrays(path, engine, sc):
    r = open_results(path)
    out = {}
    for a in sc.tapping.amplitudes:
        for f in engine.fields(sc):
            out[(a, f)] = r.extra(a, f) if f in engine.extra_fields(sc) else getattr(r, f)(a)
    return out


def assert_bitwise(x, y):
    assert x.keys() == y.keys()
    for k in x:
        assert x[k].dtype == y[k].dtype and np.array_equal(x[k], y[k]), k


def fingerprint(path):
    st = os.stat(path)
    return Path(path).read_bytes(), st.st_mtime_ns, st.st_size


@pytest.fixture(scope="module", params=ENGINE_PARAMS)
def engine(request):
    return get_engine(request.param)


@pytest.fixture(scope="module")
def reference(engine, tmp_path_factory):
    """An uninterrupted serial run of the scene by ``engine``."""
    out = tmp_path_factory.mktemp(f"ref-{engine.name}") / "ref.h5"
    summary = run_ensemble(scene(), out, engine=engine, quiet=True, log=quiet)
    return out, summary


@pytest.fixture
def default_sigint():
    """Python's own SIGINT handler, as in a terminal (a shell's background job has it ignored)."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


def test_the_store_records_the_engine_its_version_and_its_fields(engine, reference):
    out, summary = reference
    sc = scene()
    r = open_results(out)
    assert (r.engine, r.engine_version) == (engine.name, engine.version())
    assert tuple(r.extra_names) == tuple(engine.extra_fields(sc))
    assert r.scene_text == sc.to_toml() and np.array_equal(r.seeds, sc.replica_seeds())
    assert summary.units_run == 4 and summary.engine == engine.name and not summary.failures
    for a in sc.tapping.amplitudes:
        assert r.completed(a).all()
        assert r.volumes(a).shape == (2, 3) and np.isfinite(r.volumes(a)).all()
        assert r.events(a).dtype == np.int64 and np.all(r.events(a)[:, 1:] > 0)
    # every engine taps the same EDMD-prepared beds: tap 0 is the replica's bed
    from edmd.ensemble import prepare_scene_bed
    from edmd.scene import replica_seed

    for rep in range(2):
        bed = prepare_scene_bed(sc, replica_seed(sc.ensemble.seed, rep))
        assert r.volumes(2.0)[rep, 0] == pytest.approx(bed.volume, rel=1e-13)


def test_an_existing_file_is_never_overwritten(engine, reference, tmp_path):
    out = tmp_path / "keep.h5"
    out.write_bytes(Path(reference[0]).read_bytes())
    before = fingerprint(out)
    with pytest.raises(OutputExistsError, match=r"keep\.h5 already exists; pass --resume .* or --force"):
        run_ensemble(scene(), out, engine=engine, quiet=True, log=quiet)
    assert fingerprint(out) == before


def test_an_interrupted_run_resumes_bitwise(engine, reference, tmp_path):
    out = tmp_path / "part.h5"
    first = run_ensemble(scene(), out, engine=engine, quiet=True, stop_after=1, log=quiet)
    assert first.units_run == 1
    second = run_ensemble(scene(), out, engine=engine, resume=True, quiet=True, log=quiet)
    assert second.units_done_before == 1 and second.units_run == 3
    assert_bitwise(arrays(out, engine, scene()), arrays(reference[0], engine, scene()))
    assert run_ensemble(scene(), out, engine=engine, resume=True, quiet=True, log=quiet).units_run == 0


def test_resuming_another_scenes_file_is_refused_and_leaves_it(engine, reference, tmp_path):
    out = tmp_path / "other.h5"
    out.write_bytes(Path(reference[0]).read_bytes())
    before = fingerprint(out)
    with pytest.raises(StoreError, match=r"cannot resume .*other\.h5: it holds a different scene"):
        run_ensemble(scene(taps=3), out, engine=engine, resume=True, quiet=True, log=quiet)
    assert fingerprint(out) == before


def test_resuming_another_engines_file_is_refused_and_leaves_it(engine, reference, tmp_path):
    out = tmp_path / "theirs.h5"
    out.write_bytes(Path(reference[0]).read_bytes())
    before = fingerprint(out)
    others = [get_engine(n) for n in ENGINES if n != engine.name and _missing(n) is None]
    others.append(dataclasses.replace(engine, name=engine.name + "-impostor"))  # always there
    for other in others:
        with pytest.raises(StoreError, match=rf"cannot resume .*theirs\.h5: it holds a {engine.name} run, "
                                             rf"not {other.name}"):
            run_ensemble(scene(), out, engine=other, resume=True, quiet=True, log=quiet)
    assert fingerprint(out) == before


def test_a_file_with_other_per_tap_fields_is_refused(engine, reference, tmp_path):
    out = tmp_path / "fields.h5"
    out.write_bytes(Path(reference[0]).read_bytes())
    changed = dataclasses.replace(engine, extra_fields=lambda sc: ("something_else",))
    with pytest.raises(StoreError, match=r"cannot resume .*fields\.h5: it holds the per-tap fields"):
        run_ensemble(scene(), out, engine=changed, resume=True, quiet=True, log=quiet)


def test_ctrl_c_leaves_a_file_that_resumes_bitwise(engine, reference, tmp_path, default_sigint):
    calls = []

    def unit(*args):
        res = engine.run_unit(*args)
        calls.append(args[1:3])
        if len(calls) == 2:  # a real Ctrl-C, delivered while the second unit returns
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.1)
        return res

    out = tmp_path / "ctrl-c.h5"
    with pytest.raises(Interrupted, match=r"interrupted: 1 of 4 units are safely in .*ctrl-c\.h5; to finish") as info:
        run_ensemble(scene(), out, engine=dataclasses.replace(engine, run_unit=unit), quiet=True, log=quiet,
                     resume_hint="resume it")
    assert (info.value.done, info.value.total) == (1, 4)
    r = open_results(out)
    assert sum(int(r.completed(a).sum()) for a in scene().tapping.amplitudes) == 1
    s = run_ensemble(scene(), out, engine=engine, resume=True, quiet=True, log=quiet)
    assert s.units_done_before == 1 and s.units_run == 3
    assert_bitwise(arrays(out, engine, scene()), arrays(reference[0], engine, scene()))


def test_the_command_line_refuses_another_engines_file(engine, reference, tmp_path, capsys):
    # the case: `tapsuite run edmd ... -o lammps.h5 --resume` on a finished LAMMPS file
    from tapsuite.cli import EXIT_INPUT, main

    path = tmp_path / "conformance.toml"
    path.write_text(SCENE)
    out = tmp_path / "done.h5"
    out.write_bytes(Path(reference[0]).read_bytes())
    before = fingerprint(out)
    for other in (n for n in ENGINES if n != engine.name and _missing(n) is None):
        rc = main(["run", other, str(path), "-o", str(out), "--resume", "-q", "--workers", "0"])
        assert rc == EXIT_INPUT
        assert f"it holds a {engine.name} run, not {other}" in capsys.readouterr().err
    assert fingerprint(out) == before
