"""The engine against analytic results: free flight, bounces, binary collisions."""
import math

import numpy as np
import pytest

from edmd import Restitution, Simulation


def one_sphere(h: float, restitution=None) -> Simulation:
    """A sphere dropped from rest with its centre h above the contact height 1/2."""
    return Simulation(np.array([[1.0, 1.0, 0.5 + h]]), np.zeros((1, 3)), (3.0, 3.0, None), wall=True,
                      gravity=1.0, restitution=restitution)


def test_elastic_bounce_conserves_energy_and_period():
    h = 2.0
    sim = one_sphere(h)
    e0 = sim.energy
    fall = math.sqrt(2 * h)  # g = 1
    sim.record_events(100_001)
    sim.advance(fall * (2 * 100_000 + 0.5))  # 1e5 bounces and a bit
    t, kij = sim.event_log()
    assert len(t) == 100_000 and np.all(kij[:, 0] == 2)
    # 1e-12: each bounce time is an exact root of a parabola re-based at the previous bounce;
    # rounding accumulates as a random walk of ~1e-16 per bounce, far below 1e-12 in 1e5 bounces.
    assert abs(sim.energy - e0) <= 1e-12 * e0
    k = np.arange(len(t))
    np.testing.assert_allclose(t, fall * (2 * k + 1), rtol=1e-12, atol=0)
    np.testing.assert_allclose(np.diff(t), 2 * math.sqrt(2 * h), rtol=1e-12)


def test_constant_restitution_apex_heights():
    e, h0 = 0.8, 3.0
    sim = one_sphere(h0, Restitution("constant", e=e))
    sim.record_events(22)
    # bounces accumulate at t = sqrt(2 h0) (1 + 2 e / (1 - e)) = 22.05: stop short of the collapse
    sim.advance(21.95)
    t, _ = sim.event_log()
    # between bounces k and k+1 the flight lasts 2 v_k / g, so the apex is g dt^2 / 8
    apex = np.diff(t[:22]) ** 2 / 8.0
    expected = e ** (2 * np.arange(1, 22)) * h0
    # 1e-10: event times are O(10) with ~1e-15 absolute rounding; dt^2 loses no more than 1e-13
    np.testing.assert_allclose(apex[:20], expected[:20], rtol=1e-10)


@pytest.mark.parametrize("e", [1.0, 0.7, 0.3])
def test_head_on_collision(e):
    v = np.array([[0.8, 0.0, 0.0], [-0.5, 0.0, 0.0]])
    pos = np.array([[2.0, 3.0, 3.0], [4.0, 3.0, 3.0]])
    sim = Simulation(pos, v, (8.0, 8.0, 8.0), restitution=Restitution("constant", e=e))
    sim.advance(3.0)
    assert sim.event_counts["pair"] == 1
    u = v[0, 0] - v[1, 0]
    vcm = v[:, 0].mean()
    expected = np.array([vcm - e * u / 2, vcm + e * u / 2])
    np.testing.assert_allclose(sim.velocities[:, 0], expected, rtol=0, atol=1e-14)
    np.testing.assert_allclose(sim.velocities.sum(axis=0), v.sum(axis=0), atol=1e-14)
    # contact happened at t = 1 / 1.3 (gap 1 closing at speed 1.3)
    np.testing.assert_allclose(sim.positions[1, 0] - sim.positions[0, 0],
                               1.0 + e * u * (3.0 - 1.0 / 1.3), rtol=1e-13)


@pytest.mark.parametrize("e", [1.0, 0.6])
def test_oblique_collision(e):
    b = 0.6  # impact parameter
    pos = np.array([[2.0, 3.0, 3.0], [5.0, 3.0 + b, 3.0]])
    v = np.array([[1.0, 0.2, -0.1], [0.0, 0.2, -0.1]])
    sim = Simulation(pos, v, (9.0, 9.0, 9.0), restitution=Restitution("constant", e=e))
    tc = 3.0 - math.sqrt(1 - b * b)  # x-gap at contact is sqrt(1 - b^2)
    sim.advance(tc + 0.25)
    n = np.array([-math.sqrt(1 - b * b), -b, 0.0])  # from sphere 1 to sphere 0 at contact
    vn = (v[0] - v[1]) @ n
    dv = -(1 + e) / 2 * vn * n
    np.testing.assert_allclose(sim.velocities, [v[0] + dv, v[1] - dv], rtol=0, atol=1e-14)
    np.testing.assert_allclose(sim.velocities.sum(axis=0), v.sum(axis=0), atol=1e-14)
    # energy: elastic keeps it, inelastic loses (1 - e^2) of the normal relative energy / 4
    ke0 = 0.5 * np.sum(v * v)
    np.testing.assert_allclose(sim.kinetic_energy, ke0 - (1 - e * e) * vn * vn / 4, rtol=1e-14)


def test_restitution_laws_values():
    assert Restitution("threshold", e=0.5, u_c=0.1).coefficient(0.05) == 1.0
    assert Restitution("threshold", e=0.5, u_c=0.1).coefficient(0.2) == 0.5
    law = Restitution("power", e0=0.5, u0=2.0, p=3.0)
    assert law.coefficient(1.0) == pytest.approx(1 - 0.5 / 8)
    assert law.coefficient(5.0) == 0.5
    assert Restitution("tc", e=0.5, t_c=0.1).coefficient(1.0, recent=True) == 1.0


def test_power_law_bounce_follows_e_of_u():
    """One bounce at impact speed u leaves at e(u) u, for the velocity-dependent law."""
    law = Restitution("power", e0=0.4, u0=3.0, p=2.0)
    h = 1.5
    sim = one_sphere(h, law)
    fall = math.sqrt(2 * h)
    sim.advance(fall * 1.5)  # past the first bounce, before the second
    u = math.sqrt(2 * h)
    vz_after = sim.velocities[0, 2] + 1.0 * fall * 0.5  # undo gravity since the bounce
    np.testing.assert_allclose(vz_after, law.coefficient(u) * u, rtol=1e-13)


def test_single_sphere_inelastic_collapse_is_an_error_not_a_hang():
    """Constant e: infinitely many bounces before t* = sqrt(2 h)(1 + 2e/(1-e)); the engine says so."""
    from edmd import CollapseError

    sim = one_sphere(3.0, Restitution("constant", e=0.8))
    with pytest.raises(CollapseError, match=r"constant \(e=0.8\).*Spheres most involved.* 0 \("):
        sim.advance(60.0)
