"""Drubble-v0: hold the bar stool's seat at a target point (no ball).

The task: its config (:class:`DrubbleTask`), start, compiled step kernel, info
fields and termination reasons; the shell (:mod:`drubble_gym.shell`) makes the
single env (:class:`DrubbleEnv`) and the native vector env
(:class:`DrubbleVectorEnv`) from it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any, ClassVar

import numpy as np
from numba import njit, prange

from .. import dynamics as dy
from .. import generated_dynamics as gen
from ..drubble_reward import EFFORT_WEIGHT, SEAT_LENGTH_SCALE
from ..params import Params, StateIndex
from ..shell import Task, TaskEnv, TaskKernels, TaskVectorEnv, kernels
from ..shell.batch import UniformBox
from ..shell.kernels import ARM_LIMITS, LEG_LIMITS, PLAYER_TERMINATIONS, RATE_LIMITS
from ..shell.task import MirrorSymmetry, check_fields

__all__ = ["DrubbleEnv", "DrubbleTask", "DrubbleVectorEnv", "TERMINATION_REASONS"]

TERMINATION_REASONS = PLAYER_TERMINATIONS + (
    "out_of_bounds",  # |x - target_x| > X_LIMIT
)
OUT_OF_BOUNDS = TERMINATION_REASONS.index("out_of_bounds")
X_LIMIT = 20.0  # m

# Start: half-widths of the uniform noise around (target_x, y_eq, l_eq, 0, 0, 0, 0, 0).
START_HALF_WIDTHS = np.array([8.0, 0.1, 0.1, 0.3, 0.5, 0.5, 0.5, 0.5])
_START_BOX = UniformBox(-START_HALF_WIDTHS, START_HALF_WIDTHS)
_START_LOW, _START_SPAN = _START_BOX.low, _START_BOX.span

_X = int(StateIndex.x)

#: What the mirror through the target's vertical flips: the player's position and
#: tilt with their rates, and the run force and wrist moment (``gen.STATE_NAMES`` and
#: ``gen.INPUT_NAMES``); the seat's height, the leg and the arm are unchanged.
MIRRORED_STATES = ("x", "theta", "x_dot", "theta_dot")
MIRRORED_INPUTS = ("Qx", "Qth")

#: Envs the vector step integrates together, stage by stage (one block of lanes).
LANES = dy.BATCH_LANES
#: Blocks a thread takes at a time (with one scratch).
CHUNK_BLOCKS = 8
#: One block's gathered inputs to the lane integrator (the vector step's scratch).
BLOCK_DTYPE = np.dtype([
    ("states", np.float64, (LANES, 8)),
    ("Q", np.float64, (LANES, 4)),
    ("p", np.float64, (LANES, len(gen.PARAMETER_NAMES))),
    ("effort", np.float64, (LANES,)),
    ("env", np.int64, (LANES,)),
    ("sin", np.float64, (LANES,)),  # of each integrated tilt
    ("cos", np.float64, (LANES,)),
    ("error", np.float64, (LANES,)),  # seat from the target
    ("seat", np.float64, (LANES, 2)),
], align=True)


# --------------------------------------------------------------------------
# Kernels: the task's step, observation and termination (numba)
# --------------------------------------------------------------------------
@njit(cache=True, error_model="numpy")
def _termination_of(s, cfg):
    code = kernels.player_termination(s)
    if code == kernels.RUNNING and abs(s[_X] - cfg.target_x) > X_LIMIT:
        return OUT_OF_BOUNDS
    return code


@njit(cache=True, error_model="numpy")
def _termination(record, p, cfg):
    return _termination_of(record.player, cfg)


@njit(cache=True, error_model="numpy")
def _observe(record, p, cfg, obs):
    for i in range(8):
        obs[i] = record.player[i]


@njit(cache=True, error_model="numpy")
def _effort_reward(a):
    """The effort term of the reward for the normalized, clipped action ``a``."""
    return -EFFORT_WEIGHT * 0.25 * (a[0] * a[0] + a[1] * a[1] + a[2] * a[2] + a[3] * a[3])


@njit(cache=True, error_model="numpy")
def _finish(record, s, effort, p, cfg, obs, out):
    """Everything after the integration: ``s`` the integrated state (an 8-tuple or a row),
    ``effort`` the effort reward. Keeps the state, writes the reward, outputs and
    observation; returns the termination code."""
    code = _outputs(record, s, effort, p, cfg, obs, out)
    kernels.finish_observation(record.shell, record.disturbance, cfg.obs_low, cfg.obs_high,
                               obs)
    return code


@njit(cache=True, error_model="numpy")
def _outputs(record, s, effort, p, cfg, obs, out):
    """:func:`_finish` but for the observation's noise and clip."""
    code = _keep(record, s, cfg)
    theta = record.player[3]
    error, seat_x, seat_y = _seat_error(record.player, p, cfg, math.sin(theta), math.cos(theta))
    _write(record, effort, math.exp(-error / SEAT_LENGTH_SCALE), error, seat_x, seat_y, p, cfg,
           obs, out)
    return code


@njit(cache=True, error_model="numpy")
def _keep(record, s, cfg):
    """The termination code of the integrated state ``s``, kept in the record unless it
    blew up (then the last finite state is kept)."""
    code = _termination_of(s, cfg)
    if code != kernels.NUMERICAL_BLOWUP:
        state = record.player
        for i in range(8):
            state[i] = s[i]
    return code


@njit(cache=True, error_model="numpy")
def _seat_error(state, p, cfg, sin_theta, cos_theta):
    """The seat's distance from the target and the seat's position, given the sine and
    cosine of the state's tilt (the arithmetic of ``generated_dynamics.seat_position``)."""
    seat_x = -state[2] * sin_theta + state[0]
    seat_y = cos_theta * state[2] + p[2] + state[1]
    return math.hypot(seat_x - cfg.target_x, seat_y - cfg.target_y), seat_x, seat_y


@njit(cache=True, error_model="numpy")
def _write(record, effort, tracking, error, seat_x, seat_y, p, cfg, obs, out):
    """The step's outputs and raw observation."""
    out.reward_tracking = tracking
    out.reward_effort = effort
    out.reward = tracking + effort
    out.seat_error = error
    out.seat_position[0] = seat_x
    out.seat_position[1] = seat_y
    _observe(record, p, cfg, obs)


@njit(cache=True, error_model="numpy")
def _step(record, action, p, cfg, obs, out):
    ok, a, Q = kernels.begin_step(record.player, record.shell, record.disturbance, cfg.shell,
                                  action, p, out.Q)
    if not ok:
        return kernels.REFUSED
    state = record.player
    s = (state[0], state[1], state[2], state[3], state[4], state[5], state[6], state[7])
    s = dy.rk4_tuple_kernel(s, Q, p, cfg.shell.dt, cfg.shell.substeps)
    return _finish(record, s, _effort_reward(a), p, cfg, obs, out)


@njit(cache=True, error_model="numpy")
def _start(record, p, cfg, obs):
    _observe(record, p, cfg, obs)
    kernels.finish_observation(record.shell, record.disturbance, cfg.obs_low, cfg.obs_high,
                               obs)
    return _termination(record, p, cfg)


@njit(cache=True, error_model="numpy")
def _step_one(records, action, p, cfg, obs, out):
    return _step(records[0], action, p[0], cfg[0], obs[0], out[0])


@njit(cache=True, error_model="numpy")
def _gather(record, n, a, Q, p, lanes, scratch):
    """Put env ``n``'s state, inputs, parameters and effort reward in lane ``lanes``."""
    player = record.player
    states, Q_lanes, plant = scratch.states, scratch.Q, scratch.p
    for i in range(8):
        states[lanes, i] = player[i]
    for i in range(4):
        Q_lanes[lanes, i] = Q[i]
    for i in range(p.shape[1]):
        plant[lanes, i] = p[n, i]
    scratch.effort[lanes] = _effort_reward(a)
    scratch.env[lanes] = n


@njit(cache=True, error_model="numpy")
def _step_block(records, actions, p, cfg, skip, obs, out, codes, first, last, scratch, work):
    """Envs ``first:last`` (at most ``LANES``) not in ``skip``: each one's actions, then
    one RK4 integration of all of them, lane by lane
    (:func:`~drubble_gym.generated_dynamics.rk4_control_step_lanes`, the single env's
    arithmetic to the last bit), then each one's reward, termination and observation.
    ``scratch`` holds the block's gathered states, inputs, parameters and effort terms."""
    lanes = 0
    if kernels.plain(cfg.shell):
        for n in range(first, last):
            if skip[n]:
                continue
            ok, a, Q = kernels.begin_plain_step(records[n].shell, cfg.shell, actions[n],
                                                out[n].Q)
            if ok:
                _gather(records[n], n, a, Q, p, lanes, scratch)
                lanes += 1
            else:
                codes[n] = kernels.REFUSED
    else:
        for n in range(first, last):
            if skip[n]:
                continue
            record = records[n]
            ok, a, Q = kernels.begin_step(record.player, record.shell, record.disturbance,
                                          cfg.shell, actions[n], p[n], out[n].Q)
            if ok:
                _gather(record, n, a, Q, p, lanes, scratch)
                lanes += 1
            else:
                codes[n] = kernels.REFUSED
    gen.rk4_control_step_lanes(scratch.states, scratch.Q, scratch.p, 0, lanes, cfg.shell.dt,
                               cfg.shell.substeps, work)
    # The rest in passes over the block, each a loop of independent envs around at most
    # one library call (sin and cos, hypot, exp), so that the CPU overlaps the envs.
    envs = scratch.env
    for j in range(lanes):
        codes[envs[j]] = _keep(records[envs[j]], scratch.states[j], cfg)
    for j in range(lanes):
        theta = records[envs[j]].player[3]
        scratch.sin[j] = math.sin(theta)
        scratch.cos[j] = math.cos(theta)
    for j in range(lanes):
        n = envs[j]
        scratch.error[j], scratch.seat[j, 0], scratch.seat[j, 1] = _seat_error(
            records[n].player, p[n], cfg, scratch.sin[j], scratch.cos[j])
    for j in range(lanes):
        n = envs[j]
        error = scratch.error[j]
        _write(records[n], scratch.effort[j], math.exp(-error / SEAT_LENGTH_SCALE), error,
               scratch.seat[j, 0], scratch.seat[j, 1], p[n], cfg, obs[n], out[n])
    if cfg.shell.observation_noise:
        for j in range(lanes):
            n = envs[j]
            kernels.finish_observation(records[n].shell, records[n].disturbance, cfg.obs_low,
                                       cfg.obs_high, obs[n])
    else:
        for j in range(lanes):
            kernels.clip_observation(cfg.obs_low, cfg.obs_high, obs[envs[j]])


@njit(cache=True, parallel=True, error_model="numpy")
def _step_many(records, actions, p, cfg, skip, obs, out, codes):
    n = records.shape[0]
    blocks = (n + LANES - 1) // LANES
    per_chunk = CHUNK_BLOCKS
    chunks = (blocks + per_chunk - 1) // per_chunk
    for chunk in prange(chunks):  # one scratch per run of blocks
        scratch = np.empty(1, BLOCK_DTYPE)
        work = np.empty((gen.LANE_WORK_ROWS, LANES))
        for block in range(chunk * per_chunk, min((chunk + 1) * per_chunk, blocks)):
            first = block * LANES
            _step_block(records, actions, p, cfg[0], skip, obs, out, codes, first,
                        min(first + LANES, n), scratch[0], work)


@njit(cache=True, error_model="numpy")
def _start_one(records, i, p, cfg, obs):
    return _start(records[i], p[i], cfg[0], obs[i])


@njit(cache=True, error_model="numpy")
def _start_many(records, draws, centre, p, cfg, obs):
    """Starts without options from ``rng.random`` draws: ``centre`` (the nominal
    plant's) plus ``_START_BOX``'s point, as ``DrubbleTask.start``; see
    ``TaskKernels.start_many``."""
    for j in range(records.shape[0]):
        player = records[j].player
        for i in range(8):
            player[i] = centre[i] + (_START_LOW[i] + _START_SPAN[i] * draws[j, i])
        if _start(records[j], p[j], cfg[0], obs[j]):
            return j
    return -1


# --------------------------------------------------------------------------
# The task
# --------------------------------------------------------------------------
@dataclass(frozen=True)
class DrubbleTask(Task):
    """Everything that defines a Drubble-v0 variant, validated (the keywords of ``make``)."""

    target_x: float = 0.0
    target_y: float = 3.2

    env_id: ClassVar[str] = "Drubble-v0"
    obs_dim: ClassVar[int] = 8
    config_fields: ClassVar[list[tuple]] = [("target_x", np.float64), ("target_y", np.float64)]
    output_fields: ClassVar[list[tuple]] = [
        ("reward_tracking", np.float64),
        ("reward_effort", np.float64),
        ("seat_error", np.float64),
        ("seat_position", np.float64, (2,)),
    ]
    termination_reasons: ClassVar[tuple[str | None, ...]] = TERMINATION_REASONS
    kernels: ClassVar[TaskKernels] = TaskKernels(_step_one, _step_many, _start_one,
                                                 _start_many)
    start_draws: ClassVar[int] = _START_BOX.low.size

    def _validate(self) -> None:
        check_fields(self, reals=("target_x",), positive=("target_y",))
        if not LEG_LIMITS[0] < self.target_y - self.params.d < LEG_LIMITS[1] + ARM_LIMITS[1]:
            raise ValueError(f"target_y = {self.target_y} m cannot be reached by the seat")

    def observation_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Every non-terminal state lies strictly inside: x within the run limit + 5 m,
        the rates within twice their limits."""
        rates = 2.0 * np.array(RATE_LIMITS)
        high = np.array([self.target_x + X_LIMIT + 5.0, 5.0, 4.0, math.pi, *rates])
        low = np.array([self.target_x - X_LIMIT - 5.0, 0.0, 0.0, -math.pi, *(-rates)])
        return low, high

    def _fill_config(self, row: np.void) -> None:
        row["target_x"] = self.target_x
        row["target_y"] = self.target_y

    @cached_property
    def _nominal_rest(self) -> np.ndarray:
        return dy.equilibrium(self.params)

    def start(self, rng: np.random.Generator, options: dict[str, np.ndarray], plant: Params,
              record: np.void) -> None:
        if "state" in options:
            state = options["state"]
        else:
            rest = self._nominal_rest if plant is self.params else dy.equilibrium(plant)
            state = self._start_centre(rest) + _START_BOX.draw(rng)
        record["player"] = state

    def _start_centre(self, rest: np.ndarray) -> np.ndarray:
        return np.array([self.target_x, rest[1], rest[2], 0.0, 0.0, 0.0, 0.0, 0.0])

    def start_constants(self) -> np.ndarray:
        """The centre of the nominal plant's starts."""
        return self._start_centre(self._nominal_rest)

    def mirror_symmetry(self) -> MirrorSymmetry:
        """The mirror about the vertical through the target. The dynamics, the reward,
        the terminations and the start distribution are all symmetric under it (and so
        is every disturbance's distribution), so a mirrored trajectory is as likely
        and earns the same rewards."""
        centre = np.zeros(self.obs_dim)
        centre[_X] = self.target_x
        return MirrorSymmetry(
            observation_signs=np.array([-1.0 if n in MIRRORED_STATES else 1.0
                                        for n in gen.STATE_NAMES]),
            observation_centre=centre,
            action_signs=np.array([-1.0 if n in MIRRORED_INPUTS else 1.0
                                   for n in gen.INPUT_NAMES]),
        )

    def renderer_options(self) -> dict[str, Any]:
        return {"wrist_offset": self.params.d}

    def scene(self, record: np.void, plant: Params, hud) -> dict[str, Any]:
        return {
            "state": record["player"],
            "target": (self.target_x, self.target_y),
            "hud": f"t = {hud.steps * self.dt:5.2f} s   reward = {hud.last_reward:5.3f}   "
                   f"return = {hud.episode_return:7.2f}",
        }


class DrubbleEnv(TaskEnv):
    """
    ## Description

    dRuBbLe without the ball: a player who holds a bar stool overhead must bring
    the centre of the stool's seat to a target point (by default 3.2 m above the
    ground, the height at which the game's ball is met) and hold it there. The
    plant is the game's 4-degree-of-freedom model (docs/design.md, sections 1-3): the
    player is a point mass on a leg spring that runs along the ground, and the
    stool is a point mass on a telescoping, spring-loaded arm with a sprung
    wrist. Its equations of motion are derived with SymPy (Kane's and
    Lagrange's methods, proven equal) and code-generated into
    `drubble_gym.generated_dynamics`.

    ## Action Space

    `Box(-1, 1, (4,), float32)`, generalized input forces as a fraction of their
    strengths, `Q = a ⊙ Q_max`. Out-of-range actions are clipped to `[-1, 1]`;
    a NaN or infinite action, or one of another shape, raises `ValueError` and
    leaves the env unchanged. With `physical_actions=True` the space is
    `Box(-Q_max, Q_max)` in physical units and actions are clipped to it.

    | Num | Action | Q_max (default) | Unit |
    |-----|--------|-----------------|------|
    | 0 | `Qx`: run force on the player (+x) | 765.18 | N |
    | 1 | `Qy`: leg force (+y, jump / stand up) | 394.15 | N |
    | 2 | `Ql`: arm force along the stool (extend) | 114.65 | N |
    | 3 | `Qθ`: wrist moment (tilts the stool toward −x) | 222.07 | N·m |

    ## Observation Space

    `Box((8,), float32)`: the state, SI units. The bounds contain every
    non-terminal state with a margin; an observation is clipped to them (only a
    terminal one can reach them).

    | Num | Observation | Min | Max | Unit |
    |-----|-------------|-----|-----|------|
    | 0 | `x`: player position | target_x − 25 | target_x + 25 | m |
    | 1 | `y`: player height (centre of mass) | 0 | 5 | m |
    | 2 | `l`: arm length, wrist to seat | 0 | 4 | m |
    | 3 | `θ`: stool tilt, positive toward −x | −π | π | rad |
    | 4 | `ẋ` | −60 | 60 | m/s |
    | 5 | `ẏ` | −60 | 60 | m/s |
    | 6 | `l̇` | −60 | 60 | m/s |
    | 7 | `θ̇` | −120 | 120 | rad/s |

    The seat is at `(x − l sin θ, y + d + l cos θ)`.

    ## Rewards

    With `e = ‖p_seat − (target_x, target_y)‖` and `a` the normalized, clipped
    action:

        r = exp(−e / 0.25 m) − 0.05 · mean(a²)

    so a step earns at most 1 and an episode at most 500. `info` has
    `reward_tracking` (first term), `reward_effort` (second term, ≤ 0),
    `seat_error` (`e`, m), `seat_position` (m) and `Q` (the physical inputs
    applied, after clipping).

    The registered `reward_threshold` is the mean return of the LQR controller
    (`drubble_gym.controllers.LQRController`) over the starts `reset(seed=s)`,
    `s = 0..99` (`drubble_gym.DRUBBLE_V0_REWARD_THRESHOLD`; it and the other
    controllers' returns are in the README's nominal table, from
    `python -m train benchmark --no-robustness`).

    ## Starting State

    `x ~ target_x + U(−8, 8)` m, `y` and `l` at the plant's static equilibrium
    (1.112 m and 1.449 m by default) `+ U(−0.1, 0.1)` m, `θ ~ U(−0.3, 0.3)` rad,
    each rate `~ U(−0.5, 0.5)`. `reset(options={"state": s})` starts from the
    exact state `s` (8 numbers; it must not be terminal).

    ## Episode End

    Terminated (`info["termination"]` names the reason) when:
    - `stool_dropped`: `|θ| > π/2`;
    - `arm_limit`: `l` leaves `[0.25, 3.0]` m (the model is singular at `l = 0`);
    - `leg_limit`: `y` leaves `[0.2, 4.0]` m;
    - `out_of_bounds`: `|x − target_x| > 20` m;
    - `velocity_limit`: `|ẋ|`, `|ẏ|` or `|l̇|` above 30 m/s, or `|θ̇|` above 60 rad/s;
    - `numerical_blowup`: the integrator produced a non-finite state (the last
      finite state is kept and observed; never seen in testing, a safety net).

    Truncated by the env itself after `time_limit` s (default 10 s: 500 steps
    at the default `dt`); the registry adds no `TimeLimit`, and
    `gymnasium.make(..., max_episode_steps=k)` truncates earlier as usual.

    ## Arguments

    ```python
    import gymnasium as gym
    import drubble_gym

    env = gym.make("Drubble-v0", render_mode="rgb_array", target_y=3.0, mp=60.0)
    ```

    - `params`: a `drubble_gym.Params` (the default: the game's values), and/or
      any of its fields as a keyword (`mp=60.0`, `Kl=400.0`, ...), which
      override it.
    - `target_x`, `target_y` (m): the seat target, default `(0.0, 3.2)`.
    - `dt` (s, default 0.02, at most 0.1): the control period; `substeps`
      (default 4, at most 100): RK4 steps per control period.
    - `time_limit` (s, default 10): the episode length.
    - `physical_actions` (default `False`): actions in N, N, N, N·m.
    - `observation_noise_std` (default 0): Gaussian noise (SI units, the same
      standard deviation on every component) added to each observation.
    - `push_rate` (1/s, default 0) and `push_impulse` (N·s, default 0): random
      horizontal pushes on the player, a Poisson process with that rate, each
      of that size with a random sign.
    - `param_spread` (default 0): at each reset, each of the 13 model parameters
      (masses, lengths, gravity, stiffnesses, dampers; not the input strengths)
      is scaled by `U(1 − spread, 1 + spread)`.
    - The actuators (all off by default): `action_delay` (control steps, 0 to
      10) applies each command that many steps late (zero before the first
      one arrives); `actuator_time_constant` (s) passes the inputs through a
      first-order lag, updated once per step with the exact step response
      `1 − exp(−dt/τ)`; `torque_noise_mul` and `torque_noise_add` multiply each
      input by `1 + N(0, mul²)` and add `N(0, add²) · Q_max`; the result is
      saturated at `±Q_max`, and `info["Q"]` is what was applied.
    - Each disturbance keyword above is a number (the level of every episode)
      or a range `(low, high)`: each episode then draws its level at reset,
      uniform in `[low, high]` (`action_delay`: an integer, each of `low` to
      `high` equally likely); `param_spread=(0, 0.3)` draws the episode's
      spread, then the plant's factors with it. With any range, `info` at
      reset and at every step holds `info["disturbance"]`, the episode's
      level of each keyword given as a range (e.g. `{"action_delay": 3,
      "param_spread": 0.12}`). A degenerate range `(v, v)` draws nothing and
      runs exactly as `v`. A bad range (low above high, not two numbers, a
      level out of the keyword's bounds) raises `ValueError` or `TypeError`.
    - `render_mode`: `"human"` or `"rgb_array"` (pygame, `pip install "drubble-gym[render]"`).

    All randomness comes from `self.np_random`: the disturbance levels of the
    keywords given as ranges (first, in the order of the Arguments above), the
    plant and the start are drawn from it at each reset, and pushes and
    observation and torque noise from a stream seeded from it at each reset
    (inside the compiled step, so the native vector env draws them at no
    Python cost per env).

    ## Version History

    - v0: initial version.
    """

    task_class = DrubbleTask

    @property
    def target_x(self) -> float:
        return self.task.target_x

    @property
    def target_y(self) -> float:
        return self.task.target_y


class DrubbleVectorEnv(TaskVectorEnv):
    """`num_envs` copies of `Drubble-v0` stepped together in one compiled kernel.

    The same arguments and semantics as `DrubbleEnv` (see its docstring), with
    next-step autoreset, per-env generators seeded `seed + i` as
    `gymnasium.vector.SyncVectorEnv` seeds its envs (so the two agree step for
    step), and `max_episode_steps` to truncate earlier than `time_limit`.
    `reset(options={"state": s})` takes one state `(8,)` for every env or one
    per env `(N, 8)`, and `{"reset_mask": m}` resets only the envs in `m`.

    `info` holds arrays over the envs for `reward_tracking`, `reward_effort`,
    `seat_error`, `seat_position` `(N, 2)` and `Q` `(N, 4)`, each with its
    `_key` mask (False, and the value 0, on a resetting env), and `termination`
    (an object array with the reasons, masked by `_termination`). With
    disturbance ranges, every reset and step info also holds
    `info["disturbance"]` as `SyncVectorEnv` nests the single envs' dicts:
    one array over the envs per ranged keyword (each env's current episode's
    level, a resetting env's new one) with its `_key` mask, and
    `info["_disturbance"]`.
    """

    task_class = DrubbleTask
