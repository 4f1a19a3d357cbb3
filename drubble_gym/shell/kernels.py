"""Compiled pieces every task's step shares: actions, disturbances, observation, limits.

A task's step kernel (see :mod:`drubble_gym.shell.task`) is a numba function
``step(record, action, p, cfg, obs, out) -> code`` that opens with
:func:`begin_step` and closes with :func:`finish_observation`, so that every
task treats actions and disturbances alike:

1. a non-finite action is refused (:data:`REFUSED`, nothing touched);
2. the action is normalized and clipped to ``[-1, 1]`` and scaled to the
   commanded inputs ``Q = a ⊙ Q_max``;
3. the actuators: the command is applied ``action_delay`` control steps late
   (zero before the first command arrives), through a first-order lag
   (``Q_applied += lag_factor · (Q_delayed − Q_applied)`` once per step, the
   exact step response of time constant ``actuator_time_constant`` at the
   control instants), with multiplicative and additive torque noise, and
   saturated at ``±Q_max`` (``out.Q`` is what is applied);
4. a random horizontal push may hit the player (``push_probability`` per step);
5. (the task integrates its own record, writes its raw observation and output);
6. Gaussian observation noise is added and the observation clipped to its box.

The levels (``action_delay``, ``lag_factor``, the torque noises, the
observation noise, ``push_probability``, ``push_impulse``) are the episode's
own, read from its record (``record.disturbance``, filled at each reset: the
keyword's number, or the level drawn from its range); the config
(``cfg.shell``) says only which disturbances can be on in any episode
(``actuators_ideal``, ``pushes``, ``observation_noise``), which picks the
paths of a step. Every random draw comes from the record's own stream
(``record.shell.rng``, a SplitMix64 state seeded from the env's ``np_random``
at every reset), so runs are reproducible per seed, cost no Python per env,
and a single env and a vector env given the same seeds draw the same numbers.

These functions take the shell's own parts of a record and of a config
(``record.shell``, ``record.disturbance``, ``cfg.shell``: nested records of
one layout for every task), arrays and numbers, so that one compiled version
serves every task.

The termination codes shared by every task (the player's own limits) are the
first entries of :data:`PLAYER_TERMINATIONS`; a task appends its own.

Speed: these kernels are compiled with numba's ``numpy`` error model (a float
division by zero gives an IEEE infinity or NaN instead of raising; no divisor
here can be zero, and the ``python`` model's check of every division slows a
step's action handling several times). Where the actuators are ideal and
there are no pushes (:func:`plain`), a vector step calls
:func:`begin_plain_step` in a loop of its own: the same results as
:func:`begin_step`, without its rarely taken branches, whose mere presence in
the loop slows every env's step down.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .. import generated_dynamics as gen
from ..params import StateIndex

__all__ = [
    "PLAYER_TERMINATIONS",
    "REFUSED",
    "RUNNING",
    "begin_plain_step",
    "begin_step",
    "clip_observation",
    "commanded_inputs",
    "finish_observation",
    "plain",
    "player_termination",
]

#: Returned by :func:`step_env` for a non-finite action (the env raises ``ValueError``).
REFUSED = -1
#: Termination code of a running episode.
RUNNING = 0

#: Reasons every task can end with; a task's own reasons follow these. The
#: code of a reason is its position in the task's ``termination_reasons``.
PLAYER_TERMINATIONS = (
    None,  # running
    "numerical_blowup",  # the integrator produced a non-finite state (the last finite one is kept)
    "stool_dropped",  # |theta| > pi/2
    "arm_limit",  # l outside ARM_LIMITS (l = 0 is the model's singularity)
    "leg_limit",  # y outside LEG_LIMITS
    "velocity_limit",  # a rate beyond what the plant can do under control
)
NUMERICAL_BLOWUP = PLAYER_TERMINATIONS.index("numerical_blowup")
STOOL_DROPPED = PLAYER_TERMINATIONS.index("stool_dropped")
ARM_LIMIT = PLAYER_TERMINATIONS.index("arm_limit")
LEG_LIMIT = PLAYER_TERMINATIONS.index("leg_limit")
VELOCITY_LIMIT = PLAYER_TERMINATIONS.index("velocity_limit")

THETA_LIMIT = math.pi / 2  # rad
ARM_LIMITS = (0.25, 3.0)  # m
LEG_LIMITS = (0.2, 4.0)  # m
RATE_LIMITS = (30.0, 30.0, 30.0, 60.0)  # m/s, m/s, m/s, rad/s

_X, _Y, _L, _THETA = (int(StateIndex[name]) for name in ("x", "y", "l", "theta"))
_RATES = int(StateIndex.x_dot)  # the four rates follow the four coordinates

# SplitMix64 (Steele, Lea & Flood 2014): one uint64 of state, full period, good
# enough statistics for disturbances. Every constant is uint64 so that numba
# keeps the arithmetic in wrapping 64-bit integers.
_GOLDEN_GAMMA = np.uint64(0x9E3779B97F4A7C15)
_MIX_1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX_2 = np.uint64(0x94D049BB133111EB)
_SHIFT_30, _SHIFT_27, _SHIFT_31, _SHIFT_11 = (np.uint64(k) for k in (30, 27, 31, 11))
_TO_UNIT = 1.0 / 9007199254740992.0  # 2**-53


@njit(cache=True, error_model="numpy")
def next_uniform(rng):
    """A uniform draw in [0, 1) from the SplitMix64 state ``rng[0]`` (advances it)."""
    z = rng[0] + _GOLDEN_GAMMA
    rng[0] = z
    z = (z ^ (z >> _SHIFT_30)) * _MIX_1
    z = (z ^ (z >> _SHIFT_27)) * _MIX_2
    z = z ^ (z >> _SHIFT_31)
    return (z >> _SHIFT_11) * _TO_UNIT


@njit(cache=True, error_model="numpy")
def next_normal_pair(rng):
    """Two independent standard normal draws from the stream ``rng`` (Marsaglia's polar
    method: a point uniform in the unit disc, no sine or cosine)."""
    while True:
        u = 2.0 * next_uniform(rng) - 1.0
        v = 2.0 * next_uniform(rng) - 1.0
        s = u * u + v * v
        if 0.0 < s < 1.0:
            scale = math.sqrt(-2.0 * math.log(s) / s)
            return u * scale, v * scale


@njit(cache=True, error_model="numpy")
def next_normal(rng):
    """A standard normal draw from the stream ``rng`` (the first of a pair)."""
    return next_normal_pair(rng)[0]


@njit(cache=True, error_model="numpy")
def player_termination(s):
    """Termination code of the player's own limits for the 8-state ``s`` (0: within them)."""
    # Every limit at once, without a branch (a NaN fails every comparison); the reason,
    # in its order, only when one is crossed.
    within = ((abs(s[_X]) < math.inf) & (abs(s[_THETA]) <= THETA_LIMIT)
              & (s[_L] >= ARM_LIMITS[0]) & (s[_L] <= ARM_LIMITS[1])
              & (s[_Y] >= LEG_LIMITS[0]) & (s[_Y] <= LEG_LIMITS[1])
              & (abs(s[_RATES]) <= RATE_LIMITS[0]) & (abs(s[_RATES + 1]) <= RATE_LIMITS[1])
              & (abs(s[_RATES + 2]) <= RATE_LIMITS[2]) & (abs(s[_RATES + 3]) <= RATE_LIMITS[3]))
    if within:
        return RUNNING
    for i in range(8):
        if not math.isfinite(s[i]):
            return NUMERICAL_BLOWUP
    if abs(s[_THETA]) > THETA_LIMIT:
        return STOOL_DROPPED
    if s[_L] < ARM_LIMITS[0] or s[_L] > ARM_LIMITS[1]:
        return ARM_LIMIT
    if s[_Y] < LEG_LIMITS[0] or s[_Y] > LEG_LIMITS[1]:
        return LEG_LIMIT
    for i in range(4):
        if abs(s[_RATES + i]) > RATE_LIMITS[i]:
            return VELOCITY_LIMIT
    return RUNNING


@njit(cache=True, error_model="numpy")
def _clipped(value, limit):
    return min(max(value, -limit), limit)


@njit(cache=True, error_model="numpy")
def _push(player, state, p, probability, impulse):
    """Maybe kick the player horizontally: the generalized impulse (P, 0, 0, 0)."""
    happens = next_uniform(state.rng)
    direction = next_uniform(state.rng)
    if happens >= probability:
        return
    P = impulse if direction < 0.5 else -impulse
    inverse_mass = gen.inverse_mass_matrix(player, p)
    for i in range(4):
        player[_RATES + i] += inverse_mass[i, 0] * P


@njit(cache=True, error_model="numpy")
def _actuate(state, levels, cfg, Q):
    """Step 3 of the module docstring for the command ``Q`` at the episode's ``levels``;
    returns the applied inputs."""
    delay = levels.action_delay
    if delay > 0:  # a ring of the last `delay` commands: read the oldest, store the newest
        head = state.queue_head
        delayed = (state.queue[head, 0], state.queue[head, 1], state.queue[head, 2],
                   state.queue[head, 3])
        for i in range(4):
            state.queue[head, i] = Q[i]
        state.queue_head = (head + 1) % delay
        Q = delayed
    k = levels.lag_factor
    for i in range(4):
        state.applied[i] += k * (Q[i] - state.applied[i])
    Q = (state.applied[0], state.applied[1], state.applied[2], state.applied[3])
    if levels.torque_noise_mul > 0.0 or levels.torque_noise_add > 0.0:
        noisy = [0.0, 0.0, 0.0, 0.0]
        for i in range(4):
            z_mul, z_add = next_normal_pair(state.rng)
            value = Q[i] * (1.0 + levels.torque_noise_mul * z_mul)
            value += levels.torque_noise_add * cfg.q_max[i] * z_add
            noisy[i] = _clipped(value, cfg.q_max[i])
        Q = (noisy[0], noisy[1], noisy[2], noisy[3])
    return Q


@njit(cache=True, error_model="numpy")
def commanded_inputs(action, cfg):
    """Steps 1–2 of the module docstring: ``(ok, a, Q)``, ``ok`` False for a non-finite
    ``action``, else the normalized, clipped action and the commanded inputs (tuples)."""
    a = (0.0, 0.0, 0.0, 0.0)
    for i in range(4):
        if not math.isfinite(action[i]):
            return False, a, a
    scale, q_max = cfg.action_scale, cfg.q_max
    a = (_clipped(action[0] / scale[0], 1.0), _clipped(action[1] / scale[1], 1.0),
         _clipped(action[2] / scale[2], 1.0), _clipped(action[3] / scale[3], 1.0))
    Q = (a[0] * q_max[0], a[1] * q_max[1], a[2] * q_max[2], a[3] * q_max[3])
    return True, a, Q


@njit(cache=True, error_model="numpy")
def begin_step(player, state, levels, cfg, action, p, Q_out):
    """Steps 1–4 of the module docstring for one env: ``player`` its 8-state, ``state``
    and ``levels`` the shell's parts of its record (``record.shell``,
    ``record.disturbance``), ``cfg`` the shell's part of the config. Returns
    ``(ok, a, Q)``: ``ok`` False (and nothing touched) for a non-finite action, else the
    normalized commanded action and the applied inputs, as tuples."""
    ok, a, Q = commanded_inputs(action, cfg)
    if not ok:
        return ok, a, Q
    if cfg.actuators_ideal:
        for i in range(4):
            state.applied[i] = Q[i]
    else:
        Q = _actuate(state, levels, cfg, Q)
    for i in range(4):
        Q_out[i] = Q[i]
    if cfg.pushes:
        _push(player, state, p, levels.push_probability, levels.push_impulse)
    return True, a, Q


@njit(cache=True, error_model="numpy")
def plain(cfg):
    """Whether :func:`begin_plain_step` may stand for :func:`begin_step` under the
    shell config ``cfg``: ideal actuators and no pushes in any episode (no random draw,
    nothing but the command)."""
    return cfg.actuators_ideal and not cfg.pushes


@njit(cache=True, error_model="numpy")
def begin_plain_step(state, cfg, action, Q_out):
    """:func:`begin_step` where :func:`plain` holds, with the same results: the command
    is applied as it is. A vector step runs it in a loop of its own (the general
    step's rarely taken branches, in the same loop, make every env's step slower)."""
    ok, a, Q = commanded_inputs(action, cfg)
    if not ok:
        return ok, a, Q
    for i in range(4):
        state.applied[i] = Q[i]
        Q_out[i] = Q[i]
    return True, a, Q


@njit(cache=True, error_model="numpy")
def finish_observation(state, levels, low, high, obs):
    """Step 6: observation noise at the episode's level (``levels``, the record's
    ``disturbance``), then the clip to the box ``[low, high]``."""
    std = levels.observation_noise_std
    if std > 0.0:
        n = obs.shape[0]
        for i in range(0, n - 1, 2):  # both draws of each Box–Muller pair
            z0, z1 = next_normal_pair(state.rng)
            obs[i] += std * z0
            obs[i + 1] += std * z1
        if n % 2:
            obs[n - 1] += std * next_normal(state.rng)
    clip_observation(low, high, obs)


@njit(cache=True, error_model="numpy")
def clip_observation(low, high, obs):
    """The clip of step 6 alone: :func:`finish_observation` without observation noise."""
    for i in range(obs.shape[0]):
        value = obs[i]  # the same as min(max(value, low), high), in fewer branches
        if value < low[i]:
            value = low[i]
        if value > high[i]:
            value = high[i]
        obs[i] = value
