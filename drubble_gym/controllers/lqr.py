"""``LQRController``: infinite-horizon discrete LQR about the target's equilibrium.

The operating point is the static equilibrium that holds the seat at the
target with the least normalized effort: the stool upright (``θ = 0``), the
player under the target, and the leg and arm forces ``Qy``, ``Ql`` that split
the required height between leg and arm so that ``(Qy/Qy_max)² + (Ql/Ql_max)²``
is smallest. The plant is linearized there with
:func:`drubble_gym.dynamics.linearize`, discretized exactly for the control
period (zero-order hold, a matrix exponential) and the discrete algebraic
Riccati equation is solved with SciPy.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm, solve_discrete_are

from .. import dynamics as dy
from ..params import Params
from .base import BaseController

# Cost weights, in the units of the state and of the normalized action.
SEAT_WEIGHT = 1.0 / 0.05**2  # a 5 cm seat error costs as much as a full-strength input
STATE_WEIGHTS = np.array([1.0, 1.0, 1.0, 10.0, 0.1, 0.1, 0.1, 0.5])
ACTION_WEIGHT = 1.0


def least_effort_operating_point(params: Params, target_x: float,
                                 target_y: float) -> tuple[np.ndarray, np.ndarray]:
    """State and physical Q of the equilibrium holding the seat at the target.

    With ``θ = 0`` the seat height is ``y + d + l`` with ``y = y0 + (Qy − m g)/Ky``
    and ``l = l0 + (Ql − ms g)/Kl``. The least-effort split of the needed
    ``Qy/Ky + Ql/Kl = c`` is ``Qy ∝ Qy_max²/Ky``, ``Ql ∝ Ql_max²/Kl``.
    """
    p = params
    if p.Ky <= 0.0 or p.Kl <= 0.0:
        raise ValueError("the least-effort operating point needs leg and arm springs")
    needed = (target_y - p.d - p.y0 - p.l0 + p.total_mass * p.g / p.Ky + p.ms * p.g / p.Kl)
    leg_share, arm_share = p.Qy_max**2 / p.Ky, p.Ql_max**2 / p.Kl
    scale = needed / (leg_share / p.Ky + arm_share / p.Kl)
    Q = np.array([0.0, scale * leg_share, scale * arm_share, 0.0])
    state = dy.equilibrium(p, Q, x=target_x)
    return state, Q


def discretize(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretization of ``ṡ = A s + B u``."""
    n, m = B.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n] = A
    block[:n, n:] = B
    phi = expm(block * dt)
    return phi[:n, :n], phi[:n, n:]


class LQRController(BaseController):
    """Linear-quadratic regulator holding the seat at ``(target_x, target_y)``.

    ``act(obs)`` returns the normalized action ``a = a* − K (obs − s*)``,
    clipped to ``[-1, 1]`` (physical units when ``physical_actions=True``).

    Args:
        params: the plant's parameters (default: the game's).
        target_x, target_y: the seat target (m).
        dt: control period of the env (s).
        model_params: the parameters the controller *believes*; default
            ``params``. Set them differently for a deliberately mismatched
            model.
        physical_actions: return Q in N, N, N, N·m instead of ``[-1, 1]``.
    """

    name = "lqr"

    def __init__(self, params: Params | None = None, target_x: float = 0.0,
                 target_y: float = 3.2, dt: float = 0.02, model_params: Params | None = None,
                 physical_actions: bool = False) -> None:
        self.params = params or Params()
        self.model = model_params or self.params
        if not isinstance(self.model, Params):
            raise TypeError(f"model_params must be a Params, got {type(self.model).__name__}")
        if not dt > 0:
            raise ValueError(f"dt must be positive, got {dt}")
        self.target_x, self.target_y, self.dt = float(target_x), float(target_y), float(dt)
        self.physical_actions = bool(physical_actions)

        self.state_star, Q_star = least_effort_operating_point(self.model, target_x, target_y)
        q_max = self.model.q_max
        self.action_star = Q_star / q_max
        A, B = dy.linearize(self.state_star, Q_star, self.model)
        Ad, Bd = discretize(A, B * q_max, dt)  # inputs in normalized units
        seat = np.zeros((2, 8))
        seat[:, :4] = dy.contact_jacobian(self.state_star, self.model)
        state_cost = SEAT_WEIGHT * seat.T @ seat + np.diag(STATE_WEIGHTS)
        action_cost = ACTION_WEIGHT * np.eye(4)
        P = solve_discrete_are(Ad, Bd, state_cost, action_cost)
        self.gain = np.linalg.solve(action_cost + Bd.T @ P @ Bd, Bd.T @ P @ Ad)
        self.closed_loop_poles = np.linalg.eigvals(Ad - Bd @ self.gain)
        self._q_max = q_max

    @classmethod
    def from_env(cls, env, model_params: Params | None = None) -> LQRController:
        """An LQR for ``env`` (a Drubble env or a wrapper of one)."""
        task = env.unwrapped.task
        return cls(task.params, task.target_x, task.target_y, task.dt, model_params,
                   physical_actions=task.physical_actions)

    def act(self, obs: np.ndarray) -> np.ndarray:
        a = self.action_star - self.gain @ (np.asarray(obs, dtype=np.float64) - self.state_star)
        a = np.clip(a, -1.0, 1.0)
        if self.physical_actions:
            a = a * self._q_max
        return a.astype(np.float32)

    def __repr__(self) -> str:
        return (f"LQRController(target=({self.target_x}, {self.target_y}), dt={self.dt}, "
                f"mismatched={self.model != self.params})")
