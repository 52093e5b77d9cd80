"""Restitution calibration (acceptance 1): LAMMPS's wall and pair collisions return the
requested e, and the EDMD engine bounces a sphere to the same heights as LAMMPS within the
overlap correction."""

import numpy as np
import pytest

from validation import contact
from validation.calibration import (bounce_comparison, edmd_bounces, lammps_bounces,
                                    lammps_collision)

pytestmark = pytest.mark.needs_lammps  # tests/conftest.py skips these without LAMMPS

T_C = 1e-2                  # elastic pair contact time at unit speed, sqrt(a/g)
DT = T_C / 50               # fine enough that the integration error is far below 2 %
K_HERTZ = contact.stiffness_from_contact_time("hertz", T_C)
K_HOOKE = contact.stiffness_from_contact_time("hooke", T_C)


@pytest.mark.parametrize("geometry", ["wall", "pair"])
@pytest.mark.parametrize("e", [0.5, 0.8, 0.95])
@pytest.mark.parametrize("speed", [0.5, 2.0, 8.0])
def test_hertz_restitution_is_the_requested_e_at_every_speed(geometry, e, speed):
    r = lammps_collision(geometry, contact_model="hertz", stiffness=K_HERTZ, restitution=e,
                         speed=speed, timestep=DT)
    # acceptance 1: within 2 % (measured: within 0.6 % over this grid)
    assert abs(r.relative_error) < 0.02, r
    # damping only removes energy: the elastic closed form bounds the overlap
    assert r.max_overlap <= r.max_overlap_elastic
    # the contact lasts about the elastic time: damping lengthens it, by up to 9 % at
    # e = 0.5 (measured), less for larger e; +-1 step of resolution
    assert r.contact_time_elastic * 0.98 - DT <= r.contact_time <= r.contact_time_elastic * 1.10 + DT


@pytest.mark.parametrize("geometry", ["wall", "pair"])
def test_hooke_restitution(geometry):
    r = lammps_collision(geometry, contact_model="hooke", stiffness=K_HOOKE, restitution=0.8,
                         speed=2.0, timestep=DT)
    assert abs(r.relative_error) < 0.02, r


def test_pair_contact_time_is_the_scene_contact_time_at_the_reference_speed():
    r = lammps_collision("pair", stiffness=K_HERTZ, restitution=1.0, speed=1.0, timestep=DT)
    # elastic: the closed form is exact up to the timestep resolution
    assert r.contact_time == pytest.approx(T_C, abs=1.5 * DT)
    assert r.restitution_measured == pytest.approx(1.0, abs=2e-3)


@pytest.mark.parametrize("e", [0.6, 0.9])
def test_bounce_heights_match_edmd_within_the_overlap_correction(e):
    h0 = 2.5
    soft = lammps_bounces(height=h0, restitution=e, stiffness=K_HERTZ, timestep=DT, bounces=3)
    hard = edmd_bounces(height=h0, restitution=e, bounces=3)
    # the EDMD engine: exact hard-sphere apexes 1/2 + e^(2k) (h0 - 1/2), to float rounding
    expected = 0.5 + e ** (2 * np.arange(1, 4)) * (h0 - 0.5)
    np.testing.assert_allclose(hard.apex_heights, expected, rtol=1e-12)
    cmp = bounce_comparison(soft, hard, restitution=e)
    assert len(cmp.difference) == 3
    # the bound of bounce_comparison: sum of (overlap + v t_c) per contact so far
    assert cmp.within_bound, (cmp.difference, cmp.bound)
    # and the agreement is much closer than a diameter: a few overlaps at most
    assert np.all(np.abs(cmp.difference) < 4 * soft.max_overlaps.max())
