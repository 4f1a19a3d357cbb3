"""The ball and its contact with the stool's seat.

The ball is a disc of radius :data:`BALL_RADIUS` and mass ``mb`` that flies
ballistically (gravity ``g`` from the plant's parameters, down; no drag). The
seat is a segment of half-width ``w`` centred at the seat centre ``r_s`` along
``ê_x = (cos θ, sin θ)``. The ball touches the seat when the distance from its
centre to the segment falls to ``rb``; the contact normal ``n`` points from
the closest seat point to the ball centre.

An impact is an instantaneous, frictionless impulse ``P n`` with restitution
``e``, exchanged through the Jacobian ``J`` of the contact point (the seat
point ``offset`` m along the seat) and ``M(q)⁻¹``:

    v_rel = (v_ball − J q̇)·n
    P     = −(1 + e) v_rel / (1/mb + nᵀ J M⁻¹ Jᵀ n)        (only if v_rel < 0)
    v_ball += P n / mb,     q̇ −= M⁻¹ Jᵀ n P

so the normal relative velocity becomes ``−e v_rel``, the player and stool
recoil and the linear momentum of ball + player + stool is conserved (rows 0
and 1 of ``M q̇`` are the player-and-stool system's linear momentum, and rows
0 and 1 of ``Jᵀ n`` are ``n``).

Contact detection is continuous (:func:`substep_kernel`). Inside a substep of
``T`` s the player's coordinates follow the cubic Hermite path through the
substep's start and end states (positions and velocities matched at both ends;
the end is the RK4 step's result) and the ball its exact parabola. Along that
path the gap ``G`` (ball surface to seat) obeys, for every ``Δ ≥ 0`` in the
substep,

    G(τ + Δ) ≥ G(τ) + G'(τ) Δ − A Δ² / 2,

with ``G'`` the normal velocity of the ball centre relative to the closest seat
point and ``A`` a bound on the acceleration of the ball centre seen from the
seat (a frame moving with the seat centre and turning with θ). Why: in that
frame the seat is a fixed segment; the distance to a segment, a convex set, is
a convex function of the point with a unit gradient, so it is at least its
linearization at ``τ``, and the ball's displacement in that frame differs from
its velocity times ``Δ`` by at most ``A Δ² / 2``. ``A`` and a speed bound ``V``
come from the path itself: its velocities are quadratic and its accelerations
linear in time, a quadratic Bézier curve lies in the convex hull of its
control points, so the largest control point bounds ``|ẋ|, |l̇|, |θ̇|`` and
``|l|`` over the substep and the end values bound the accelerations; then
``ρ̈ = R(−θ) (r̈ − θ̈ k̂×r − 2 θ̇ k̂×ṙ − θ̇² r)`` (``r`` from the seat centre to the
ball, ``ρ`` the same in the seat frame) gives ``A``.

The sweep (conservative advancement) steps from ``τ`` to the first zero of that
lower bound, the earliest time the gap can reach zero, so it never steps over a
contact, whatever the speeds: ball and seat cannot pass through each other at
any relative speed, a seat swinging at any rate included (the tests check
glancing passes at 1-30 m/s on the three seats at 3 to 8 substeps per 20 ms,
against an exact first-touch time and a 100× finer simulation; the juggling env
ends an episode when the ball is faster than 40 m/s). Steps shrink like
Newton's near a contact; when the ball is approaching within 1e-9 m, one Newton
step puts the contact time on the root, the player is integrated there from the
substep start with one RK4 step (it differs from the Hermite path by the
integrator's error), the ball is put at touching along ``n``, the impulse is
applied and the rest of the substep is swept and integrated the same way.
Before any sweep, a cheap test settles the common case: the distance from the
ball centre to the segment is at least its distance to the seat centre minus
``w``, which changes by at most ``V T`` in the substep; a ball out of reach for
the whole substep needs no sweep.

Limits, exactly: while the ball touches the seat (gap ≤ 1 µm) without
approaching (resting, rolling, just bounced) the lower bound gives little or
no progress, so the sweep moves on by at least ``T / 16``; a contact that
begins then (a resting ball pressed into the seat) is found as an overlap at
the next sweep point, at most ``T / 16`` later, and resolved with the ball
moved back out along ``n`` to touching, so a resting ball does not sink into
the seat. After 4
impulses in one substep the substep is finished without contacts and an
overlap left at its end is resolved at the start of the next. A sweep stops
after 1000 steps, a guard against a loop that never ends; on glancing passes by
a moving, swinging seat ``tests/test_contact.py`` asserts fewer than 50.

The ``*_kernel`` functions are unchecked numba hot paths; the functions
without the suffix are small checked wrappers for tests and scripts.
"""

from __future__ import annotations

import math
from enum import IntEnum

import numpy as np
from numba import njit

from . import dynamics as dy
from . import generated_dynamics as gen
from .params import ParamIndex, Params

__all__ = [
    "BALL_RADIUS",
    "DEFAULT_BALL_MASS",
    "DEFAULT_RESTITUTION",
    "ballistic",
    "seat_gap",
    "resolve_impact",
    "step_with_ball",
    "system_momentum",
]

class BallIndex(IntEnum):
    """The ball's state ``(x, y, vx, vy)`` (m, m/s): the layout of every ball array."""

    x = 0
    y = 1
    vx = 2
    vy = 3


_BX, _BY, _BVX, _BVY = int(BallIndex.x), int(BallIndex.y), int(BallIndex.vx), int(BallIndex.vy)

BALL_RADIUS = 0.2  # m (the game's ball)
DEFAULT_BALL_MASS = 0.4  # kg (a kick ball; the game gives none)
DEFAULT_RESTITUTION = 0.8  # on the stool (the game uses 0.7-0.9)

MAX_EVENTS_PER_SUBSTEP = 4  # impulses per substep; after them the substep ends without contacts
CONTACT_GAP = 1e-9  # m: an approaching ball within this gap of the seat is in contact
TOUCHING_GAP = 1e-6  # m: a ball within this gap that is not approaching is touching the seat
TOUCHING_STEPS = 16  # a touching, non-approaching ball is swept at least 1/16 interval per step
MAX_SWEEP_STEPS = 1000  # safety cap on the steps of one sweep
MIN_INTERVAL = 1e-12  # s: a shorter remainder of a substep is integrated without a sweep


# --------------------------------------------------------------------------
# Kernels (numba, unchecked)
# --------------------------------------------------------------------------
@njit(cache=True)
def landing_kernel(b, surface_y, g):
    """``(t, x)``: when (s from now) and where the ball, in free flight from ``b``, next
    comes down to touch the height ``surface_y`` (m: its centre :data:`BALL_RADIUS` above
    it); ``(nan, nan)`` when it does not (no gravity, or it stays below)."""
    disc = b[_BVY] * b[_BVY] + 2.0 * g * (b[_BY] - surface_y - BALL_RADIUS)
    if not (g > 0.0 and disc >= 0.0):
        return math.nan, math.nan
    t = (b[_BVY] + math.sqrt(disc)) / g
    if not t >= 0.0:
        return math.nan, math.nan
    return t, b[_BX] + b[_BVX] * t


@njit(cache=True)
def ballistic_kernel(b, g, tau):
    """Ball ``(x, y, vx, vy)`` after ``tau`` s of free flight (exact), as a 4-tuple."""
    return (b[0] + b[2] * tau, b[1] + (b[3] - 0.5 * g * tau) * tau, b[2], b[3] - g * tau)


@njit(cache=True)
def seat_contact_kernel(s, p, bx, by, half_width):
    """``(gap, offset, nx, ny)``: gap between the ball surface and the seat segment (m),
    the closest seat point's signed position along the seat and the unit normal from it
    to the ball centre (the seat's own normal ê_y if the centre lies on the seat)."""
    c = math.cos(s[3])
    sn = math.sin(s[3])
    cx, cy = gen.seat_position(s, p)
    dx = bx - cx
    dy_ = by - cy
    offset = min(max(dx * c + dy_ * sn, -half_width), half_width)
    rx = dx - offset * c
    ry = dy_ - offset * sn
    dist = math.sqrt(rx * rx + ry * ry)
    if dist > 0.0:
        nx, ny = rx / dist, ry / dist
    else:
        nx, ny = -sn, c
    return dist - BALL_RADIUS, offset, nx, ny


@njit(cache=True)
def impulse_kernel(s, p, bvx, bvy, offset, nx, ny, inv_mb, e):
    """Resolve one seat impact. Returns ``(state 8-tuple, bvx, bvy, P)``; ``P = 0`` and
    nothing changes when the ball is not approaching the seat point along ``n``."""
    J = gen.contact_jacobian(s, p, offset)
    jn0 = J[0, 0] * nx + J[1, 0] * ny
    jn1 = J[0, 1] * nx + J[1, 1] * ny
    jn2 = J[0, 2] * nx + J[1, 2] * ny
    jn3 = J[0, 3] * nx + J[1, 3] * ny
    v_rel = bvx * nx + bvy * ny - (jn0 * s[4] + jn1 * s[5] + jn2 * s[6] + jn3 * s[7])
    if not v_rel < 0.0:
        return ((s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7]), bvx, bvy, 0.0)
    Mi = gen.inverse_mass_matrix(s, p)
    w0 = Mi[0, 0] * jn0 + Mi[0, 1] * jn1 + Mi[0, 2] * jn2 + Mi[0, 3] * jn3
    w1 = Mi[1, 0] * jn0 + Mi[1, 1] * jn1 + Mi[1, 2] * jn2 + Mi[1, 3] * jn3
    w2 = Mi[2, 0] * jn0 + Mi[2, 1] * jn1 + Mi[2, 2] * jn2 + Mi[2, 3] * jn3
    w3 = Mi[3, 0] * jn0 + Mi[3, 1] * jn1 + Mi[3, 2] * jn2 + Mi[3, 3] * jn3
    P = -(1.0 + e) * v_rel / (inv_mb + jn0 * w0 + jn1 * w1 + jn2 * w2 + jn3 * w3)
    new_s = (s[0], s[1], s[2], s[3], s[4] - w0 * P, s[5] - w1 * P, s[6] - w2 * P,
             s[7] - w3 * P)
    return new_s, bvx + P * nx * inv_mb, bvy + P * ny * inv_mb, P


@njit(cache=True)
def hermite_state_kernel(s0, s1, T, tau):
    """The point ``tau`` s along the cubic Hermite path of the coordinates from ``s0``
    (``tau = 0``) to ``s1`` (``tau = T``), matching positions and velocities at both ends:
    an 8-tuple of the positions and their exact derivatives along the path."""
    u = tau / T
    u2 = u * u
    u3 = u2 * u
    h00 = 2.0 * u3 - 3.0 * u2 + 1.0
    h10 = (u3 - 2.0 * u2 + u) * T
    h01 = 3.0 * u2 - 2.0 * u3
    h11 = (u3 - u2) * T
    d00 = 6.0 * (u2 - u) / T
    d10 = 3.0 * u2 - 4.0 * u + 1.0
    d11 = 3.0 * u2 - 2.0 * u
    return (
        h00 * s0[0] + h10 * s0[4] + h01 * s1[0] + h11 * s1[4],
        h00 * s0[1] + h10 * s0[5] + h01 * s1[1] + h11 * s1[5],
        h00 * s0[2] + h10 * s0[6] + h01 * s1[2] + h11 * s1[6],
        h00 * s0[3] + h10 * s0[7] + h01 * s1[3] + h11 * s1[7],
        d00 * (s0[0] - s1[0]) + d10 * s0[4] + d11 * s1[4],
        d00 * (s0[1] - s1[1]) + d10 * s0[5] + d11 * s1[5],
        d00 * (s0[2] - s1[2]) + d10 * s0[6] + d11 * s1[6],
        d00 * (s0[3] - s1[3]) + d10 * s0[7] + d11 * s1[7],
    )


@njit(cache=True)
def gap_rate_kernel(s, p, b, half_width):
    """``(gap, dgap/dt)`` of the ball ``b`` and the seat of ``s``: the rate is the normal
    velocity of the ball centre relative to the closest seat point (m/s, < 0 approaching)."""
    gap, offset, nx, ny = seat_contact_kernel(s, p, b[0], b[1], half_width)
    vx, vy = gen.seat_point_velocity(s, p, offset)
    return gap, (b[2] - vx) * nx + (b[3] - vy) * ny


@njit(cache=True)
def _path_speed_bounds(s0, s1, b, g, T):
    """Bounds over the Hermite path from ``s0`` to ``s1`` (``T`` s) and the ball's
    parabola from ``b``: ``(V, l_max, l_rate, omega, vm)`` with ``V ≥ |d/dt (ball − seat
    centre)|``, ``l_max ≥ |l|``, ``l_rate ≥ |l̇|``, ``omega ≥ |θ̇|`` everywhere on the
    interval, and ``vm`` the middle Bézier control point of the path's velocity.

    The path's velocity is a quadratic in time whose Bézier control points are the
    start velocity, ``vm = 3 (q1 − q0) / T − q̇0 − q̇1`` and the end velocity; a Bézier
    curve lies in the convex hull of its control points, so the largest control point
    bounds every norm along it (the ball's linear velocity is a quadratic Bézier too,
    with its mean as the middle point)."""
    k = 3.0 / T
    vm = (k * (s1[0] - s0[0]) - s0[4] - s1[4], k * (s1[1] - s0[1]) - s0[5] - s1[5],
          k * (s1[2] - s0[2]) - s0[6] - s1[6], k * (s1[3] - s0[3]) - s0[7] - s1[7])
    # Ball velocity relative to the player (the wrist pivot moves with the player).
    dx0 = b[2] - s0[4]
    dy0 = b[3] - s0[5]
    dxm = b[2] - vm[0]
    dym = b[3] - 0.5 * g * T - vm[1]
    dx1 = b[2] - s1[4]
    dy1 = b[3] - g * T - s1[5]
    rel = math.sqrt(max(dx0 * dx0 + dy0 * dy0, dxm * dxm + dym * dym, dx1 * dx1 + dy1 * dy1))
    l_max = max(abs(s0[2]), abs(s0[2] + T * s0[6] / 3.0), abs(s1[2] - T * s1[6] / 3.0),
                abs(s1[2]))
    l_rate = max(abs(s0[6]), abs(vm[2]), abs(s1[6]))
    omega = max(abs(s0[7]), abs(vm[3]), abs(s1[7]))
    # seat centre c = (x − l sin θ, y + d + l cos θ): ċ = (ẋ, ẏ) + l̇ (−sin θ, cos θ)
    # − l θ̇ (cos θ, sin θ), so |ball velocity − ċ| ≤ rel + |l̇| + |l| |θ̇|.
    return rel + l_rate + l_max * omega, l_max, l_rate, omega, vm


@njit(cache=True)
def _path_acceleration_bound(s0, s1, g, T, V, l_max, l_rate, omega, vm, R):
    """A bound ``A`` on the acceleration of the ball centre seen in the seat's frame
    (translating with the seat centre and rotating with θ) over the interval, given
    ``R ≥ |ball − seat centre|`` there and the speed bounds of :func:`_path_speed_bounds`.

    With ``r = ball − seat centre`` and ``ρ = R(−θ) r`` (the seat frame),
    ``ρ̈ = R(−θ) (r̈ − θ̈ k̂×r − 2 θ̇ k̂×ṙ − θ̇² r)``, and ``r̈ = (0, −g) − c̈`` with
    ``c̈ − (ẍ, ÿ) = l̈ (−sin θ, cos θ) − (2 l̇ θ̇ + l θ̈) (cos θ, sin θ) + l θ̇² (sin θ, −cos θ)``;
    the path's accelerations are linear in time, so their end values bound them."""
    a0x = 2.0 * (vm[0] - s0[4]) / T
    a1x = 2.0 * (s1[4] - vm[0]) / T
    a0y = 2.0 * (vm[1] - s0[5]) / T
    a1y = 2.0 * (s1[5] - vm[1]) / T
    l_acc = max(abs(2.0 * (vm[2] - s0[6]) / T), abs(2.0 * (s1[6] - vm[2]) / T))
    th_acc = max(abs(2.0 * (vm[3] - s0[7]) / T), abs(2.0 * (s1[7] - vm[3]) / T))
    ball_vs_player = max(math.hypot(a0x, g + a0y), math.hypot(a1x, g + a1y))
    turning = th_acc + omega * omega
    return (ball_vs_player + l_acc + 2.0 * l_rate * omega + (l_max + R) * turning
            + 2.0 * omega * V)


@njit(cache=True)
def out_of_reach_kernel(s0, b, p, half_width, travel):
    """True when the ball cannot touch the seat during an interval in which the ball
    centre moves at most ``travel`` m relative to the seat centre: the distance from the
    ball centre to the segment is at least its distance to the seat centre minus ``w``."""
    cx, cy = gen.seat_position(s0, p)
    dx = b[0] - cx
    dy_ = b[1] - cy
    reach = half_width + BALL_RADIUS + travel
    return dx * dx + dy_ * dy_ > reach * reach


@njit(cache=True)
def first_contact_kernel(s0, s1, b, p, T, half_width, tau_start):
    """The first approaching contact in ``[tau_start, T]`` of an interval along the Hermite
    path of the player from ``s0`` to ``s1`` and the ball's parabola from ``b``.

    Returns ``(found, tau, sweep_steps)``. Conservative advancement: from a time with gap
    ``G`` and gap rate ``G'`` the gap cannot reach zero before ``G + G' Δ − A Δ² / 2``
    does (the module docstring has the proof), so the sweep steps to that zero; it
    never steps over a contact. ``sweep_steps = 0`` when the cheap early-out (the ball
    out of reach of the seat for the whole interval) settles it.
    """
    g = p[ParamIndex.g]
    V, l_max, l_rate, omega, vm = _path_speed_bounds(s0, s1, b, g, T)
    if out_of_reach_kernel(s0, b, p, half_width, V * T):
        return False, T, 0
    cx, cy = gen.seat_position(s0, p)
    r0 = math.hypot(b[0] - cx, b[1] - cy)
    A = _path_acceleration_bound(s0, s1, g, T, V, l_max, l_rate, omega, vm, r0 + V * T)
    min_touching_step = T / TOUCHING_STEPS
    tau = tau_start
    for step_count in range(1, MAX_SWEEP_STEPS + 1):
        st = hermite_state_kernel(s0, s1, T, tau)
        bt = ballistic_kernel(b, g, tau)
        gap, rate = gap_rate_kernel(st, p, bt, half_width)
        if rate < 0.0:
            if gap <= CONTACT_GAP:
                # One Newton step puts the time on the root to second order in the gap.
                return True, min(tau + max(gap, 0.0) / -rate, T), step_count
            # Stable form of the positive root of gap + rate Δ − A Δ² / 2 (also for A = 0).
            step = 2.0 * gap / (math.sqrt(rate * rate + 2.0 * A * gap) - rate)
        else:
            if gap < 0.0:
                step = 0.0  # overlapping but separating: no bound from here
            elif A > 0.0:
                step = (rate + math.sqrt(rate * rate + 2.0 * A * gap)) / A
            else:
                step = math.inf
            if gap <= TOUCHING_GAP:
                step = max(step, min_touching_step)
        tau += step
        if not tau < T:
            return False, T, step_count
    return False, T, MAX_SWEEP_STEPS


@njit(cache=True)
def substep_kernel(s, b, Q, p, h, half_width, inv_mb, e):
    """One RK4 substep of ``h`` s of player and ball with seat contacts resolved in time.

    ``s`` an 8-tuple, ``b`` a ball 4-tuple. Returns ``(s, b, impacts, x_impact, impulse)``:
    the number of impulses applied, the ball x at the first one and their total (N s).
    Every approaching contact on the substep's path is found by a conservative sweep
    (:func:`first_contact_kernel`; the module docstring states what is guaranteed).
    """
    g = p[ParamIndex.g]
    impacts = 0
    x_impact = 0.0
    impulse = 0.0
    t_left = h
    while True:
        s1 = dy.rk4_tuple_kernel(s, Q, p, t_left, 1)
        b1 = ballistic_kernel(b, g, t_left)
        if impacts >= MAX_EVENTS_PER_SUBSTEP or not t_left > MIN_INTERVAL:
            return s1, b1, impacts, x_impact, impulse
        # The common case, a ball far from the seat, settled without a sweep.
        V, _, _, _, _ = _path_speed_bounds(s, s1, b, g, t_left)
        if out_of_reach_kernel(s, b, p, half_width, V * t_left):
            return s1, b1, impacts, x_impact, impulse
        tau_start = 0.0
        P = 0.0
        while P == 0.0:
            found, tau, _ = first_contact_kernel(s, s1, b, p, t_left, half_width, tau_start)
            if not found:
                return s1, b1, impacts, x_impact, impulse
            # The contact state is the RK4 step to the contact time; the ball is put at
            # touching along the normal (it is within CONTACT_GAP, or overlapping).
            sc = dy.rk4_tuple_kernel(s, Q, p, tau, 1) if tau > 0.0 else s
            bc = ballistic_kernel(b, g, tau)
            gap, offset, nx, ny = seat_contact_kernel(sc, p, bc[0], bc[1], half_width)
            sn, bvx, bvy, P = impulse_kernel(sc, p, bc[2], bc[3], offset, nx, ny, inv_mb, e)
            # Not approaching in the integrated state after all: treat it as touching.
            tau_start = tau + t_left / TOUCHING_STEPS
        if impacts == 0:
            x_impact = bc[0] - gap * nx
        impacts += 1
        impulse += P
        s = sn
        b = (bc[0] - gap * nx, bc[1] - gap * ny, bvx, bvy)
        t_left -= tau


@njit(cache=True)
def step_kernel(state, ball, Q, p, dt, substeps, half_width, inv_mb, e):
    """``substeps`` substeps of ``dt / substeps``, in place on the arrays; returns impacts."""
    s = (state[0], state[1], state[2], state[3], state[4], state[5], state[6], state[7])
    b = (ball[0], ball[1], ball[2], ball[3])
    h = dt / substeps
    total = 0
    for _ in range(substeps):
        s, b, k, _, _ = substep_kernel(s, b, Q, p, h, half_width, inv_mb, e)
        total += k
    for i in range(8):
        state[i] = s[i]
    for i in range(4):
        ball[i] = b[i]
    return total


# --------------------------------------------------------------------------
# Checked wrappers
# --------------------------------------------------------------------------
def _params(params: Params | None) -> Params:
    if params is None:
        return Params()
    if not isinstance(params, Params):
        raise TypeError(f"params must be a drubble_gym.Params, got {type(params).__name__}")
    return params


def _vector(name: str, value, size: int) -> np.ndarray:
    array = np.asarray(value, dtype=np.float64)
    if array.shape != (size,):
        raise ValueError(f"{name} must have shape ({size},), got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite, got {array}")
    return array


def _positive(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be positive and finite, got {value}")
    return value


def _restitution(value: float) -> float:
    value = float(value)
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"restitution must be in [0, 1], got {value}")
    return value


def _state(state) -> np.ndarray:
    s = _vector("state", state, 8)
    if s[2] <= 0.0:
        raise ValueError("l (state[2]) must be positive: the mass matrix is singular at l = 0")
    return s


def ballistic(ball, tau: float, params: Params | None = None) -> np.ndarray:
    """Ball ``(x, y, vx, vy)`` after ``tau`` s of free flight."""
    b = _vector("ball", ball, 4)
    return np.array(ballistic_kernel(b, _params(params).g, float(tau)))


def seat_gap(state, ball_position, params: Params | None = None,
             half_width: float = 0.35) -> tuple[float, float, np.ndarray]:
    """``(gap, offset, normal)`` between the ball at ``ball_position`` and the seat."""
    s = _state(state)
    bp = _vector("ball_position", ball_position, 2)
    gap, offset, nx, ny = seat_contact_kernel(s, _params(params).vector, bp[0], bp[1],
                                              _positive("half_width", half_width))
    return float(gap), float(offset), np.array([nx, ny])


def resolve_impact(state, ball_velocity, offset: float, normal, params: Params | None = None,
                   ball_mass: float = DEFAULT_BALL_MASS,
                   restitution: float = DEFAULT_RESTITUTION
                   ) -> tuple[np.ndarray, np.ndarray, float]:
    """Apply one impact at the seat point ``offset`` m along the seat with unit ``normal``
    (from the seat to the ball). Returns ``(state, ball_velocity, P)``; ``P = 0`` (nothing
    changes) when the ball is not approaching."""
    s = _state(state)
    v = _vector("ball_velocity", ball_velocity, 2)
    n = _vector("normal", normal, 2)
    norm = math.hypot(n[0], n[1])
    if not abs(norm - 1.0) < 1e-9:
        raise ValueError(f"normal must be a unit vector, got {n} (norm {norm})")
    offset = float(offset)
    if not math.isfinite(offset):
        raise ValueError(f"offset must be finite, got {offset}")
    new_s, bvx, bvy, P = impulse_kernel(s, _params(params).vector, v[0], v[1], offset,
                                        n[0], n[1], 1.0 / _positive("ball_mass", ball_mass),
                                        _restitution(restitution))
    return np.array(new_s), np.array([bvx, bvy]), float(P)


def step_with_ball(state, ball, Q, params: Params | None = None, dt: float = 0.02,
                   substeps: int = 4, half_width: float = 0.35,
                   ball_mass: float = DEFAULT_BALL_MASS,
                   restitution: float = DEFAULT_RESTITUTION
                   ) -> tuple[np.ndarray, np.ndarray, int]:
    """One control period of player and ball with seat contacts: ``(state, ball, impacts)``."""
    s = _state(state).copy()
    b = _vector("ball", ball, 4).copy()
    q = _vector("Q", Q, 4)
    dt = _positive("dt", dt)
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
    impacts = step_kernel(s, b, q, _params(params).vector, dt, int(substeps),
                          _positive("half_width", half_width),
                          1.0 / _positive("ball_mass", ball_mass), _restitution(restitution))
    return s, b, int(impacts)


def system_momentum(state, ball_velocity, params: Params | None = None,
                    ball_mass: float = DEFAULT_BALL_MASS) -> np.ndarray:
    """Linear momentum ``mp v_player + ms v_stool + mb v_ball`` (N s), shape (2,)."""
    p = _params(params)
    s = _state(state)
    v = _vector("ball_velocity", ball_velocity, 2)
    seat_v = np.array(gen.seat_velocity(s, p.vector))
    return p.mp * s[4:6] + p.ms * seat_v + float(ball_mass) * v
