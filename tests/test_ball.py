"""Tests of the ball and its contact with the seat (drubble_gym.ball)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drubble_gym import Params
from drubble_gym import ball as bl
from drubble_gym import dynamics as dy
from drubble_gym import generated_dynamics as gen

P = Params()
MB = bl.DEFAULT_BALL_MASS


def _random_configuration(rng: np.random.Generator, approaching: bool = True):
    s = np.array([rng.uniform(-5, 5), rng.uniform(0.5, 2.0), rng.uniform(0.5, 2.5),
                  rng.uniform(-1.2, 1.2), *rng.uniform(-3, 3, 4)])
    offset = rng.uniform(-0.35, 0.35)
    phi = rng.uniform(0, 2 * math.pi)
    n = np.array([math.cos(phi), math.sin(phi)])
    v = rng.uniform(-15, 15, 2)
    seat_v = np.array(gen.seat_point_velocity(s, P.vector, offset))
    v_rel = (v - seat_v) @ n
    if (v_rel >= 0) == approaching:  # mirror the relative velocity along n
        v -= (2 * v_rel + (0.1 if approaching else -0.1)) * n
    return s, v, offset, n


def _normal_relative_velocity(s, v, offset, n) -> float:
    return float((v - np.array(gen.seat_point_velocity(s, P.vector, offset))) @ n)


def _energy(s, v, mb=MB) -> float:
    return gen.kinetic_energy(s, P.vector) + 0.5 * mb * float(v @ v)


@pytest.mark.parametrize("restitution", [0.0, 0.5, 0.8, 1.0])
def test_impact_conserves_momentum_and_reverses_normal_velocity(restitution):
    rng = np.random.default_rng(int(restitution * 10))
    for _ in range(200):
        s, v, offset, n = _random_configuration(rng)
        mb = rng.uniform(0.1, 2.0)
        before = _normal_relative_velocity(s, v, offset, n)
        assert before < 0
        momentum = bl.system_momentum(s, v, P, mb)
        s2, v2, impulse = bl.resolve_impact(s, v, offset, n, P, mb, restitution)
        assert impulse > 0
        np.testing.assert_array_equal(s2[:4], s[:4])  # an impulse changes velocities only
        # Linear momentum (both components, so also along the normal) is conserved.
        np.testing.assert_allclose(bl.system_momentum(s2, v2, P, mb), momentum,
                                   rtol=0, atol=1e-9 * (1 + np.abs(momentum).max()))
        # The ball's momentum changes by P n exactly.
        np.testing.assert_allclose(mb * (v2 - v), impulse * n, rtol=1e-12, atol=1e-12)
        after = _normal_relative_velocity(s2, v2, offset, n)
        assert after == pytest.approx(-restitution * before, rel=1e-9, abs=1e-9)
        e0, e1 = _energy(s, v, mb), _energy(s2, v2, mb)
        if restitution == 1.0:
            assert e1 == pytest.approx(e0, rel=1e-10)
        else:
            assert e1 < e0  # an inelastic impact loses energy


def test_no_impulse_when_separating():
    rng = np.random.default_rng(7)
    for _ in range(100):
        s, v, offset, n = _random_configuration(rng, approaching=False)
        assert _normal_relative_velocity(s, v, offset, n) > 0
        s2, v2, impulse = bl.resolve_impact(s, v, offset, n, P)
        assert impulse == 0.0
        np.testing.assert_array_equal(s2, s)
        np.testing.assert_array_equal(v2, v)


def test_seat_gap_geometry():
    s = dy.equilibrium(P, x=2.0)
    cx, cy = dy.seat_position(s, P)
    gap, offset, n = bl.seat_gap(s, (cx + 0.1, cy + 1.0), P, half_width=0.3)
    assert gap == pytest.approx(1.0 - bl.BALL_RADIUS)
    assert offset == pytest.approx(0.1)
    np.testing.assert_allclose(n, [0.0, 1.0], atol=1e-12)
    # Beyond the end of the seat the closest point is its end.
    gap, offset, n = bl.seat_gap(s, (cx + 0.3 + 0.3, cy + 0.4), P, half_width=0.3)
    assert offset == pytest.approx(0.3)
    assert gap == pytest.approx(0.5 - bl.BALL_RADIUS)
    np.testing.assert_allclose(n, [0.6, 0.8], atol=1e-12)
    # A tilted seat: the offset is measured along (cos θ, sin θ).
    tilted = s.copy()
    tilted[3] = 0.4
    cx, cy = dy.seat_position(tilted, P)
    ex = np.array([math.cos(0.4), math.sin(0.4)])
    ey = np.array([-math.sin(0.4), math.cos(0.4)])
    gap, offset, n = bl.seat_gap(tilted, np.array([cx, cy]) - 0.2 * ex + 0.7 * ey, P)
    assert offset == pytest.approx(-0.2)
    assert gap == pytest.approx(0.5)
    np.testing.assert_allclose(n, ey, atol=1e-12)


def test_ballistic_flight_is_exact():
    b = bl.ballistic([1.0, 2.0, 3.0, 4.0], 0.5, P)
    np.testing.assert_allclose(b, [2.5, 2.0 + 2.0 - 0.5 * P.g * 0.25, 3.0, 4.0 - P.g * 0.5])


@pytest.mark.parametrize("offset_fraction", [-0.8, 0.0, 0.8])
def test_fast_ball_never_passes_through_the_seat(offset_fraction):
    """A 25 m/s ball from every direction that hits the still seat from above bounces."""
    hw = 0.25  # the smallest seat
    rest = dy.equilibrium(P, x=0.0)
    centre = dy.seat_position(rest, P)
    for angle in np.linspace(-80, 80, 33):  # from the vertical
        a = math.radians(angle)
        direction = np.array([math.sin(a), -math.cos(a)])
        aim = centre + np.array([offset_fraction * hw, bl.BALL_RADIUS])
        start = aim - 0.8 * direction
        ball = np.array([*start, *(25.0 * direction)])
        s = rest.copy()
        impacts = 0
        for _ in range(4):  # 4 × 24 ms (the silly pace)
            s, ball, k = bl.step_with_ball(s, ball, np.zeros(4), P, dt=0.024, substeps=4,
                                           half_width=hw)
            impacts += k
            assert ball[1] > centre[1], f"the ball went through the seat at {angle}°"
        assert impacts >= 1, angle
        assert ball[3] > 0, f"the ball did not bounce at {angle}°"
        assert np.all(np.isfinite(s)) and np.all(np.isfinite(ball))


def test_step_with_ball_conserves_momentum_without_external_forces():
    """With gravity, springs and dampers off, a full step with an impact conserves momentum."""
    free = Params(g=0.0, Ky=0.0, Kl=0.0, Kth=0.0, Cx=0.0, Cy=0.0, Cl=0.0, Cth=0.0)
    s = np.array([0.0, 1.1, 1.45, 0.1, 0.0, 0.0, 0.0, 0.0])
    centre = dy.seat_position(s, free)
    ball = np.array([centre[0] + 0.05, centre[1] + 0.5, 0.5, -12.0])
    momentum = bl.system_momentum(s, ball[2:], free)
    s2, ball2, impacts = bl.step_with_ball(s, ball, np.zeros(4), free, dt=0.1, substeps=4)
    assert impacts == 1
    np.testing.assert_allclose(bl.system_momentum(s2, ball2[2:], free), momentum, atol=1e-9)


def test_checked_wrappers_reject_bad_input():
    s = dy.equilibrium(P)
    with pytest.raises(ValueError, match="unit vector"):
        bl.resolve_impact(s, [0, -1], 0.0, [0, 2], P)
    with pytest.raises(ValueError, match="restitution"):
        bl.resolve_impact(s, [0, -1], 0.0, [0, 1], P, restitution=1.5)
    with pytest.raises(ValueError, match="ball_mass"):
        bl.resolve_impact(s, [0, -1], 0.0, [0, 1], P, ball_mass=0.0)
    with pytest.raises(ValueError, match="state"):
        bl.seat_gap(s[:4], (0, 3), P)
    with pytest.raises(ValueError, match="finite"):
        bl.step_with_ball(s, [0, np.nan, 0, 0], np.zeros(4), P)
    with pytest.raises(ValueError, match="singular"):
        bl.step_with_ball(np.zeros(8), [0, 3, 0, 0], np.zeros(4), P)


def test_landing_kernel_is_where_the_free_flight_comes_down_to_the_surface():
    ball = np.array([1.0, 3.0, 2.0, 4.0])  # rising
    g = 9.81
    t, x = bl.landing_kernel(ball, 1.5, g)
    later = bl.ballistic_kernel(ball, g, t)
    assert later[1] == pytest.approx(1.5 + bl.BALL_RADIUS, abs=1e-12)
    assert later[3] < 0.0 and x == pytest.approx(later[0], abs=1e-12)  # coming down, there
    # below the surface and not rising enough to reach it, or no gravity: never
    assert np.isnan(bl.landing_kernel(np.array([0.0, 1.0, 0.0, 1.0]), 5.0, g)).all()
    assert np.isnan(bl.landing_kernel(ball, 1.5, 0.0)).all()
