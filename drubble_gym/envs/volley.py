"""DrubbleVolley-v0: Volley dRuBbLe, two players on either side of a net.

The task: its config (:class:`VolleyTask`), start (a serve), compiled step
kernel (two players, the ball, seat impacts, the net and the back walls, the
points and the game), info fields and termination reasons; the shell
(:mod:`drubble_gym.shell`, with its two-player part :mod:`drubble_gym.shell.partner`)
makes the single env (:class:`DrubbleVolleyEnv`, the other player a
controller) and the native vector env (:class:`DrubbleVolleyVectorEnv`);
:mod:`drubble_gym.multiagent` makes the PettingZoo form.

Each player sees and acts in its own frame: player 0's is the world's, player
1's is mirrored (``x → −x``), so that both see their own half on the left of
the net and one policy can play either side (:func:`mirror_state`).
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
from ..volley_layout import SCORE_OTHER, SCORE_OWN
from . import _two_player as two
from ._two_player import PARTNER_TERMINATIONS, rest_state
from .juggle import START_HALF_WIDTHS, BallGame

__all__ = ["DrubbleVolleyEnv", "DrubbleVolleyVectorEnv", "VOLLEY_TERMINATION_REASONS",
           "VolleyTask", "mirror_state", "fixed_contact", "observe_both"]

NET_HALF_WIDTH = 0.5  # m: the post is 1 m wide, its top a half-disc of this radius
NET_TOP_Y = 5.0  # m, centre of the rounded top
WALL_X = 25.0  # m, the back walls at x = ±25
PLAYER_NET_X = 0.5  # m: players stay at |x| >= 0.5 on their own side
PLAYER_WALL_X = WALL_X  # m: and at |x| <= 25
SERVE_X = 24.0  # m: the serve leaves 1 m inside the server's back wall
PLAYER_START_X = 12.5  # m
SERVE_ANGLE = 60.0  # deg
SERVE_SPEED = 10.0  # m/s
BALL_Y_LIMIT = 40.0  # m
BALL_SPEED_LIMIT = 40.0  # m/s
MAX_FIXED_EVENTS = 4  # net and wall bounces resolved per substep
_BISECTION_TOLERANCE = 1e-7  # s
# shaping=True (player 0's reward only; see the env docstring)
SHAPING_UNDER_WEIGHT = 0.01  # per step, at most: the seat under the ball's landing point
SHAPING_UNDER_SCALE = 2.5  # m
SHAPING_TOUCH = 0.15  # the first seat contact of each visit of the ball to player 0's half
SHAPING_AIM = 0.45  # and, at that contact, at most this for where the ball is sent
SHAPING_AIM_SCALE = 5.0  # m
SHAPING_OVER = 0.6  # the ball crossing the net to player 1's half after player 0 touched it

VOLLEY_TERMINATION_REASONS = PLAYER_TERMINATIONS + ("game_over",) + PARTNER_TERMINATIONS
GAME_OVER = VOLLEY_TERMINATION_REASONS.index("game_over")
PARTNER_OFFSET = GAME_OVER  # partner code = PARTNER_OFFSET + the player code

OBS_DIM = 24
_PLAYER_HIGH = [PLAYER_WALL_X + 1.0, 5.0, 4.0, math.pi, *(2.0 * r for r in RATE_LIMITS)]
_PLAYER_LOW = [-PLAYER_WALL_X - 1.0, 0.0, 0.0, -math.pi, *(-2.0 * r for r in RATE_LIMITS)]
_BALL_HIGH = [WALL_X + 1.0, BALL_Y_LIMIT + 5.0, BALL_SPEED_LIMIT + 5.0, BALL_SPEED_LIMIT + 5.0,
              2.0 * WALL_X + 10.0, BALL_Y_LIMIT + 10.0]
_BALL_LOW = [-WALL_X - 1.0, 0.0, -BALL_SPEED_LIMIT - 5.0, -BALL_SPEED_LIMIT - 5.0,
             -2.0 * WALL_X - 10.0, -15.0]
_OBS_HIGH = np.array(_PLAYER_HIGH + _BALL_HIGH + _PLAYER_HIGH + [5.0, 5.0])
_OBS_LOW = np.array(_PLAYER_LOW + _BALL_LOW + _PLAYER_LOW + [0.0, 0.0])
_START_HALF_WIDTHS = START_HALF_WIDTHS.copy()  # a numba global (frozen at compile time)
MAX_POINTS = 5  # observation bound of a score (points_to_win is at most this)

_X = int(StateIndex.x)
_G = int(ParamIndex.g)
_BX, _BY, _BVX, _BVY = (int(bl.BallIndex.x), int(bl.BallIndex.y), int(bl.BallIndex.vx),
                      int(bl.BallIndex.vy))


# --------------------------------------------------------------------------
# Kernels (numba)
# --------------------------------------------------------------------------
@njit(cache=True)
def _fixed_contact(bx, by):
    """``(gap, nx, ny)`` between the ball and the nearest fixed body (net or back wall),
    the unit normal pointing from the body to the ball centre."""
    # The net: all points within NET_HALF_WIDTH of the segment x = 0, y <= NET_TOP_Y.
    if by <= NET_TOP_Y:
        dist = abs(bx)
        nx, ny = (1.0 if bx >= 0.0 else -1.0), 0.0
    else:
        dist = math.hypot(bx, by - NET_TOP_Y)
        if dist > 0.0:
            nx, ny = bx / dist, (by - NET_TOP_Y) / dist
        else:
            nx, ny = 0.0, 1.0
    gap = dist - NET_HALF_WIDTH - bl.BALL_RADIUS
    wall_gap = WALL_X - bl.BALL_RADIUS - abs(bx)
    if wall_gap < gap:
        return wall_gap, (-1.0 if bx >= 0.0 else 1.0), 0.0
    return gap, nx, ny


@njit(cache=True)
def _bounce(b, e):
    """Move a ball touching or overlapping a fixed body out to touching and reflect its
    normal velocity times ``e`` (tangential kept). Returns ``(ball, bounced)``."""
    gap, nx, ny = _fixed_contact(b[0], b[1])
    bx, by = b[0], b[1]
    if gap < 0.0:
        bx -= gap * nx
        by -= gap * ny
    vn = b[2] * nx + b[3] * ny
    if not vn < 0.0:
        return (bx, by, b[2], b[3]), False
    return (bx, by, b[2] - (1.0 + e) * vn * nx, b[3] - (1.0 + e) * vn * ny), True


@njit(cache=True)
def _keep_on_side(s, side):
    """The player held on its half (``side`` −1: left, +1: right): at the limit, its
    position is held there and its speed toward the limit set to zero."""
    lo = -PLAYER_WALL_X if side < 0 else PLAYER_NET_X
    hi = -PLAYER_NET_X if side < 0 else PLAYER_WALL_X
    x, xd = s[0], s[4]
    if x < lo:
        x = lo
        xd = max(xd, 0.0)
    elif x > hi:
        x = hi
        xd = min(xd, 0.0)
    return (x, s[1], s[2], s[3], xd, s[5], s[6], s[7])


@njit(cache=True)
def _both_substep(s_hit, s_other, b, Q_hit, Q_other, p, h, cfg):
    """``h`` s of both players and the ball: ``s_hit``'s seat collides with the ball, the
    net and the walls are fixed bodies. Returns ``(s_hit, s_other, b, seat_impacts,
    fixed_bounces)``. A fixed-body contact is found by bisection on the ball's free flight
    and resolved at its time; a seat impact before it changes the flight, so the rest of
    the substep is searched again."""
    g = p[_G]
    seat_impacts = 0
    fixed_bounces = 0
    t_left = h
    for _ in range(MAX_FIXED_EVENTS + 1):
        b1 = bl.ballistic_kernel(b, g, t_left)
        gap1, _, _ = _fixed_contact(b1[0], b1[1])
        if not gap1 < 0.0 or fixed_bounces >= MAX_FIXED_EVENTS:
            break
        gap0, _, _ = _fixed_contact(b[0], b[1])
        tau = 0.0
        if gap0 > 0.0:
            lo, hi = 0.0, t_left
            while hi - lo > _BISECTION_TOLERANCE:
                mid = 0.5 * (lo + hi)
                bm = bl.ballistic_kernel(b, g, mid)
                gm, _, _ = _fixed_contact(bm[0], bm[1])
                if gm > 0.0:
                    lo = mid
                else:
                    hi = mid
            tau = lo
        if tau > 0.0:
            s_hit, s_other, b, k, _ = two.both_players_substep(s_hit, s_other, b, Q_hit,
                                                               Q_other, p, tau, cfg)
            t_left -= tau
            if k > 0:
                seat_impacts += k
                continue  # the flight changed: search the rest of the substep again
        b, bounced = _bounce(b, cfg.wall_restitution)
        if bounced:
            fixed_bounces += 1
        else:
            break  # touching but leaving: let it go
    s_hit, s_other, b, k, _ = two.both_players_substep(s_hit, s_other, b, Q_hit, Q_other, p,
                                                       t_left, cfg)
    return s_hit, s_other, b, seat_impacts + k, fixed_bounces


@njit(cache=True)
def _observe_player(own, other, b, p, own_points, other_points, sigma, obs):
    """One player's observation in its own frame (``sigma`` −1 mirrors x)."""
    seat_x, seat_y = gen.seat_position(own, p)
    for base, s in ((0, own), (14, other)):
        obs[base + 0] = sigma * s[0]
        obs[base + 1] = s[1]
        obs[base + 2] = s[2]
        obs[base + 3] = sigma * s[3]
        obs[base + 4] = sigma * s[4]
        obs[base + 5] = s[5]
        obs[base + 6] = s[6]
        obs[base + 7] = sigma * s[7]
    obs[8] = sigma * b[_BX]
    obs[9] = b[_BY]
    obs[10] = sigma * b[_BVX]
    obs[11] = b[_BVY]
    obs[12] = sigma * (b[_BX] - seat_x)
    obs[13] = b[_BY] - seat_y
    obs[SCORE_OWN] = own_points
    obs[SCORE_OTHER] = other_points


@njit(cache=True)
def _observe(record, p, cfg, obs):
    _observe_player(record.player, record.partner, record.ball, p, record.score[0],
                    record.score[1], 1.0, obs)
    _observe_player(record.partner, record.player, record.ball, p, record.score[1],
                    record.score[0], -1.0, record.partner_obs)
    levels = record.disturbance
    kernels.finish_observation(record.shell, levels, cfg.obs_low, cfg.obs_high, obs)
    kernels.finish_observation(record.shell, levels, cfg.obs_low, cfg.obs_high,
                               record.partner_obs)


@njit(cache=True)
def _serve_noise(rng, i):
    """One uniform draw in ``±START_HALF_WIDTHS[i]`` from the SplitMix64 stream ``rng``."""
    return (2.0 * kernels.next_uniform(rng) - 1.0) * _START_HALF_WIDTHS[i]


@njit(cache=True)
def _serve(record, cfg):
    """Players back at their start positions, perturbed as at reset (uniform in
    ``±START_HALF_WIDTHS``, drawn from the record's serve stream), the ball served from the
    server's side."""
    side = -1.0 if record.server == 0 else 1.0
    for i in range(8):
        record.player[i] = record.rest[i] + _serve_noise(record.serve_rng, i)
    for i in range(8):
        record.partner[i] = record.rest[i] + _serve_noise(record.serve_rng, i)
    record.player[_X] += -PLAYER_START_X
    record.partner[_X] += PLAYER_START_X
    record.ball[_BX] = side * SERVE_X
    record.ball[_BY] = bl.BALL_RADIUS
    record.ball[_BVX] = -side * cfg.serve_speed * math.cos(cfg.serve_angle)
    record.ball[_BVY] = cfg.serve_speed * math.sin(cfg.serve_angle)
    record.rally_time = 0.0
    record.rally_hits = 0
    record.last_hitter = record.server
    record.touched = False


@njit(cache=True)
def _termination(record, p, cfg):
    code = kernels.player_termination(record.player)
    if code != kernels.RUNNING:
        return code
    code = kernels.player_termination(record.partner)
    if code != kernels.RUNNING:
        return PARTNER_OFFSET + code
    if record.score[0] >= cfg.points_to_win or record.score[1] >= cfg.points_to_win:
        return GAME_OVER
    return two.ball_code(record.ball)


@njit(cache=True)
def _aim(b, g):
    """``exp(−d / SHAPING_AIM_SCALE)``, ``d`` how far short of the net (m) the ball, in free
    flight from ``b`` (the net and walls ignored), comes down to the floor on player 0's
    half; 1 for a ball that comes down beyond the net."""
    _, land_x = bl.landing_kernel(b, 0.0, g)
    if land_x != land_x:
        return 0.0
    return math.exp(-max(0.0, -land_x) / SHAPING_AIM_SCALE)


@njit(cache=True)
def _under_ball(record, p):
    """The dense shaping term: ``SHAPING_UNDER_WEIGHT · exp(−|x_land − x_seat| / scale)``
    while the ball, not yet touched by player 0 on this visit, will come down to seat height
    on player 0's half (``x_land`` from its free flight, the net and walls ignored); else 0."""
    if record.touched:
        return 0.0
    b = record.ball
    seat_x, seat_y = gen.seat_position(record.player, p)
    _, land_x = bl.landing_kernel(b, seat_y, p[_G])
    if not land_x < 0.0:  # on the other half, or never (nan)
        return 0.0
    return SHAPING_UNDER_WEIGHT * math.exp(-abs(land_x - seat_x) / SHAPING_UNDER_SCALE)


@njit(cache=True)
def _step(record, action, p, cfg, obs, out):
    ok, Q0, Qm = two.begin_both_steps(record, action, p, cfg, out)
    if not ok:
        return kernels.REFUSED
    Q1 = (-Qm[0], Qm[1], Qm[2], -Qm[3])  # player 1 acts in its mirrored frame
    out.partner_Q[0] = Q1[0]
    out.partner_Q[3] = Q1[3]
    s0, s1, b = two.load_bodies(record)
    h = cfg.shell.dt / cfg.shell.substeps
    winner = -1
    impacts = 0
    fixed = 0
    bonus = 0.0
    for _ in range(cfg.shell.substeps):
        was_left = b[_BX] < 0.0
        if was_left:
            s0, s1, b, k, f = _both_substep(s0, s1, b, Q0, Q1, p, h, cfg)
            hitter = 0
        else:
            s1, s0, b, k, f = _both_substep(s1, s0, b, Q1, Q0, p, h, cfg)
            hitter = 1
        s0 = _keep_on_side(s0, -1)
        s1 = _keep_on_side(s1, 1)
        record.rally_time += h
        fixed += f
        if k > 0:
            impacts += k
            record.rally_hits += 1
            record.last_hitter = hitter
            if hitter == 0 and not record.touched:
                record.touched = True
                bonus += SHAPING_TOUCH + SHAPING_AIM * _aim(b, p[_G])
        if was_left and not b[_BX] < 0.0:
            if record.touched:
                bonus += SHAPING_OVER
            record.touched = False
        elif b[_BX] < 0.0 and not was_left:
            record.touched = False  # a new visit to player 0's half
        if b[_BY] <= bl.BALL_RADIUS and b[_BVY] <= 0.0:
            winner = 1 if b[_BX] < 0.0 else 0
            break
        if b[_BY] > BALL_Y_LIMIT or math.hypot(b[_BVX], b[_BVY]) > BALL_SPEED_LIMIT:
            winner = 1 - record.last_hitter
            break
    code0 = kernels.player_termination(s0)
    code1 = kernels.player_termination(s1)
    blown = (code0 == kernels.NUMERICAL_BLOWUP or code1 == kernels.NUMERICAL_BLOWUP
             or two.ball_code(b) != kernels.RUNNING)
    if not blown:  # a blown-up state is not kept: the last finite one is
        two.store_bodies(record, s0, s1, b)
    shaping = 0.0
    if cfg.shaping > 0.0:
        shaping = cfg.shaping * (bonus + _under_ball(record, p))
    reward = 0.0
    rally_hits = record.rally_hits
    let = False
    if code0 != kernels.RUNNING:
        code = code0
        if code0 != kernels.NUMERICAL_BLOWUP:  # the player who fails forfeits the game
            reward = -(cfg.points_to_win - record.score[1])
    elif code1 != kernels.RUNNING:
        code = PARTNER_OFFSET + code1
        if code1 != kernels.NUMERICAL_BLOWUP:
            reward = cfg.points_to_win - record.score[0]
    elif blown:
        code = kernels.NUMERICAL_BLOWUP
    else:
        code = kernels.RUNNING
        if winner < 0 and record.rally_time >= cfg.rally_time_limit:
            let = True  # the rally is replayed, nobody scores
            _serve(record, cfg)
        if winner >= 0:
            record.score[winner] += 1
            record.points_played += 1
            reward = 1.0 if winner == 0 else -1.0
            record.server = winner
            if record.score[winner] >= cfg.points_to_win:
                code = GAME_OVER
            else:
                _serve(record, cfg)
    out.reward = reward + shaping
    out.reward_partner = -reward
    out.reward_point = reward
    out.reward_shaping = shaping
    out.score[0] = record.score[0]
    out.score[1] = record.score[1]
    out.point_winner = winner if code == kernels.RUNNING or code == GAME_OVER else -1
    out.server = record.server
    out.rally_hits = rally_hits
    out.let = let
    out.impact = impacts > 0
    out.fixed_bounces = fixed
    out.points_played = record.points_played
    for i in range(4):
        out.ball[i] = record.ball[i]
    _observe(record, p, cfg, obs)
    return code


@njit(cache=True)
def _start(record, p, cfg, obs):
    _observe(record, p, cfg, obs)
    return _termination(record, p, cfg)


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


# --------------------------------------------------------------------------
# Python helpers (tests, controllers, scripts)
# --------------------------------------------------------------------------
def mirror_state(state: np.ndarray) -> np.ndarray:
    """A player's 8-state seen in the mirrored frame (``x, θ`` and their rates negated)."""
    s = np.array(state, dtype=np.float64)
    s[[0, 3, 4, 7]] *= -1.0
    return s


def fixed_contact(ball_xy: Any) -> tuple[float, np.ndarray]:
    """``(gap, normal)`` between a ball centred at ``ball_xy`` and the net or a back wall."""
    b = np.asarray(ball_xy, dtype=np.float64)
    if b.shape != (2,) or not np.all(np.isfinite(b)):
        raise ValueError(f"ball_xy must be 2 finite numbers, got {ball_xy!r}")
    gap, nx, ny = _fixed_contact(b[0], b[1])
    return float(gap), np.array([nx, ny])


def observe_both(task: VolleyTask, record: np.void, plant: Params | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Both players' observations of one record (without observation noise)."""
    return two.observe_both(task, record, _observe, OBS_DIM, plant)


# --------------------------------------------------------------------------
# The task
# --------------------------------------------------------------------------
@dataclass(frozen=True)
class VolleyTask(BallGame, Task):
    """Everything that defines a DrubbleVolley-v0 variant, validated (the keywords of ``make``)."""

    difficulty: str = "hard"
    ball_mass: float = bl.DEFAULT_BALL_MASS
    restitution: float = bl.DEFAULT_RESTITUTION
    wall_restitution: float = 0.8
    points_to_win: int = 5
    rally_time_limit: float = 60.0  # s of game time (30 before issue 20)
    serve_angle: float = SERVE_ANGLE
    serve_speed: float = SERVE_SPEED
    time_limit: float = 300.0  # s of game time
    shaping: float = 0.0  # weight of the shaping terms (True: 1, False: 0)

    env_id: ClassVar[str] = "DrubbleVolley-v0"
    obs_dim: ClassVar[int] = OBS_DIM
    #: the observation's score entries (the observer's points, the other player's)
    score_entries: ClassVar[tuple[int, int]] = (SCORE_OWN, SCORE_OTHER)
    record_fields: ClassVar[list[tuple]] = [
        ("partner", np.float64, (8,)),  # player 1's state (world frame)
        ("ball", np.float64, (4,)),
        *partner_record_fields(OBS_DIM),
        ("rest", np.float64, (8,)),  # the players' static equilibrium (x = 0)
        ("score", np.int64, (2,)),
        ("server", np.int64),
        ("last_hitter", np.int64),
        ("rally_hits", np.int64),  # seat contacts (substeps with one) this rally
        ("rally_time", np.float64),
        ("points_played", np.int64),
        ("touched", np.bool_),  # player 0's seat touched the ball on its current visit
        ("serve_rng", np.uint64, (1,)),  # SplitMix64 state of the serves after the first
    ]
    config_fields: ClassVar[list[tuple]] = [
        ("seat_half_width", np.float64),
        ("inverse_ball_mass", np.float64),
        ("restitution", np.float64),
        ("wall_restitution", np.float64),
        ("points_to_win", np.int64),
        ("rally_time_limit", np.float64),
        ("serve_angle", np.float64),  # rad
        ("serve_speed", np.float64),
        ("shaping", np.float64),
    ]
    output_fields: ClassVar[list[tuple]] = [
        ("reward_partner", np.float64),
        ("reward_point", np.float64),
        ("reward_shaping", np.float64),
        ("score", np.int64, (2,)),
        ("point_winner", np.int64),
        ("server", np.int64),
        ("rally_hits", np.int64),
        ("let", np.bool_),
        ("impact", np.bool_),
        ("fixed_bounces", np.int64),
        ("points_played", np.int64),
        ("ball", np.float64, (4,)),
        ("partner_Q", np.float64, (4,)),
    ]
    termination_reasons: ClassVar[tuple[str | None, ...]] = VOLLEY_TERMINATION_REASONS
    reset_options: ClassVar[dict[str, int]] = {"state": 8, "partner_state": 8, "ball": 4,
                                               "server": 1, "score": 2}
    kernels: ClassVar[TaskKernels] = TaskKernels(_step_one, _step_many, _start_one)

    def _validate(self) -> None:
        self._check_difficulty()
        check_fields(self, positive=("ball_mass", "rally_time_limit", "serve_speed"),
                     reals=("serve_angle",), integers=("points_to_win",))
        self._check_restitutions(("restitution", "wall_restitution"))
        if self.points_to_win > MAX_POINTS:
            raise ValueError(f"points_to_win must be at most {MAX_POINTS}, "
                             f"got {self.points_to_win}")
        if not 0.0 < self.serve_angle < 90.0 or self.serve_speed > BALL_SPEED_LIMIT:
            raise ValueError(f"the serve must have an angle in (0, 90) deg and a speed of at "
                             f"most {BALL_SPEED_LIMIT} m/s, got {self.serve_angle} deg, "
                             f"{self.serve_speed} m/s")
        sh = self.shaping
        if isinstance(sh, (bool, np.bool_)):
            sh = float(sh)
        if not isinstance(sh, (int, float, np.integer, np.floating)) or not 0.0 <= sh < math.inf:
            raise ValueError(f"shaping must be True, False or a finite weight >= 0, got {sh!r}")
        object.__setattr__(self, "shaping", float(sh))

    def observation_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return _OBS_LOW.copy(), _OBS_HIGH.copy()

    def _fill_config(self, row: np.void) -> None:
        self._fill_ball_config(row)
        row["wall_restitution"] = self.wall_restitution
        row["points_to_win"] = self.points_to_win
        row["rally_time_limit"] = self.rally_time_limit
        row["serve_angle"] = math.radians(self.serve_angle)
        row["serve_speed"] = self.serve_speed
        row["shaping"] = self.shaping

    def check_reset_options(self, options: dict[str, np.ndarray]) -> None:
        if "server" in options and options["server"][0] not in (0.0, 1.0):
            raise ValueError(f'options["server"] must be 0 or 1, got {options["server"][0]}')
        if "score" in options:
            score = options["score"]
            if not all(v == int(v) and 0 <= v < self.points_to_win for v in score):
                raise ValueError(f'options["score"] must be two whole numbers in '
                                 f"[0, {self.points_to_win}), got {tuple(score)}")
        for key, side in (("state", -1.0), ("partner_state", 1.0)):
            if key in options:
                x = side * options[key][0]
                if not PLAYER_NET_X <= x <= PLAYER_WALL_X:
                    raise ValueError(f'options["{key}"] must put the player on its own half '
                                     f"({PLAYER_NET_X} <= {'-x' if side < 0 else 'x'} <= "
                                     f"{PLAYER_WALL_X}), got x = {options[key][0]}")
        if "ball" in options:
            _check_ball_option(options["ball"])

    @cached_property
    def _nominal_rest(self) -> np.ndarray:
        return rest_state(self.params)

    def start(self, rng: np.random.Generator, options: dict[str, np.ndarray], plant: Params,
              record: np.void) -> None:
        # Drawn in the same order whatever the options: the server, both players, then the
        # seed of the later serves' stream.
        rest = self._nominal_rest if plant is self.params else rest_state(plant)
        server = int(rng.integers(0, 2))
        noise = rng.uniform(-START_HALF_WIDTHS, START_HALF_WIDTHS, (2, 8))
        record["serve_rng"] = rng.integers(0, 2**64, size=1, dtype=np.uint64)
        if "server" in options:
            server = int(options["server"][0])
        record["rest"] = rest
        record["server"] = server
        if "score" in options:
            record["score"] = options["score"].astype(np.int64)
        _serve_py(record, self)
        record["player"] = record["player"] + noise[0]
        record["partner"] = record["partner"] + noise[1]
        if "state" in options:
            record["player"] = options["state"]
        if "partner_state" in options:
            record["partner"] = options["partner_state"]
        if "ball" in options:
            record["ball"] = options["ball"]

    def renderer_options(self) -> dict[str, Any]:
        return {"seat_half_width": self.seat_half_width, "wrist_offset": self.params.d,
                "ball_radius": bl.BALL_RADIUS, "width": 800, "height": 450,
                "pixels_per_metre": 15.0}

    def scene(self, record: np.void, plant: Params, hud) -> dict[str, Any]:
        side = "left" if record["ball"][0] < 0.0 else "right"
        return {
            "state": record["player"],
            "others": [record["partner"]],
            "ball": record["ball"][:2],
            "net": (NET_HALF_WIDTH, NET_TOP_Y),
            "walls": (-WALL_X, WALL_X),
            "camera_x": 0.0,
            "active": 0 if side == "left" else 1,
            "hud": (f"VOLLEY   player 0  {record['score'][0]} : {record['score'][1]}  player 1"
                    f"   first to {self.points_to_win}\n"
                    f"ball on the {side}: player {0 if side == 'left' else 1} to play   "
                    f"server: player {record['server']}   hits this rally: "
                    f"{record['rally_hits']}   t = {hud.steps * self.step_time:5.1f} s"),
        }


def _check_ball_option(ball: np.ndarray) -> None:
    """Refuse a ``ball`` reset option that starts a rally already decided or impossible:
    inside the net or a wall, on or under the floor (unless rising from it, as a serve),
    above ``BALL_Y_LIMIT`` or faster than ``BALL_SPEED_LIMIT``."""
    x, y, vx, vy = (float(v) for v in ball)
    gap = float(_fixed_contact(x, y)[0])
    if gap < 0.0:
        raise ValueError(f'options["ball"] must not overlap the net (|x| >= {NET_HALF_WIDTH} '
                         f"+ r below y = {NET_TOP_Y}, its rounded top above) or a back wall "
                         f"(|x| <= {WALL_X} - r), r = {bl.BALL_RADIUS} m; got x = {x}, y = {y} "
                         f"(overlap {-gap:.3g} m)")
    if y < bl.BALL_RADIUS or (y == bl.BALL_RADIUS and not vy > 0.0):
        raise ValueError(f'options["ball"] must be above the floor (y > r = {bl.BALL_RADIUS} '
                         f"m, or y = r moving up), got y = {y}, vy = {vy}")
    if y > BALL_Y_LIMIT or math.hypot(vx, vy) > BALL_SPEED_LIMIT:
        raise ValueError(f'options["ball"] must be at most {BALL_Y_LIMIT} m high and at most '
                         f"{BALL_SPEED_LIMIT} m/s fast, got y = {y}, speed "
                         f"{math.hypot(vx, vy):.6g} m/s")


def _serve_py(record: np.void, task: VolleyTask) -> None:
    side = -1.0 if record["server"] == 0 else 1.0
    record["player"] = record["rest"]
    record["partner"] = record["rest"]
    record["player"][_X] = -PLAYER_START_X
    record["partner"][_X] = PLAYER_START_X
    a = math.radians(task.serve_angle)
    record["ball"] = (side * SERVE_X, bl.BALL_RADIUS, -side * task.serve_speed * math.cos(a),
                      task.serve_speed * math.sin(a))
    record["rally_time"] = 0.0
    record["rally_hits"] = 0
    record["last_hitter"] = record["server"]
    record["touched"] = False


def _computer_opponent(env: Any) -> Any:
    from ..controllers.volley_ai import VolleyAIController

    return VolleyAIController.from_env(env)




class DrubbleVolleyEnv(PartnerEnv):
    """
    ## Description

    Volley dRuBbLe: the player of `DrubbleJuggle-v0` (player 0, the agent)
    plays on the left of a net at `x = 0`, another player (player 1, the
    `opponent` controller) on the right. The net is a post 1 m wide whose top
    is a half-disc of radius 0.5 m centred at `(0, 5)` m; back walls stand at
    `x = ±25` m. The ball (as in `DrubbleJuggle-v0`) bounces off the net and
    the walls with restitution `wall_restitution` (0.8) along the contact
    normal, its tangential velocity kept; those contacts are found by
    bisection on the ball's flight inside the substeps. Only the seat of the
    player on whose side the ball is (`x_ball < 0`: player 0) collides with
    it, through that player's contact Jacobian and `M⁻¹` (the hitter recoils).
    The players do not collide with each other. Each is held on its own half:
    at `|x| = 0.5` m (the net) and `|x| = 25` m its position is held and its
    speed toward the limit set to zero.

    A rally starts with a serve: both players near rest at `x ≈ ∓12.5` m, the
    ball leaving the ground 1 m inside the server's back wall (`x = ∓24` m) at
    `serve_angle` (60°) and `serve_speed` (10 m/s) toward the net. When the
    ball touches the floor the player on the other side wins the point and
    serves the next rally; the first to `points_to_win` (5) wins the game. A
    rally that lasts `rally_time_limit` (60 s of game time) without a point is
    replayed by the same server (a let). Every serve, the first and each one
    after a point or a let, perturbs both players as the first serve does
    (uniform in `DrubbleJuggle-v0`'s start box), each later serve drawing from
    the env's own stream (seeded from `np_random` at reset): `reset(seed)`
    fixes the whole game, and no two rallies are the same unless the seed
    says so. A ball above 40 m or faster than 40 m/s loses the point for the
    player who touched it last (the server if nobody has).

    Each env step advances `pace × dt` of game time (as in `DrubbleJuggle-v0`).

    ## Action Space

    Player 0's, as `Drubble-v0`: `Box(-1, 1, (4,), float32)`, `Q = a ⊙ Q_max`.
    The opponent acts in its mirrored frame: its `a[0]` and `a[3]` are negated
    before they are applied (positive `a[0]` runs toward the net for both).

    ## Observation Space

    `Box((24,), float32)`, in the player's own frame (player 0's is the world
    frame; player 1's mirrored, `x → −x`, so its half is also `x < 0`):

    | Num | Observation | Unit |
    |-----|-------------|------|
    | 0–7 | own state `x, y, l, θ, ẋ, ẏ, l̇, θ̇` (`x, θ, ẋ, θ̇` mirrored) | SI |
    | 8–11 | ball `x, y, vx, vy` (`x, vx` mirrored) | m, m/s |
    | 12–13 | ball relative to own seat centre (`x` mirrored) | m |
    | 14–21 | the other player's state (mirrored as 0–7) | SI |
    | 22, 23 | own points, the other's points | – |

    ## Rewards

    +1 when player 0 wins a point, −1 when it loses one (`info["reward_partner"]`
    is the opponent's, the negative). A player whose own limits end the
    episode (`stool_dropped`, ...) forfeits the game: it is paid −1 for each
    point the other still needed to win (the other +1 each).

    With `shaping=w` (`True` is 1, default off: 0) player 0's reward also
    earns, times `w` (the opponent's `reward_partner` stays the unshaped
    game's): `0.01 · exp(−|x_land − x_seat| / 2.5 m)` per step while the ball,
    not yet touched by player 0 since it came to its half, will come down to
    seat height on that half (`x_land` from its free flight, the net and walls
    ignored); for player 0's first seat contact on each visit of the ball to
    its half, `0.15 + 0.45 · exp(−d / 5 m)`, `d` how far short of the net the
    ball leaving the seat would come down to the floor in free flight (0 if
    beyond it); `0.6` when the ball then crosses the net to the other half.
    These reward running under the ball, touching it and sending it over, the
    steps toward a point that a sparse ±1 does not reward.
    `info["reward_point"]` is the unshaped ±1, `info["reward_shaping"]` the
    shaping part.

    `info`: `score` (2 ints), `point_winner` (0, 1, or −1 on steps without a
    point), `server`, `rally_hits` (seat contacts so far this rally), `let`,
    `impact`, `fixed_bounces` (net and wall bounces this step),
    `points_played`, `ball`, `Q` and `partner_Q` (the physical inputs
    applied, in the world frame), `reward_partner`, `reward_point`,
    `reward_shaping`.

    ## Starting State

    The first server is drawn at random (option `{"server": [0]}` or `[1]` fixes
    it); the serve's players are perturbed as in `DrubbleJuggle-v0` (and so is
    every later serve's, from the env's own stream).
    Options: `{"state": s}`, `{"partner_state": s}` (each on its own half),
    `{"ball": (x, y, vx, vy)}` (clear of the net, the walls and the floor, at
    most 40 m high and 40 m/s fast), `{"score": (p0, p1)}`.

    ## Episode End

    Terminated (`info["termination"]`): `game_over` (a player has
    `points_to_win`), player 0's limits of `Drubble-v0` (`stool_dropped`,
    `arm_limit`, `leg_limit`, `velocity_limit`, `numerical_blowup`) and the
    opponent's (`partner_stool_dropped`, ...). Truncated at `time_limit`
    (300 s of game time).

    ## Arguments

    - `opponent`: `"game_ai"` (default, `VolleyAIController` at its default
      level, `"normal"`; pass `VolleyAIController(level="hard")` for another), `"zero"`,
      `"random"`, any controller (`act`, `reset`), a training run's folder or
      a model `.zip` (a `PolicyController`), or None (then the env is stepped
      with `step_both(action, opponent_action)`).
    - `difficulty` (`"easy"`, `"hard"`, `"silly"`: seat half-width and pace
      as `DrubbleJuggle-v0`), `ball_mass`, `restitution` (seat),
      `wall_restitution`, `points_to_win` (1–5), `rally_time_limit`,
      `serve_angle` (deg), `serve_speed` (m/s), `shaping` (the weight of the
      shaping terms above; default off), and the keywords every task
      takes (`dt`, `substeps`, `physical_actions`, `time_limit`, the
      disturbances, `params` and parameter overrides). The disturbances act
      on both players, each a number or, as in `Drubble-v0`, a range
      `(low, high)` from which each episode (game) draws its level at reset,
      the same for both players, reported in `info["disturbance"]` at reset
      and at every step.

    ## Version History

    - v0: initial version.
    - v0, revised (issue 20; the id kept): every serve after a point or a
      let perturbs both players afresh, from the env's own stream (before, a
      let served again from rest, so two deterministic players replayed the
      same rally forever); `rally_time_limit` 60 s (was 30 s: in the
      original game a rally only ends when the ball lands); the default
      opponent is the computer player's `"normal"` level, which misses and
      aims (docs/two_player.md). Results of the first v0 are not comparable.
    """

    task_class = VolleyTask
    partner_keyword = "opponent"
    computer_player = staticmethod(_computer_opponent)
    default_partner = "game_ai"

    @property
    def ball(self) -> np.ndarray | None:
        """A copy of the ball state, or None before reset."""
        return self._batch.records["ball"][0].copy() if self._started else None

    @property
    def partner_state(self) -> np.ndarray | None:
        """A copy of player 1's state (world frame), or None before reset."""
        return self._batch.records["partner"][0].copy() if self._started else None


class DrubbleVolleyVectorEnv(PartnerVectorEnv):
    """`num_envs` copies of `DrubbleVolley-v0` in one compiled kernel (next-step autoreset,
    seeds `seed + i` as `SyncVectorEnv`); `opponent=` as the single env's, one controller
    asked for every env's action (at once if it acts on batches)."""

    task_class = VolleyTask
    partner_keyword = "opponent"
    computer_player = staticmethod(_computer_opponent)
    default_partner = "game_ai"
