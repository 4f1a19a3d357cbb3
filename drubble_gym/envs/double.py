"""DrubbleDouble-v0: Double dRuBbLe, two players on one side taking turns with the ball.

The task: its config (:class:`DoubleTask`), start (a throw, as in Single),
compiled step kernel (two players and the ball; only the active player's seat
collides with it, and the turn passes at every seat contact), info fields and
termination reasons; the shell (:mod:`drubble_gym.shell`, with its two-player
part :mod:`drubble_gym.shell.partner`) makes the single env
(:class:`DrubbleDoubleEnv`, the partner a controller) and the native vector
env (:class:`DrubbleDoubleVectorEnv`); :mod:`drubble_gym.multiagent` makes the
PettingZoo form.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any, ClassVar

import numpy as np
from numba import njit, prange

from .. import ball as bl
from .. import generated_dynamics as gen
from ..params import ParamIndex, Params, StateIndex
from ..shell import Task, TaskKernels, kernels
from ..shell.kernels import PLAYER_TERMINATIONS, RATE_LIMITS
from ..shell.partner import (
    PartnerEnv,
    PartnerVectorEnv,
    partner_record_fields,
)
from ..shell.task import check_fields
from . import _two_player as two
from ._two_player import PARTNER_TERMINATIONS, rest_state
from .juggle import (
    BALL_SPEED_LIMIT,
    BALL_X_LIMIT,
    BALL_Y_LIMIT,
    GAME_OUTPUT_FIELDS,
    GAME_RECORD_FIELDS,
    PLAYER_X,
    RISE_HEIGHT,
    SHAPING_SCALE,
    SHAPING_WEIGHT,
    START_HALF_WIDTHS,
    THROW_ANGLES,
    THROW_SPEEDS,
    BallGame,
    ball_path,
    game_score,
    throw_ball,
)

__all__ = ["DOUBLE_TERMINATION_REASONS", "DoubleTask", "DrubbleDoubleEnv",
           "DrubbleDoubleVectorEnv", "observe_both"]

PARTNER_X = PLAYER_X + 5.0  # m, where the partner stands at reset
DOUBLE_TERMINATION_REASONS = (PLAYER_TERMINATIONS + ("ball_dropped", "ball_out_of_bounds")
                              + PARTNER_TERMINATIONS)
BALL_DROPPED = DOUBLE_TERMINATION_REASONS.index("ball_dropped")
BALL_OUT_OF_BOUNDS = DOUBLE_TERMINATION_REASONS.index("ball_out_of_bounds")
PARTNER_OFFSET = BALL_OUT_OF_BOUNDS  # partner code = PARTNER_OFFSET + the player code

OBS_DIM = 22
_PLAYER_HIGH = [BALL_X_LIMIT + 5.0, 5.0, 4.0, math.pi, *(2.0 * r for r in RATE_LIMITS)]
_PLAYER_LOW = [-BALL_X_LIMIT - 5.0, 0.0, 0.0, -math.pi, *(-2.0 * r for r in RATE_LIMITS)]
_OBS_HIGH = np.array(_PLAYER_HIGH + [BALL_Y_LIMIT + 5.0, BALL_SPEED_LIMIT + 5.0,
                                     BALL_SPEED_LIMIT + 5.0, BALL_X_LIMIT + 10.0,
                                     BALL_Y_LIMIT + 10.0] + _PLAYER_HIGH + [1.0])
_OBS_LOW = np.array(_PLAYER_LOW + [0.0, -BALL_SPEED_LIMIT - 5.0, -BALL_SPEED_LIMIT - 5.0,
                                   -BALL_X_LIMIT - 10.0, -15.0] + _PLAYER_LOW + [0.0])

_X = int(StateIndex.x)
_G = int(ParamIndex.g)
_BX, _BY, _BVX, _BVY = (int(bl.BallIndex.x), int(bl.BallIndex.y), int(bl.BallIndex.vx),
                      int(bl.BallIndex.vy))


# --------------------------------------------------------------------------
# Kernels (numba)
# --------------------------------------------------------------------------
@njit(cache=True)
def _observe_player(own, other, b, p, my_turn, obs):
    """One player's observation: Single's 13 numbers, the other player, whose turn it is."""
    seat_x, seat_y = gen.seat_position(own, p)
    obs[0] = own[0] - b[_BX]
    for i in range(1, 8):
        obs[i] = own[i]
    obs[8] = b[_BY]
    obs[9] = b[_BVX]
    obs[10] = b[_BVY]
    obs[11] = b[_BX] - seat_x
    obs[12] = b[_BY] - seat_y
    obs[13] = other[0] - b[_BX]
    for i in range(1, 8):
        obs[13 + i] = other[i]
    obs[21] = 1.0 if my_turn else 0.0


@njit(cache=True)
def _observe(record, p, cfg, obs):
    _observe_player(record.player, record.partner, record.ball, p, record.active == 0, obs)
    _observe_player(record.partner, record.player, record.ball, p, record.active == 1,
                    record.partner_obs)
    levels = record.disturbance
    kernels.finish_observation(record.shell, levels, cfg.obs_low, cfg.obs_high, obs)
    kernels.finish_observation(record.shell, levels, cfg.obs_low, cfg.obs_high,
                               record.partner_obs)


@njit(cache=True)
def _ball_termination(b, s0, s1):
    if two.ball_code(b) != kernels.RUNNING:
        return kernels.NUMERICAL_BLOWUP
    if b[_BY] <= bl.BALL_RADIUS and b[_BVY] <= 0.0:
        return BALL_DROPPED
    if (min(abs(b[_BX] - s0[_X]), abs(b[_BX] - s1[_X])) > BALL_X_LIMIT or b[_BY] > BALL_Y_LIMIT
            or math.hypot(b[_BVX], b[_BVY]) > BALL_SPEED_LIMIT):
        return BALL_OUT_OF_BOUNDS
    return kernels.RUNNING


@njit(cache=True)
def _termination_of(s0, s1, b):
    code = kernels.player_termination(s0)
    if code != kernels.RUNNING:
        return code
    code = kernels.player_termination(s1)
    if code != kernels.RUNNING:
        return PARTNER_OFFSET + code
    return _ball_termination(b, s0, s1)


@njit(cache=True)
def _under_ball(record, p):
    """The shaping term: ``SHAPING_WEIGHT · exp(−|x_land − x_seat| / SHAPING_SCALE)`` while
    it is player 0's turn and its next contact would score (``x_land`` where the ball, in
    free flight, next comes down to touching height over player 0's seat centre); else 0."""
    if record.active != 0 or not record.armed:
        return 0.0
    b = record.ball
    seat_x, seat_y = gen.seat_position(record.player, p)
    _, land_x = bl.landing_kernel(b, seat_y, p[_G])
    if land_x != land_x:  # it does not come down to the seat
        return 0.0
    return SHAPING_WEIGHT * math.exp(-abs(land_x - seat_x) / SHAPING_SCALE)


@njit(cache=True)
def _step(record, action, p, cfg, obs, out):
    ok, Q0, Q1 = two.begin_both_steps(record, action, p, cfg, out)
    if not ok:
        return kernels.REFUSED
    s0, s1, b = two.load_bodies(record)
    h = cfg.shell.dt / cfg.shell.substeps
    scored = 0
    contacts = 0
    for _ in range(cfg.shell.substeps):
        if record.active == 0:
            s0, s1, b, k, x_impact = two.both_players_substep(s0, s1, b, Q0, Q1, p, h, cfg)
        else:
            s1, s0, b, k, x_impact = two.both_players_substep(s1, s0, b, Q1, Q0, p, h, cfg)
        if k > 0:
            contacts += 1
            record.contact_y = b[_BY]
            if record.armed:
                scored += 1
                record.armed = False
                record.bounces += 1
                record.distance = max(record.distance, x_impact - record.throw_x)
                record.started = True
            record.active = 1 - record.active  # the turn passes at every seat contact
        elif b[_BY] - record.contact_y >= RISE_HEIGHT:
            record.armed = True
        if record.started and b[_BY] > record.max_height:
            record.max_height = b[_BY]
    code = _termination_of(s0, s1, b)
    if not (code == kernels.NUMERICAL_BLOWUP or code == PARTNER_OFFSET + kernels.NUMERICAL_BLOWUP):
        two.store_bodies(record, s0, s1, b)
    shaping = _under_ball(record, p) if cfg.shaping else 0.0
    out.reward = scored + shaping
    out.reward_partner = scored
    out.reward_shaping = shaping
    out.bounces = record.bounces
    out.distance = record.distance
    out.max_height = record.max_height
    out.score = int(record.distance * record.max_height * record.bounces)
    out.active = record.active
    out.impact = contacts > 0
    for i in range(4):
        out.ball[i] = record.ball[i]
    _observe(record, p, cfg, obs)
    return code


@njit(cache=True)
def _start(record, p, cfg, obs):
    _observe(record, p, cfg, obs)
    return _termination_of(record.player, record.partner, record.ball)


@njit(cache=True)
def _step_one(records, action, p, cfg, obs, out):
    return _step(records[0], action, p[0], cfg[0], obs[0], out[0])


@njit(cache=True, parallel=True)
def _step_many(records, actions, p, cfg, skip, obs, out, codes):
    for n in prange(records.shape[0]):
        if not skip[n]:
            codes[n] = _step(records[n], actions[n], p[n], cfg[0], obs[n], out[n])


@njit(cache=True)
def _start_one(records, i, p, cfg, obs):
    return _start(records[i], p[i], cfg[0], obs[i])


def observe_both(task: DoubleTask, record: np.void, plant: Params | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Both players' observations of one record (without observation noise)."""
    return two.observe_both(task, record, _observe, OBS_DIM, plant)


# --------------------------------------------------------------------------
# The task
# --------------------------------------------------------------------------
@dataclass(frozen=True)
class DoubleTask(BallGame, Task):
    """Everything that defines a DrubbleDouble-v0 variant, validated (the keywords of ``make``)."""

    difficulty: str = "hard"
    ball_mass: float = bl.DEFAULT_BALL_MASS
    restitution: float = bl.DEFAULT_RESTITUTION
    time_limit: float = 60.0  # s of game time
    shaping: bool = False

    env_id: ClassVar[str] = "DrubbleDouble-v0"
    obs_dim: ClassVar[int] = OBS_DIM
    record_fields: ClassVar[list[tuple]] = [
        ("partner", np.float64, (8,)),  # player 1's state
        ("ball", np.float64, (4,)),
        *partner_record_fields(OBS_DIM),
        ("active", np.int64),  # whose seat collides with the ball (0 or 1)
        *GAME_RECORD_FIELDS,
    ]
    config_fields: ClassVar[list[tuple]] = [
        ("seat_half_width", np.float64),
        ("inverse_ball_mass", np.float64),
        ("restitution", np.float64),
        ("shaping", np.bool_),
    ]
    output_fields: ClassVar[list[tuple]] = [
        ("reward_partner", np.float64),
        ("reward_shaping", np.float64),
        *GAME_OUTPUT_FIELDS,
        ("active", np.int64),
        ("impact", np.bool_),
        ("ball", np.float64, (4,)),
        ("partner_Q", np.float64, (4,)),
    ]
    termination_reasons: ClassVar[tuple[str | None, ...]] = DOUBLE_TERMINATION_REASONS
    reset_options: ClassVar[dict[str, int]] = {"state": 8, "partner_state": 8, "throw": 2,
                                               "ball": 4, "active": 1}
    kernels: ClassVar[TaskKernels] = TaskKernels(_step_one, _step_many, _start_one)

    def _validate(self) -> None:
        self._check_difficulty()
        check_fields(self, positive=("ball_mass",), flags=("shaping",))
        self._check_restitutions()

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
        if "active" in options and options["active"][0] not in (0.0, 1.0):
            raise ValueError(f'options["active"] must be 0 or 1, got {options["active"][0]}')

    @cached_property
    def _nominal_rest(self) -> np.ndarray:
        return rest_state(self.params)

    def start(self, rng: np.random.Generator, options: dict[str, np.ndarray], plant: Params,
              record: np.void) -> None:
        # Drawn in the same order whatever the options: both players, the throw, the receiver.
        rest = self._nominal_rest if plant is self.params else rest_state(plant)
        noise = rng.uniform(-START_HALF_WIDTHS, START_HALF_WIDTHS, (2, 8))
        angle, speed = rng.uniform((THROW_ANGLES[0], THROW_SPEEDS[0]),
                                   (THROW_ANGLES[1], THROW_SPEEDS[1]))
        receiver = int(rng.integers(0, 2))
        player, partner = rest + noise[0], rest + noise[1]
        player[_X] += PLAYER_X
        partner[_X] += PARTNER_X
        if "throw" in options:
            angle, speed = options["throw"]
        ball = options["ball"] if "ball" in options else throw_ball(angle, speed)
        record["player"] = options.get("state", player)
        record["partner"] = options.get("partner_state", partner)
        record["ball"] = ball
        record["active"] = int(options["active"][0]) if "active" in options else receiver
        record["armed"] = True
        record["throw_x"] = ball[_BX]
        record["contact_y"] = ball[_BY]

    def renderer_options(self) -> dict[str, Any]:
        return {"seat_half_width": self.seat_half_width, "wrist_offset": self.params.d,
                "ball_radius": bl.BALL_RADIUS}

    def scene(self, record: np.void, plant: Params, hud) -> dict[str, Any]:
        score = game_score(record["distance"], record["max_height"], record["bounces"])
        return {
            "state": record["player"],
            "others": [record["partner"]],
            "ball": record["ball"][:2],
            "ball_path": ball_path(record["ball"], plant.g),
            "active": int(record["active"]),
            "hud": (f"DOUBLE   turn: player {record['active']}   "
                    f"t = {hud.steps * self.step_time:5.1f} s\n"
                    f"distance = {record['distance']:5.1f} m   "
                    f"height = {record['max_height']:4.1f} m   bounces = {record['bounces']}"
                    f"   score = {score}"),
        }


def _computer_partner(env: Any) -> Any:
    from ..controllers.volley_ai import DoubleAIController

    return DoubleAIController.from_env(env)




class DrubbleDoubleEnv(PartnerEnv):
    """
    ## Description

    Double dRuBbLe: two players of `DrubbleJuggle-v0` on the same side keep
    one ball bouncing, taking turns. Player 0 is the agent, player 1 the
    `partner` controller. Only the active player's seat collides with the ball
    (through that player's contact Jacobian and `M⁻¹`); the turn passes to the
    other player at every seat contact. The players do not collide with each
    other. A dropped ball ends the game. The score is Single's, shared:
    `int(distance × max height × bounces)` over both players' bounces.

    ## Action Space

    Player 0's, as `Drubble-v0`: `Box(-1, 1, (4,), float32)`, `Q = a ⊙ Q_max`.
    The partner's action has the same form (both players face the same way:
    nothing is mirrored).

    ## Observation Space

    `Box((22,), float32)`, each player's own: 0–12 Single's observation of
    that player (`DrubbleJuggle-v0`'s table: own state with `x` relative to the
    ball, the ball, the ball relative to own seat), 13–20 the other player's
    state (`x` relative to the ball), 21 whose turn (1: this player's).
    Player 1 sees the same layout from its side of the pair, so one policy
    can play either role.

    ## Rewards

    +1 for each scored seat bounce, of either player, paid to both
    (`info["reward_partner"]` equals the reward). A contact scores as in
    `DrubbleJuggle-v0` (the ball must have climbed 0.5 m since the last).
    With `shaping=True` (default off) player 0's reward also earns
    `DrubbleJuggle-v0`'s shaping term for its own seat, paid only on its own
    turn while its next contact would score; `reward_partner` stays unshaped.
    `info`: `bounces`, `distance`, `max_height`, `score`, `active`, `impact`,
    `ball`, `Q`, `partner_Q`, `reward_partner`, `reward_shaping`.

    ## Starting State

    Player 0 at `x = 5` m, player 1 at `x = 10` m, both perturbed as in
    `DrubbleJuggle-v0`; the ball thrown from `x = 0` as in `DrubbleJuggle-v0`;
    the first turn (the receiver) drawn at random. Options: `state`,
    `partner_state`, `throw`, `ball`, `active` (`[0]` or `[1]`).

    ## Episode End

    Terminated: `ball_dropped`, `ball_out_of_bounds` (more than 30 m from both
    players, above 40 m or faster than 40 m/s), player 0's limits of
    `Drubble-v0` and the partner's (`partner_stool_dropped`, ...). Truncated
    at `time_limit` (60 s of game time).

    ## Arguments

    - `partner`: `"game_ai"` (default, `DoubleAIController`), `"zero"`,
      `"random"`, any controller, a training run's folder or a model `.zip`,
      or None (then stepped with `step_both`).
    - `difficulty`, `ball_mass`, `restitution` as `DrubbleJuggle-v0`,
      `shaping` (the term above, default off), and the keywords every task
      takes, the disturbances among them (on both players): each a number
      or, as in `Drubble-v0`, a range `(low, high)` from which each episode
      draws its level at reset, the same for both players, reported in
      `info["disturbance"]` at reset and at every step.

    ## Version History

    - v0: initial version.
    """

    task_class = DoubleTask
    partner_keyword = "partner"
    computer_player = staticmethod(_computer_partner)
    default_partner = "game_ai"

    @property
    def ball(self) -> np.ndarray | None:
        return self._batch.records["ball"][0].copy() if self._started else None

    @property
    def partner_state(self) -> np.ndarray | None:
        return self._batch.records["partner"][0].copy() if self._started else None


class DrubbleDoubleVectorEnv(PartnerVectorEnv):
    """`num_envs` copies of `DrubbleDouble-v0` in one compiled kernel (next-step autoreset,
    seeds `seed + i` as `SyncVectorEnv`); `partner=` as the single env's."""

    task_class = DoubleTask
    partner_keyword = "partner"
    computer_player = staticmethod(_computer_partner)
    default_partner = "game_ai"
