"""The LIGGGHTS leg: the LAMMPS leg's contact, tap and measurements in LIGGGHTS 3.8.

Skipped where LIGGGHTS is not installed (setup.sh installs it as root with apt)."""
from __future__ import annotations

import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from validation.lammps_data import write_data_file
from validation.lammps_scene import validate_lammps_table

needs_liggghts = pytest.mark.needs_liggghts  # tests/conftest.py skips it, saying how to install


def _params(**kw):
    return validate_lammps_table({"contact_time": 1e-2, "timestep_fraction": 0.01, "overlap_check_every": 1, **kw},
                                 source="test")


@needs_liggghts
def test_a_wall_impact_has_the_lammps_legs_restitution_and_overlap(tmp_path):
    # one sphere falling onto the wall at 5 sqrt(g a): the same Hertz contact (E from LAMMPS' k)
    # must give the same largest overlap and, within the 2 % calibration standard, the same e
    from validation.calibration import lammps_collision
    from validation.liggghts_engine import run_liggghts_taps

    p, e, speed = _params(), 0.8, 5.0
    data = write_data_file(tmp_path / "one.data", np.array([[1.0, 1.0, 0.52]]), (2.0, 2.0),
                           velocities=np.array([[0.0, 0.0, -speed]]))
    s = run_liggghts_taps(data, 0.0, params=p, restitution=e, taps=1, interval=0.05, workdir=tmp_path / "w")
    from validation.liggghts_engine import _read_dump

    x, v = _read_dump(tmp_path / "w" / "tap_1.dump", 1)
    z, vz = x[0, 2], v[0, 2]
    assert vz > 0 and z > 0.5  # bounced and left the wall
    # the rebound speed at the wall from the final state's energy (gravity 1)
    u_in = math.sqrt(speed ** 2 + 2.0 * 0.02)
    u_out = math.sqrt(vz ** 2 + 2.0 * (z - 0.5))
    ref = lammps_collision("wall", stiffness=p.stiffness, restitution=e, speed=speed, timestep=p.timestep)
    assert u_out / u_in == pytest.approx(e, rel=0.02)
    assert u_out / u_in == pytest.approx(ref.restitution_measured, rel=0.02)
    assert s.max_overlap[1] == pytest.approx(ref.max_overlap, rel=0.02)
    assert s.meta["engine"] == "liggghts" and "3.8" in s.meta["engine_version"]


@needs_liggghts
def test_a_head_on_pair_has_the_lammps_legs_restitution(tmp_path):
    from validation.calibration import lammps_collision
    from validation.liggghts_engine import _read_dump, run_liggghts_taps

    p, e, speed = _params(), 0.7, 4.0
    x = np.array([[1.0, 2.0, 5.0], [2.02, 2.0, 5.0]])      # 0.02 apart, far above the wall
    v = np.array([[speed / 2, 0.0, 0.0], [-speed / 2, 0.0, 0.0]])
    data = write_data_file(tmp_path / "two.data", x, (6.0, 4.0), velocities=v)
    run_liggghts_taps(data, 0.0, params=p, restitution=e, taps=1, interval=0.05, workdir=tmp_path / "w")
    _, v1 = _read_dump(tmp_path / "w" / "tap_1.dump", 2)
    measured = (v1[1, 0] - v1[0, 0]) / speed
    ref = lammps_collision("pair", stiffness=p.stiffness, restitution=e, speed=speed, timestep=p.timestep)
    assert measured == pytest.approx(e, rel=0.02) and measured == pytest.approx(ref.restitution_measured, rel=0.02)


@needs_liggghts
def test_a_bed_is_tapped_as_the_lammps_leg_taps_it_and_settling_by_kinetic_energy_ends_early(tmp_path):
    from validation.lammps_engine import run_lammps_taps
    from validation.liggghts_engine import run_liggghts_taps

    rng = np.random.default_rng(5)
    grid = np.array([[0.6 + 1.1 * i, 0.6 + 1.1 * j, 0.5 + 1.05 * k] for i in range(3) for j in range(3) for k in range(3)])
    grid[:, :2] += rng.uniform(-0.02, 0.02, (len(grid), 2))
    data = write_data_file(tmp_path / "bed.data", grid, (3.3, 3.3))
    p = _params(timestep_fraction=0.05, overlap_check_every=5, settle="kinetic_energy",
                settle_kinetic_energy=1e-4, settle_check_interval=0.5)
    kw = dict(params=p, restitution=0.5, taps=2, interval=40.0, layer_height=1.0)
    lig = run_liggghts_taps(data, 2.0, **kw)
    lmp = run_lammps_taps(data, 2.0, **kw)
    assert np.array_equal(lig.tapped, lmp.tapped) and lig.tapped[1] == 9  # the bottom layer, both
    assert lig.volumes[0] == lmp.volumes[0] and lig.bulk_volumes[0] == lmp.bulk_volumes[0]
    steps = round(40.0 / p.timestep)
    assert 0 < lig.steps[1] < steps and 0 < lmp.steps[1] < steps  # settled before the interval ended
    assert np.all(lig.kinetic_energy[1:] / 27 < 1e-4)
    # a settled simple-cubic stack stays one: both engines end near the same bed
    assert lig.bulk_volumes[1:] == pytest.approx(lmp.bulk_volumes[1:], rel=0.02)


@needs_liggghts
def test_overlap_sampling_leaves_the_liggghts_trajectory_bitwise(tmp_path):
    # fix ave/histo samples the overlap without touching the state: every 3 steps must give
    # the every-step run's volumes bitwise and a sampled maximum no larger than its
    from validation.liggghts_engine import run_liggghts_taps

    grid = np.array([[0.6 + 1.1 * i, 0.6 + 1.1 * j, 0.5 + 1.05 * k] for i in range(3) for j in range(3) for k in range(3)])
    data = write_data_file(tmp_path / "bed.data", grid, (3.3, 3.3))
    runs = [run_liggghts_taps(data, 2.0, params=_params(timestep_fraction=0.05, overlap_check_every=k),
                              restitution=0.5, taps=1, interval=3.0, layer_height=1.0) for k in (1, 3)]
    np.testing.assert_array_equal(runs[0].volumes, runs[1].volumes)
    np.testing.assert_array_equal(runs[0].bulk_volumes, runs[1].bulk_volumes)
    assert 0 < runs[1].max_overlap[1] <= runs[0].max_overlap[1]


@needs_liggghts
def test_liggghts_errors_are_surfaced_with_its_message(tmp_path):
    from validation.liggghts_engine import LiggghtsError, run_liggghts_taps

    bad = tmp_path / "bad.data"
    bad.write_text("# not a bed\n\n2 atoms\n1 atom types\n\n0 2 xlo xhi\n0 2 ylo yhi\n0 2 zlo zhi\n\n"
                   "Atoms\n\n1 1 1 1.9 0.5 0.5 0.5\n")  # one atom of two
    with pytest.raises(ValueError, match="bad.data: expected 2 atoms, found 1"):
        run_liggghts_taps(bad, 1.0, params=_params(), restitution=0.8, taps=1, interval=0.1)
    # a file LIGGGHTS itself refuses: its ERROR line is the message
    lost = write_data_file(tmp_path / "lost.data", np.array([[1.0, 1.0, 0.5]]), (2.0, 2.0))
    text = lost.read_text().replace("1 atom types", "2 atom types")
    lost.write_text(text)
    with pytest.raises(LiggghtsError, match="ERROR"):
        run_liggghts_taps(lost, 0.0, params=_params(), restitution=0.8, taps=1, interval=0.1)
    with pytest.raises(LiggghtsError, match="within 0.01 s"):
        data = write_data_file(tmp_path / "one.data", np.array([[1.0, 1.0, 0.5]]), (2.0, 2.0))
        run_liggghts_taps(data, 0.0, params=_params(), restitution=0.8, taps=1, interval=50.0, timeout=0.01)
    with pytest.raises(LiggghtsError, match="Hertz contact only"):
        run_liggghts_taps(data, 0.0, params=validate_lammps_table({"contact_model": "hooke", "contact_time": 1e-2},
                                                                  source="t"), restitution=0.8, taps=1, interval=1.0)


def test_a_missing_liggghts_says_how_to_install_it(monkeypatch, tmp_path):
    from validation.liggghts_engine import LiggghtsMissing, find_liggghts

    monkeypatch.setenv("TAPSUITE_LIGGGHTS", str(tmp_path / "nowhere"))
    with pytest.raises(LiggghtsMissing, match="apt-get install -y liggghts"):
        find_liggghts()


def _pair_restitution(tmp_path, p, speed):
    from validation.liggghts_engine import _read_dump, run_liggghts_taps

    x = np.array([[1.0, 2.0, 5.0], [2.02, 2.0, 5.0]])
    v = np.array([[speed / 2, 0.0, 0.0], [-speed / 2, 0.0, 0.0]])
    data = write_data_file(tmp_path / "two.data", x, (6.0, 4.0), velocities=v)
    run_liggghts_taps(data, 0.0, params=p, restitution=math.nan, taps=1, interval=0.05, workdir=tmp_path / "w")
    _, v1 = _read_dump(tmp_path / "w" / "tap_1.dump", 2)
    return (v1[1, 0] - v1[0, 0]) / speed


@needs_liggghts
@pytest.mark.parametrize("speed", [1.0, 4.0])
def test_the_viscoelastic_contact_is_lammps_viscoelastic_contact(tmp_path, speed):
    # LIGGGHTS' hertz/stiffness (gamman M* sqrt(R* delta) v_n) is LAMMPS' hertz with damping
    # viscoelastic (eta_n0 a m_eff v_n): with kn = k and gamman = eta_n0, the same e to
    # rounding (measured: 13 digits), at a speed-dependent e that the constant-e contact lacks
    from validation.calibration import lammps_collision

    p = _params(damping="viscoelastic", damping_coefficient=3000.0)
    measured = _pair_restitution(tmp_path, p, speed)
    ref = lammps_collision("pair", stiffness=p.stiffness, restitution=0.5, speed=speed, timestep=p.timestep,
                           damping="viscoelastic", damping_coefficient=3000.0, gap=0.02)
    assert measured == pytest.approx(ref.restitution_measured, rel=1e-9)
    assert 0.6 < measured < 0.8


@needs_liggghts
def test_the_viscoelastic_wall_has_the_pairs_e(tmp_path):
    # the wall is atom type 2 with the wall's eta_n0 (eta 2^(-4/5)); a sphere falling onto it
    # under gravity (which acts during the 0.01 contact: ~1e-3 on e) rebounds with the pairs' e
    from validation.liggghts_engine import _read_dump, run_liggghts_taps

    p, speed = _params(damping="viscoelastic", damping_coefficient=3000.0), 4.0
    data = write_data_file(tmp_path / "one.data", np.array([[1.0, 1.0, 0.52]]), (2.0, 2.0),
                           velocities=np.array([[0.0, 0.0, -speed]]))
    run_liggghts_taps(data, 0.0, params=p, restitution=math.nan, taps=1, interval=0.05, workdir=tmp_path / "w")
    x, v = _read_dump(tmp_path / "w" / "tap_1.dump", 1)
    wall = math.sqrt(v[0, 2] ** 2 + 2.0 * (x[0, 2] - 0.5)) / math.sqrt(speed ** 2 + 2.0 * 0.02)
    assert wall == pytest.approx(_pair_restitution(tmp_path, p, speed), abs=2e-3)


@needs_liggghts
@pytest.mark.parametrize("speed", [0.01, 0.3, 10.0])
def test_the_constant_e_contact_is_lammps_contact_to_rounding(tmp_path, speed):
    # LAMMPS' hertz with damping coeff_restitution and LIGGGHTS' hertz with
    # coefficientRestitution (E from k) are one force law: the same e, to 1e-10, from a
    # settling rattle to the fastest tap, at the legs' own timestep (measured: 5e-11 at
    # u = 0.01, below 1e-12 above); so two DEM stores of one scene differ only through chaos
    from validation.calibration import lammps_collision
    from validation.liggghts_engine import _read_dump, run_liggghts_taps

    p = validate_lammps_table({"contact_time": 1e-2, "timestep_fraction": 0.05}, source="test")
    gap = min(0.02, 2 * speed * p.contact_time_at(speed))
    x = np.array([[1.0, 2.0, 5.0], [2.0 + gap, 2.0, 5.0]])
    v = np.array([[speed / 2, 0.0, 0.0], [-speed / 2, 0.0, 0.0]])
    data = write_data_file(tmp_path / "two.data", x, (6.0, 4.0), velocities=v)
    run_liggghts_taps(data, 0.0, params=p, restitution=0.5, taps=1,
                      interval=2 * gap / speed + 3 * p.contact_time_at(speed), workdir=tmp_path / "w")
    _, v1 = _read_dump(tmp_path / "w" / "tap_1.dump", 2)
    ref = lammps_collision("pair", stiffness=p.stiffness, restitution=0.5, speed=speed, timestep=p.timestep, gap=gap)
    assert (v1[1, 0] - v1[0, 0]) / speed == pytest.approx(ref.restitution_measured, rel=1e-9)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_a_liggghts_child_does_not_outlive_a_killed_worker():
    """An interrupted run kills its pool workers without cleanup; the LIGGGHTS each started must
    stop with it, not finish its taps as an orphan. A stand-in worker starts a long child the way
    the engine starts LIGGGHTS, and is killed (SIGKILL: no handler runs)."""
    worker = subprocess.Popen(
        [sys.executable, "-c", "import sys; from validation.liggghts_engine import run_tied; "
                               "run_tied(['sleep', '60'])"],
        cwd=Path(__file__).resolve().parents[1])
    try:
        children = Path(f"/proc/{worker.pid}/task/{worker.pid}/children")
        deadline = time.monotonic() + 30
        while not children.read_text().split() and time.monotonic() < deadline:
            time.sleep(0.05)
        child = int(children.read_text().split()[0])
        worker.kill()
        worker.wait()
        deadline = time.monotonic() + 10
        while _alive(child) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _alive(child), "the child outlived its killed parent"
    finally:
        worker.kill()


def _alive(pid: int) -> bool:
    """Running, not merely a zombie waiting to be reaped."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False
