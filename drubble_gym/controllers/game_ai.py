"""``GameAIController``: the game's computer player for DrubbleJuggle-v0.

(Docstring of the class below gives the logic, gains and measured figures.)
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
    """PLACEHOLDER"""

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
            # n ∝ u/e... see the class docstring: n ∝ (v_out − v_in) for the relative
            # velocities; the vertical part of v_out is refreshed from the reflection.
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
        s, c = math.sin(th), math.cos(th)
        seat_vx = xd - ld * s - l * c * thd
        seat_vy = yd + ld * c - l * s * thd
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
        qth = -self.kth * (th - th_want) - self.dth * thd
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
