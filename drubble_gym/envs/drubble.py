"""Drubble-v0: hold the bar stool's seat at a target height (no ball)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numba import njit, prange

from .. import dynamics as dy
from .. import generated_dynamics as gen
from ..params import Params

__all__ = ["DrubbleEnv", "DrubbleVectorEnv", "TERMINATION_REASONS"]

# Reward shaping constants (DESIGN.md section 4).
SEAT_LENGTH_SCALE = 0.25  # m: the tracking reward falls by e per 0.25 m of seat error
EFFORT_WEIGHT = 0.05

# Termination limits. Index 0 of TERMINATION_REASONS means "still running".
TERMINATION_REASONS = (
    None,
    "numerical_blowup",  # the integrator produced a non-finite state
    "stool_dropped",  # |theta| > pi/2
    "arm_limit",  # l outside [0.25, 3.0] m (l = 0 is the model's singularity)
    "leg_limit",  # y outside [0.2, 4.0] m
    "out_of_bounds",  # |x - target_x| > 20 m
    "velocity_limit",  # a rate beyond what the plant can do under control
)
THETA_LIMIT = math.pi / 2
ARM_LIMITS = (0.25, 3.0)
LEG_LIMITS = (0.2, 4.0)
X_LIMIT = 20.0
RATE_LIMITS = (30.0, 30.0, 30.0, 60.0)  # m/s, m/s, m/s, rad/s

# Start distribution: half-widths of the uniform noise around the centre state
# (target_x, y_eq, l_eq, 0, 0, 0, 0, 0).
START_HALF_WIDTHS = np.array([8.0, 0.1, 0.1, 0.3, 0.5, 0.5, 0.5, 0.5])

# Layout of the float64 task vector handed to the kernels.
_CFG_DT, _CFG_SUBSTEPS, _CFG_TX, _CFG_TY = 0, 1, 2, 3
_CFG_DIVISOR = 4  # 4 entries: what the action is divided by to normalize it
_CFG_QMAX = 8  # 4 entries: Q = a * q_max
_CFG_LOW = 12  # 8 entries: observation lower bounds
_CFG_HIGH = 20  # 8 entries: observation upper bounds
_CFG_SIZE = 28
# Layout of the per-step output vector.
_OUT_TRACKING, _OUT_EFFORT, _OUT_SEAT_X, _OUT_SEAT_Y, _OUT_ERROR, _OUT_Q = 0, 1, 2, 3, 4, 5
_OUT_SIZE = 9


def observation_bounds(target_x: float) -> tuple[np.ndarray, np.ndarray]:
    """Observation box: every non-terminal state lies strictly inside it."""
    high = np.array([target_x + X_LIMIT + 5.0, 5.0, 4.0, math.pi, *(2.0 * r for r in RATE_LIMITS)])
    low = np.array([target_x - X_LIMIT - 5.0, 0.0, 0.0, -math.pi,
                    *(-2.0 * r for r in RATE_LIMITS)])
    return low, high


# --------------------------------------------------------------------------
# The step kernel (numba): clip, integrate, reward, terminate, observe.
# --------------------------------------------------------------------------
@njit(cache=True)
def _termination_code(s, target_x):
    for i in range(8):
        if not math.isfinite(s[i]):
            return 1
    if abs(s[3]) > THETA_LIMIT:
        return 2
    if s[2] < ARM_LIMITS[0] or s[2] > ARM_LIMITS[1]:
        return 3
    if s[1] < LEG_LIMITS[0] or s[1] > LEG_LIMITS[1]:
        return 4
    if abs(s[0] - target_x) > X_LIMIT:
        return 5
    for i in range(4):
        if abs(s[4 + i]) > RATE_LIMITS[i]:
            return 6
    return 0


@njit(cache=True)
def _clipped(value, limit):
    return min(max(value, -limit), limit)


@njit(cache=True)
def _observe(state, cfg, obs):
    for i in range(8):
        obs[i] = min(max(state[i], cfg[_CFG_LOW + i]), cfg[_CFG_HIGH + i])


@njit(cache=True)
def step_core(state, action, p, cfg, obs, out):
    """Advance one env by one control period, in place.

    Returns -1 for a non-finite action (nothing is touched), else the
    termination code (0 = running). ``out`` receives the reward terms, the
    seat and the applied Q; ``obs`` the float32 observation, clipped to the box.
    """
    for i in range(4):
        if not math.isfinite(action[i]):
            return -1
    a0 = _clipped(action[0] / cfg[_CFG_DIVISOR], 1.0)
    a1 = _clipped(action[1] / cfg[_CFG_DIVISOR + 1], 1.0)
    a2 = _clipped(action[2] / cfg[_CFG_DIVISOR + 2], 1.0)
    a3 = _clipped(action[3] / cfg[_CFG_DIVISOR + 3], 1.0)
    Q = (a0 * cfg[_CFG_QMAX], a1 * cfg[_CFG_QMAX + 1], a2 * cfg[_CFG_QMAX + 2],
         a3 * cfg[_CFG_QMAX + 3])
    s = (state[0], state[1], state[2], state[3], state[4], state[5], state[6], state[7])
    s = dy.rk4_tuple_kernel(s, Q, p, cfg[_CFG_DT], int(cfg[_CFG_SUBSTEPS]))
    code = _termination_code(s, cfg[_CFG_TX])
    if code != 1:  # a blown-up state is not kept: the last finite one is observed
        for i in range(8):
            state[i] = s[i]
    seat_x, seat_y = gen.seat_position(state, p)
    error = math.hypot(seat_x - cfg[_CFG_TX], seat_y - cfg[_CFG_TY])
    out[_OUT_TRACKING] = math.exp(-error / SEAT_LENGTH_SCALE)
    out[_OUT_EFFORT] = -EFFORT_WEIGHT * 0.25 * (a0 * a0 + a1 * a1 + a2 * a2 + a3 * a3)
    out[_OUT_SEAT_X] = seat_x
    out[_OUT_SEAT_Y] = seat_y
    out[_OUT_ERROR] = error
    for i in range(4):
        out[_OUT_Q + i] = Q[i]
    _observe(state, cfg, obs)
    return code


@njit(cache=True, parallel=True)
def _vector_step_kernel(states, actions, p, cfg, skip, obs, out, codes):
    for n in prange(states.shape[0]):
        if skip[n]:
            codes[n] = 0
        else:
            codes[n] = step_core(states[n], actions[n], p[n], cfg, obs[n], out[n])


# --------------------------------------------------------------------------
# Configuration shared by the single and the vector env
# --------------------------------------------------------------------------
def split_kwargs(env_id: str, config_cls: type, params: Params | None,
                 kwargs: dict[str, Any]) -> tuple[Params, dict[str, Any]]:
    """Split env keywords into the plant (``params`` with any field overrides) and
    the options of the dataclass ``config_cls``; unknown names raise ``ValueError``."""
    task_names = {f.name for f in dataclasses.fields(config_cls)} - {"params"}
    param_names = set(Params.field_names())
    unknown = set(kwargs) - task_names - param_names
    if unknown:
        raise ValueError(
            f"unknown keyword argument(s) {sorted(unknown)} for {env_id}; task options: "
            f"{sorted(task_names)}; parameter overrides: {sorted(param_names)}"
        )
    if params is None:
        params = Params()
    elif not isinstance(params, Params):
        raise TypeError(f"params must be a drubble_gym.Params, got {type(params).__name__}")
    overrides = {k: v for k, v in kwargs.items() if k in param_names}
    if overrides:
        params = dataclasses.replace(params, **overrides)
    return params, {k: v for k, v in kwargs.items() if k in task_names}


def check_fields(config: Any, *, reals: tuple[str, ...] = (), positive: tuple[str, ...] = (),
                 non_negative: tuple[str, ...] = (), integers: tuple[str, ...] = (),
                 flags: tuple[str, ...] = ()) -> None:
    """Validate and normalize fields of a frozen config dataclass in place: finite
    numbers (optionally positive / non-negative) become floats, positive integers
    ints, flags bools; a wrong value raises TypeError or ValueError naming it."""
    for name in reals + positive + non_negative:
        value = getattr(config, name)
        if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)):
            raise TypeError(f"{name} must be a number, got {value!r}")
        if not math.isfinite(value):
            raise ValueError(f"{name} must be finite, got {value}")
        if name in positive and value <= 0:
            raise ValueError(f"{name} must be positive, got {value}")
        if name in non_negative and value < 0:
            raise ValueError(f"{name} must be non-negative, got {value}")
        object.__setattr__(config, name, float(value))
    for name in integers:
        _check_positive_int(name, getattr(config, name))
        object.__setattr__(config, name, int(getattr(config, name)))
    for name in flags:
        if not isinstance(getattr(config, name), (bool, np.bool_)):
            raise TypeError(f"{name} must be a bool, got {getattr(config, name)!r}")
        object.__setattr__(config, name, bool(getattr(config, name)))


@dataclass(frozen=True)
class TaskConfig:
    """Everything that defines a Drubble-v0 variant, validated."""

    params: Params
    target_x: float = 0.0
    target_y: float = 3.2
    dt: float = 0.02
    substeps: int = 4
    physical_actions: bool = False
    observation_noise_std: float = 0.0
    push_rate: float = 0.0
    push_impulse: float = 0.0
    param_spread: float = 0.0

    @classmethod
    def from_kwargs(cls, params: Params | None = None, **kwargs: Any) -> TaskConfig:
        params, task_kwargs = split_kwargs("Drubble-v0", cls, params, kwargs)
        return cls(params=params, **task_kwargs)

    def __post_init__(self) -> None:
        check_fields(self, reals=("target_x",), positive=("target_y", "dt"),
                     non_negative=("observation_noise_std", "push_rate", "push_impulse",
                                   "param_spread"),
                     integers=("substeps",), flags=("physical_actions",))
        if self.param_spread >= 1.0:
            raise ValueError(f"param_spread must be below 1 (a relative spread), "
                             f"got {self.param_spread}")
        if not LEG_LIMITS[0] < self.target_y - self.params.d < LEG_LIMITS[1] + ARM_LIMITS[1]:
            raise ValueError(f"target_y = {self.target_y} m cannot be reached by the seat")

    def kernel_vector(self, params: Params) -> np.ndarray:
        cfg = np.empty(_CFG_SIZE)
        cfg[_CFG_DT] = self.dt
        cfg[_CFG_SUBSTEPS] = self.substeps
        cfg[_CFG_TX] = self.target_x
        cfg[_CFG_TY] = self.target_y
        cfg[_CFG_DIVISOR:_CFG_DIVISOR + 4] = params.q_max if self.physical_actions else 1.0
        cfg[_CFG_QMAX:_CFG_QMAX + 4] = params.q_max
        low, high = observation_bounds(self.target_x)
        cfg[_CFG_LOW:_CFG_LOW + 8] = low
        cfg[_CFG_HIGH:_CFG_HIGH + 8] = high
        return cfg

    def action_space(self) -> spaces.Box:
        high = (self.params.q_max if self.physical_actions else np.ones(4)).astype(np.float32)
        return spaces.Box(-high, high, dtype=np.float32)

    def observation_space(self) -> spaces.Box:
        low, high = observation_bounds(self.target_x)
        return spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)

    # -- randomness: each function draws from the generator in a fixed order,
    #    so the vector env reproduces N single envs draw for draw.
    def sample_plant(self, rng: np.random.Generator) -> Params:
        """The plant for one episode: nominal, or with each model parameter scaled."""
        if self.param_spread == 0.0:
            return self.params
        factors = rng.uniform(1.0 - self.param_spread, 1.0 + self.param_spread,
                              len(gen.PARAMETER_NAMES))
        return self.params.scaled(dict(zip(gen.PARAMETER_NAMES, factors.tolist())))

    def sample_start(self, rng: np.random.Generator, plant: Params) -> np.ndarray:
        rest = dy.equilibrium(plant)
        centre = np.array([self.target_x, rest[1], rest[2], 0.0, 0.0, 0.0, 0.0, 0.0])
        return centre + rng.uniform(-START_HALF_WIDTHS, START_HALF_WIDTHS)

    def check_start(self, state: Any) -> np.ndarray:
        s = np.array(state, dtype=np.float64)
        if s.shape != (8,):
            raise ValueError(f'options["state"] must have shape (8,), got {s.shape}')
        if not np.all(np.isfinite(s)):
            raise ValueError(f'options["state"] must be finite, got {s}')
        code = _termination_code(s, self.target_x)
        if code:
            raise ValueError(f'options["state"] {s} is already terminal '
                             f"({TERMINATION_REASONS[code]})")
        return s

    def push(self, rng: np.random.Generator, state: np.ndarray, p: np.ndarray) -> float:
        """Maybe kick the player horizontally; returns the impulse applied (N s)."""
        if self.push_rate == 0.0:
            return 0.0
        happens, direction = rng.random(2)
        if happens >= -math.expm1(-self.push_rate * self.dt):
            return 0.0
        impulse = self.push_impulse if direction < 0.5 else -self.push_impulse
        # A horizontal impulse on the player point: generalized impulse (P, 0, 0, 0).
        state[4:] += gen.inverse_mass_matrix(state, p)[:, 0] * impulse
        return impulse

    def add_noise(self, rng: np.random.Generator, obs: np.ndarray, space: spaces.Box) -> None:
        if self.observation_noise_std > 0.0:
            obs += rng.normal(0.0, self.observation_noise_std, 8).astype(np.float32)
            np.clip(obs, space.low, space.high, out=obs)


def _check_positive_int(name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")


def _check_render_mode(render_mode: str | None, modes: list[str]) -> None:
    if render_mode is not None and render_mode not in modes:
        raise ValueError(f"render_mode must be one of {modes} or None, got {render_mode!r}")


def _hud(time_s: float, reward: float, total: float) -> str:
    return f"t = {time_s:5.2f} s   reward = {reward:5.3f}   return = {total:7.2f}"


class DrubbleEnv(gym.Env[np.ndarray, np.ndarray]):
    """
    ## Description

    dRuBbLe without the ball: a player who holds a bar stool overhead must bring
    the centre of the stool's seat to a target point (by default 3.2 m above the
    ground, the height at which the game's ball is met) and hold it there. The
    plant is the game's 4-degree-of-freedom model (DESIGN.md section 2): the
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

    The registered `reward_threshold` (458) is the mean return of the LQR
    controller (`drubble_gym.controllers.LQRController`) over the starts
    `reset(seed=s)`, `s = 0..99`: LQR 458.0 ± 19.2, hand-tuned PD 450.6 ± 18.4,
    zero action 9.3 ± 29.9, random actions −0.5 ± 16.2, measured with
    `python -m train.benchmark --no-robustness`.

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

    Truncated after 500 steps (10 s at the default `dt`) by the registered
    `TimeLimit`.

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
    - `dt` (s, default 0.02): the control period; `substeps` (default 4): RK4
      steps per control period.
    - `physical_actions` (default `False`): actions in N, N, N, N·m.
    - `observation_noise_std` (default 0): Gaussian noise (SI units, the same
      standard deviation on every component) added to each observation.
    - `push_rate` (1/s, default 0) and `push_impulse` (N·s, default 0): random
      horizontal pushes on the player, a Poisson process with that rate, each
      of that size with a random sign.
    - `param_spread` (default 0): at each reset, each of the 13 model parameters
      (masses, lengths, gravity, stiffnesses, dampers; not the input strengths)
      is scaled by `U(1 − spread, 1 + spread)`.
    - `render_mode`: `"human"` or `"rgb_array"` (pygame, `pip install "drubble-gym[render]"`).

    All randomness comes from `self.np_random`.

    ## Version History

    - v0: initial version.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 50}

    def __init__(self, render_mode: str | None = None, params: Params | None = None,
                 **kwargs: Any) -> None:
        self.task = TaskConfig.from_kwargs(params=params, **kwargs)
        _check_render_mode(render_mode, self.metadata["render_modes"])
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": 1.0 / self.task.dt}
        self.observation_space = self.task.observation_space()
        self.action_space = self.task.action_space()
        self.plant = self.task.params
        self._p = self.plant.vector
        self._cfg = self.task.kernel_vector(self.plant)
        self._state: np.ndarray | None = None
        self._obs = np.zeros(8, dtype=np.float32)
        self._out = np.zeros(_OUT_SIZE)
        self._time = 0.0
        self._return = 0.0
        self._last_reward = 0.0
        self._renderer = None

    # Read-only views of the configuration, for controllers and scripts.
    @property
    def params(self) -> Params:
        return self.task.params

    @property
    def target_x(self) -> float:
        return self.task.target_x

    @property
    def target_y(self) -> float:
        return self.task.target_y

    @property
    def dt(self) -> float:
        return self.task.dt

    @property
    def state(self) -> np.ndarray | None:
        """A copy of the full-precision state (float64), or None before reset."""
        return None if self._state is None else self._state.copy()

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        options = options or {}
        unknown = set(options) - {"state"}
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown)}; known: ['state']")
        # Validate before seeding, so that a refused reset leaves the env as it was.
        start = self.task.check_start(options["state"]) if "state" in options else None
        super().reset(seed=seed)
        self.plant = self.task.sample_plant(self.np_random)
        self._p = self.plant.vector
        self._state = start if start is not None else self.task.sample_start(
            self.np_random, self.plant)
        self._time = 0.0
        self._return = 0.0
        self._last_reward = 0.0
        _observe(self._state, self._cfg, self._obs)
        obs = self._obs.copy()
        self.task.add_noise(self.np_random, obs, self.observation_space)
        if self.render_mode == "human":
            self.render()
        return obs, {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._state is None:
            raise ResetNeeded("call reset() before step()")
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (4,):
            raise ValueError(f"action must have shape (4,), got shape {a.shape}: {action!r}")
        if self.task.push_rate > 0.0:
            if not np.all(np.isfinite(a)):  # checked before the push touches the state
                raise ValueError(f"action must be finite, got {action!r}")
            self.task.push(self.np_random, self._state, self._p)
        code = step_core(self._state, a, self._p, self._cfg, self._obs, self._out)
        if code < 0:
            raise ValueError(f"action must be finite, got {action!r}")
        out = self._out
        reward = float(out[_OUT_TRACKING] + out[_OUT_EFFORT])
        info = {
            "reward_tracking": float(out[_OUT_TRACKING]),
            "reward_effort": float(out[_OUT_EFFORT]),
            "seat_error": float(out[_OUT_ERROR]),
            "seat_position": out[_OUT_SEAT_X:_OUT_SEAT_Y + 1].copy(),
            "Q": out[_OUT_Q:_OUT_Q + 4].copy(),
        }
        terminated = code > 0
        if terminated:
            info["termination"] = TERMINATION_REASONS[code]
        obs = self._obs.copy()
        self.task.add_noise(self.np_random, obs, self.observation_space)
        self._time += self.task.dt
        self._return += reward
        self._last_reward = reward
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, False, info

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            env_id = self.spec.id if self.spec is not None else "Drubble-v0"
            gym.logger.warn(
                "You are calling render method without specifying any render mode. "
                "You can specify the render_mode at initialization, "
                f'e.g. gym.make("{env_id}", render_mode="rgb_array")'
            )
            return None
        if self._state is None:
            raise ResetNeeded("call reset() before render()")
        if self._renderer is None:
            from ..rendering import DrubbleRenderer

            self._renderer = DrubbleRenderer(self.render_mode, fps=self.metadata["render_fps"],
                                             wrist_offset=self.plant.d)
        return self._renderer.draw(
            self._state, target=(self.task.target_x, self.task.target_y),
            hud=_hud(self._time, self._last_reward, self._return),
        )

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def get_keys_to_action(self) -> dict[tuple[int, ...], np.ndarray]:
        """The human controls for ``gymnasium.utils.play.play`` (``drubble_gym.play.keyboard``)."""
        return __import__("drubble_gym.play.keyboard", fromlist=["_"]).keys_to_action()

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_renderer"] = None  # a pygame window does not pickle
        return state


def vector_seeds(seed: int | list[int | None] | None, n: int) -> list[int | None]:
    """Per-env seeds as `SyncVectorEnv` derives them: ``seed + i`` from an int."""
    if seed is None:
        return [None] * n
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
        return [int(seed) + i for i in range(n)]
    seeds = list(seed)
    if len(seeds) != n:
        raise ValueError(f"seed must be an int, None or a list of {n} seeds, got {len(seeds)}")
    return seeds


def reset_mask(mask: Any, n: int, reset_called: bool) -> np.ndarray:
    """The envs a vector reset applies to (all of them without a mask)."""
    if mask is None:
        return np.ones(n, dtype=bool)
    if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_ or mask.shape != (n,) \
            or not mask.any():
        raise ValueError(f'options["reset_mask"] must be a bool array of shape ({n},) '
                         f"with at least one True, got {mask!r}")
    if not reset_called and not mask.all():
        raise ResetNeeded("the first reset must reset every env")
    return mask


def checked_actions(actions: Any, n: int) -> np.ndarray:
    """A batch of actions as float64 ``(n, 4)``, all finite, or a ValueError."""
    a = np.asarray(actions, dtype=np.float64)
    if a.shape != (n, 4):
        raise ValueError(f"actions must have shape ({n}, 4), got {a.shape}")
    if not np.all(np.isfinite(a)):
        bad = np.flatnonzero(~np.all(np.isfinite(a), axis=1)).tolist()
        raise ValueError(f"actions must be finite; envs {bad} got NaN or infinity")
    return a


class DrubbleVectorEnv(VectorEnv):
    """`num_envs` copies of `Drubble-v0` stepped together in one compiled kernel.

    The same arguments and semantics as `DrubbleEnv` (see its docstring), with
    next-step autoreset: the step after an env terminates or truncates resets it
    and returns its first observation with reward 0 and both flags False. Each
    sub-env has its own random generator, seeded `seed + i` as
    `gymnasium.vector.SyncVectorEnv` seeds its envs, so with the same seeds the
    two give the same observations, rewards, terminations and truncations.
    Truncation happens after `max_episode_steps` steps (500, from the registry).

    `info` holds arrays over the envs for `reward_tracking`, `reward_effort`,
    `seat_error`, `seat_position` `(N, 2)` and `Q` `(N, 4)`, and `termination`
    (an object array with the reasons, masked by `_termination`).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50,
                "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, max_episode_steps: int = 500,
                 render_mode: str | None = None, params: Params | None = None,
                 **kwargs: Any) -> None:
        _check_positive_int("num_envs", num_envs)
        _check_positive_int("max_episode_steps", max_episode_steps)
        self.task = TaskConfig.from_kwargs(params=params, **kwargs)
        _check_render_mode(render_mode, self.metadata["render_modes"])
        self.num_envs = int(num_envs)
        self.max_episode_steps = int(max_episode_steps)
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": 1.0 / self.task.dt}
        self.single_observation_space = self.task.observation_space()
        self.single_action_space = self.task.action_space()
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

        n = self.num_envs
        self.plants = [self.task.params] * n
        self._p = np.tile(self.task.params.vector, (n, 1))
        self._cfg = self.task.kernel_vector(self.task.params)
        self._states = np.zeros((n, 8))
        self._obs = np.zeros((n, 8), dtype=np.float32)
        self._out = np.zeros((n, _OUT_SIZE))
        self._codes = np.zeros(n, dtype=np.int64)
        self._steps = np.zeros(n, dtype=np.int64)
        self._prev_done = np.zeros(n, dtype=bool)
        self._rngs: list[np.random.Generator | None] = [None] * n
        self._reset_called = False
        self._renderers: list | None = None

    @property
    def states(self) -> np.ndarray:
        """A copy of the full-precision states (N, 8)."""
        return self._states.copy()

    def _rng(self, i: int) -> np.random.Generator:
        if self._rngs[i] is None:
            self._rngs[i], _ = seeding.np_random()
        return self._rngs[i]

    def _reset_one(self, i: int, start: np.ndarray | None) -> None:
        rng = self._rng(i)
        plant = self.task.sample_plant(rng)
        self.plants[i] = plant
        self._p[i] = plant.vector
        self._states[i] = start if start is not None else self.task.sample_start(rng, plant)
        self._steps[i] = 0
        _observe(self._states[i], self._cfg, self._obs[i])
        self.task.add_noise(rng, self._obs[i], self.single_observation_space)

    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        n = self.num_envs
        seeds = vector_seeds(seed, n)
        options = dict(options or {})
        unknown = set(options) - {"state", "reset_mask"}
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown)}; "
                             "known: ['reset_mask', 'state']")
        mask = reset_mask(options.pop("reset_mask", None), n, self._reset_called)
        starts: list[np.ndarray | None] = [None] * n
        if "state" in options:
            given = np.asarray(options["state"], dtype=np.float64)
            given = np.broadcast_to(given, (n, 8)) if given.shape == (8,) else given
            if given.shape != (n, 8):
                raise ValueError(f'options["state"] must have shape (8,) or ({n}, 8), '
                                 f"got {given.shape}")
            starts = [self.task.check_start(row) for row in given]
        for i in np.flatnonzero(mask):
            if seeds[i] is not None:
                self._rngs[i], _ = seeding.np_random(seeds[i])
            self._reset_one(i, starts[i])
        self._prev_done[mask] = False
        self._reset_called = True
        return self._obs.copy(), {}

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                          dict[str, Any]]:
        if not self._reset_called:
            raise ResetNeeded("call reset() before step()")
        a = checked_actions(actions, self.num_envs)
        resetting = self._prev_done.copy()
        if self.task.push_rate > 0.0:
            for i in np.flatnonzero(~resetting):
                self.task.push(self._rng(i), self._states[i], self._p[i])
        _vector_step_kernel(self._states, a, self._p, self._cfg, resetting, self._obs,
                            self._out, self._codes)
        if self.task.observation_noise_std > 0.0:
            for i in np.flatnonzero(~resetting):
                self.task.add_noise(self._rng(i), self._obs[i], self.single_observation_space)

        out = self._out
        rewards = out[:, _OUT_TRACKING] + out[:, _OUT_EFFORT]
        terminated = self._codes > 0
        self._steps += 1
        truncated = self._steps >= self.max_episode_steps
        for i in np.flatnonzero(resetting):
            self._reset_one(i, None)
        rewards[resetting] = 0.0
        terminated[resetting] = False
        truncated[resetting] = False
        self._prev_done = terminated | truncated

        running = ~resetting
        info: dict[str, Any] = {
            "reward_tracking": out[:, _OUT_TRACKING].copy(),
            "_reward_tracking": running,
            "reward_effort": out[:, _OUT_EFFORT].copy(),
            "_reward_effort": running,
            "seat_error": out[:, _OUT_ERROR].copy(),
            "_seat_error": running,
            "seat_position": out[:, _OUT_SEAT_X:_OUT_SEAT_Y + 1].copy(),
            "_seat_position": running,
            "Q": out[:, _OUT_Q:_OUT_Q + 4].copy(),
            "_Q": running,
        }
        if terminated.any():
            reasons = np.full(self.num_envs, None, dtype=object)
            for i in np.flatnonzero(terminated):
                reasons[i] = TERMINATION_REASONS[self._codes[i]]
            info["termination"] = reasons
            info["_termination"] = terminated.copy()
        return self._obs.copy(), rewards, terminated, truncated, info

    def render(self) -> tuple[np.ndarray, ...] | None:
        """One `rgb_array` frame per sub-env (costly for large `num_envs`)."""
        if self.render_mode is None:
            gym.logger.warn("You are calling render method without specifying any render mode.")
            return None
        if self._renderers is None:
            from ..rendering import DrubbleRenderer

            self._renderers = [DrubbleRenderer("rgb_array", fps=self.metadata["render_fps"],
                                               wrist_offset=self.task.params.d)
                               for _ in range(self.num_envs)]
        target = (self.task.target_x, self.task.target_y)
        return tuple(r.draw(s, target=target, hud=f"env {i}")
                     for i, (r, s) in enumerate(zip(self._renderers, self._states)))

    def close_extras(self, **kwargs: Any) -> None:
        for renderer in self._renderers or []:
            renderer.close()
        self._renderers = None
