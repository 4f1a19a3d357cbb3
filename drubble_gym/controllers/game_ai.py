"""``GameAIController``: the game's computer player for DrubbleJuggle-v0.

The original game's ``control_logic`` (docs/design.md, section 9, "The
original game"), rebuilt on the observation alone, with a better tilt rule as
the default. See :class:`GameAIController` for the logic and the gains;
docs/game_ai.md has the measured figures, each with the command that produced it.
"""

from __future__ import annotations

import math

import numpy as np

from .base import BaseController

# (seat half-width m, pace) of DrubbleJuggle-v0's difficulties; kept here so the
# controller does not import the env (the values are checked against it in the tests).
_DIFFICULTIES = {"easy": (0.35, 0.85), "hard": (0.30, 1.0), "silly": (0.25, 1.2)}
_BALL_RADIUS = 0.2  # m
TILT_RULES = ("predictive", "game")


def _default_params():
    from ..params import Params

    return Params()


class GameAIController(BaseController):
    """The game's computer player: run under the ball, tilt, crouch and push.

    Everything comes from one DrubbleJuggle-v0 observation (game units: the
    rates are per second of game time; see the env's docstring for the table).

    **Prediction.** With ``h = (y_ball − y_seat) − rb`` (obs 12 minus the ball
    radius) and ``v_y`` the ball's vertical speed, the ball comes down to
    touching height over the current seat after
    ``t = (v_y + √(v_y² + 2 g h)) / g`` s of game time, ``v_x t`` further along
    (no drag), arriving with ``v_in = (v_x, v_y − g t)``. If it never does (it
    is already below the seat), the player just runs under the ball. The
    prediction is redone every step, so the seat's own motion (crouch, push)
    is corrected as it happens.

    **Run** (saturated PD on x). The seat centre is at ``x − l sin θ``; the
    player's wanted position puts it under the predicted impact point with the
    stool at the tilt it will have then:
    ``e_x = (x − x_ball) − v_x t − l sin θ_want`` and
    ``Qx = −kx e_x − dx ẋ``, clipped to ``±Qx_max``.

    **Tilt** (``tilt=``; positive θ tilts the stool toward −x, seat normal
    ``n = (−sin θ, cos θ)``):

    * ``"game"``: the game's plain rule, point the stool at the ball from the
      wrist, ``θ_want = atan2(−Δx, Δy)`` with ``(Δx, Δy)`` from the wrist
      ``(x, y + d)`` to the ball.
    * ``"predictive"`` (default): the seat normal that sends the ball off with
      horizontal speed ``out_speed`` (1 m/s toward +x by default; negative
      sends it back). A frictionless impact changes the ball's velocity only
      along the contact normal, ``v_out = v_in − (1 + e)(v_in·n) n`` (also with
      the seat's recoil: the impulse is along ``n`` whatever the masses), so
      ``n ∝ v_out − v_in``, whatever ``e``. Only the horizontal part of
      ``v_out`` is chosen; its vertical part follows from the reflection, so it
      is found by a fixed point: start from the flat seat's ``−e v_in,y``, take
      ``n ∝ v_out − v_in``, ``θ = atan2(−n_x, n_y)``, reflect ``v_in`` off
      that ``n`` to refresh ``v_out,y``, four times (tests/test_game_ai.py
      checks the outgoing horizontal speed to 1e-6 m/s for incoming velocities
      of the game's size).

    Either ``θ_want`` is clipped to ``±max_tilt`` and tracked by the wrist with
    the feed-forward moment that holds it statically
    (``Kθ θ_want − ms g l sin θ_want``) plus a PD,
    ``Qθ = ff − kth (θ − θ_want) − dth θ̇``.

    **Crouch and push** (the game's timing, in game time): once the predicted
    time to impact is ``t ≤ crouch_time`` (0.5 s; the game crouches from 0.6
    to 0.4 s before it) the leg and the arm pull down (``Qy``, ``Ql`` at
    ``−crouch_level`` of their strength);
    for ``t ≤ push_time`` (0.2 s, plus half a control period: the action is
    held over the step) they push up at ``+push_level``, putting energy back
    into the ball (without it each bounce keeps ``e²`` of its height). At all
    other times the leg and arm hold the static equilibrium by feed-forward
    (spring and weight) plus PD (``ky, dy, kl, dl``).

    **Gains** (SI units, per game second). ``kx = 2400`` N/m, ``dx = 500`` N s/m:
    the run gains ``PDController`` uses on Drubble-v0 (the run force saturates,
    nearly bang-bang, beyond ``Qx_max / kx`` = 0.32 m of error); ``ky = 500``,
    ``dy = 400``, ``kl = 420``, ``dl = 60``: also ``PDController``'s;
    ``kth = 400`` N m/rad, ``dth = 40`` N m s/rad with the feed-forward above.

    What the controller achieves (bounces, distance, score on the benchmark
    throws, a throw grid over the game's whole range, one-at-a-time changes of
    the gains) is in docs/game_ai.md, with the commands.

    Parameters
    ----------
    difficulty:
        ``"easy"``, ``"hard"`` or ``"silly"``: the seat half-width and pace
        (``"hard"``'s, the env's default, when None).
    seat_half_width, pace:
        override the difficulty's values (m; game seconds per control second).
        The logic aims the ball at the seat centre, so the half-width is only
        recorded (for reports); the pace sets ``game_dt``, the game time one
        step holds the action, used to time the push.
    params:
        the plant's ``drubble_gym.Params`` (nominal when None).
    dt:
        control period (s); a step advances ``pace · dt`` of game time.
    restitution:
        ball-on-seat coefficient of restitution assumed by the tilt rule.
    tilt:
        ``"predictive"`` (default) or ``"game"``.
    out_speed:
        horizontal ball speed wanted off the seat (m/s, +x forward).
    kx, dx, kth, dth, ky, dy, kl, dl:
        the gains above.
    crouch_time, push_time:
        game seconds before the predicted impact to start crouching / pushing.
    crouch_level, push_level:
        fraction of the leg and arm strength used to crouch / push, in [0, 1].
    max_tilt:
        largest wanted tilt (rad).
    """

    name = "game_ai"

    def __init__(
        self,
        difficulty: str | None = None,
        seat_half_width: float | None = None,
        params=None,
        dt: float = 0.02,
        pace: float | None = None,
        restitution: float = 0.8,
        tilt: str = "predictive",
        out_speed: float = 1.0,
        kx: float = 2400.0,
        dx: float = 500.0,
        kth: float = 400.0,
        dth: float = 40.0,
        ky: float = 500.0,
        dy: float = 400.0,
        kl: float = 420.0,
        dl: float = 60.0,
        crouch_time: float = 0.5,
        push_time: float = 0.2,
        crouch_level: float = 1.0,
        push_level: float = 1.0,
        max_tilt: float = 0.6,
    ):
        if tilt not in TILT_RULES:
            raise ValueError(f"tilt must be one of {TILT_RULES}, got {tilt!r}")
        if difficulty is not None and difficulty not in _DIFFICULTIES:
            raise ValueError(f"difficulty must be one of {sorted(_DIFFICULTIES)}, "
                             f"got {difficulty!r}")
        hw, pc = _DIFFICULTIES[difficulty or "hard"]
        self.difficulty = difficulty
        self.seat_half_width = float(hw if seat_half_width is None else seat_half_width)
        self.pace = float(pc if pace is None else pace)
        self.dt = float(dt)
        self.restitution = float(restitution)
        self.tilt = tilt
        self.out_speed = float(out_speed)
        self.kx, self.dx = float(kx), float(dx)
        self.kth, self.dth = float(kth), float(dth)
        self.ky, self.dy = float(ky), float(dy)
        self.kl, self.dl = float(kl), float(dl)
        self.crouch_time = float(crouch_time)
        self.push_time = float(push_time)
        self.crouch_level = float(crouch_level)
        self.push_level = float(push_level)
        self.max_tilt = float(max_tilt)
        self.params = params if params is not None else _default_params()
        p = self.params
        self.q_max = np.array([p.Qx_max, p.Qy_max, p.Ql_max, p.Qth_max], dtype=np.float64)
        m = p.mp + p.ms
        self.y_set = p.y0 - m * p.g / p.Ky if p.Ky > 0 else p.y0
        self.l_set = p.l0 - p.ms * p.g / p.Kl if p.Kl > 0 else p.l0
        self.qy_ff = p.Ky * (self.y_set - p.y0) + m * p.g
        self.ql_ff = p.Kl * (self.l_set - p.l0) + p.ms * p.g

    @classmethod
    def from_env(cls, env, **kwargs) -> GameAIController:
        """A controller matched to a DrubbleJuggle-v0 env (or a wrapper of one)."""
        task = env.unwrapped.task
        return cls(difficulty=task.difficulty, seat_half_width=task.seat_half_width,
                   params=task.params, dt=task.dt, pace=task.pace,
                   restitution=task.restitution, **kwargs)

    @property
    def game_dt(self) -> float:
        """Game time one env step advances (s)."""
        return self.pace * self.dt

    # -- prediction ---------------------------------------------------------
    def predict(self, obs: np.ndarray) -> tuple[float, float, float, float] | None:
        """``(t, dx, vx, vy)``: game time until the ball falls to touching height over the
        current seat, its x then relative to the ball now (m), and its velocity then; None
        if it never comes down to the seat (already below it)."""
        g = self.params.g
        h = float(obs[12]) - _BALL_RADIUS
        vy = float(obs[10])
        disc = vy * vy + 2.0 * g * h
        if g <= 0.0 or disc < 0.0:
            return None
        t = (vy + math.sqrt(disc)) / g
        if t < 0.0:
            return None
        vx = float(obs[9])
        return t, vx * t, vx, vy - g * t

    def predictive_tilt(self, vx: float, vy: float, sx: float = 0.0, sy: float = 0.0) -> float:
        """Seat tilt that sends a ball arriving at ``(vx, vy)`` off a seat moving at
        ``(sx, sy)`` with horizontal speed ``out_speed``."""
        e = self.restitution
        rx, ry = vx - sx, vy - sy  # relative velocity in
        if ry >= 0.0:
            return 0.0
        # outgoing relative velocity: target horizontal, vertical from the reflection
        ux = self.out_speed - sx
        uy = -e * ry
        th = 0.0
        for _ in range(4):
            # n ∝ v_out − v_in (class docstring); v_out,y is refreshed from the reflection
            nx, ny = ux - rx, uy - ry
            th = math.atan2(-nx, ny)
            s, c = math.sin(th), math.cos(th)
            vn = -rx * s + ry * c
            uy = ry - (1.0 + e) * vn * c
        return th

    # -- control ------------------------------------------------------------
    def act(self, obs: np.ndarray) -> np.ndarray:
        o = np.asarray(obs, dtype=np.float64)
        x_rel, y, l, th, xd, yd, ld, thd = o[:8]
        pred = self.predict(o)
        if pred is None:
            # ball below the seat: just stand under it
            t_hit, dx_hit, vx_in, vy_in = math.inf, 0.0, float(o[9]), float(o[10])
        else:
            t_hit, dx_hit, vx_in, vy_in = pred
        # tilt wanted at impact
        if self.tilt == "game":
            # point the stool at the ball from the wrist
            th_want = math.atan2(float(x_rel), float(o[8]) - y - self.params.d)
        else:
            th_want = self.predictive_tilt(vx_in, vy_in, 0.0, 0.0)
        th_want = min(max(th_want, -self.max_tilt), self.max_tilt)
        # run: the seat under the ball at impact (seat x = x - l sin θ)
        ex = x_rel - dx_hit - l * math.sin(th_want)
        qx = -self.kx * ex - self.dx * xd
        p = self.params
        qth_ff = p.Kth * th_want - p.ms * p.g * l * math.sin(th_want)  # holds θ = θ_want
        qth = qth_ff - self.kth * (th - th_want) - self.dth * thd
        qy = self.qy_ff - self.ky * (y - self.y_set) - self.dy * yd
        ql = self.ql_ff - self.kl * (l - self.l_set) - self.dl * ld
        a = np.array([qx, qy, ql, qth]) / self.q_max
        if t_hit <= self.push_time + 0.5 * self.game_dt:
            a[1] = self.push_level
            a[2] = self.push_level
        elif t_hit <= self.crouch_time:
            a[1] = -self.crouch_level
            a[2] = -self.crouch_level
        return np.clip(a, -1.0, 1.0).astype(np.float32)

    def __repr__(self) -> str:
        return (f"GameAIController(tilt={self.tilt!r}, seat_half_width={self.seat_half_width}, "
                f"pace={self.pace}, out_speed={self.out_speed}, push_level={self.push_level})")
