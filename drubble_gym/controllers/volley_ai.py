"""``VolleyAIController`` and ``DoubleAIController``: the computer player of the two-player modes.

Both are the Single computer player (:class:`~.game_ai.GameAIController`:
its impact prediction, its predictive tilt, its run, crouch and push) fed a
Single-shaped observation built from the player's own two-player observation,
with a choice of where the ball should go and where to wait:

* **Volley** (``DrubbleVolley-v0``, own frame: own half at ``x < 0``). When
  the ball's predicted impact at seat height is on the player's half (a back
  wall bounce folded in), the player runs under it and chooses the outgoing
  horizontal speed (:meth:`VolleyAIController.out_speed_for`), by the same
  ball prediction: of the slowest send that clears the net by
  ``clear_height`` (it lands just over the net, at least ``short_x`` beyond
  it) and the fastest (``max_send_speed``, landing at most ``deep_x``
  beyond it), it aims at the landing point farther from the other player,
  off by up to ``aim_error``; when even ``max_send_speed`` does not clear
  the net the ball is juggled toward the net at ``approach_speed`` (closer
  to the net a slower send clears it). The ball's rise off the pushing seat
  is modelled as ``rise_base + rise_slope |v_in,y|`` (the push sets most of
  it), reduced by ``send_rise_factor`` for a tilted send. The seat normal is
  the one that turns the incoming velocity into the chosen outgoing one
  (:meth:`VolleyAIController.aim_for`). Under a ball the other player sent
  over it puts its seat off by up to ``miss`` m (beyond the seat's half-width
  plus the ball's radius, 0.5 m, it misses), and it starts running to the
  ball only once the ball is nearer the net than ``reaction_x`` on the other
  half. Until then, and while the impact is on the other half, it waits at
  ``wait_x`` with the stool upright and the legs and arm at rest. The errors
  are pseudo-random numbers fixed by the ball's flight
  (:func:`flight_jitter`), so the player stays memoryless and a game replays
  from its seed. ``level=`` picks one of :data:`VOLLEY_LEVELS` (``"easy"``,
  ``"normal"``, the default, ``"hard"``).
* **Double** (``DrubbleDouble-v0``). The active player plays the ball to
  where its partner stands; the waiting one runs to ``lead`` m ahead of the
  predicted impact and waits there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from .base import BaseController
from .game_ai import GameAIController

__all__ = ["DEFAULT_LEVEL", "VOLLEY_LEVELS", "DoubleAIController", "VolleyAIController",
           "VolleyLevel", "single_view_of_volley"]

_BALL_RADIUS = 0.2  # m
_WALL_X = 25.0  # m, the volley back wall
_NET_CLEARANCE_Y = 5.5 + _BALL_RADIUS  # m: top of the net plus the ball radius


def single_view_of_volley(obs: np.ndarray) -> np.ndarray:
    """The 13-number DrubbleJuggle-v0 observation of a DrubbleVolley-v0 own-frame observation."""
    o = np.asarray(obs, dtype=np.float64)
    single = np.empty(13)
    single[0] = o[0] - o[8]
    single[1:8] = o[1:8]
    single[8:13] = o[9:14]
    return single


class _TwoPlayerAI(BaseController):
    def __init__(self, game: GameAIController, kx: float = 2400.0, dx: float = 500.0) -> None:
        self.game = game
        self.kx, self.dx = float(kx), float(dx)

    def _hold(self, single: np.ndarray, run_error: float) -> np.ndarray:
        """Run to cancel ``run_error`` (m) with the stool upright and the legs and arm at rest."""
        g = self.game
        _, y, l, th, xd, yd, ld, thd = single[:8]
        qx = -self.kx * run_error - self.dx * xd
        qy = g.qy_ff - g.ky * (y - g.y_set) - g.dy * yd
        ql = g.ql_ff - g.kl * (l - g.l_set) - g.dl * ld
        qth = -g.kth * th - g.dth * thd
        return np.clip(np.array([qx, qy, ql, qth]) / g.q_max, -1.0, 1.0).astype(np.float32)

    def _outgoing_rise(self, vy_in: float) -> float:
        """Vertical speed the ball leaves the seat with (m/s): ``e |v_in,y|``."""
        return self.game.restitution * abs(vy_in)


@dataclass(frozen=True)
class VolleyLevel:
    """One skill level of :class:`VolleyAIController`: its settings, frozen.

    ``miss`` (m): half-width of the error of where the player puts its seat under a ball
    the other player sent over (one draw per shot, :func:`flight_jitter`; the seat's
    half-width plus the ball's radius is 0.5 m). ``reaction_x`` (m beyond the net): the
    player starts running to a ball coming to its half only once the ball is nearer the
    net than this (25: at once, 0: once it has crossed the net); until then it stays at
    ``wait_x``. ``aim_error`` (m): half-width of the error of where it aims (one draw per
    shot). ``max_send_speed`` (m/s): the largest horizontal speed it sends the ball with.
    ``deep_x`` and ``short_x`` (m beyond the net): the deepest and the shortest landing
    points it aims at; it aims at the deep or the short one, whichever is farther from the
    other player (``aim=False``: always deep). ``clear_height`` (m above the net's top the
    path must pass), ``approach_speed`` (m/s toward the net while the ball is too low to
    send over) and ``wait_x`` (m, own frame) as the module docstring describes.
    """

    miss: float
    reaction_x: float
    aim_error: float
    max_send_speed: float
    deep_x: float
    short_x: float
    clear_height: float
    approach_speed: float
    wait_x: float
    aim: bool = True


#: The levels of :class:`VolleyAIController` (``level=``); docs/two_player.md has how they
#: fare against each other, with the command.
VOLLEY_LEVELS: dict[str, VolleyLevel] = {
    "easy": VolleyLevel(miss=0.8, reaction_x=0.0, aim_error=3.0, max_send_speed=10.0,
                        deep_x=18.0, short_x=6.0, clear_height=0.8, approach_speed=2.0,
                        wait_x=-10.0, aim=False),
    "normal": VolleyLevel(miss=0.6, reaction_x=8.0, aim_error=1.5, max_send_speed=10.0,
                          deep_x=21.0, short_x=3.0, clear_height=0.6, approach_speed=2.0,
                          wait_x=-10.0),
    "hard": VolleyLevel(miss=0.45, reaction_x=25.0, aim_error=0.5, max_send_speed=10.0,
                        deep_x=22.5, short_x=2.0, clear_height=0.5, approach_speed=2.0,
                        wait_x=-10.0),
}
DEFAULT_LEVEL = "normal"


def flight_jitter(o: np.ndarray, g: float, salt: float = 0.0) -> float:
    """A number in [−1, 1) that looks random but is a fixed function of the ball's current
    free flight (own-frame observation ``o``): of its horizontal speed and its energy
    ``v_y² + 2 g y``, both constant along a flight (rounded so that the float32
    observation's rounding does not change it). One shot draws one number, the controller
    stays memoryless, and a game replays from its seed."""
    vx = round(float(o[10]), 2)
    energy = round(float(o[11]) ** 2 + 2.0 * g * float(o[9]), 1)
    z = 12.9898 * vx + 78.233 * energy + 37.719 * salt
    return 2.0 * math.modf(abs(math.sin(z) * 43758.5453))[0] - 1.0


class VolleyAIController(_TwoPlayerAI):
    """The computer player of Volley dRuBbLe (module docstring), from its own-frame observation.

    Parameters: ``level`` (``"easy"``, ``"normal"``, the default, or ``"hard"``: the
    settings of :data:`VOLLEY_LEVELS`, :class:`VolleyLevel`); ``difficulty``,
    ``params``, ``dt``, ``pace``, ``restitution`` as :class:`GameAIController` (whose
    other keywords ``game_kwargs`` passes on); any setting of the level given as a keyword
    (``max_send_speed=8.5``, ``wait_x=-8``, ...; ``target_depth`` is ``deep_x``) overrides
    it; ``rise_base`` (m/s), ``rise_slope`` and ``send_rise_factor`` model the ball's rise
    off the pushing seat, as the module docstring describes. The action is a function
    of the observation alone (no memory), so that one controller can play every env of a
    vector env.
    """

    name = "volley_ai"

    def __init__(self, level: str = DEFAULT_LEVEL, *, difficulty: str | None = None, params=None,
                 dt: float = 0.02, pace: float | None = None, restitution: float = 0.8,
                 target_depth: float | None = None, rise_base: float = 9.4,
                 rise_slope: float = 0.2, send_rise_factor: float = 0.8,
                 **kwargs) -> None:
        if level not in VOLLEY_LEVELS:
            raise ValueError(f"level must be one of {sorted(VOLLEY_LEVELS)}, got {level!r}")
        settings = {f.name: kwargs.pop(f.name) for f in fields(VolleyLevel) if f.name in kwargs}
        if target_depth is not None:
            settings["deep_x"] = target_depth
        super().__init__(GameAIController(difficulty=difficulty, params=params, dt=dt, pace=pace,
                                          restitution=restitution, **kwargs))
        self.level = level
        chosen = replace(VOLLEY_LEVELS[level], **settings)
        for f in fields(VolleyLevel):
            value = getattr(chosen, f.name)
            setattr(self, f.name, bool(value) if f.name == "aim" else float(value))
        self.rise_base = float(rise_base)
        self.rise_slope = float(rise_slope)
        self.send_rise_factor = float(send_rise_factor)

    @property
    def target_depth(self) -> float:
        """The deep target (m beyond the net), ``deep_x``."""
        return self.deep_x

    @classmethod
    def from_env(cls, env, **kwargs) -> VolleyAIController:
        """A controller matched to a DrubbleVolley-v0 env (or a wrapper of one)."""
        task = env.unwrapped.task
        return cls(difficulty=task.difficulty, params=task.params, dt=task.dt, pace=task.pace,
                   restitution=task.restitution, **kwargs)

    def _outgoing_rise(self, vy_in: float) -> float:
        """Vertical speed the ball leaves the pushing seat with (m/s):
        ``rise_base + rise_slope |v_in,y|`` (the push, not the restitution, sets most of it)."""
        return self.rise_base + self.rise_slope * abs(vy_in)

    def out_speed_for(self, x_impact: float, seat_y: float, vy_in: float,
                      other_x: float | None = None, jitter: float = 0.0) -> float:
        """Horizontal speed to leave the seat with from ``x_impact`` (own frame, m).

        The slowest send whose path passes the net ``clear_height`` above its top (with a
        10 % margin) lands just over the net; the fastest, ``max_send_speed``, deepest, but
        not beyond ``deep_x``. Of the two landing points (at seat height), the player aims
        at the one farther from the other player at ``other_x`` (own frame; the deep one when
        None or ``aim`` is off), moved by ``jitter · aim_error``, and sends at the speed that
        lands there (kept between the two). ``approach_speed`` (juggle toward the net, higher
        at each push) when even ``max_send_speed`` does not clear the net."""
        g = self.game.params.g
        rise = self.send_rise_factor * self._outgoing_rise(vy_in)  # a tilted push lifts less
        y0 = seat_y + _BALL_RADIUS
        flight = 2.0 * rise / g  # back to seat height
        if flight <= 0.0:
            return self.approach_speed
        clear = _NET_CLEARANCE_Y + self.clear_height - y0
        disc = rise * rise - 2.0 * g * clear
        if disc <= 0.0:  # the path never rises to the clearance height
            return self.approach_speed
        t_late = (rise + math.sqrt(disc)) / g  # last time the ball is above the clearance
        slowest = 1.1 * (-x_impact / t_late)
        if slowest > self.max_send_speed:
            return self.approach_speed
        fastest = min(self.max_send_speed, (self.deep_x - x_impact) / flight)
        short = max(x_impact + slowest * flight, self.short_x)
        deep = x_impact + fastest * flight
        target = deep
        if self.aim and other_x is not None and abs(short - other_x) > abs(deep - other_x):
            target = short
        target += jitter * self.aim_error
        return min(max((target - x_impact) / flight, slowest), max(fastest, slowest))

    def act(self, obs: np.ndarray) -> np.ndarray:
        o = np.asarray(obs, dtype=np.float64)
        single = single_view_of_volley(o)
        pred = self.game.predict(single)
        bx = float(o[8])
        if pred is None:
            x_impact = bx
        else:
            x_impact = bx + pred[1]
            wall = -(_WALL_X - _BALL_RADIUS)
            if x_impact < wall:  # folded back off the wall (its 0.8 ignored)
                x_impact = 2.0 * wall - x_impact
        if x_impact >= 0.0 or (bx >= 0.0 and pred is None) or bx > self.reaction_x:
            return self._hold(single, float(o[0]) - self.wait_x)
        if pred is not None and x_impact != bx + pred[1]:
            # The ball will come back off the wall: wait under the folded impact point.
            return self._hold(single, float(o[0]) - x_impact)
        seat_y = float(o[9] - o[13])
        vy_in = pred[3] if pred is not None else float(o[11])
        g = self.game.params.g
        if o[10] < 0.0:  # a ball the other player sent over: the seat put under it off by up
            single[0] += self.miss * flight_jitter(o, g, 1.0)  # to ``miss``
        speed = self.out_speed_for(x_impact, seat_y, vy_in, float(o[14]),
                                   flight_jitter(o, g, 2.0))
        self.game.out_speed = speed if pred is None else self.aim_for(speed, pred[2], pred[3])
        return self.game.act(single)

    def aim_for(self, speed: float, vx_in: float, vy_in: float) -> float:
        """The ``out_speed`` to give the Single player's predictive tilt so that its seat
        normal is the one that turns ``(vx_in, vy_in)`` into ``(speed, rise)`` (the rise of
        :meth:`_outgoing_rise`): that tilt reflects ``v_in`` (restitution only) to the
        horizontal speed returned, and the push adds speed along the same normal."""
        e = self.game.restitution
        th = math.atan2(-(speed - vx_in), self._outgoing_rise(vy_in) - vy_in)
        nx, ny = -math.sin(th), math.cos(th)
        vn = vx_in * nx + vy_in * ny
        return vx_in - (1.0 + e) * vn * nx

    def __repr__(self) -> str:
        return (f"VolleyAIController(level={self.level!r}, deep_x={self.deep_x}, "
                f"short_x={self.short_x}, max_send_speed={self.max_send_speed})")


class DoubleAIController(_TwoPlayerAI):
    """The computer player of Double dRuBbLe (module docstring), from its own observation.

    Parameters as :class:`VolleyAIController`'s plant keywords, plus ``lead``
    (m ahead of the predicted impact the waiting player stands) and
    ``max_pass_speed`` (m/s, the largest horizontal speed a pass is given).
    """

    name = "double_ai"

    def __init__(self, difficulty: str | None = None, params=None, dt: float = 0.02,
                 pace: float | None = None, restitution: float = 0.8, lead: float = 2.5,
                 max_pass_speed: float = 4.0, **game_kwargs) -> None:
        super().__init__(GameAIController(difficulty=difficulty, params=params, dt=dt, pace=pace,
                                          restitution=restitution, **game_kwargs))
        self.lead = float(lead)
        self.max_pass_speed = float(max_pass_speed)

    @classmethod
    def from_env(cls, env, **kwargs) -> DoubleAIController:
        """A controller matched to a DrubbleDouble-v0 env (or a wrapper of one)."""
        task = env.unwrapped.task
        return cls(difficulty=task.difficulty, params=task.params, dt=task.dt, pace=task.pace,
                   restitution=task.restitution, **kwargs)

    def act(self, obs: np.ndarray) -> np.ndarray:
        o = np.asarray(obs, dtype=np.float64)
        single = o[:13]
        pred = self.game.predict(single)
        dx_hit = 0.0 if pred is None else pred[1]
        if o[21] < 0.5:  # the partner's turn: wait ahead of its impact
            return self._hold(single, float(o[0]) - dx_hit - self.lead)
        if pred is not None:
            # pass to the partner's seat (its x relative to the ball is obs 13)
            partner_seat = float(o[13]) - float(o[15]) * math.sin(float(o[16]))
            flight = 2.0 * self._outgoing_rise(pred[3]) / self.game.params.g
            speed = (partner_seat - dx_hit) / flight if flight > 0.0 else 0.0
            self.game.out_speed = min(max(speed, -self.max_pass_speed), self.max_pass_speed)
        return self.game.act(single)

    def __repr__(self) -> str:
        return f"DoubleAIController(lead={self.lead}, max_pass_speed={self.max_pass_speed})"
