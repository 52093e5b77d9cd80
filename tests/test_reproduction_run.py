"""studies/reproduction/run.py's stop rule: the run ends once the planned replicas are complete
at every amplitude (the N = 250 part stops at 40 of its scene's 96, the N = 1000 part at 6 of 12)."""
import importlib.util
from pathlib import Path

import numpy as np

from analysis.store import ResultsStore

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("reproduction_run", ROOT / "studies" / "reproduction" / "run.py")
run = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(run)


def _store(path, done):
    """A store of 2 amplitudes x 3 replicas x 2 taps with the (amplitude, replica) units ``done``."""
    with ResultsStore.create(path, scene_text="# test\n", engine="edmd", engine_version="0", amplitudes=[1.0, 2.0],
                             replicas=3, taps=2, seeds=np.arange(3, dtype=np.uint64), n_particles=10,
                             box_lengths=(3.0, 3.0)) as st:
        for a, r in done:
            v = np.array([10.0, 9.0, 9.5])
            st.write_replica(a, r, volumes=v, bulk_volumes=0.9 * v, kinetic_energy=np.zeros(3),
                             events=np.zeros(3, np.int64))
    return path


def test_the_run_stops_only_when_the_first_replicas_are_complete_at_every_amplitude(tmp_path):
    p = _store(tmp_path / "s.h5", [(1.0, 0), (2.0, 0), (1.0, 1), (2.0, 1), (1.0, 2)])
    assert run.first_replicas_done(p, 2)
    assert not run.first_replicas_done(p, 3)             # replica 2 is missing at A = 2
    q = _store(tmp_path / "gap.h5", [(1.0, 0), (2.0, 0), (1.0, 2), (2.0, 2)])
    assert not run.first_replicas_done(q, 2)             # replica 1 missing: not "any 2 replicas"
    assert not run.first_replicas_done(tmp_path / "none.h5", 1)
    assert run.PARTS["n250"][3] == 40 and run.PARTS["n1000"][3] == 6   # the README's plan


def test_a_unit_that_fails_stops_the_run_one_replica_past_the_plan(tmp_path):
    # replica 1 at A = 2 missing (failed) while tapsuite went on: nothing to report until
    # replica 2, the first beyond a plan of 2, is complete at every amplitude
    p = _store(tmp_path / "f.h5", [(1.0, 0), (2.0, 0), (1.0, 1), (1.0, 2)])
    assert run.failed_below(p, 2) == []                  # replica 2 still running at A = 2
    q = _store(tmp_path / "g.h5", [(1.0, 0), (2.0, 0), (1.0, 1), (1.0, 2), (2.0, 2)])
    assert run.failed_below(q, 2) == [(2.0, 1)]
    assert run.failed_below(q, 3) == []                  # no replica beyond a plan of 3 in a 3-replica store
    full = _store(tmp_path / "h.h5", [(a, r) for r in range(3) for a in (1.0, 2.0)])
    assert run.failed_below(full, 2) == []               # nothing missing
    assert run.failed_below(tmp_path / "none.h5", 1) == []
