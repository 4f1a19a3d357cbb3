"""What Volley (:mod:`.volley`) and Double (:mod:`.double`) share: two players and one ball
in one record (``player``, ``partner``, ``ball``), stepped together.

Kernels: :func:`begin_both_steps` (both players' actions checked and turned into inputs),
:func:`load_bodies` / :func:`store_bodies` (the record's states as tuples and back),
:func:`both_players_substep` (one substep: the hitter's seat collides with the ball, the
other player moves on its own), :func:`ball_code`. Python: :func:`rest_state`,
:func:`observe_both`, :data:`PARTNER_TERMINATIONS`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from .. import ball as bl
from .. import dynamics as dy
from ..params import Params
from ..shell import kernels
from ..shell.kernels import PLAYER_TERMINATIONS
from ..shell.partner import begin_partner_step

#: the second player's limits, as termination reasons (``partner_stool_dropped``, ...)
PARTNER_TERMINATIONS = tuple(f"partner_{r}" for r in PLAYER_TERMINATIONS[1:])


@njit(cache=True)
def begin_both_steps(record, action, p, cfg, out):
    """Both players' actions (player 0's ``action``, player 1's ``record.partner_action``)
    through the shell's actuators. Returns ``(ok, Q0, Q1)``; ``ok`` False (nothing
    touched) when either action is not finite."""
    a1 = record.partner_action
    zero = (0.0, 0.0, 0.0, 0.0)
    for i in range(4):
        if not (math.isfinite(action[i]) and math.isfinite(a1[i])):
            return False, zero, zero
    _, _, Q0 = kernels.begin_step(record.player, record.shell, record.disturbance, cfg.shell,
                                  action, p, out.Q)
    _, _, Q1 = begin_partner_step(record.partner, record.partner_shell, record.shell,
                                  record.disturbance, cfg.shell, a1, p, out.partner_Q)
    return True, Q0, Q1


@njit(cache=True)
def load_bodies(record):
    """``(s0, s1, b)``: both players' 8-states and the ball's 4-state, as tuples."""
    pl, pa, ba = record.player, record.partner, record.ball
    s0 = (pl[0], pl[1], pl[2], pl[3], pl[4], pl[5], pl[6], pl[7])
    s1 = (pa[0], pa[1], pa[2], pa[3], pa[4], pa[5], pa[6], pa[7])
    return s0, s1, (ba[0], ba[1], ba[2], ba[3])


@njit(cache=True)
def store_bodies(record, s0, s1, b):
    """Write :func:`load_bodies`'s tuples back into the record."""
    for i in range(8):
        record.player[i] = s0[i]
        record.partner[i] = s1[i]
    for i in range(4):
        record.ball[i] = b[i]


@njit(cache=True)
def both_players_substep(s_hit, s_other, b, Q_hit, Q_other, p, h, cfg):
    """``h`` s of both players and the ball: ``s_hit``'s seat collides with the ball
    (through its contact Jacobian and ``M⁻¹``, :func:`drubble_gym.ball.substep_kernel`),
    ``s_other`` moves on its own. Returns ``(s_hit, s_other, b, contacts, x_impact)``."""
    s_hit, b, k, x_impact, _ = bl.substep_kernel(s_hit, b, Q_hit, p, h, cfg.seat_half_width,
                                                 cfg.inverse_ball_mass, cfg.restitution)
    s_other = dy.rk4_tuple_kernel(s_other, Q_other, p, h, 1)
    return s_hit, s_other, b, k, x_impact


@njit(cache=True)
def ball_code(b):
    """``NUMERICAL_BLOWUP`` for a non-finite ball state, else ``RUNNING``."""
    for i in range(4):
        if not math.isfinite(b[i]):
            return kernels.NUMERICAL_BLOWUP
    return kernels.RUNNING


def rest_state(plant: Params) -> np.ndarray:
    """The player's static equilibrium at x = 0; without a leg spring (no equilibrium) the
    unloaded lengths, at rest."""
    if plant.Ky <= 0.0:
        return np.array([0.0, plant.y0, plant.l0, 0.0, 0.0, 0.0, 0.0, 0.0])
    return dy.equilibrium(plant, x=0.0)


def observe_both(task: Any, record: np.void, observe: Any, obs_dim: int,
                 plant: Params | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Both players' observations of one record (without observation noise), by the task's
    ``observe(record, p, cfg, obs)`` kernel."""
    records = np.zeros(1, task.record_dtype)
    records[0] = record
    records["disturbance"]["observation_noise_std"] = 0.0
    cfg = task.kernel_config()
    obs = np.zeros((1, obs_dim), np.float32)
    observe(records[0], (plant or task.params).vector, cfg[0], obs[0])
    return obs[0].copy(), records[0]["partner_obs"].copy()
