"""The dynamics core: pure functions of (state, Q, params).

State ``s = (x, y, l, theta, x_dot, y_dot, l_dot, theta_dot)`` and generalized
inputs ``Q = (Qx, Qy, Ql, Qth)`` are in SI units; ``Q`` is physical (N, N, N,
N m), not the normalized action. The equations themselves come from
:mod:`drubble_gym.generated_dynamics` (``python -m codegen``); this module adds
input checking, batching, the equilibrium, the linearization and a fixed-step
RK4 integrator.

The public functions validate their input and accept one state or a batch
(``(..., 8)``). The ``*_kernel`` functions are the unchecked numba hot paths the
environments call.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from . import generated_dynamics as gen
from .params import Params

__all__ = [
    "STATE_DIM",
    "INPUT_DIM",
    "accelerations",
    "state_derivative",
    "linearize",
    "equilibrium",
    "rk4_step",
    "rk4_step_batch",
    "operations_per_control_step",
    "simulate",
    "kinetic_energy",
    "potential_energy",
    "total_energy",
    "damping_power",
    "seat_position",
    "seat_velocity",
    "contact_jacobian",
    "mass_matrix",
    "forcing",
]

STATE_DIM = 8
INPUT_DIM = 4


# --------------------------------------------------------------------------
# Input checking
# --------------------------------------------------------------------------
def _params(params: Params | None) -> Params:
    if params is None:
        return _DEFAULT_PARAMS
    if not isinstance(params, Params):
        raise TypeError(f"params must be a drubble_gym.Params, got {type(params).__name__}")
    return params


def _checked(name: str, value, last: int) -> np.ndarray:
    """``value`` as float64 with trailing dimension ``last``, all finite."""
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{name} must be numeric, got {value!r}") from error
    if array.ndim == 0 or array.shape[-1] != last:
        raise ValueError(f"{name} must have shape (..., {last}), got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} contains NaN or infinite values: {array}")
    return array


def _pair(state, Q) -> tuple[np.ndarray, np.ndarray, tuple[int, ...]]:
    s = _checked("state", state, STATE_DIM)
    q = _checked("Q", Q, INPUT_DIM)
    try:
        batch = np.broadcast_shapes(s.shape[:-1], q.shape[:-1])
    except ValueError as error:
        raise ValueError(f"state {s.shape} and Q {q.shape} batches do not broadcast") from error
    s = np.ascontiguousarray(np.broadcast_to(s, batch + (STATE_DIM,))).reshape(-1, STATE_DIM)
    q = np.ascontiguousarray(np.broadcast_to(q, batch + (INPUT_DIM,))).reshape(-1, INPUT_DIM)
    return s, q, batch


def _check_arm(states: np.ndarray) -> None:
    if np.any(states[:, 2] <= 0.0):
        raise ValueError("l (state[2]) must be positive: the mass matrix is singular at l = 0")


# --------------------------------------------------------------------------
# Kernels (numba, unchecked)
# --------------------------------------------------------------------------
@njit(cache=True)
def derivative_kernel(s, Q, p):
    """State derivative as an 8-tuple; ``s`` may be an array or a tuple."""
    x_ddot, y_ddot, l_ddot, theta_ddot = gen.accelerations(s, Q, p)
    return (s[4], s[5], s[6], s[7], x_ddot, y_ddot, l_ddot, theta_ddot)


@njit(cache=True)
def rk4_tuple_kernel(s, Q, p, dt, substeps):
    """``substeps`` classical RK4 steps of ``dt / substeps`` with Q held; 8-tuple in and out.

    The generated :func:`~drubble_gym.generated_dynamics.rk4_control_step`: the
    four stages with the accelerations inlined, the terms of ``p`` and ``Q``
    alone computed once per call, everything in registers (no array is
    allocated). :func:`rk4_batch_kernel` does the same arithmetic to the last bit.
    """
    return gen.rk4_control_step(s, Q, p, dt, substeps)


#: States a batch kernel advances together, stage by stage (one work block).
BATCH_LANES = 32


@njit(cache=True)
def rk4_kernel(state, Q, p, dt, substeps, out):
    """One control step of one state: ``out[:] = RK4(state)``; out may be state."""
    s = (state[0], state[1], state[2], state[3], state[4], state[5], state[6], state[7])
    s = rk4_tuple_kernel(s, Q, p, dt, substeps)
    for i in range(8):
        out[i] = s[i]


@njit(cache=True, parallel=True)
def rk4_batch_kernel(states, Q, p, dt, substeps):
    """One control step of N states, in place. ``Q`` (N, 4), ``p`` (N, 13).

    The states are advanced in blocks of :data:`BATCH_LANES` (numba gives each
    thread a contiguous run of blocks) by the generated
    :func:`~drubble_gym.generated_dynamics.rk4_control_step_lanes`, which runs
    every RK4 stage across the whole block before the next, so the CPU overlaps
    independent states instead of waiting on one state's chain of dependent
    operations. Same results as :func:`rk4_tuple_kernel` to the last bit.
    """
    n = states.shape[0]
    for block in prange((n + BATCH_LANES - 1) // BATCH_LANES):
        first = block * BATCH_LANES
        lanes = min(BATCH_LANES, n - first)
        work = np.empty((gen.LANE_WORK_ROWS, BATCH_LANES))
        gen.rk4_control_step_lanes(states, Q, p, first, lanes, dt, substeps, work)


@njit(cache=True)
def _accelerations_many(states, Q, p, out):
    for n in range(states.shape[0]):
        a = gen.accelerations(states[n], Q[n], p)
        for i in range(4):
            out[n, i] = a[i]


@njit(cache=True)
def _energies_many(states, p, out):
    for n in range(states.shape[0]):
        out[n, 0] = gen.kinetic_energy(states[n], p)
        out[n, 1] = gen.potential_energy(states[n], p)


@njit(cache=True)
def _seat_many(states, p, out):
    for n in range(states.shape[0]):
        out[n, 0], out[n, 1] = gen.seat_position(states[n], p)
        out[n, 2], out[n, 3] = gen.seat_velocity(states[n], p)


# --------------------------------------------------------------------------
# Public, checked API
# --------------------------------------------------------------------------
def accelerations(state, Q, params: Params | None = None) -> np.ndarray:
    """Generalized accelerations ``q̈``: state ``(..., 8)``, Q ``(..., 4)`` → ``(..., 4)``."""
    p = _params(params)
    s, q, batch = _pair(state, Q)
    _check_arm(s)
    out = np.empty((s.shape[0], 4))
    _accelerations_many(s, q, p.vector, out)
    return out.reshape(batch + (4,))


def state_derivative(state, Q, params: Params | None = None) -> np.ndarray:
    """``ṡ = f(s, Q)``, shape ``(..., 8)``."""
    qdd = accelerations(state, Q, params)
    s = np.broadcast_to(np.asarray(state, dtype=np.float64), qdd.shape[:-1] + (STATE_DIM,))
    return np.concatenate([s[..., 4:], qdd], axis=-1)


def linearize(state, Q, params: Params | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Continuous-time Jacobians ``A = ∂f/∂s`` (8, 8) and ``B = ∂f/∂Q`` (8, 4) at one point.

    Columns of ``B`` are in the order Qx, Qy, Ql, Qth (physical units).
    """
    p = _params(params)
    s = _checked("state", state, STATE_DIM)
    q = _checked("Q", Q, INPUT_DIM)
    if s.shape != (STATE_DIM,) or q.shape != (INPUT_DIM,):
        raise ValueError(f"linearize takes one state (8,) and one Q (4,), got {s.shape}, {q.shape}")
    _check_arm(s[None])
    return gen.state_jacobian(s, q, p.vector), gen.input_jacobian(s, p.vector)


def equilibrium(params: Params | None = None, Q=(0.0, 0.0, 0.0, 0.0), x: float = 0.0) -> np.ndarray:
    """Static equilibrium state for constant inputs ``Q`` (physical units).

    A static equilibrium needs ``Qx = 0`` (any other run force makes the player
    run) and a leg spring (``Ky > 0``) to hold the weight. The arm and wrist
    balance is solved by Newton's method (wrist stiffness beats the stool's
    toppling moment for any realistic parameters).
    """
    p = _params(params)
    q = _checked("Q", Q, INPUT_DIM)
    if q.shape != (INPUT_DIM,):
        raise ValueError(f"equilibrium takes one constant Q of shape (4,), got {q.shape}")
    Qx, Qy, Ql, Qth = (float(v) for v in q)
    if Qx != 0.0:
        raise ValueError(f"no static equilibrium with a run force Qx = {Qx} N (it must be 0)")
    if p.Ky <= 0.0:
        raise ValueError("no static equilibrium without a leg spring (Ky = 0)")
    y = p.y0 + (Qy - p.total_mass * p.g) / p.Ky
    # Arm:   Kl (l - l0) + ms g cos(theta) = Ql
    # Wrist: Kth theta - ms g l sin(theta) = Qth
    l, theta = p.l0, Qth / p.Kth if p.Kth > 0 else 0.0
    w = p.ms * p.g
    for _ in range(50):
        r1 = p.Kl * (l - p.l0) + w * math.cos(theta) - Ql
        r2 = p.Kth * theta - w * l * math.sin(theta) - Qth
        j11, j12 = p.Kl, -w * math.sin(theta)
        j21, j22 = -w * math.sin(theta), p.Kth - w * l * math.cos(theta)
        det = j11 * j22 - j12 * j21
        if det == 0.0:
            raise ValueError("no unique static equilibrium: arm or wrist stiffness too low")
        dl = (r1 * j22 - r2 * j12) / det
        dtheta = (j11 * r2 - j21 * r1) / det
        l, theta = l - dl, theta - dtheta
        if abs(dl) < 1e-15 and abs(dtheta) < 1e-15:
            break
    else:
        raise ValueError(f"static equilibrium did not converge for Q = {Q}")
    if l <= 0.0 or abs(theta) >= math.pi / 2:
        raise ValueError(f"the equilibrium for Q = {Q} is outside the model (l={l}, theta={theta})")
    return np.array([x, y, l, theta, 0.0, 0.0, 0.0, 0.0])


def _step_args(dt: float, substeps: int) -> tuple[float, int]:
    if isinstance(dt, bool) or not isinstance(dt, (int, float, np.floating)) or not dt > 0:
        raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
    if not math.isfinite(dt):
        raise ValueError(f"dt must be finite, got {dt!r}")
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
    return float(dt), int(substeps)


def rk4_step(state, Q, params: Params | None = None, dt: float = 0.02,
             substeps: int = 4) -> np.ndarray:
    """One control period of RK4 for one state ``(8,)`` with Q held; returns the new state."""
    p = _params(params)
    dt, substeps = _step_args(dt, substeps)
    s = _checked("state", state, STATE_DIM)
    q = _checked("Q", Q, INPUT_DIM)
    if s.shape != (STATE_DIM,) or q.shape != (INPUT_DIM,):
        raise ValueError(f"rk4_step takes state (8,) and Q (4,), got {s.shape} and {q.shape}; "
                         "use rk4_step_batch for batches")
    _check_arm(s[None])
    out = np.empty(STATE_DIM)
    rk4_kernel(s, q, p.vector, dt, substeps, out)
    return out


def operations_per_control_step(substeps: int = 4) -> dict[str, int]:
    """Floating-point operations of one control step of the RK4 kernels, by kind.

    Keys ``add_sub``, ``mul``, ``div``, ``sqrt``, ``sin_cos`` (each sin or cos
    call is one): ``4 × substeps`` derivative evaluations, the RK4 stage points
    and combination of every substep, and the terms computed once per call,
    from the counts ``python -m codegen`` writes into the generated module.
    """
    _, substeps = _step_args(1.0, substeps)
    return {kind: gen.OPERATIONS_PER_CALL[kind]
            + substeps * (4 * gen.OPERATIONS_PER_STAGE[kind]
                          + gen.OPERATIONS_PER_SUBSTEP_GLUE[kind])
            for kind in gen.OPERATIONS_PER_STAGE}


def _numeric(name: str, value, last: int) -> np.ndarray:
    """``value`` as float64 with trailing dimension ``last`` (finiteness not checked)."""
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{name} must be numeric, got {value!r}") from error
    if array.ndim == 0 or array.shape[-1] != last:
        raise ValueError(f"{name} must have shape (..., {last}), got shape {array.shape}")
    return array


_BATCH_OK, _BATCH_STATE_NOT_FINITE, _BATCH_Q_NOT_FINITE, _BATCH_ARM_NOT_POSITIVE = range(4)


@njit(cache=True)
def _copy_checked_batch(states, Q, out_states, out_Q):
    """Copy states (N, 8) and Q (N, 4) or (4,) into contiguous arrays, checking them.

    One pass over the data; returns ``_BATCH_OK`` or the first problem found.
    """
    n = states.shape[0]
    shared_q = Q.ndim == 1
    for i in range(n):
        for k in range(8):
            value = states[i, k]
            if not math.isfinite(value):
                return _BATCH_STATE_NOT_FINITE
            out_states[i, k] = value
        if not states[i, 2] > 0.0:
            return _BATCH_ARM_NOT_POSITIVE
        for k in range(4):
            value = Q[k] if shared_q else Q[i, k]
            if not math.isfinite(value):
                return _BATCH_Q_NOT_FINITE
            out_Q[i, k] = value
    return _BATCH_OK


def rk4_step_batch(states, Q, params: Params | None = None, dt: float = 0.02,
                   substeps: int = 4) -> np.ndarray:
    """One control period of RK4 for ``N`` states ``(N, 8)``; Q ``(N, 4)`` or ``(4,)``.

    Returns a new array; the environments call :func:`rk4_batch_kernel` in place.
    The result equals :func:`rk4_step` on each state to the last bit.
    """
    p = _params(params)
    dt, substeps = _step_args(dt, substeps)
    s = _numeric("states", states, STATE_DIM)
    if s.ndim != 2:
        raise ValueError(f"states must have shape (N, 8), got {s.shape}")
    q = _numeric("Q", Q, INPUT_DIM)
    if q.shape not in ((INPUT_DIM,), (s.shape[0], INPUT_DIM)):
        raise ValueError(f"Q must have shape (4,) or ({s.shape[0]}, 4) for {s.shape[0]} states, "
                         f"got {q.shape}")
    out = np.empty((s.shape[0], STATE_DIM))
    q_rows = np.empty((s.shape[0], INPUT_DIM))
    status = _copy_checked_batch(s, q, out, q_rows)
    if status == _BATCH_STATE_NOT_FINITE:
        raise ValueError(f"states contains NaN or infinite values: {s}")
    if status == _BATCH_Q_NOT_FINITE:
        raise ValueError(f"Q contains NaN or infinite values: {q}")
    if status == _BATCH_ARM_NOT_POSITIVE:
        _check_arm(s)  # raises, with the message every public function gives
    rk4_batch_kernel(out, q_rows, _rows(p, s.shape[0]), dt, substeps)
    return out


def _rows(p: Params, n: int) -> np.ndarray:
    """``p.vector`` as an (n, 13) read-only view with zero row stride (no copy)."""
    return np.broadcast_to(p.vector, (n, p.vector.size))


def simulate(state, Q, params: Params | None = None, duration: float = 10.0,
             dt: float = 0.02, substeps: int = 4) -> np.ndarray:
    """States at every control period over ``duration`` with Q held: ``(steps + 1, 8)``."""
    p = _params(params)
    dt, substeps = _step_args(dt, substeps)
    s = _single("state", state)
    q = _checked("Q", Q, INPUT_DIM)
    if q.shape != (INPUT_DIM,):
        raise ValueError(f"Q must have shape (4,), got {q.shape}")
    _check_arm(s[None])
    steps = int(round(duration / dt))
    trajectory = np.empty((steps + 1, STATE_DIM))
    trajectory[0] = s
    for k in range(steps):
        rk4_kernel(trajectory[k], q, p.vector, dt, substeps, trajectory[k + 1])
    return trajectory


def _energies(state, params: Params | None) -> tuple[np.ndarray, tuple[int, ...]]:
    p = _params(params)
    s = _checked("state", state, STATE_DIM)
    batch = s.shape[:-1]
    flat = np.ascontiguousarray(s.reshape(-1, STATE_DIM))
    out = np.empty((flat.shape[0], 2))
    _energies_many(flat, p.vector, out)
    return out, batch


def kinetic_energy(state, params: Params | None = None) -> np.ndarray | float:
    out, batch = _energies(state, params)
    return out[:, 0].reshape(batch) if batch else float(out[0, 0])


def potential_energy(state, params: Params | None = None) -> np.ndarray | float:
    """Gravity (zero at y = 0, seat height for the stool) plus the three springs."""
    out, batch = _energies(state, params)
    return out[:, 1].reshape(batch) if batch else float(out[0, 1])


def total_energy(state, params: Params | None = None) -> np.ndarray | float:
    """Total mechanical energy ``T + V`` in J."""
    out, batch = _energies(state, params)
    total = out.sum(axis=1)
    return total.reshape(batch) if batch else float(total[0])


def damping_power(state, params: Params | None = None) -> np.ndarray | float:
    """Power the four dampers take out of the system (W, ≥ 0)."""
    p = _params(params)
    s = _checked("state", state, STATE_DIM)
    power = p.Cx * s[..., 4] ** 2 + p.Cy * s[..., 5] ** 2 + p.Cl * s[..., 6] ** 2 \
        + p.Cth * s[..., 7] ** 2
    return float(power) if power.ndim == 0 else power


def _seat_kinematics(state, params: Params | None) -> tuple[np.ndarray, tuple[int, ...]]:
    """Seat position and velocity ``(N, 4)`` of a flattened batch, and its batch shape."""
    p = _params(params)
    s = _checked("state", state, STATE_DIM)
    flat = np.ascontiguousarray(s.reshape(-1, STATE_DIM))
    out = np.empty((flat.shape[0], 4))
    _seat_many(flat, p.vector, out)
    return out, s.shape[:-1]


def seat_position(state, params: Params | None = None) -> np.ndarray:
    """Seat centre ``(..., 2)`` in m."""
    out, batch = _seat_kinematics(state, params)
    return out[:, :2].reshape(batch + (2,))


def seat_velocity(state, params: Params | None = None) -> np.ndarray:
    """Seat centre velocity ``(..., 2)`` in m/s."""
    out, batch = _seat_kinematics(state, params)
    return out[:, 2:].reshape(batch + (2,))


def _single(name: str, state) -> np.ndarray:
    s = _checked(name, state, STATE_DIM)
    if s.shape != (STATE_DIM,):
        raise ValueError(f"{name} must have shape (8,), got {s.shape}")
    return s


def contact_jacobian(state, params: Params | None = None, offset: float = 0.0) -> np.ndarray:
    """``∂(seat point)/∂q``, shape (2, 4), for the seat point ``offset`` m along the seat.

    That point's velocity is ``J q̇``; an impulse ``P`` on it changes the
    generalized velocities by ``M⁻¹ Jᵀ P``.
    """
    if not math.isfinite(offset):
        raise ValueError(f"offset must be finite, got {offset}")
    return gen.contact_jacobian(_single("state", state), _params(params).vector, float(offset))


def mass_matrix(state, params: Params | None = None) -> np.ndarray:
    """``M(q)``, shape (4, 4)."""
    return gen.mass_matrix(_single("state", state), _params(params).vector)


def forcing(state, Q, params: Params | None = None) -> np.ndarray:
    """``F(q, q̇, Q)`` of ``M q̈ = F``, shape (4,)."""
    q = _checked("Q", Q, INPUT_DIM)
    if q.shape != (INPUT_DIM,):
        raise ValueError(f"Q must have shape (4,), got {q.shape}")
    return gen.forcing(_single("state", state), q, _params(params).vector)


_DEFAULT_PARAMS = Params()
