"""DrubbleJuggle-v0: Single dRuBbLe, the game itself, with the ball."""

from __future__ import annotations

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

from .. import ball as bl
from .. import dynamics as dy
from .. import generated_dynamics as gen
from ..params import Params
from .drubble import (
    ARM_LIMITS,
    LEG_LIMITS,
    RATE_LIMITS,
    TERMINATION_REASONS,
    THETA_LIMIT,
    _check_positive_int,
    _check_render_mode,
    _clipped,
    check_fields,
    checked_actions,
    reset_mask,
    split_kwargs,
    vector_seeds,
)

__all__ = ["DrubbleJuggleEnv", "DrubbleJuggleVectorEnv", "JUGGLE_TERMINATION_REASONS",
           "DIFFICULTIES", "JuggleConfig"]

# Difficulty: (seat half-width in m, game pace = game seconds per control-period second).
DIFFICULTIES = {"easy": (0.35, 0.85), "hard": (0.30, 1.0), "silly": (0.25, 1.2)}

# Codes 1-6 are Drubble-v0's (5, out_of_bounds, is unused: the player may run
# without bound); 7 and 8 are the ball's.
JUGGLE_TERMINATION_REASONS = TERMINATION_REASONS + ("ball_dropped", "ball_out_of_bounds")
BALL_X_LIMIT = 30.0  # m, |x_ball - x_player|
BALL_Y_LIMIT = 40.0  # m
BALL_SPEED_LIMIT = 40.0  # m/s

RISE_HEIGHT = 0.5  # m the ball must climb above its last stool contact before the next scores
THROW_X = 0.0  # m, where the ball is thrown from (on the ground)
PLAYER_X = 5.0  # m, where the player stands at reset
THROW_ANGLES = (55.0, 70.0)  # deg, the sampled range (the game's: 11-79)
THROW_SPEEDS = (11.0, 13.0)  # m/s, the sampled range (the game's: 6-18)
START_HALF_WIDTHS = np.array([0.1, 0.02, 0.02, 0.05, 0.1, 0.1, 0.1, 0.1])
SHAPING_WEIGHT = 0.01  # per step, at most
SHAPING_SCALE = 0.5  # m
PATH_DOTS = 8  # predicted-flight dots drawn
PATH_SPACING = 0.1  # s of game time between the dots

OBS_DIM = 13
_OBS_HIGH = np.array([BALL_X_LIMIT + 5.0, 5.0, 4.0, math.pi, *(2.0 * r for r in RATE_LIMITS),
                      BALL_Y_LIMIT + 5.0, BALL_SPEED_LIMIT + 5.0, BALL_SPEED_LIMIT + 5.0,
                      BALL_X_LIMIT + 10.0, BALL_Y_LIMIT + 10.0])
_OBS_LOW = np.array([-BALL_X_LIMIT - 5.0, 0.0, 0.0, -math.pi, *(-2.0 * r for r in RATE_LIMITS),
                     0.0, -BALL_SPEED_LIMIT - 5.0, -BALL_SPEED_LIMIT - 5.0,
                     -BALL_X_LIMIT - 10.0, -15.0])

# Layout of the float64 task vector handed to the kernels.
_C_DT, _C_SUBSTEPS, _C_HW, _C_INV_MB, _C_E, _C_SHAPING = 0, 1, 2, 3, 4, 5
_C_DIVISOR = 6  # 4 entries
_C_QMAX = 10  # 4 entries
_C_LOW = 14  # OBS_DIM entries
_C_HIGH = _C_LOW + OBS_DIM
_C_SIZE = _C_HIGH + OBS_DIM
# Layout of the per-env game record (float64), kept between steps.
_G_ARMED, _G_BOUNCES, _G_DISTANCE, _G_MAX_HEIGHT, _G_X0, _G_STARTED, _G_CONTACT_Y = range(7)
_G_SIZE = 7
# Layout of the per-step output vector.
_O_SCORED, _O_IMPACTS, _O_IMPULSE, _O_SHAPING, _O_SEAT_X, _O_SEAT_Y, _O_LAND_X = range(7)
_O_Q = 7
_O_SIZE = 11


# --------------------------------------------------------------------------
# Kernels (numba)
# --------------------------------------------------------------------------
@njit(cache=True)
def _termination_code(s, b):
    for i in range(8):
        if not math.isfinite(s[i]):
            return 1
    for i in range(4):
        if not math.isfinite(b[i]):
            return 1
    if abs(s[3]) > THETA_LIMIT:
        return 2
    if s[2] < ARM_LIMITS[0] or s[2] > ARM_LIMITS[1]:
        return 3
    if s[1] < LEG_LIMITS[0] or s[1] > LEG_LIMITS[1]:
        return 4
    for i in range(4):
        if abs(s[4 + i]) > RATE_LIMITS[i]:
            return 6
    if b[1] <= bl.BALL_RADIUS and b[3] <= 0.0:
        return 7
    if (abs(b[0] - s[0]) > BALL_X_LIMIT or b[1] > BALL_Y_LIMIT
            or math.hypot(b[2], b[3]) > BALL_SPEED_LIMIT):
        return 8
    return 0


@njit(cache=True)
def _observe(state, ball, seat_x, seat_y, cfg, obs):
    raw = (state[0] - ball[0], state[1], state[2], state[3], state[4], state[5], state[6],
           state[7], ball[1], ball[2], ball[3], ball[0] - seat_x, ball[1] - seat_y)
    for i in range(OBS_DIM):
        obs[i] = min(max(raw[i], cfg[_C_LOW + i]), cfg[_C_HIGH + i])


@njit(cache=True)
def juggle_step_core(state, ball, game, action, p, cfg, obs, out):
    """Advance one env by one control period (``pace × dt`` of game time), in place.

    Returns -1 for a non-finite action (nothing is touched), else the
    termination code (0 = running). ``game`` is the per-episode record (armed
    flag, bounces, distance, max height, throw x, first-bounce flag).
    """
    for i in range(4):
        if not math.isfinite(action[i]):
            return -1
    a0 = _clipped(action[0] / cfg[_C_DIVISOR], 1.0)
    a1 = _clipped(action[1] / cfg[_C_DIVISOR + 1], 1.0)
    a2 = _clipped(action[2] / cfg[_C_DIVISOR + 2], 1.0)
    a3 = _clipped(action[3] / cfg[_C_DIVISOR + 3], 1.0)
    Q = (a0 * cfg[_C_QMAX], a1 * cfg[_C_QMAX + 1], a2 * cfg[_C_QMAX + 2],
         a3 * cfg[_C_QMAX + 3])
    s = (state[0], state[1], state[2], state[3], state[4], state[5], state[6], state[7])
    b = (ball[0], ball[1], ball[2], ball[3])
    n = int(cfg[_C_SUBSTEPS])
    h = cfg[_C_DT] / n
    hw = cfg[_C_HW]
    scored = 0
    impacts = 0
    impulse = 0.0
    for _ in range(n):
        s, b, k, x_impact, P = bl.substep_kernel(s, b, Q, p, h, hw, cfg[_C_INV_MB], cfg[_C_E])
        if k > 0:
            impacts += k
            impulse += P
            # The ball must climb from this contact before the next one scores:
            # a ball resting, chattering or left behind by a dropping seat never does.
            game[_G_CONTACT_Y] = b[1]
            if game[_G_ARMED] > 0.0:
                scored += 1
                game[_G_ARMED] = 0.0
                game[_G_BOUNCES] += 1.0
                game[_G_DISTANCE] = max(game[_G_DISTANCE], x_impact - game[_G_X0])
                game[_G_STARTED] = 1.0
        elif b[1] - game[_G_CONTACT_Y] >= RISE_HEIGHT:
            game[_G_ARMED] = 1.0
        if game[_G_STARTED] > 0.0 and b[1] > game[_G_MAX_HEIGHT]:
            game[_G_MAX_HEIGHT] = b[1]
    code = _termination_code(s, b)
    if code != 1:  # a blown-up state is not kept: the last finite one is observed
        for i in range(8):
            state[i] = s[i]
        for i in range(4):
            ball[i] = b[i]
    seat_x, seat_y = gen.seat_position(state, p)
    # Where the ball, in free flight, next comes down to touching height over the seat centre.
    land_x = math.nan
    shaping = 0.0
    g = p[3]
    disc = ball[3] * ball[3] + 2.0 * g * (ball[1] - seat_y - bl.BALL_RADIUS)
    if g > 0.0 and disc >= 0.0:
        t = (ball[3] + math.sqrt(disc)) / g
        if t >= 0.0:
            land_x = ball[0] + ball[2] * t
            # Only while the next contact would score: a ball resting on the
            # seat must not earn shaping reward either.
            if cfg[_C_SHAPING] > 0.0 and game[_G_ARMED] > 0.0:
                shaping = SHAPING_WEIGHT * math.exp(-abs(land_x - seat_x) / SHAPING_SCALE)
    out[_O_SCORED] = scored
    out[_O_IMPACTS] = impacts
    out[_O_IMPULSE] = impulse
    out[_O_SHAPING] = shaping
    out[_O_SEAT_X] = seat_x
    out[_O_SEAT_Y] = seat_y
    out[_O_LAND_X] = land_x
    for i in range(4):
        out[_O_Q + i] = Q[i]
    _observe(state, ball, seat_x, seat_y, cfg, obs)
    return code


@njit(cache=True, parallel=True)
def _vector_step_kernel(states, balls, games, actions, p, cfg, skip, obs, out, codes):
    for n in prange(states.shape[0]):
        if skip[n]:
            codes[n] = 0
        else:
            codes[n] = juggle_step_core(states[n], balls[n], games[n], actions[n], p[n], cfg,
                                        obs[n], out[n])


def _score(game: np.ndarray) -> int:
    return int(game[_G_DISTANCE] * game[_G_MAX_HEIGHT] * game[_G_BOUNCES])


def _ball_path(ball: np.ndarray, g: float) -> np.ndarray:
    t = PATH_SPACING * np.arange(1, PATH_DOTS + 1)
    path = np.stack([ball[0] + ball[2] * t, ball[1] + ball[3] * t - 0.5 * g * t * t], axis=1)
    return path[path[:, 1] >= 0.0]


# --------------------------------------------------------------------------
# Configuration shared by the single and the vector env
# --------------------------------------------------------------------------
@dataclass(frozen=True)
class JuggleConfig:
    """Everything that defines a DrubbleJuggle-v0 variant, validated."""

    params: Params
    difficulty: str = "hard"
    dt: float = 0.02
    substeps: int = 4
    physical_actions: bool = False
    ball_mass: float = bl.DEFAULT_BALL_MASS
    restitution: float = bl.DEFAULT_RESTITUTION
    shaping: bool = False
    time_limit: float = 60.0

    @classmethod
    def from_kwargs(cls, params: Params | None = None, **kwargs: Any) -> JuggleConfig:
        params, task_kwargs = split_kwargs("DrubbleJuggle-v0", cls, params, kwargs)
        return cls(params=params, **task_kwargs)

    def __post_init__(self) -> None:
        if self.difficulty not in DIFFICULTIES:
            raise ValueError(f"difficulty must be one of {sorted(DIFFICULTIES)}, "
                             f"got {self.difficulty!r}")
        check_fields(self, positive=("dt", "ball_mass", "time_limit"),
                     integers=("substeps",), flags=("physical_actions", "shaping"))
        e = self.restitution
        if isinstance(e, bool) or not isinstance(e, (int, float, np.floating)) \
                or not 0.0 <= e <= 1.0:
            raise ValueError(f"restitution must be a number in [0, 1], got {e!r}")
        object.__setattr__(self, "restitution", float(e))

    @property
    def seat_half_width(self) -> float:
        return DIFFICULTIES[self.difficulty][0]

    @property
    def pace(self) -> float:
        return DIFFICULTIES[self.difficulty][1]

    @property
    def game_dt(self) -> float:
        """Game time one env step advances (s)."""
        return self.pace * self.dt

    @property
    def limit_steps(self) -> int:
        """Steps after which the episode is truncated (``time_limit`` s of game time)."""
        return max(1, math.ceil(self.time_limit / self.game_dt - 1e-9))

    def kernel_vector(self) -> np.ndarray:
        cfg = np.empty(_C_SIZE)
        cfg[_C_DT] = self.game_dt
        cfg[_C_SUBSTEPS] = self.substeps
        cfg[_C_HW] = self.seat_half_width
        cfg[_C_INV_MB] = 1.0 / self.ball_mass
        cfg[_C_E] = self.restitution
        cfg[_C_SHAPING] = 1.0 if self.shaping else 0.0
        cfg[_C_DIVISOR:_C_DIVISOR + 4] = self.params.q_max if self.physical_actions else 1.0
        cfg[_C_QMAX:_C_QMAX + 4] = self.params.q_max
        cfg[_C_LOW:_C_LOW + OBS_DIM] = _OBS_LOW
        cfg[_C_HIGH:_C_HIGH + OBS_DIM] = _OBS_HIGH
        return cfg

    def action_space(self) -> spaces.Box:
        high = (self.params.q_max if self.physical_actions else np.ones(4)).astype(np.float32)
        return spaces.Box(-high, high, dtype=np.float32)

    def observation_space(self) -> spaces.Box:
        return spaces.Box(_OBS_LOW.astype(np.float32), _OBS_HIGH.astype(np.float32),
                          dtype=np.float32)

    # -- starts: the generator is always drawn from in the same order (8 player
    #    perturbations, then angle and speed), whatever the options say.
    def start(self, rng: np.random.Generator, options: dict[str, Any]
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(state, ball, game)`` for a new episode."""
        rest = dy.equilibrium(self.params, x=PLAYER_X)
        state = rest + rng.uniform(-START_HALF_WIDTHS, START_HALF_WIDTHS)
        angle, speed = rng.uniform((THROW_ANGLES[0], THROW_SPEEDS[0]),
                                   (THROW_ANGLES[1], THROW_SPEEDS[1]))
        if options.get("state") is not None:
            state = self.check_state(options["state"])
        if options.get("throw") is not None:
            angle, speed = self.check_throw(options["throw"])
        ball = throw_ball(angle, speed)
        if options.get("ball") is not None:
            ball = np.array(options["ball"], dtype=np.float64)
        code = _termination_code(state, ball)
        if code:
            raise ValueError(f"the start (player {state}, ball {ball}) is already terminal "
                             f"({JUGGLE_TERMINATION_REASONS[code]})")
        game = np.zeros(_G_SIZE)
        game[_G_ARMED] = 1.0  # the thrown ball's first stool contact scores
        game[_G_X0] = ball[0]
        game[_G_CONTACT_Y] = ball[1]
        return state, ball, game

    @staticmethod
    def check_options(options: dict[str, Any] | None, extra: tuple[str, ...] = ()
                      ) -> dict[str, Any]:
        options = dict(options or {})
        known = ("state", "throw", "ball", *extra)
        unknown = set(options) - set(known)
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown)}; known: {list(known)}")
        if options.get("throw") is not None and options.get("ball") is not None:
            raise ValueError('give reset option "throw" or "ball", not both')
        if options.get("ball") is not None:
            b = np.array(options["ball"], dtype=np.float64)
            if b.shape != (4,) or not np.all(np.isfinite(b)):
                raise ValueError(f'options["ball"] must be 4 finite numbers (x, y, vx, vy), '
                                 f"got {options['ball']!r}")
        return options

    @staticmethod
    def check_state(state: Any) -> np.ndarray:
        s = np.array(state, dtype=np.float64)
        if s.shape != (8,) or not np.all(np.isfinite(s)):
            raise ValueError(f'options["state"] must be 8 finite numbers, got {state!r}')
        return s

    @staticmethod
    def check_throw(throw: Any) -> tuple[float, float]:
        t = np.array(throw, dtype=np.float64)
        if t.shape != (2,) or not np.all(np.isfinite(t)) or not 0.0 < t[0] < 180.0 \
                or not 0.0 < t[1] <= BALL_SPEED_LIMIT:
            raise ValueError(f'options["throw"] must be (angle in (0, 180) deg, speed in '
                             f"(0, {BALL_SPEED_LIMIT}] m/s), got {throw!r}")
        return float(t[0]), float(t[1])


def throw_ball(angle_deg: float, speed: float) -> np.ndarray:
    """The ball state ``(x, y, vx, vy)`` of a throw from the ground at ``x = 0``."""
    a = math.radians(angle_deg)
    return np.array([THROW_X, bl.BALL_RADIUS, speed * math.cos(a), speed * math.sin(a)])


def _hud(time_s: float, game: np.ndarray, scored: bool) -> str:
    return (f"t = {time_s:5.1f} s   distance = {game[_G_DISTANCE]:5.1f} m   "
            f"height = {game[_G_MAX_HEIGHT]:4.1f} m   bounces = {int(game[_G_BOUNCES])}"
            f"{'  Boing!' if scored else ''}   score = {_score(game)}")


class DrubbleJuggleEnv(gym.Env[np.ndarray, np.ndarray]):
    """
    ## Description

    Single dRuBbLe, the game itself: the player of `Drubble-v0` (a point mass
    on a leg spring, running along the ground, holding a bar stool overhead on
    a sprung, telescoping arm and a sprung wrist) must keep a kick ball bouncing
    on the stool's seat, as far and as high as possible. The ball is a disc of
    radius 0.2 m and mass `ball_mass` in free flight (gravity, no drag). The
    seat is a segment of the difficulty's half-width centred at the seat centre
    along the stool's axis `(cos θ, sin θ)`. A ball-seat impact is an
    instantaneous frictionless impulse along the contact normal with
    restitution `restitution`, exchanged through the contact Jacobian of the
    seat point and `M(q)⁻¹`, so the player and stool recoil and linear momentum
    is conserved (`drubble_gym.ball`). Contacts are located inside the RK4
    substeps (bisection on the gap) and resolved at the contact time, so a
    fast ball does not pass through the seat.

    Each env step advances `pace × dt` of game time: `pace` is 0.85 / 1.0 /
    1.2 on the easy / hard / silly difficulty (the game speeds up as it gets
    harder); the agent still acts once per step.

    ## Action Space

    As `Drubble-v0`: `Box(-1, 1, (4,), float32)`, `Q = a ⊙ Q_max`, clipped;
    a NaN or infinite action, or one of another shape, raises `ValueError` and
    leaves the env unchanged. `physical_actions=True` gives `Box(-Q_max, Q_max)`.

    | Num | Action | Q_max (default) | Unit |
    |-----|--------|-----------------|------|
    | 0 | `Qx`: run force on the player (+x) | 765.18 | N |
    | 1 | `Qy`: leg force (+y) | 394.15 | N |
    | 2 | `Ql`: arm force along the stool (extend) | 114.65 | N |
    | 3 | `Qθ`: wrist moment (tilts the stool toward −x) | 222.07 | N·m |

    ## Observation Space

    `Box((13,), float32)`, SI units. Nothing depends on the absolute distance
    travelled: horizontal positions are relative to the ball. The bounds contain
    every non-terminal state; observations are clipped to them.

    | Num | Observation | Min | Max | Unit |
    |-----|-------------|-----|-----|------|
    | 0 | `x − x_ball`: player relative to the ball | −35 | 35 | m |
    | 1 | `y`: player height (centre of mass) | 0 | 5 | m |
    | 2 | `l`: arm length, wrist to seat | 0 | 4 | m |
    | 3 | `θ`: stool tilt, positive toward −x | −π | π | rad |
    | 4 | `ẋ` | −60 | 60 | m/s |
    | 5 | `ẏ` | −60 | 60 | m/s |
    | 6 | `l̇` | −60 | 60 | m/s |
    | 7 | `θ̇` | −120 | 120 | rad/s |
    | 8 | `y_ball`: ball centre height | 0 | 45 | m |
    | 9 | `vx_ball` | −45 | 45 | m/s |
    | 10 | `vy_ball` | −45 | 45 | m/s |
    | 11 | `x_ball − x_seat`: ball relative to the seat centre | −40 | 40 | m |
    | 12 | `y_ball − y_seat` | −15 | 50 | m |

    The seat centre is at `(x − l sin θ, y + d + l cos θ)`.

    ## Rewards

    +1 for each scored stool bounce. A stool contact scores only if, since the
    previous stool contact, the ball has climbed at least 0.5 m above the
    height it had at that contact (the first contact after the throw always
    scores). A ball resting or chattering on the seat, or left in the air by a
    seat that drops away from it, never climbs, so it scores nothing.
    With `shaping=True` each step also earns
    `0.01 · exp(−|x_land − x_seat| / 0.5 m)`, where `x_land` is where the ball,
    in free flight, next comes down to touching height over the seat centre
    (0 when it never does), paid only while the next contact would score
    (so balancing the ball on the seat earns nothing): a hint to keep the seat
    under the ball.

    `info` (every step): `bounces` (scored bounces so far, int, unshaped),
    `distance` (m, the farthest ball x at a scored bounce measured from the
    throw point, ≥ 0), `max_height` (m, the highest ball centre after the first
    scored bounce), `score` (`int(distance × max_height × bounces)`, the game's
    score), `impact` (True on steps with a stool contact), `reward_bounce`,
    `reward_shaping`, `impulse` (N·s, total this step), `ball` (x, y, vx, vy),
    `seat_position` (m), `landing_x` (m, NaN if none) and `Q` (the physical
    inputs applied).

    ## Starting State

    The player stands at `x = 5 m` at static equilibrium, perturbed by
    `U(±0.1) m` in x, `U(±0.02) m` in y and l, `U(±0.05) rad` in θ and
    `U(±0.1)` in each rate. The ball is thrown from `x = 0` on the ground
    (centre at `y = 0.2 m`) toward the player, at an angle `U(55°, 70°)` and a
    speed `U(11, 13) m/s` (inside the game's 11°–79°, 6–18 m/s). Every such
    throw peaks 4.3–7.8 m high, well above the 2.86 m seat, and comes down to
    seat height 6.7–13.9 m from the thrower: beyond the standing player's seat
    (so doing nothing scores nothing) and within reach of a player who runs
    there (at most 8.9 m in at least 1.78 s of game time; the player covers
    about 12 m in that time from rest at full run force). Reset options set
    parts of the start exactly (the generator is drawn from in the same way
    regardless):
    `{"throw": (angle_deg, speed)}`, `{"ball": (x, y, vx, vy)}` (instead of a
    throw; distance is measured from this x), `{"state": s}` (the player's 8-state).

    ## Episode End

    Terminated (`info["termination"]`) when:
    - `ball_dropped`: the ball touches the ground (`y_ball − 0.2 ≤ 0`, falling);
    - `ball_out_of_bounds`: the ball is more than 30 m from the player
      horizontally, above 40 m or faster than 40 m/s;
    - the player's limits of `Drubble-v0`: `stool_dropped` (`|θ| > π/2`),
      `arm_limit` (`l ∉ [0.25, 3]` m), `leg_limit` (`y ∉ [0.2, 4]` m),
      `velocity_limit`, `numerical_blowup` (there is no limit on `x`).

    Truncated at `time_limit` (60) s of game time, i.e. after
    `ceil(60 / (pace · dt))` steps: 3530 / 3000 / 2500 on easy / hard / silly.
    The registered `max_episode_steps` is 3000 (the default difficulty, hard):
    on easy pass `max_episode_steps=3530` to `gymnasium.make` to get the whole
    minute.

    ## Arguments

    ```python
    env = gym.make("DrubbleJuggle-v0", difficulty="easy", max_episode_steps=3530)
    ```

    - `difficulty`: `"easy"`, `"hard"` (default) or `"silly"`: seat half-width
      0.35 / 0.30 / 0.25 m and pace 0.85 / 1.0 / 1.2.
    - `ball_mass` (kg, default 0.4), `restitution` (stool, default 0.8, in [0, 1]).
    - `shaping` (default `False`): the shaping term above.
    - `dt` (s, default 0.02, control period in wall-clock-of-the-agent terms;
      game time per step is `pace · dt`), `substeps` (default 4),
      `physical_actions` (default `False`), `time_limit` (s of game time, 60).
    - `params` and parameter overrides (`mp=60.0`, `g=9.81`, ...) as `Drubble-v0`.
    - `render_mode`: `"human"` or `"rgb_array"`: the player, the ball, its
      predicted flight (dots every 0.1 s) and a HUD like the game's.

    ## Version History

    - v0: initial version.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 50}

    def __init__(self, render_mode: str | None = None, params: Params | None = None,
                 **kwargs: Any) -> None:
        self.task = JuggleConfig.from_kwargs(params=params, **kwargs)
        _check_render_mode(render_mode, self.metadata["render_modes"])
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": 1.0 / self.task.dt}
        self.observation_space = self.task.observation_space()
        self.action_space = self.task.action_space()
        self._p = self.task.params.vector
        self._cfg = self.task.kernel_vector()
        self._limit_steps = self.task.limit_steps
        self._state: np.ndarray | None = None
        self._ball = np.zeros(4)
        self._game = np.zeros(_G_SIZE)
        self._obs = np.zeros(OBS_DIM, dtype=np.float32)
        self._out = np.zeros(_O_SIZE)
        self._steps = 0
        self._last_scored = False
        self._renderer = None

    @property
    def params(self) -> Params:
        return self.task.params

    @property
    def state(self) -> np.ndarray | None:
        """A copy of the player's full-precision state (float64), or None before reset."""
        return None if self._state is None else self._state.copy()

    @property
    def ball(self) -> np.ndarray | None:
        """A copy of the ball state ``(x, y, vx, vy)``, or None before reset."""
        return None if self._state is None else self._ball.copy()

    @property
    def game_time(self) -> float:
        return self._steps * self.task.game_dt

    def _game_info(self) -> dict[str, Any]:
        return {"bounces": int(self._game[_G_BOUNCES]),
                "distance": float(self._game[_G_DISTANCE]),
                "max_height": float(self._game[_G_MAX_HEIGHT]),
                "score": _score(self._game)}

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        options = self.task.check_options(options)
        state, ball, game = self.task.start(self.np_random, options)
        self._state, self._ball, self._game = state, ball, game
        self._steps = 0
        self._last_scored = False
        _observe(self._state, self._ball, *gen.seat_position(self._state, self._p), self._cfg,
                 self._obs)
        if self.render_mode == "human":
            self.render()
        return self._obs.copy(), {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._state is None:
            raise ResetNeeded("call reset() before step()")
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (4,):
            raise ValueError(f"action must have shape (4,), got shape {a.shape}: {action!r}")
        code = juggle_step_core(self._state, self._ball, self._game, a, self._p, self._cfg,
                                self._obs, self._out)
        if code < 0:
            raise ValueError(f"action must be finite, got {action!r}")
        out = self._out
        reward = float(out[_O_SCORED] + out[_O_SHAPING])
        info = self._game_info()
        info.update({
            "impact": bool(out[_O_IMPACTS] > 0),
            "reward_bounce": float(out[_O_SCORED]),
            "reward_shaping": float(out[_O_SHAPING]),
            "impulse": float(out[_O_IMPULSE]),
            "ball": self._ball.copy(),
            "seat_position": out[_O_SEAT_X:_O_SEAT_Y + 1].copy(),
            "landing_x": float(out[_O_LAND_X]),
            "Q": out[_O_Q:_O_Q + 4].copy(),
        })
        terminated = code > 0
        if terminated:
            info["termination"] = JUGGLE_TERMINATION_REASONS[code]
        self._steps += 1
        truncated = self._steps >= self._limit_steps
        self._last_scored = out[_O_SCORED] > 0
        if self.render_mode == "human":
            self.render()
        return self._obs.copy(), reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            assert self.spec is not None
            gym.logger.warn(
                "You are calling render method without specifying any render mode. "
                "You can specify the render_mode at initialization, "
                f'e.g. gym.make("{self.spec.id}", render_mode="rgb_array")'
            )
            return None
        if self._state is None:
            raise ResetNeeded("call reset() before render()")
        if self._renderer is None:
            from ..rendering import DrubbleRenderer

            self._renderer = DrubbleRenderer(
                self.render_mode, fps=self.metadata["render_fps"],
                seat_half_width=self.task.seat_half_width, wrist_offset=self.params.d,
                ball_radius=bl.BALL_RADIUS)
        return self._renderer.draw(
            self._state, hud=_hud(self.game_time, self._game, self._last_scored),
            ball=self._ball[:2], ball_path=_ball_path(self._ball, self.params.g))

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


class DrubbleJuggleVectorEnv(VectorEnv):
    """`num_envs` copies of `DrubbleJuggle-v0` stepped together in one compiled kernel.

    The same arguments and semantics as `DrubbleJuggleEnv` (see its docstring),
    with next-step autoreset: the step after an env terminates or truncates
    resets it and returns its first observation with reward 0 and both flags
    False. Each sub-env has its own generator, seeded `seed + i` as
    `gymnasium.vector.SyncVectorEnv` seeds its envs, so with the same seeds and
    actions the two give the same observations, rewards, terminations and
    truncations. Truncation after `max_episode_steps` steps (3000, from the
    registry) or `time_limit` s of game time, whichever comes first.

    `info` holds arrays over the envs (each with its `_key` mask, False on a
    resetting env): `bounces`, `distance`, `max_height`, `score`, `impact`,
    `reward_bounce`, `reward_shaping`, `impulse`, `ball` `(N, 4)`,
    `seat_position` `(N, 2)`, `landing_x`, `Q` `(N, 4)` and `termination`.
    Reset options as the single env's (each broadcast to all envs, or one row
    per env: `state` `(N, 8)`, `throw` `(N, 2)`, `ball` `(N, 4)`).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50,
                "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, max_episode_steps: int = 3000,
                 render_mode: str | None = None, params: Params | None = None,
                 **kwargs: Any) -> None:
        _check_positive_int("num_envs", num_envs)
        _check_positive_int("max_episode_steps", max_episode_steps)
        self.task = JuggleConfig.from_kwargs(params=params, **kwargs)
        _check_render_mode(render_mode, self.metadata["render_modes"])
        self.num_envs = int(num_envs)
        self.max_episode_steps = int(max_episode_steps)
        self._limit_steps = min(self.max_episode_steps, self.task.limit_steps)
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": 1.0 / self.task.dt}
        self.single_observation_space = self.task.observation_space()
        self.single_action_space = self.task.action_space()
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

        n = self.num_envs
        self._p = np.ascontiguousarray(np.tile(self.task.params.vector, (n, 1)))
        self._cfg = self.task.kernel_vector()
        self._states = np.zeros((n, 8))
        self._balls = np.zeros((n, 4))
        self._games = np.zeros((n, _G_SIZE))
        self._obs = np.zeros((n, OBS_DIM), dtype=np.float32)
        self._out = np.zeros((n, _O_SIZE))
        self._codes = np.zeros(n, dtype=np.int64)
        self._steps = np.zeros(n, dtype=np.int64)
        self._prev_done = np.zeros(n, dtype=bool)
        self._rngs: list[np.random.Generator | None] = [None] * n
        self._reset_called = False
        self._renderers: list | None = None

    @property
    def states(self) -> np.ndarray:
        """A copy of the players' full-precision states (N, 8)."""
        return self._states.copy()

    @property
    def balls(self) -> np.ndarray:
        """A copy of the ball states (N, 4)."""
        return self._balls.copy()

    def _rng(self, i: int) -> np.random.Generator:
        if self._rngs[i] is None:
            self._rngs[i], _ = seeding.np_random()
        return self._rngs[i]

    def _reset_one(self, i: int, options: dict[str, Any]) -> None:
        state, ball, game = self.task.start(self._rng(i), options)
        self._states[i], self._balls[i], self._games[i] = state, ball, game
        self._steps[i] = 0
        _observe(self._states[i], self._balls[i], *gen.seat_position(self._states[i], self._p[i]),
                 self._cfg, self._obs[i])

    def _per_env_options(self, options: dict[str, Any]) -> list[dict[str, Any]]:
        n = self.num_envs
        rows: list[dict[str, Any]] = [{} for _ in range(n)]
        for key, size in (("state", 8), ("throw", 2), ("ball", 4)):
            if options.get(key) is None:
                continue
            given = np.asarray(options[key], dtype=np.float64)
            if given.shape == (size,):
                given = np.broadcast_to(given, (n, size))
            if given.shape != (n, size):
                raise ValueError(f'options["{key}"] must have shape ({size},) or ({n}, {size}), '
                                 f"got {given.shape}")
            for i in range(n):
                rows[i][key] = given[i]
        return rows

    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        n = self.num_envs
        seeds = vector_seeds(seed, n)
        options = self.task.check_options(options, extra=("reset_mask",))
        mask = reset_mask(options.pop("reset_mask", None), n, self._reset_called)
        rows = self._per_env_options(options)
        for row in rows:  # validate everything before touching any env
            self.task.check_options(row)
        for i in np.flatnonzero(mask):
            if seeds[i] is not None:
                self._rngs[i], _ = seeding.np_random(seeds[i])
            self._reset_one(i, rows[i])
        self._prev_done[mask] = False
        self._reset_called = True
        return self._obs.copy(), {}

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                          dict[str, Any]]:
        if not self._reset_called:
            raise ResetNeeded("call reset() before step()")
        a = checked_actions(actions, self.num_envs)
        resetting = self._prev_done.copy()
        _vector_step_kernel(self._states, self._balls, self._games, a, self._p, self._cfg,
                            resetting, self._obs, self._out, self._codes)
        out = self._out
        rewards = out[:, _O_SCORED] + out[:, _O_SHAPING]
        terminated = self._codes > 0
        self._steps += 1
        truncated = self._steps >= self._limit_steps
        games = self._games.copy()  # the finished episodes' records, before autoreset
        for i in np.flatnonzero(resetting):
            self._reset_one(i, {})
        rewards[resetting] = 0.0
        terminated[resetting] = False
        truncated[resetting] = False
        self._prev_done = terminated | truncated

        running = ~resetting
        g = games
        info: dict[str, Any] = {
            "bounces": g[:, _G_BOUNCES].astype(np.int64),
            "distance": g[:, _G_DISTANCE].copy(),
            "max_height": g[:, _G_MAX_HEIGHT].copy(),
            "score": (g[:, _G_DISTANCE] * g[:, _G_MAX_HEIGHT] * g[:, _G_BOUNCES]).astype(
                np.int64),
            "impact": out[:, _O_IMPACTS] > 0,
            "reward_bounce": out[:, _O_SCORED].copy(),
            "reward_shaping": out[:, _O_SHAPING].copy(),
            "impulse": out[:, _O_IMPULSE].copy(),
            "ball": self._balls.copy(),
            "seat_position": out[:, _O_SEAT_X:_O_SEAT_Y + 1].copy(),
            "landing_x": out[:, _O_LAND_X].copy(),
            "Q": out[:, _O_Q:_O_Q + 4].copy(),
        }
        for key in list(info):
            info[key][resetting] = 0
            info[f"_{key}"] = running
        if terminated.any():
            reasons = np.full(self.num_envs, None, dtype=object)
            for i in np.flatnonzero(terminated):
                reasons[i] = JUGGLE_TERMINATION_REASONS[self._codes[i]]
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

            self._renderers = [DrubbleRenderer(
                "rgb_array", fps=self.metadata["render_fps"],
                seat_half_width=self.task.seat_half_width, wrist_offset=self.task.params.d,
                ball_radius=bl.BALL_RADIUS) for _ in range(self.num_envs)]
        g = self.task.params.g
        return tuple(r.draw(s, hud=f"env {i}   bounces = {int(game[_G_BOUNCES])}",
                            ball=b[:2], ball_path=_ball_path(b, g))
                     for i, (r, s, b, game) in enumerate(
                         zip(self._renderers, self._states, self._balls, self._games)))

    def close_extras(self, **kwargs: Any) -> None:
        for renderer in self._renderers or []:
            renderer.close()
        self._renderers = None
