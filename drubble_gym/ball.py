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

Contacts are found inside every RK4 substep and resolved at the contact time
(:func:`substep_kernel`): when the gap is negative at the end of a substep,
bisection on the gap finds the contact time ``τ`` (the player re-integrated
from the substep start by ``τ`` with one RK4 step, the ball moved exactly), the
impulse is applied there and the rest of the substep is integrated. The ball
cannot pass through the seat unless the relative speed exceeds ``2 rb / h``
(80 m/s at the default 5 ms substep; the juggling env ends an episode long
before). A ball found overlapping the seat at the start of a substep (after
the per-substep event cap, or resting on the seat) is moved out along ``n`` to
touching before the impulse, so a resting ball never sinks into the seat.

The ``*_kernel`` functions are unchecked numba hot paths; the functions
without the suffix are small checked wrappers for tests and scripts.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import dynamics as dy
from . import generated_dynamics as gen
from .params import Params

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

BALL_RADIUS = 0.2  # m (the game's ball)
DEFAULT_BALL_MASS = 0.4  # kg (a kick ball; the game gives none)
DEFAULT_RESTITUTION = 0.8  # on the stool (the game uses 0.7-0.9)

MAX_EVENTS_PER_SUBSTEP = 4  # contact resolutions per substep before overlap is accepted
BISECTION_TOLERANCE = 1e-7  # s, contact-time bracket width


# --------------------------------------------------------------------------
# Kernels (numba, unchecked)
# --------------------------------------------------------------------------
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
def substep_kernel(s, b, Q, p, h, half_width, inv_mb, e):
    """One RK4 substep of ``h`` s of player and ball with seat contacts resolved in time.

    ``s`` an 8-tuple, ``b`` a ball 4-tuple. Returns ``(s, b, impacts, x_impact, impulse)``:
    the number of impulses applied, the ball x at the first one and their total (N s).
    """
    g = p[3]
    impacts = 0
    x_impact = 0.0
    impulse = 0.0
    t_left = h
    for _ in range(MAX_EVENTS_PER_SUBSTEP + 1):
        s1 = dy.rk4_tuple_kernel(s, Q, p, t_left, 1)
        b1 = ballistic_kernel(b, g, t_left)
        gap1, _, _, _ = seat_contact_kernel(s1, p, b1[0], b1[1], half_width)
        if not gap1 < 0.0 or impacts >= MAX_EVENTS_PER_SUBSTEP:
            return s1, b1, impacts, x_impact, impulse
        gap0, offset, nx, ny = seat_contact_kernel(s, p, b[0], b[1], half_width)
        if gap0 <= 0.0:
            # Touching or overlapping already: move the ball out to touching, resolve now.
            tau = 0.0
            sc = s
            bc = (b[0] - gap0 * nx, b[1] - gap0 * ny, b[2], b[3])
        else:
            lo, hi = 0.0, t_left
            while hi - lo > BISECTION_TOLERANCE:
                mid = 0.5 * (lo + hi)
                sm = dy.rk4_tuple_kernel(s, Q, p, mid, 1)
                bm = ballistic_kernel(b, g, mid)
                gm, _, _, _ = seat_contact_kernel(sm, p, bm[0], bm[1], half_width)
                if gm > 0.0:
                    lo = mid
                else:
                    hi = mid
            tau = lo
            sc = dy.rk4_tuple_kernel(s, Q, p, tau, 1) if tau > 0.0 else s
            bc = ballistic_kernel(b, g, tau)
            _, offset, nx, ny = seat_contact_kernel(sc, p, bc[0], bc[1], half_width)
        sn, bvx, bvy, P = impulse_kernel(sc, p, bc[2], bc[3], offset, nx, ny, inv_mb, e)
        if P == 0.0:  # overlapping but separating: let it leave
            return s1, b1, impacts, x_impact, impulse
        if impacts == 0:
            x_impact = bc[0]
        impacts += 1
        impulse += P
        s = sn
        b = (bc[0], bc[1], bvx, bvy)
        t_left -= tau
    return s, b, impacts, x_impact, impulse  # not reached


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
