"""``VolleyAIController`` and ``DoubleAIController``: the computer player of the two-player modes.

Both are the Single computer player (:class:`~.game_ai.GameAIController`:
its impact prediction, its predictive tilt, its run, crouch and push) fed a
Single-shaped observation built from the player's own two-player observation,
with a choice of where the ball should go and where to wait:

* **Volley** (``DrubbleVolley-v0``, own frame: own half at ``x < 0``). When
  the ball's predicted impact at seat height is on the player's half (a back
  wall bounce folded in), the player runs under it and chooses the outgoing
  horizontal speed (:meth:`VolleyAIController.out_speed_for`): toward
  ``target_depth`` m beyond the net, at most ``max_send_speed``, if that path
  clears the net by ``clear_height``; otherwise the ball is juggled toward
  the net at ``approach_speed`` (closer to the net a slower send clears it).
  The ball's rise off the pushing seat is modelled as
  ``rise_base + rise_slope |v_in,y|`` (the push sets most of it), reduced by
  ``send_rise_factor`` for a tilted send. The seat normal is the one that
  turns the incoming velocity into the chosen outgoing one
  (:meth:`VolleyAIController.aim_for`). When the impact is on the other half
  the player waits at ``wait_x`` with the stool upright and the legs and arm
  at rest.
* **Double** (``DrubbleDouble-v0``). The active player plays the ball to
  where its partner stands; the waiting one runs to ``lead`` m ahead of the
  predicted impact and waits there.
"""

from __future__ import annotations

import math

import numpy as np

from .base import BaseController
from .game_ai import GameAIController

__all__ = ["DoubleAIController", "VolleyAIController", "single_view_of_volley"]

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


class VolleyAIController(_TwoPlayerAI):
    """The computer player of Volley dRuBbLe (module docstring), from its own-frame observation.

    Parameters: ``difficulty``, ``params``, ``dt``, ``pace``, ``restitution`` as
    :class:`GameAIController` (whose other keywords ``game_kwargs`` passes on);
    ``target_depth`` (m beyond the net the ball is sent to), ``clear_height``
    (m above the net's top the ball's path must pass), ``approach_speed``
    (m/s toward the net while the ball is too low to send over), ``wait_x``
    (m, own frame, where to wait while the ball is on the other half),
    ``rise_base`` (m/s), ``rise_slope``, ``send_rise_factor`` and
    ``max_send_speed`` (m/s), as the module docstring describes. The
    action is a function of the observation alone (no memory), so that one
    controller can play every env of a vector env.
    """

    name = "volley_ai"

    def __init__(self, difficulty: str | None = None, params=None, dt: float = 0.02,
                 pace: float | None = None, restitution: float = 0.8,
                 target_depth: float = 18.0, clear_height: float = 0.8,
                 approach_speed: float = 2.0, wait_x: float = -10.0,
                 rise_base: float = 9.4, rise_slope: float = 0.2,
                 max_send_speed: float = 10.0, send_rise_factor: float = 0.8,
                 **game_kwargs) -> None:
        super().__init__(GameAIController(difficulty=difficulty, params=params, dt=dt, pace=pace,
                                          restitution=restitution, **game_kwargs))
        self.target_depth = float(target_depth)
        self.clear_height = float(clear_height)
        self.approach_speed = float(approach_speed)
        self.wait_x = float(wait_x)
        self.rise_base = float(rise_base)
        self.rise_slope = float(rise_slope)
        self.max_send_speed = float(max_send_speed)
        self.send_rise_factor = float(send_rise_factor)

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

    def out_speed_for(self, x_impact: float, seat_y: float, vy_in: float) -> float:
        """Horizontal speed to leave the seat with from ``x_impact`` (own frame, m): toward
        ``target_depth`` beyond the net, at most ``max_send_speed``, if that path passes the
        net ``clear_height`` above its top (with a 10 % margin on the speed); else
        ``approach_speed`` (juggle toward the net, higher at each push)."""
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
        slowest = -x_impact / t_late
        speed = min((self.target_depth - x_impact) / flight, self.max_send_speed)
        if speed < 1.1 * slowest:
            return self.approach_speed
        return speed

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
        if x_impact >= 0.0 or (bx >= 0.0 and pred is None):
            return self._hold(single, float(o[0]) - self.wait_x)
        if pred is not None and x_impact != bx + pred[1]:
            # The ball will come back off the wall: wait under the folded impact point.
            return self._hold(single, float(o[0]) - x_impact)
        seat_y = float(o[9] - o[13])
        vy_in = pred[3] if pred is not None else float(o[11])
        speed = self.out_speed_for(x_impact, seat_y, vy_in)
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
        return (f"VolleyAIController(target_depth={self.target_depth}, "
                f"clear_height={self.clear_height}, wait_x={self.wait_x})")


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
