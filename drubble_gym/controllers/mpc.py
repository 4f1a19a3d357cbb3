"""``MPCController``: nonlinear model-predictive control of the seat, with CasADi.

At every control step an optimal-control problem over the next ``horizon``
control periods is solved from the observed state, and its first action is
applied:

* **Model**: the continuous dynamics of :mod:`drubble_gym.generated_casadi`
  (generated from the SymPy model by ``python -m codegen.casadi_model``),
  integrated by classical RK4 with ``substeps`` steps per control period and
  the input held over the period (zero-order hold, as in the env).
* **Transcription**: multiple shooting. The states at the ``horizon + 1``
  nodes and the ``horizon`` normalized actions are the unknowns; the
  integrator links consecutive nodes as equality constraints; the first node
  is fixed to the observation.
* **Bounds**: the actuator saturations ``|Q_i| ≤ Q_max_i`` as the bounds
  ``[-1, 1]`` on the normalized actions; the env's termination limits (stool
  tilt, arm and leg ranges, distance, rates) with a margin as bounds on the
  predicted states, so that a plan never ends the episode.
* **Running cost**: a smooth surrogate of the task's reward. The task pays
  ``exp(−‖e‖/L) − 0.05·mean(a²)`` per step for a seat error ``e``, ``L =
  0.25 m``; the norm has a kink at ``e = 0`` (exactly where the optimum is),
  which Newton-type solvers handle badly, so ``‖e‖`` is replaced by
  ``√(‖e‖² + δ²)`` with ``δ = 1 cm``. The cost per step is
  ``1 − exp(−√(‖e‖² + δ²)/L) + 0.05·mean(a²)``: minus the reward, up to a
  constant and the smoothing.
* **Terminal cost**: the reward is flat far from the target (a seat 2 m away
  earns ``e⁻⁸``), so a short horizon sees no reason to move. The cost-to-go
  of the discrete LQR of :class:`LQRController` about the same operating
  point, ``terminal_weight · (s_N − s*)ᵀ P (s_N − s*)``, closes the horizon.
* **Solver**: IPOPT through ``casadi.nlpsol`` (exact Hessian, MUMPS), or
  CasADi's ``sqpmethod`` with the ``qrqp`` QP solver; each solve is
  warm-started from the previous plan shifted by one period (the last action
  repeated, the last state propagated through the model). The first solve of
  an episode starts from a rollout of the LQR in the model.

``compute_times`` lists the wall-clock time of every ``act`` call (s), for
comparison against the 0.02 s control period.
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..envs.drubble import EFFORT_WEIGHT, SEAT_LENGTH_SCALE
from ..params import Params
from .base import BaseController
from .lqr import LQRController

try:
    import casadi
except ImportError:  # pragma: no cover - exercised only without the extra
    casadi = None

SMOOTHING = 0.01  # m, δ of the smoothed seat distance √(‖e‖² + δ²)

# Bounds on predicted states: the env's termination limits shrunk by a margin.
THETA_BOUND = math.pi / 2 - 0.1
ARM_BOUNDS = (0.3, 2.95)
LEG_BOUNDS = (0.25, 3.95)
X_BOUND = 19.5
RATE_BOUNDS = (28.0, 28.0, 28.0, 55.0)

SOLVERS = ("ipopt", "sqp")


def _require_casadi() -> None:
    if casadi is None:
        raise ImportError("MPCController needs CasADi: pip install 'drubble-gym[mpc]'")


def rk4_step_function(params: Params, dt: float, substeps: int) -> casadi.Function:
    """``step(state[8], a[4]) -> next_state[8]``: one control period of RK4, ``Q = a ⊙ Q_max``.

    The same scheme as the env's integrator: ``substeps`` classical RK4 steps
    of ``dt / substeps`` with the input held.
    """
    _require_casadi()
    from .. import generated_casadi

    if not dt > 0:
        raise ValueError(f"dt must be positive, got {dt}")
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
    f = generated_casadi.dynamics_function()
    s = casadi.SX.sym("state", 8)
    a = casadi.SX.sym("a", 4)
    Q = a * casadi.DM(params.q_max)
    p = casadi.DM(params.vector)
    h = dt / substeps
    x = s
    for _ in range(int(substeps)):
        k1 = f(x, Q, p)
        k2 = f(x + 0.5 * h * k1, Q, p)
        k3 = f(x + 0.5 * h * k2, Q, p)
        k4 = f(x + h * k3, Q, p)
        x = x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return casadi.Function("drubble_rk4_step", [s, a], [x], ["state", "a"], ["next_state"])


def state_bounds(target_x: float) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds on a predicted state: the termination limits with a margin."""
    low = np.array([target_x - X_BOUND, LEG_BOUNDS[0], ARM_BOUNDS[0], -THETA_BOUND,
                    *(-r for r in RATE_BOUNDS)])
    high = np.array([target_x + X_BOUND, LEG_BOUNDS[1], ARM_BOUNDS[1], THETA_BOUND,
                     *RATE_BOUNDS])
    return low, high


def smoothed_reward_cost(seat: casadi.SX, a: casadi.SX, target: tuple[float, float],
                         smoothing: float = SMOOTHING) -> casadi.SX:
    """``1 − exp(−√(‖seat − target‖² + δ²)/L) + 0.05·mean(a²)``: minus the task reward + 1,
    with the seat distance smoothed by ``δ`` (``δ = 0`` gives the task's exact reward)."""
    error = seat - casadi.DM(target)
    distance = casadi.sqrt(casadi.sumsqr(error) + smoothing**2)
    return 1.0 - casadi.exp(-distance / SEAT_LENGTH_SCALE) + EFFORT_WEIGHT * casadi.sumsqr(a) / 4


class MPCController(BaseController):
    """Nonlinear MPC holding the seat at ``(target_x, target_y)`` (see the module docstring).

    ``act(obs)`` returns the first normalized action of the optimal plan, in
    ``[-1, 1]`` (physical units when ``physical_actions=True``).

    Args:
        params: the plant's parameters (default: the game's).
        target_x, target_y: the seat target (m).
        dt: control period of the env (s).
        horizon: number of control periods predicted.
        substeps: RK4 steps per control period in the prediction model.
        terminal_weight: weight of the LQR cost-to-go at the end of the horizon.
        solver: ``"ipopt"`` or ``"sqp"`` (``sqpmethod`` with ``qrqp``).
        max_iter: iteration limit of each solve.
        solver_options: extra ``casadi.nlpsol`` options (e.g. ``{"ipopt.linear_solver": ...}``).
        model_params: the parameters the controller believes (default ``params``).
        physical_actions: return Q in N, N, N, N·m instead of ``[-1, 1]``.
    """

    name = "mpc"

    def __init__(self, params: Params | None = None, target_x: float = 0.0,
                 target_y: float = 3.2, dt: float = 0.02, horizon: int = 20,
                 substeps: int = 1, terminal_weight: float = 0.05, solver: str = "ipopt",
                 max_iter: int = 30, solver_options: dict | None = None,
                 model_params: Params | None = None,
                 physical_actions: bool = False) -> None:
        _require_casadi()
        self.params = params or Params()
        self.model = model_params or self.params
        if not isinstance(self.model, Params):
            raise TypeError(f"model_params must be a Params, got {type(self.model).__name__}")
        if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
            raise ValueError(f"horizon must be a positive integer, got {horizon!r}")
        if solver not in SOLVERS:
            raise ValueError(f"solver must be one of {SOLVERS}, got {solver!r}")
        if not terminal_weight >= 0:
            raise ValueError(f"terminal_weight must be non-negative, got {terminal_weight}")
        if isinstance(max_iter, bool) or not isinstance(max_iter, (int, np.integer)) \
                or max_iter < 1:
            raise ValueError(f"max_iter must be a positive integer, got {max_iter!r}")
        self.target_x, self.target_y, self.dt = float(target_x), float(target_y), float(dt)
        self.horizon, self.solver_name = int(horizon), solver
        self.physical_actions = bool(physical_actions)
        self.lqr = LQRController(self.model, target_x, target_y, dt)
        self.step_function = rk4_step_function(self.model, self.dt, substeps)
        self._solver = self._build(float(terminal_weight), int(max_iter),
                                   dict(solver_options or {}))
        self._q_max = self.params.q_max
        self.compute_times: list[float] = []
        self.solver_failures = 0
        self.reset()

    @classmethod
    def from_env(cls, env, **kwargs) -> MPCController:
        """An MPC for ``env`` (a Drubble env or a wrapper of one); ``kwargs`` as ``__init__``."""
        base = env.unwrapped
        return cls(base.params, base.target_x, base.target_y, base.dt,
                   physical_actions=base.task.physical_actions, **kwargs)

    # -- the NLP --------------------------------------------------------------
    def _build(self, terminal_weight: float, max_iter: int, extra: dict):
        N = self.horizon
        X = casadi.SX.sym("X", 8, N + 1)
        U = casadi.SX.sym("U", 4, N)
        from .. import generated_casadi

        seat = generated_casadi.seat_function()
        p = casadi.DM(self.model.vector)
        target = (self.target_x, self.target_y)
        cost = 0
        for k in range(N):
            cost += smoothed_reward_cost(seat(X[:, k + 1], p), U[:, k], target)
        delta = X[:, N] - casadi.DM(self.lqr.state_star)
        P = casadi.DM(self._lqr_cost_to_go())
        cost += terminal_weight * casadi.bilin(P, delta, delta)
        shooting = self.step_function.map(N)(X[:, :N], U) - X[:, 1:]
        self._n_x = 8 * (N + 1)
        variables = casadi.veccat(X, U)
        nlp = {"x": variables, "f": cost, "g": casadi.vec(shooting)}
        if self.solver_name == "ipopt":
            options = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                       "ipopt.max_iter": max_iter, "ipopt.tol": 1e-6,
                       "ipopt.warm_start_init_point": "yes",
                       "ipopt.mu_init": 1e-3}
            solver = casadi.nlpsol("mpc", "ipopt", nlp, options | extra)
        else:
            options = {"qpsol": "qrqp", "print_time": False, "print_header": False,
                       "print_iteration": False, "print_status": False, "max_iter": max_iter,
                       "qpsol_options": {"print_iter": False, "print_header": False,
                                         "error_on_fail": False},
                       "error_on_fail": False}
            solver = casadi.nlpsol("mpc", "sqpmethod", nlp, options | extra)
        low, high = state_bounds(self.target_x)
        self._lbx = np.concatenate([np.tile(low, N + 1), -np.ones(4 * N)])
        self._ubx = np.concatenate([np.tile(high, N + 1), np.ones(4 * N)])
        self._n_g = 8 * N
        return solver

    def _lqr_cost_to_go(self) -> np.ndarray:
        """The DARE solution P of the LQR, in the LQR's own weights."""
        from scipy.linalg import solve_discrete_are

        from . import lqr as lqr_module

        model = self.model
        A, B = lqr_module.dy.linearize(self.lqr.state_star, self.lqr.action_star * model.q_max,
                                       model)
        Ad, Bd = lqr_module.discretize(A, B * model.q_max, self.dt)
        seat = np.zeros((2, 8))
        seat[:, :4] = lqr_module.dy.contact_jacobian(self.lqr.state_star, model)
        state_cost = lqr_module.SEAT_WEIGHT * seat.T @ seat + np.diag(lqr_module.STATE_WEIGHTS)
        return solve_discrete_are(Ad, Bd, state_cost, lqr_module.ACTION_WEIGHT * np.eye(4))

    # -- the control loop -----------------------------------------------------
    def reset(self) -> None:
        """Forget the previous plan (the next solve starts from an LQR rollout)."""
        self._plan: np.ndarray | None = None
        self._multipliers: tuple[np.ndarray, np.ndarray] | None = None

    def _lqr_guess(self, state: np.ndarray) -> np.ndarray:
        N = self.horizon
        X = np.empty((N + 1, 8))
        U = np.empty((N, 4))
        X[0] = state
        low, high = state_bounds(self.target_x)
        for k in range(N):
            U[k] = self.lqr.act(X[k])
            X[k + 1] = np.clip(np.asarray(self.step_function(X[k], U[k])).ravel(), low, high)
        return np.concatenate([X.ravel(), U.ravel()])

    def _shifted(self, state: np.ndarray) -> np.ndarray:
        N = self.horizon
        X = self._plan[:self._n_x].reshape(N + 1, 8)
        U = self._plan[self._n_x:].reshape(N, 4)
        U_next = np.vstack([U[1:], U[-1:]])
        last = np.asarray(self.step_function(X[-1], U[-1])).ravel()
        low, high = state_bounds(self.target_x)
        X_next = np.vstack([state, X[2:], np.clip(last, low, high)[None]])
        return np.concatenate([X_next.ravel(), U_next.ravel()])

    def plan(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Solve from ``obs``; the predicted states ``(horizon + 1, 8)`` and actions
        ``(horizon, 4)`` (normalized). Updates the warm start."""
        state = np.asarray(obs, dtype=np.float64)
        if state.shape != (8,):
            raise ValueError(f"obs must have shape (8,), got {state.shape}")
        if not np.all(np.isfinite(state)):
            raise ValueError(f"obs must be finite, got {state}")
        low, high = state_bounds(self.target_x)
        state_fixed = np.clip(state, low, high)
        guess = self._lqr_guess(state_fixed) if self._plan is None else self._shifted(state_fixed)
        lbx, ubx = self._lbx.copy(), self._ubx.copy()
        lbx[:8] = ubx[:8] = state_fixed
        kwargs = {"x0": guess, "lbx": lbx, "ubx": ubx, "lbg": 0.0, "ubg": 0.0}
        if self._multipliers is not None:
            kwargs["lam_x0"], kwargs["lam_g0"] = self._multipliers
        result = self._solver(**kwargs)
        solution = np.asarray(result["x"]).ravel()
        if not self._solver.stats()["success"]:
            self.solver_failures += 1
        if not np.all(np.isfinite(solution)):  # keep the guess rather than a broken plan
            solution = guess
            self._multipliers = None
        else:
            self._multipliers = (np.asarray(result["lam_x"]).ravel(),
                                 np.asarray(result["lam_g"]).ravel())
        self._plan = solution
        N = self.horizon
        return solution[:self._n_x].reshape(N + 1, 8), solution[self._n_x:].reshape(N, 4)

    def act(self, obs: np.ndarray) -> np.ndarray:
        start = time.perf_counter()
        _, actions = self.plan(obs)
        a = np.clip(actions[0], -1.0, 1.0)
        if self.physical_actions:
            a = a * self._q_max
        self.compute_times.append(time.perf_counter() - start)
        return a.astype(np.float32)

    def __repr__(self) -> str:
        return (f"MPCController(target=({self.target_x}, {self.target_y}), dt={self.dt}, "
                f"horizon={self.horizon}, solver={self.solver_name!r})")
