"""Continuous ball-seat contact detection (drubble_gym.ball.substep_kernel).

Glancing passes, many of which overlap the seat only between two substep ends,
must give the contact an exact reference gives: on a still seat the ball flies
on a known parabola, so the first touch is the first zero of the exact gap
along it (sampled every microsecond, refined by bisection) and the impact there
is :func:`drubble_gym.ball.resolve_impact`; on a moving, swinging seat the same
pass simulated with a hundred times more substeps is the reference.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import drubble_gym  # noqa: F401  (registers the ids)
from drubble_gym import Params
from drubble_gym import ball as bl
from drubble_gym import dynamics as dy

P = Params()
RB = bl.BALL_RADIUS
MB = bl.DEFAULT_BALL_MASS
E = bl.DEFAULT_RESTITUTION
DT = 0.02
HALF_WIDTHS = (0.35, 0.30, 0.25)  # easy, hard, silly
SPEEDS = (1.0, 3.0, 10.0, 30.0)


# --------------------------------------------------------------------------
# Exact reference on a still seat
# --------------------------------------------------------------------------
def _gaps(state, positions: np.ndarray, params: Params, half_width: float) -> np.ndarray:
    """The ball-seat gap at many ball positions ``(n, 2)`` (vectorized ``seat_gap``)."""
    theta = state[3]
    ex = np.array([math.cos(theta), math.sin(theta)])
    r = positions - dy.seat_position(state, params)
    along = np.clip(r @ ex, -half_width, half_width)
    return np.hypot(*(r - along[:, None] * ex).T) - RB


def _first_touch(state, ball, params: Params, half_width: float, t_max: float) -> float | None:
    """The first time in ``[0, t_max]`` at which the ball on its parabola touches the still
    seat of ``state`` (the gap sampled every microsecond, the first sign change refined by
    bisection to 1e-13 s); None if it does not touch."""
    t = np.arange(0.0, t_max, 1e-6)
    b = ball
    positions = np.stack([b[0] + b[2] * t, b[1] + b[3] * t - 0.5 * params.g * t**2], axis=1)
    gaps = _gaps(state, positions, params, half_width)
    assert gaps[0] > 0.0
    inside = np.flatnonzero(gaps <= 0.0)
    if inside.size == 0:
        assert gaps.min() > 1e-8, "a touch too close to tangent to tell"
        return None
    lo, hi = t[inside[0] - 1], t[inside[0]]
    while hi - lo > 1e-13:
        mid = 0.5 * (lo + hi)
        gap = _gaps(state, bl.ballistic(ball, mid, params)[None, :2], params, half_width)[0]
        lo, hi = (mid, hi) if gap > 0 else (lo, mid)
    return hi


def _run_substeps(state, ball, Q, params: Params, half_width: float, substeps: int,
                  duration: float, restitution: float = E):
    """Simulate with ``substep_kernel`` as the envs do: the end state and ball and a list
    of ``(time at the end of the substep, impacts, x_impact, impulse, ball)`` per substep."""
    s = tuple(float(v) for v in state)
    b = tuple(float(v) for v in ball)
    q = tuple(float(v) for v in Q)
    h = DT / substeps
    record = []
    for i in range(int(round(duration / DT)) * substeps):
        s, b, k, x_impact, impulse = bl.substep_kernel(s, b, q, params.vector, h, half_width,
                                                       1.0 / MB, restitution)
        record.append(((i + 1) * h, k, x_impact, impulse, np.array(b)))
    return np.array(s), np.array(b), record


def _pass_through(point, velocity, t_closest: float, params: Params) -> np.ndarray:
    """The ball state at t = 0 of the parabola through ``point`` with ``velocity`` at
    ``t_closest``."""
    vy0 = velocity[1] + params.g * t_closest
    return np.array([point[0] - velocity[0] * t_closest,
                     point[1] - vy0 * t_closest + 0.5 * params.g * t_closest**2,
                     velocity[0], vy0])


# Glancing passes in the seat's frame: (name, closest point relative to the seat centre
# as a function of w and the overlap depth, direction of motion).
def _glancing_passes(w: float, depth: float):
    graze = RB - depth
    return {
        "right end, upward": ((w + graze, 0.0), (0.0, 1.0)),
        "right end, downward": ((w + graze, 0.0), (0.0, -1.0)),
        "left end, upward": ((-w - graze, 0.0), (0.0, 1.0)),
        "left end, downward": ((-w - graze, 0.0), (0.0, -1.0)),
        "right end, sideways from the right, above": ((w, graze), (-1.0, 0.0)),
        "left end, sideways from the left, below": ((-w, -graze), (1.0, 0.0)),
        "right end, sideways from the right, below": ((w, -graze), (-1.0, 0.0)),
        "face, downward at a shallow angle": ((0.5 * w, graze), (math.cos(0.1), -math.sin(0.1))),
        "face, upward at a shallow angle": ((-0.5 * w, -graze), (-math.cos(0.1), math.sin(0.1))),
    }


def _check_pass_against_exact(state, Q, ball, params, half_width, substeps, duration,
                              label: str = ""):
    """Simulate the pass and check it against the exact first touch; returns None if the
    ball does not touch, else the touch time and the end of the substep it falls in."""
    t_touch = _first_touch(state, ball, params, half_width, duration)
    end_state, end_ball, record = _run_substeps(state, ball, Q, params, half_width, substeps,
                                                duration)
    impacts = sum(r[1] for r in record)
    if t_touch is None:
        assert impacts == 0, label
        return None
    # Later contacts (a slow ball landing on the seat after the graze) are not checked.
    hit = next(r for r in record if r[1] > 0)
    assert hit[1] == 1, f"{label}: {hit[1]} impacts in one substep, one expected"
    assert hit[0] - DT / substeps <= t_touch <= hit[0] + 1e-12, label  # the right substep
    # The exact impact: the seat is still, so its state at the touch is the start state.
    at_touch = bl.ballistic(ball, t_touch, params)
    gap, offset, normal = bl.seat_gap(state, at_touch[:2], params, half_width)
    s_after, v_after, impulse = bl.resolve_impact(state, at_touch[2:], offset, normal, params,
                                                  MB, E)
    assert impulse > 0
    assert hit[3] == pytest.approx(impulse, rel=1e-5, abs=1e-9), label
    assert hit[2] == pytest.approx(at_touch[0], abs=1e-7)
    # Restitution -e along the normal and the ball's momentum change P n in the reference.
    seat_point = dy.contact_jacobian(state, params, offset)
    v_rel_before = (at_touch[2:] - seat_point @ state[4:]) @ normal
    v_rel_after = (v_after - seat_point @ s_after[4:]) @ normal
    assert v_rel_before < 0
    assert v_rel_after == pytest.approx(-E * v_rel_before, rel=1e-9)
    np.testing.assert_allclose(MB * (v_after - at_touch[2:]), impulse * normal, atol=1e-12)
    # After the impact the simulated ball flies on the reference's parabola.
    expected = bl.ballistic([*at_touch[:2], *v_after], hit[0] - t_touch, params)
    np.testing.assert_allclose(hit[4], expected, rtol=0, atol=2e-6)
    return t_touch, hit[0]


def _still_seat_passes(state, params: Params, half_width: float, depths, rng):
    """``(name, speed, ball)`` of every glancing pass by the still seat of ``state`` at
    every speed, its closest approach at a random time 12-28 ms in (a random phase on the
    substep grid); a pass whose parabola would start inside the seat is left out (a 1 m/s
    ball crossing over an end curves down more sharply than the rounded end)."""
    theta = state[3]
    rot = np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])
    centre = dy.seat_position(state, params)
    for depth in depths:
        for name, (closest, direction) in _glancing_passes(half_width, depth).items():
            for speed in SPEEDS:
                ball = _pass_through(centre + rot @ closest, speed * rot @ direction,
                                     rng.uniform(0.012, 0.028), params)
                if bl.seat_gap(state, ball[:2], params, half_width)[0] > 0.0:
                    yield name, speed, ball


@pytest.mark.parametrize("substeps", [4, 7])
@pytest.mark.parametrize("half_width", HALF_WIDTHS)
def test_glancing_passes_on_a_still_seat_give_the_exact_contact(half_width, substeps):
    """Ends from above, below and the side and the face at a shallow angle, 1-30 m/s,
    overlaps of 10 µm and 1 mm: exactly one impact, at the exact first touch."""
    rng = np.random.default_rng(int(1000 * half_width) + substeps)
    state = dy.equilibrium(P, x=5.0)
    between_substep_ends = 0
    checked = 0
    for name, speed, ball in _still_seat_passes(state, P, half_width, (1e-5, 1e-3), rng):
        result = _check_pass_against_exact(state, np.zeros(4), ball, P, half_width, substeps,
                                           0.06, f"{name} at {speed} m/s")
        if result is None:
            continue  # a slow sideways ball curving away from a 10 µm graze
        checked += 1
        # Was the overlap over by the end of the substep it started in?
        t_touch, substep_end = result
        undeflected = bl.ballistic(ball, substep_end, P)[:2]
        if bl.seat_gap(state, undeflected, P, half_width)[0] > 0:
            between_substep_ends += 1
    assert checked >= 50
    # A check of the gap at the substep ends only would miss these passes.
    assert between_substep_ends >= checked // 5


@pytest.mark.parametrize("substeps", [4, 5])
def test_glancing_passes_on_a_still_tilted_seat(substeps):
    """The seat held tilted by the wrist (a static equilibrium with Qθ), the silly seat."""
    hw = 0.25
    rng = np.random.default_rng(substeps)
    checked = 0
    for q_theta in (-80.0, 60.0):
        Q = np.array([0.0, 0.0, 0.0, q_theta])
        state = dy.equilibrium(P, Q=Q, x=-2.0)
        assert abs(state[3]) > 0.2
        for name, speed, ball in _still_seat_passes(state, P, hw, (1e-4,), rng):
            label = f"{name} at {speed} m/s, Qθ = {q_theta}"
            checked += _check_pass_against_exact(state, Q, ball, P, hw, substeps, 0.06,
                                                 label) is not None
    assert checked >= 50


def test_glancing_passes_without_external_forces_conserve_momentum():
    """With gravity, springs and dampers off the momentum of ball + player + stool is
    conserved through every pass, and every graze is the exact one impact."""
    free = Params(g=0.0, Ky=0.0, Kl=0.0, Kth=0.0, Cx=0.0, Cy=0.0, Cl=0.0, Cth=0.0)
    state = np.array([0.0, 1.1, 1.45, 0.0, 0.0, 0.0, 0.0, 0.0])
    rng = np.random.default_rng(3)
    passes = grazes = 0
    for hw in HALF_WIDTHS:
        for name, speed, ball in _still_seat_passes(state, free, hw, (1e-4,), rng):
            passes += 1
            momentum = bl.system_momentum(state, ball[2:], free)
            grazes += _check_pass_against_exact(state, np.zeros(4), ball, free, hw, 4, 0.04,
                                                f"{name} at {speed} m/s") is not None
            end_state, end_ball, _ = _run_substeps(state, ball, np.zeros(4), free, hw, 4, 0.04)
            np.testing.assert_allclose(bl.system_momentum(end_state, end_ball[2:], free),
                                       momentum, rtol=0, atol=1e-9)
    assert grazes == passes == 3 * 9 * len(SPEEDS)  # without gravity every pass grazes


# --------------------------------------------------------------------------
# A moving, rotating seat against a fine reference
# --------------------------------------------------------------------------
def _moving_seat_passes(rng: np.random.Generator, count: int):
    """Random player states (running, bouncing, the stool swinging at up to 4 rad/s) and
    balls passing the seat at 1-30 m/s within a few millimetres of its ends or face."""
    for _ in range(count):
        state = np.array([rng.uniform(-3, 3), rng.uniform(0.9, 1.3), rng.uniform(1.2, 1.7),
                          rng.uniform(-0.5, 0.5), rng.uniform(-5, 5), rng.uniform(-1.5, 1.5),
                          rng.uniform(-1.5, 1.5), rng.uniform(-4, 4)])
        hw = rng.choice(HALF_WIDTHS)
        theta = state[3]
        ex = np.array([math.cos(theta), math.sin(theta)])
        ey = np.array([-math.sin(theta), math.cos(theta)])
        kind = rng.integers(3)
        side = rng.choice([-1.0, 1.0])
        if kind == 0:  # past an end, along the seat normal
            closest = side * (hw + RB) * ex + rng.uniform(-0.01, 0.01) * ex
            direction = rng.choice([-1.0, 1.0]) * ey
        elif kind == 1:  # past an end, along the seat
            height = rng.choice([-1.0, 1.0]) * (RB + rng.uniform(-0.01, 0.01))
            closest = side * hw * ex + height * ey
            direction = -side * ex  # arriving from beyond the end
        else:  # onto the face at a shallow angle
            closest = rng.uniform(-hw, hw) * ex + side * (RB + rng.uniform(-0.01, 0.005)) * ey
            a = rng.uniform(0.02, 0.2)
            direction = math.cos(a) * ex - side * math.sin(a) * ey
        speed = rng.uniform(1.0, 30.0)
        t_closest = rng.uniform(0.01, 0.03)
        # The ball is aimed at where the seat centre will be (moving at its initial speed).
        centre = dy.seat_position(state, P) + dy.seat_velocity(state, P) * t_closest
        ball = _pass_through(centre + closest, speed * direction, t_closest, P)
        if bl.seat_gap(state, ball[:2], P, hw)[0] > 0.01:
            yield state, ball, hw


@pytest.mark.parametrize("substeps", [4, 6])
def test_passes_by_a_moving_rotating_seat_match_a_fine_reference(substeps):
    """The first contact (where and with what impulse) is the fine reference's; a pass the
    reference resolves with one impact gets exactly one, with the same end state. (After
    a bounce with little normal speed the swinging seat may catch the ball again and
    again; how many impulses that takes depends on the substep.)"""
    rng = np.random.default_rng(substeps)
    single = repeated = 0
    for state, ball, hw in _moving_seat_passes(rng, 150):
        Q = rng.uniform(-1, 1, 4) * P.q_max
        s, b, record = _run_substeps(state, ball, Q, P, hw, substeps, 3 * DT)
        s_ref, b_ref, record_ref = _run_substeps(state, ball, Q, P, hw, 100 * substeps, 3 * DT)
        hits = [r for r in record if r[1] > 0]
        hits_ref = [r for r in record_ref if r[1] > 0]
        impacts_ref = sum(r[1] for r in hits_ref)
        if impacts_ref == 0:
            assert not hits, (state, ball, hw)
            continue
        assert hits, f"contact missed: {state}, {ball}, {hw}"
        assert hits[0][2] == pytest.approx(hits_ref[0][2], abs=1e-5)  # ball x at the impact
        if impacts_ref == 1:
            single += 1
            assert sum(r[1] for r in hits) == 1, (state, ball, hw)
            assert hits[0][3] == pytest.approx(hits_ref[0][3], rel=1e-4)
            # The player's integration error (~1e-7 m at 5 ms substeps) moves the contact
            # normal of a graze a little.
            np.testing.assert_allclose(b, b_ref, rtol=0, atol=1e-4)
            np.testing.assert_allclose(s, s_ref, rtol=0, atol=1e-4)
        else:
            repeated += 1
            assert sum(r[1] for r in hits) >= 2, (state, ball, hw)
    assert single >= 40
    assert repeated <= single


def test_sweep_steps_stay_few():
    """Conservative advancement on the glancing passes takes a few steps per substep,
    far from the safety cap."""
    rng = np.random.default_rng(11)
    most = 0
    for state, ball, hw in _moving_seat_passes(rng, 200):
        Q = (0.0, 0.0, 0.0, 0.0)
        s = tuple(state)
        b = tuple(ball)
        h = DT / 4
        for _ in range(12):
            s1 = dy.rk4_tuple_kernel(s, Q, P.vector, h, 1)
            _, _, steps = bl.first_contact_kernel(s, s1, b, P.vector, h, hw, 0.0)
            most = max(most, steps)
            s, b, _, _, _ = bl.substep_kernel(s, b, Q, P.vector, h, hw, 1.0 / MB, E)
    assert 0 < most < 50 < bl.MAX_SWEEP_STEPS


def _seat(state) -> np.ndarray:
    return dy.seat_position(np.array(state), P)


def test_the_sweep_bounds_hold_along_the_path():
    """On random substeps of a moving, swinging player the speed bound V, the seat-frame
    acceleration bound A and the gap's lower bound G + G' Δ − A Δ²/2 of the sweep hold
    at every one of 201 points along the Hermite path (the proof, checked numerically)."""
    rng = np.random.default_rng(5)
    p = P.vector
    tightest = 0.0
    for _ in range(100):
        s0 = (rng.uniform(-3, 3), rng.uniform(0.9, 1.3), rng.uniform(1.0, 1.9),
              rng.uniform(-0.8, 0.8), *rng.uniform(-6, 6, 4))
        Q = tuple(rng.uniform(-1, 1, 4) * P.q_max)
        T = rng.choice([0.005, 0.02 / 7, 0.01])
        s1 = dy.rk4_tuple_kernel(s0, Q, p, T, 1)
        hw = rng.choice(HALF_WIDTHS)
        centre0 = _seat(s0)
        b = (*(centre0 + rng.uniform(-0.6, 0.6, 2)), *rng.uniform(-30, 30, 2))
        V, l_max, l_rate, omega, vm = bl._path_speed_bounds(s0, s1, b, P.g, T)
        r0 = math.hypot(b[0] - centre0[0], b[1] - centre0[1])
        A = bl._path_acceleration_bound(s0, s1, P.g, T, V, l_max, l_rate, omega, vm, r0 + V * T)
        taus = np.linspace(0.0, T, 201)
        path = [bl.hermite_state_kernel(s0, s1, T, t) for t in taus]
        balls = [bl.ballistic_kernel(b, P.g, t) for t in taus]
        np.testing.assert_allclose(path[0], s0, rtol=0, atol=1e-12)
        np.testing.assert_allclose(path[-1], s1, rtol=0, atol=1e-9)
        rho = []
        gaps = []
        rates = []
        for st, bt in zip(path, balls):
            c = _seat(st)
            r_dot = np.array(bt[2:]) - dy.seat_velocity(np.array(st), P)
            assert np.linalg.norm(r_dot) <= V * (1 + 1e-12)
            assert abs(st[2]) <= l_max * (1 + 1e-12) and abs(st[7]) <= omega * (1 + 1e-12)
            th = st[3]
            rho.append([[math.cos(th), math.sin(th)], [-math.sin(th), math.cos(th)]]
                       @ (np.array(bt[:2]) - c))
            gap, rate = bl.gap_rate_kernel(st, p, bt, hw)
            gaps.append(gap)
            rates.append(rate)
        rho = np.array(rho)
        d = taus[1] - taus[0]
        rho_ddot = (rho[2:] - 2 * rho[1:-1] + rho[:-2]) / d**2
        assert np.linalg.norm(rho_ddot, axis=1).max() <= A * (1 + 1e-3) + 1e-3
        tightest = max(tightest, np.linalg.norm(rho_ddot, axis=1).max() / A)
        gaps, rates = np.array(gaps), np.array(rates)
        for i in range(0, 201, 10):
            delta = taus[i:] - taus[i]
            bound = gaps[i] + rates[i] * delta - 0.5 * A * delta**2
            assert np.all(gaps[i:] >= bound - 1e-10)
    assert tightest > 0.5  # and not loose: 0.89 of A is reached on these substeps


# --------------------------------------------------------------------------
# The reproducer of the issue
# --------------------------------------------------------------------------
REPRODUCER_BALL = (5.495, 1.6704, 0.0, 25.0)  # 0.495 m right of the seat centre, 25 m/s up


def _climb_past_the_seat(substeps: int):
    s = dy.equilibrium(P, x=5.0)
    b = np.array(REPRODUCER_BALL)
    impacts = 0
    for _ in range(10):
        s, b, k = bl.step_with_ball(s, b, np.zeros(4), P, substeps=substeps, half_width=0.30)
        impacts += k
        if b[1] > dy.seat_position(s, P)[1] + 1.0:
            return impacts, b
    raise AssertionError("the ball did not climb past the seat")


def test_issue_reproducer_grazes_the_right_end_at_any_substep_count():
    impacts_ref, ball_ref = _climb_past_the_seat(64)
    assert impacts_ref == 1
    assert ball_ref[2] > 5.0  # deflected to the right by the rounded end
    for substeps in (4, 8, 3):
        impacts, ball = _climb_past_the_seat(substeps)
        assert impacts == 1, substeps
        np.testing.assert_allclose(ball, ball_ref, rtol=0, atol=1e-6)


def test_issue_reproducer_in_the_juggle_env():
    env = gym.make("DrubbleJuggle-v0")  # hard: seat half-width 0.30, 4 substeps
    env.reset(seed=0, options={"state": dy.equilibrium(P, x=5.0), "ball": REPRODUCER_BALL})
    impacts = 0
    for _ in range(10):
        _, _, terminated, truncated, info = env.step(np.zeros(4, dtype=np.float32))
        impacts += info["impact"]
        if terminated or truncated or info["ball"][1] > 4.5:
            break
    env.close()
    assert impacts == 1
    assert info["ball"][2] > 5.0
