"""DrubbleJuggle-v0: Single dRuBbLe, the game itself, with the ball.

The task: its config (:class:`JuggleTask`), start (a throw), compiled step
kernel (player and ball with seat impacts), info fields (the game's record)
and termination reasons; the shell (:mod:`drubble_gym.shell`) makes the single
env (:class:`DrubbleJuggleEnv`) and the native vector env
(:class:`DrubbleJuggleVectorEnv`) from it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any, ClassVar

import numpy as np
from numba import njit, prange

from .. import ball as bl
from .. import dynamics as dy
from .. import generated_dynamics as gen
from ..params import ParamIndex, Params, StateIndex
from ..shell import Task, TaskEnv, TaskKernels, TaskVectorEnv, kernels
from ..shell.batch import UniformBox
from ..shell.kernels import PLAYER_TERMINATIONS, RATE_LIMITS
from ..shell.task import check_fields

__all__ = ["DIFFICULTIES", "DrubbleJuggleEnv", "DrubbleJuggleVectorEnv",
           "JUGGLE_TERMINATION_REASONS", "JuggleTask", "throw_ball"]

# Difficulty: (seat half-width in m, game pace = game seconds per control-period second).
DIFFICULTIES = {"easy": (0.35, 0.85), "hard": (0.30, 1.0), "silly": (0.25, 1.2)}

# The player may run without bound (no out_of_bounds); the ball's reasons follow the player's.
JUGGLE_TERMINATION_REASONS = PLAYER_TERMINATIONS + ("ball_dropped", "ball_out_of_bounds")
BALL_DROPPED = JUGGLE_TERMINATION_REASONS.index("ball_dropped")
BALL_OUT_OF_BOUNDS = JUGGLE_TERMINATION_REASONS.index("ball_out_of_bounds")
BALL_X_LIMIT = 30.0  # m, |x_ball - x_player|
BALL_Y_LIMIT = 40.0  # m
BALL_SPEED_LIMIT = 40.0  # m/s

RISE_HEIGHT = 0.5  # m the ball must climb above its last stool contact before the next scores
THROW_X = 0.0  # m, where the ball is thrown from (on the ground)
PLAYER_X = 5.0  # m, where the player stands at reset
THROW_ANGLES = (55.0, 70.0)  # deg, the sampled range (the game's: 11-79)
THROW_SPEEDS = (11.0, 13.0)  # m/s, the sampled range (the game's: 6-18)
START_HALF_WIDTHS = np.array([0.1, 0.02, 0.02, 0.05, 0.1, 0.1, 0.1, 0.1])
#: The start's draws in the order made: the 8 player perturbations, the throw's angle, speed.
_START_BOX = UniformBox([*-START_HALF_WIDTHS, THROW_ANGLES[0], THROW_SPEEDS[0]],
                        [*START_HALF_WIDTHS, THROW_ANGLES[1], THROW_SPEEDS[1]])
_START_LOW, _START_SPAN = _START_BOX.low, _START_BOX.span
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

_X = int(StateIndex.x)
_G = int(ParamIndex.g)
# The ball's state (x, y, vx, vy).
_BX, _BY, _BVX, _BVY = (int(bl.BallIndex.x), int(bl.BallIndex.y), int(bl.BallIndex.vx),
                      int(bl.BallIndex.vy))


# --------------------------------------------------------------------------
# Kernels: the task's step, observation and termination (numba)
# --------------------------------------------------------------------------
@njit(cache=True, error_model="numpy")
def _termination_of(s, b):
    code = kernels.player_termination(s)
    if code != kernels.RUNNING:
        return code
    for i in range(4):
        if not math.isfinite(b[i]):
            return kernels.NUMERICAL_BLOWUP
    if b[_BY] <= bl.BALL_RADIUS and b[_BVY] <= 0.0:
        return BALL_DROPPED
    if (abs(b[_BX] - s[_X]) > BALL_X_LIMIT or b[_BY] > BALL_Y_LIMIT
            or math.hypot(b[_BVX], b[_BVY]) > BALL_SPEED_LIMIT):
        return BALL_OUT_OF_BOUNDS
    return kernels.RUNNING


@njit(cache=True, error_model="numpy")
def _termination(record, p, cfg):
    return _termination_of(record.player, record.ball)


@njit(cache=True, error_model="numpy")
def _observe_with_seat(record, seat_x, seat_y, obs):
    s, b = record.player, record.ball
    obs[0] = s[_X] - b[_BX]  # nothing depends on the distance run: x relative to the ball
    for i in range(1, 8):
        obs[i] = s[i]
    obs[8] = b[_BY]
    obs[9] = b[_BVX]
    obs[10] = b[_BVY]
    obs[11] = b[_BX] - seat_x
    obs[12] = b[_BY] - seat_y


@njit(cache=True, error_model="numpy")
def _observe(record, p, cfg, obs):
    seat_x, seat_y = gen.seat_position(record.player, p)
    _observe_with_seat(record, seat_x, seat_y, obs)


@njit(cache=True, error_model="numpy")
def _step(record, action, p, cfg, obs, out):
    ok, a, Q = kernels.begin_step(record.player, record.shell, record.disturbance, cfg.shell,
                                  action, p, out.Q)
    if not ok:
        return kernels.REFUSED
    code = _advance(record, Q, p, cfg, obs, out)
    kernels.finish_observation(record.shell, record.disturbance, cfg.obs_low, cfg.obs_high,
                               obs)
    return code


@njit(cache=True, error_model="numpy")
def _advance(record, Q, p, cfg, obs, out):
    """The step after the inputs ``Q`` are known, but for the observation's noise and clip:
    player and ball, the game's record, the reward, outputs and raw observation."""
    state, ball = record.player, record.ball
    s = (state[0], state[1], state[2], state[3], state[4], state[5], state[6], state[7])
    b = (ball[0], ball[1], ball[2], ball[3])
    h = cfg.shell.dt / cfg.shell.substeps
    scored = 0
    impacts = 0
    impulse = 0.0
    for _ in range(cfg.shell.substeps):
        s, b, k, x_impact, P = bl.substep_kernel(s, b, Q, p, h, cfg.seat_half_width,
                                                 cfg.inverse_ball_mass, cfg.restitution)
        if k > 0:
            impacts += k
            impulse += P
            # The ball must climb from this contact before the next one scores:
            # a ball resting, chattering or left behind by a dropping seat never does.
            record.contact_y = b[_BY]
            if record.armed:
                scored += 1
                record.armed = False
                record.bounces += 1
                record.distance = max(record.distance, x_impact - record.throw_x)
                record.started = True
        elif b[_BY] - record.contact_y >= RISE_HEIGHT:
            record.armed = True
        if record.started and b[_BY] > record.max_height:
            record.max_height = b[_BY]
    code = _termination_of(s, b)
    if code != kernels.NUMERICAL_BLOWUP:  # a blown-up state is not kept: the last finite one is
        for i in range(8):
            state[i] = s[i]
        for i in range(4):
            ball[i] = b[i]
    seat_x, seat_y = gen.seat_position(state, p)
    # Where the ball, in free flight, next comes down to touching height over the seat centre.
    shaping = 0.0
    _, land_x = bl.landing_kernel(ball, seat_y, p[_G])
    # Only while the next contact would score: a ball resting on the seat must not
    # earn shaping reward either.
    if cfg.shaping and record.armed and land_x == land_x:
        shaping = SHAPING_WEIGHT * math.exp(-abs(land_x - seat_x) / SHAPING_SCALE)
    out.reward = scored + shaping
    out.bounces = record.bounces
    out.distance = record.distance
    out.max_height = record.max_height
    out.score = int(record.distance * record.max_height * record.bounces)
    out.impact = impacts > 0
    out.reward_bounce = scored
    out.reward_shaping = shaping
    out.impulse = impulse
    for i in range(4):
        out.ball[i] = ball[i]
    out.seat_position[0] = seat_x
    out.seat_position[1] = seat_y
    out.landing_x = land_x
    _observe_with_seat(record, seat_x, seat_y, obs)
    return code


@njit(cache=True, error_model="numpy")
def _start(record, p, cfg, obs):
    _observe(record, p, cfg, obs)
    kernels.finish_observation(record.shell, record.disturbance, cfg.obs_low, cfg.obs_high,
                               obs)
    return _termination(record, p, cfg)


@njit(cache=True, error_model="numpy")
def _step_one(records, action, p, cfg, obs, out):
    return _step(records[0], action, p[0], cfg[0], obs[0], out[0])


@njit(cache=True, parallel=True, error_model="numpy")
def _step_many_plain(records, actions, p, cfg, skip, obs, out, codes):
    """:func:`_step_many` where the commands are applied as they are and there is no
    observation noise: the same steps without the disturbances' rarely taken branches
    in the loop (which slow every env's step down)."""
    for n in prange(records.shape[0]):
        if skip[n]:
            continue
        ok, a, Q = kernels.begin_plain_step(records[n].shell, cfg[0].shell, actions[n],
                                            out[n].Q)
        if ok:
            codes[n] = _advance(records[n], Q, p[n], cfg[0], obs[n], out[n])
            kernels.clip_observation(cfg[0].obs_low, cfg[0].obs_high, obs[n])
        else:
            codes[n] = kernels.REFUSED


@njit(cache=True, parallel=True, error_model="numpy")
def _step_many_general(records, actions, p, cfg, skip, obs, out, codes):
    for n in prange(records.shape[0]):
        if not skip[n]:
            codes[n] = _step(records[n], actions[n], p[n], cfg[0], obs[n], out[n])


@njit(cache=True, error_model="numpy")
def _step_many(records, actions, p, cfg, skip, obs, out, codes):
    if kernels.plain(cfg[0].shell) and not cfg[0].shell.observation_noise:
        _step_many_plain(records, actions, p, cfg, skip, obs, out, codes)
    else:
        _step_many_general(records, actions, p, cfg, skip, obs, out, codes)


@njit(cache=True, error_model="numpy")
def _start_one(records, i, p, cfg, obs):
    return _start(records[i], p[i], cfg[0], obs[i])


@njit(cache=True, error_model="numpy")
def _start_many(records, draws, rest, p, cfg, obs):
    """Starts without options from ``rng.random`` draws, as ``JuggleTask.start``: the
    nominal plant's ``rest`` plus the player's perturbation, and the throw; see
    ``TaskKernels.start_many``."""
    for j in range(records.shape[0]):
        record, u = records[j], draws[j]
        for i in range(8):
            record.player[i] = rest[i] + (_START_LOW[i] + _START_SPAN[i] * u[i])
        angle = math.radians(_START_LOW[8] + _START_SPAN[8] * u[8])
        speed = _START_LOW[9] + _START_SPAN[9] * u[9]
        ball = record.ball  # throw_ball's
        ball[_BX] = THROW_X
        ball[_BY] = bl.BALL_RADIUS
        ball[_BVX] = speed * math.cos(angle)
        ball[_BVY] = speed * math.sin(angle)
        record.armed = True
        record.throw_x = ball[_BX]
        record.contact_y = ball[_BY]
        if _start(record, p[j], cfg[0], obs[j]):
            return j
    return -1


def game_score(distance: float, max_height: float, bounces: int) -> int:
    """The game's score: ``int(distance × max height × bounces)``."""
    return int(distance * max_height * bounces)


def throw_ball(angle_deg: float, speed: float) -> np.ndarray:
    """The ball state ``(x, y, vx, vy)`` of a throw from the ground at ``x = 0``."""
    a = math.radians(angle_deg)
    return np.array([THROW_X, bl.BALL_RADIUS, speed * math.cos(a), speed * math.sin(a)])


def ball_path(ball: np.ndarray, g: float) -> np.ndarray:
    """The ball's predicted free flight, every ``PATH_SPACING`` s, above the ground."""
    t = PATH_SPACING * np.arange(1, PATH_DOTS + 1)
    path = np.stack([ball[0] + ball[2] * t, ball[1] + ball[3] * t - 0.5 * g * t * t], axis=1)
    return path[path[:, 1] >= 0.0]


#: The Single game's record of an episode (shared by every game played with one ball).
GAME_RECORD_FIELDS = [
    ("armed", np.bool_),  # the next stool contact scores
    ("started", np.bool_),  # a bounce has scored (max height counts from then)
    ("bounces", np.int64),
    ("distance", np.float64),  # m, farthest ball x at a scored bounce, from the throw
    ("max_height", np.float64),  # m
    ("throw_x", np.float64),  # m
    ("contact_y", np.float64),  # m, ball height at the last stool contact
]
#: What of it every step reports.
GAME_OUTPUT_FIELDS = [("bounces", np.int64), ("distance", np.float64),
                      ("max_height", np.float64), ("score", np.int64)]


# --------------------------------------------------------------------------
# The task
# --------------------------------------------------------------------------
class BallGame:
    """What the tasks with the ball share (Single, Volley, Double): the difficulty's seat
    width and pace, and the ball's mass and restitution in the config record. A mixin for
    a :class:`Task` dataclass with the fields ``difficulty``, ``ball_mass`` and
    ``restitution``."""

    def _check_difficulty(self) -> None:
        if self.difficulty not in DIFFICULTIES:
            raise ValueError(f"difficulty must be one of {sorted(DIFFICULTIES)}, "
                             f"got {self.difficulty!r}")

    def _check_restitutions(self, names: tuple[str, ...] = ("restitution",)) -> None:
        """Each field in ``names`` a number in [0, 1], stored as a float."""
        for name in names:
            e = getattr(self, name)
            if isinstance(e, bool) or not isinstance(e, (int, float, np.floating)) \
                    or not 0.0 <= e <= 1.0:
                raise ValueError(f"{name} must be a number in [0, 1], got {e!r}")
            object.__setattr__(self, name, float(e))

    @property
    def seat_half_width(self) -> float:
        return DIFFICULTIES[self.difficulty][0]

    @property
    def pace(self) -> float:
        return DIFFICULTIES[self.difficulty][1]

    @property
    def step_time(self) -> float:
        """Game time one env step advances (s): ``pace × dt``."""
        return self.pace * self.dt

    def _fill_ball_config(self, row: np.void) -> None:
        row["seat_half_width"] = self.seat_half_width
        row["inverse_ball_mass"] = 1.0 / self.ball_mass
        row["restitution"] = self.restitution


@dataclass(frozen=True)
class JuggleTask(BallGame, Task):
    """Everything that defines a DrubbleJuggle-v0 variant, validated (the keywords of ``make``)."""

    difficulty: str = "hard"
    ball_mass: float = bl.DEFAULT_BALL_MASS
    restitution: float = bl.DEFAULT_RESTITUTION
    shaping: bool = False
    time_limit: float = 60.0  # s of game time

    env_id: ClassVar[str] = "DrubbleJuggle-v0"
    obs_dim: ClassVar[int] = OBS_DIM
    record_fields: ClassVar[list[tuple]] = [
        ("ball", np.float64, (4,)),  # x, y, vx, vy
        *GAME_RECORD_FIELDS,
    ]
    config_fields: ClassVar[list[tuple]] = [
        ("seat_half_width", np.float64),
        ("inverse_ball_mass", np.float64),
        ("restitution", np.float64),
        ("shaping", np.bool_),
    ]
    output_fields: ClassVar[list[tuple]] = [
        *GAME_OUTPUT_FIELDS,
        ("impact", np.bool_),
        ("reward_bounce", np.float64),
        ("reward_shaping", np.float64),
        ("impulse", np.float64),
        ("ball", np.float64, (4,)),
        ("seat_position", np.float64, (2,)),
        ("landing_x", np.float64),
    ]
    termination_reasons: ClassVar[tuple[str | None, ...]] = JUGGLE_TERMINATION_REASONS
    reset_options: ClassVar[dict[str, int]] = {"state": 8, "throw": 2, "ball": 4}
    kernels: ClassVar[TaskKernels] = TaskKernels(_step_one, _step_many, _start_one,
                                                 _start_many)
    start_draws: ClassVar[int] = _START_BOX.low.size

    def _validate(self) -> None:
        self._check_difficulty()
        check_fields(self, positive=("ball_mass",), flags=("shaping",))
        self._check_restitutions()

    @property
    def game_dt(self) -> float:
        """Game time one env step advances (s); the same as ``step_time``."""
        return self.step_time

    def observation_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return _OBS_LOW.copy(), _OBS_HIGH.copy()

    def _fill_config(self, row: np.void) -> None:
        self._fill_ball_config(row)
        row["shaping"] = self.shaping

    def check_reset_options(self, options: dict[str, np.ndarray]) -> None:
        if "throw" in options and "ball" in options:
            raise ValueError('give reset option "throw" or "ball", not both')
        if "throw" in options:
            angle, speed = options["throw"]
            if not 0.0 < angle < 180.0 or not 0.0 < speed <= BALL_SPEED_LIMIT:
                raise ValueError(f'options["throw"] must be (angle in (0, 180) deg, speed in '
                                 f"(0, {BALL_SPEED_LIMIT}] m/s), got {tuple(options['throw'])}")

    @cached_property
    def _nominal_rest(self) -> np.ndarray:
        return dy.equilibrium(self.params, x=PLAYER_X)

    def start(self, rng: np.random.Generator, options: dict[str, np.ndarray], plant: Params,
              record: np.void) -> None:
        # The generator is drawn from in the same order (8 player perturbations,
        # then angle and speed) whatever the options say.
        rest = self._nominal_rest if plant is self.params else dy.equilibrium(plant, x=PLAYER_X)
        draws = _START_BOX.draw(rng)
        state = rest + draws[:8]
        angle, speed = draws[8], draws[9]
        if "state" in options:
            state = options["state"]
        if "throw" in options:
            angle, speed = options["throw"]
        ball = options["ball"] if "ball" in options else throw_ball(angle, speed)
        record["player"] = state
        record["ball"] = ball
        record["armed"] = True  # the thrown ball's first stool contact scores
        record["throw_x"] = ball[_BX]
        record["contact_y"] = ball[_BY]

    def start_constants(self) -> np.ndarray:
        """The nominal plant's rest state at the start."""
        return self._nominal_rest.copy()

    def renderer_options(self) -> dict[str, Any]:
        return {"seat_half_width": self.seat_half_width, "wrist_offset": self.params.d,
                "ball_radius": bl.BALL_RADIUS}

    def scene(self, record: np.void, plant: Params, hud) -> dict[str, Any]:
        scored = hud.last_output is not None and hud.last_output["reward_bounce"] > 0
        score = game_score(record["distance"], record["max_height"], record["bounces"])
        return {
            "state": record["player"],
            "ball": record["ball"][:2],
            "ball_path": ball_path(record["ball"], plant.g),
            "hud": (f"t = {hud.steps * self.step_time:5.1f} s   "
                    f"distance = {record['distance']:5.1f} m   "
                    f"height = {record['max_height']:4.1f} m   bounces = {record['bounces']}"
                    f"{'  Boing!' if scored else ''}   score = {score}"),
        }


class DrubbleJuggleEnv(TaskEnv):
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
    is conserved (`drubble_gym.ball`). Contacts are found by a conservative sweep of the
    gap over every RK4 substep and resolved at the contact time, so the ball
    never passes through the seat (`drubble_gym.ball`).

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

    Truncated by the env itself at `time_limit` (60) s of game time, i.e.
    after `ceil(60 / (pace · dt))` steps: 3530 / 3000 / 2500 on easy / hard /
    silly (`env.unwrapped.task.episode_steps`). The registry adds no
    `TimeLimit`; `gymnasium.make(..., max_episode_steps=k)` truncates earlier.

    ## Arguments

    ```python
    env = gym.make("DrubbleJuggle-v0", difficulty="easy")
    ```

    - `difficulty`: `"easy"`, `"hard"` (default) or `"silly"`: seat half-width
      0.35 / 0.30 / 0.25 m and pace 0.85 / 1.0 / 1.2.
    - `ball_mass` (kg, default 0.4), `restitution` (stool, default 0.8, in [0, 1]).
    - `shaping` (default `False`): the shaping term above.
    - `dt` (s, default 0.02, control period in wall-clock-of-the-agent terms;
      game time per step is `pace · dt`), `substeps` (default 4),
      `physical_actions` (default `False`), `time_limit` (s of game time, 60).
    - `params` and parameter overrides (`mp=60.0`, `g=9.81`, ...) as `Drubble-v0`.
    - The disturbances of `Drubble-v0`, with the same meaning:
      `observation_noise_std` (on all 13 observations), `push_rate` (per
      second of game time) and `push_impulse`, `param_spread`, and the
      actuators' `action_delay`, `actuator_time_constant` (s of game time),
      `torque_noise_mul` and `torque_noise_add`. Each is a number or, as in
      `Drubble-v0`, a range `(low, high)` from which each episode draws its
      level at reset (uniform; `action_delay` an integer), reported in
      `info["disturbance"]` at reset and at every step.
    - `render_mode`: `"human"` or `"rgb_array"`: the player, the ball, its
      predicted flight (dots every 0.1 s) and a HUD like the game's.

    ## Version History

    - v0: initial version. Since the environment-shell release: the ball–seat
      contact is detected continuously (a glancing pass at a rounded end of
      the seat, entered and left within one substep, was missed before), the
      env truncates its own episodes at `time_limit` (the registry's
      `TimeLimit(3000)` is gone, so easy episodes get their whole minute), and
      it takes the disturbance keywords of `Drubble-v0`.
    """

    task_class = JuggleTask

    @property
    def ball(self) -> np.ndarray | None:
        """A copy of the ball state ``(x, y, vx, vy)``, or None before reset."""
        return self._batch.records["ball"][0].copy() if self._started else None

    @property
    def game_time(self) -> float:
        """Game time elapsed in this episode (s)."""
        return self._steps * self.task.step_time


class DrubbleJuggleVectorEnv(TaskVectorEnv):
    """`num_envs` copies of `DrubbleJuggle-v0` stepped together in one compiled kernel.

    The same arguments and semantics as `DrubbleJuggleEnv` (see its docstring),
    with next-step autoreset, per-env generators seeded `seed + i` as
    `gymnasium.vector.SyncVectorEnv` seeds its envs (so the two agree step for
    step), and `max_episode_steps` to truncate earlier than `time_limit`.

    `info` holds arrays over the envs (each with its `_key` mask, False, and
    the value 0, on a resetting env): `bounces`, `distance`, `max_height`,
    `score`, `impact`, `reward_bounce`, `reward_shaping`, `impulse`, `ball`
    `(N, 4)`, `seat_position` `(N, 2)`, `landing_x`, `Q` `(N, 4)` and
    `termination`, and with disturbance ranges `disturbance` (one array per
    ranged keyword, each env's episode's level, nested as `SyncVectorEnv`
    nests the single envs' dicts). Reset options as the single env's, each one row for all
    envs or one row per env: `state` `(N, 8)`, `throw` `(N, 2)`, `ball`
    `(N, 4)`; every row is checked before any env is reset.
    """

    task_class = JuggleTask

    @property
    def balls(self) -> np.ndarray:
        """A copy of the ball states (N, 4)."""
        return self._batch.records["ball"].copy()
