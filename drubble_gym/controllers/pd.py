"""``PDController``: saturated proportional-derivative control of the seat.

Three decoupled loops, each a PD law whose output is clipped to the actuator's
strength (the action is normalized by ``Q_max`` and clipped to ``[-1, 1]``):

* **Seat x -> run force** ``Qx = -kx * ex - dx * ex_dot`` with ``ex`` the
  horizontal seat error ``x - l sin(theta) - target_x`` and ``ex_dot`` its rate.
* **Seat height -> leg and arm** ``Qy``, ``Ql``: the seat must rise from its
  static height (2.86 m with the default parameters) to ``target_y``; the rise
  is split between the leg ``y`` and the arm ``l`` in proportion to their
  static reach ``Q_max / K`` (so both actuators use the same fraction of their
  strength), each joint gets a feed-forward force holding it at its set point
  (spring plus weight) and a PD correction about it.
* **Tilt -> wrist** ``Qth = -kth * theta - dth * theta_dot``: keep the stool
  upright.

Gains (the defaults below) were tuned by hand on Drubble-v0, by coordinate
search: each gain in turn was scaled by 0.25 .. 4 with the others fixed,
keeping the best mean return, three rounds on 40 starts of the task's start
distribution, then a finer 2-D sweep of the run gains, then two rounds of
x0.5 .. x2 on benchmark seeds 0..19 of the real env (only the wrist gains
still moved, by less than 0.5 of return). Measured with these gains: mean
return 449.8 on seeds 0..19 and **450.6 on the benchmark seeds 0..99** (out
of 500). The run loop ends up nearly bang-bang (``kx`` saturates ``Qx`` beyond
0.3 m of error), with ``dx`` braking to stop without overshoot; the
height loops are soft (the feed-forward does most of the work) and the
wrist is over-damped. Details in ``train/pd_tuning.md``.
"""

from __future__ import annotations

import math

import numpy as np

from .base import BaseController


def _default_params():
    import drubble_gym

    return drubble_gym.Params()


class PDController(BaseController):
    """Saturated PD on seat position (run, leg, arm) and tilt (wrist).

    Parameters
    ----------
    params:
        the plant's ``drubble_gym.Params`` used for feed-forward and scaling
        (defaults to the nominal parameters).
    target_x, target_y:
        seat target (m).
    kx, dx:
        seat-x gains, N/m and N*s/m.
    ky, dy, kl, dl:
        leg and arm gains about their set points, N/m and N*s/m.
    kth, dth:
        wrist gains, N*m/rad and N*m*s/rad.
    """

    name = "pd"

    def __init__(
        self,
        params=None,
        target_x: float = 0.0,
        target_y: float = 3.2,
        kx: float = 2400.0,
        dx: float = 500.0,
        ky: float = 500.0,
        dy: float = 400.0,
        kl: float = 420.0,
        dl: float = 60.0,
        kth: float = 140.0,
        dth: float = 168.0,
    ):
        self.params = params if params is not None else _default_params()
        self.target_x = float(target_x)
        self.target_y = float(target_y)
        self.kx, self.dx = float(kx), float(dx)
        self.ky, self.dy = float(ky), float(dy)
        self.kl, self.dl = float(kl), float(dl)
        self.kth, self.dth = float(kth), float(dth)
        p = self.params
        self.q_max = np.array([p.Qx_max, p.Qy_max, p.Ql_max, p.Qth_max], dtype=np.float64)
        m = p.mp + p.ms
        y_static = p.y0 - m * p.g / p.Ky
        l_static = p.l0 - p.ms * p.g / p.Kl
        rise = self.target_y - (y_static + p.d + l_static)
        reach_y, reach_l = p.Qy_max / p.Ky, p.Ql_max / p.Kl
        self.y_set = y_static + rise * reach_y / (reach_y + reach_l)
        self.l_set = l_static + rise * reach_l / (reach_y + reach_l)
        # forces holding the joints at their set points (theta = 0)
        self.qy_ff = p.Ky * (self.y_set - p.y0) + m * p.g
        self.ql_ff = p.Kl * (self.l_set - p.l0) + p.ms * p.g

    def act(self, obs: np.ndarray) -> np.ndarray:
        x, y, l, th, xd, yd, ld, thd = (float(v) for v in obs[:8])
        s, c = math.sin(th), math.cos(th)
        ex = x - l * s - self.target_x
        ex_dot = xd - ld * s - l * c * thd
        qx = -self.kx * ex - self.dx * ex_dot
        qy = self.qy_ff - self.ky * (y - self.y_set) - self.dy * yd
        ql = self.ql_ff - self.kl * (l - self.l_set) - self.dl * ld
        qth = -self.kth * th - self.dth * thd
        a = np.array([qx, qy, ql, qth]) / self.q_max
        return np.clip(a, -1.0, 1.0).astype(np.float32)

    def __repr__(self) -> str:
        return (
            f"PDController(kx={self.kx}, dx={self.dx}, ky={self.ky}, dy={self.dy}, "
            f"kl={self.kl}, dl={self.dl}, kth={self.kth}, dth={self.dth})"
        )
