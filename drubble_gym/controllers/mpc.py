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
* **Solver**, one of three (``solver=``), each warm-started from the previous
  plan shifted by one period (the last action repeated, the last state
  propagated through the model); the first solve of an episode starts from a
  rollout of the LQR in the model:

  - ``"ipopt"`` (default): IPOPT through ``casadi.nlpsol`` (exact Hessian,
    MUMPS), at most ``max_iter`` iterations per control step;
  - ``"sqp"``: CasADi's ``sqpmethod`` with the ``qrqp`` QP solver;
  - ``"rti"``: the real-time iteration. Per control step, ``max_iter`` (default
    1) full Gauss-Newton SQP steps from the shifted plan. Each is a convex QP:
    the dynamics linearized along the plan (their curvature left out), the
    exact gradient of the cost, a positive semidefinite Hessian (per node a
    2×2 curvature of the reward term in the seat, by default its majorizer
    ``(φ'/ρ)·I`` of :func:`convexified_reward_hessian`, mapped through the
    seat Jacobian; the effort's and the terminal cost's exact Hessians) plus
    ``damping · ‖dU‖²``. The QP is condensed onto
    the action steps (the states are eliminated through the linearized
    dynamics; the state bounds become rows) and solved by a dense solver
    through ``casadi.conic`` (qpOASES by default). Linearization, condensing,
    QP and update are one ``casadi.Function``, so a control step is one call.
    A failed QP (the solver raising, e.g. on an infeasible QP when the
    observed state is already at a state bound, or a non-finite step, or one
    outside the action bounds) keeps the shifted plan and counts in
    ``solver_failures``.

``compute_times`` lists the wall-clock time of every ``act`` call (s), for
comparison against the 0.02 s control period.
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..drubble_reward import EFFORT_WEIGHT, SEAT_LENGTH_SCALE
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

SOLVERS = ("ipopt", "sqp", "rti")
#: QP solvers of the real-time iteration (``solver="rti"``), through ``casadi.conic``
QP_SOLVERS = ("qpoases", "daqp", "osqp")
RTI_DAMPING = 0.1  # weight of ‖dU‖² in each real-time-iteration QP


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


def convexified_reward_hessian(seat: casadi.SX, target: tuple[float, float],
                               smoothing: float = SMOOTHING, majorize: bool = True) -> casadi.SX:
    """A positive semidefinite curvature (2×2, in the seat) of the reward term
    ``φ = 1 − exp(−ρ/L)``, ``ρ = √(‖e‖² + δ²)``: the Hessian of the real-time-iteration QP.

    The exact Hessian has the eigenvalue ``φ'/ρ > 0`` across ``e`` and
    ``φ'·δ²/ρ³ + φ''·‖e‖²/ρ²`` along ``e``, negative beyond about ``√(Lδ)`` (the
    reward is concave there). ``majorize=True`` (the default) uses ``(φ'/ρ)·I``:
    ``φ`` is concave in ``ρ²``, so the quadratic with this curvature and the
    exact gradient lies above ``φ`` everywhere: a step that lowers it lowers
    ``φ`` (a majorization-minimization step). ``majorize=False`` keeps the
    exact Hessian with its negative eigenvalue raised to zero.
    """
    error = seat - casadi.DM(target)
    squared = casadi.sumsqr(error)
    rho = casadi.sqrt(squared + smoothing**2)
    d1 = casadi.exp(-rho / SEAT_LENGTH_SCALE) / SEAT_LENGTH_SCALE  # φ'(ρ)
    across = d1 / rho
    if majorize:
        return across * casadi.SX.eye(2)
    d2 = -d1 / SEAT_LENGTH_SCALE  # φ''(ρ)
    along = casadi.fmax(d1 * smoothing**2 / rho**3 + d2 * squared / rho**2, 0.0)
    # across·I − (across − along)·e eᵀ/‖e‖²; e eᵀ/‖e‖² is bounded and (across − along)
    # vanishes at e = 0, so the floor on ‖e‖² only avoids 0/0 there
    return across * casadi.SX.eye(2) - (across - along) * casadi.mtimes(error, error.T) / (
        casadi.fmax(squared, 1e-300))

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
        solver: ``"ipopt"``, ``"sqp"`` (``sqpmethod`` with ``qrqp``) or ``"rti"`` (the
            real-time iteration: Gauss-Newton QPs solved by ``qp_solver``).
        max_iter: iteration limit of each solve (default 30; 1 for ``"rti"``, the
            number of QPs per control step).
        solver_options: extra options of the solver (``casadi.nlpsol``, or ``casadi.conic``
            for ``"rti"``), e.g. ``{"ipopt.linear_solver": ...}``.
        model_params: the parameters the controller believes (default ``params``).
        physical_actions: return Q in N, N, N, N·m instead of ``[-1, 1]``.
        qp_solver: the QP solver of ``"rti"``: one of :data:`QP_SOLVERS`.
        smoothing: ``δ`` of the smoothed seat distance in the running cost (m).
        damping: weight of ``‖dU‖²`` added to each QP of ``"rti"`` (a
            Levenberg-Marquardt term that keeps the full Gauss-Newton step short).
    """

    name = "mpc"

    def __init__(self, params: Params | None = None, target_x: float = 0.0,
                 target_y: float = 3.2, dt: float = 0.02, horizon: int = 20,
                 substeps: int = 1, terminal_weight: float = 0.05, solver: str = "ipopt",
                 max_iter: int | None = None, solver_options: dict | None = None,
                 model_params: Params | None = None,
                 physical_actions: bool = False, qp_solver: str = "qpoases",
                 smoothing: float = SMOOTHING, damping: float = RTI_DAMPING,
                 majorize: bool = True) -> None:
        _require_casadi()
        self.params = params or Params()
        self.model = model_params or self.params
        if not isinstance(self.model, Params):
            raise TypeError(f"model_params must be a Params, got {type(self.model).__name__}")
        if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
            raise ValueError(f"horizon must be a positive integer, got {horizon!r}")
        if solver not in SOLVERS:
            raise ValueError(f"solver must be one of {SOLVERS}, got {solver!r}")
        if qp_solver not in QP_SOLVERS:
            raise ValueError(f"qp_solver must be one of {QP_SOLVERS}, got {qp_solver!r}")
        if not smoothing > 0:
            raise ValueError(f"smoothing must be positive, got {smoothing}")
        if not damping >= 0:
            raise ValueError(f"damping must be non-negative, got {damping}")
        if not terminal_weight >= 0:
            raise ValueError(f"terminal_weight must be non-negative, got {terminal_weight}")
        if max_iter is None:
            max_iter = 1 if solver == "rti" else 30
        if isinstance(max_iter, bool) or not isinstance(max_iter, (int, np.integer)) \
                or max_iter < 1:
            raise ValueError(f"max_iter must be a positive integer, got {max_iter!r}")
        self.target_x, self.target_y, self.dt = float(target_x), float(target_y), float(dt)
        self.horizon, self.solver_name, self.qp_solver = int(horizon), solver, qp_solver
        self.max_iter = int(max_iter)
        self.smoothing, self.damping = float(smoothing), float(damping)
        self.majorize = bool(majorize)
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
            cost += smoothed_reward_cost(seat(X[:, k + 1], p), U[:, k], target,
                                         self.smoothing)
        delta = X[:, N] - casadi.DM(self.lqr.state_star)
        P = casadi.DM(self._lqr_cost_to_go())
        cost += terminal_weight * casadi.bilin(P, delta, delta)
        shooting = self.step_function.map(N)(X[:, :N], U) - X[:, 1:]
        self._n_x = 8 * (N + 1)
        variables = casadi.veccat(X, U)
        low, high = state_bounds(self.target_x)
        self._lbx = np.concatenate([np.tile(low, N + 1), -np.ones(4 * N)])
        self._ubx = np.concatenate([np.tile(high, N + 1), np.ones(4 * N)])
        self._n_g = 8 * N
        if self.solver_name == "rti":
            return self._build_rti(X, U, cost, terminal_weight * P, extra)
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
        return solver

    def _build_rti(self, X, U, cost, terminal_hessian, extra: dict):
        """The derivatives one real-time iteration needs, ``qp_data``, and its QP solver.

        ``qp_data(w)`` evaluates at the plan ``w = (X, U)``: the gradient of the
        cost in ``X`` and in ``U``, a positive semidefinite Hessian per node
        (the seat Jacobian's ``Jᵀ H_φ J`` with the reward's curvature ``H_φ`` of
        :func:`convexified_reward_hessian`, plus the exact Hessian of the
        terminal cost at the last node), and the dynamics linearized per
        period, ``dx_{k+1} = A_k dx_k + B_k du_k + c_k`` with the shooting gaps
        ``c_k``. The curvature of the dynamics is left out, so the QP is convex and
        needs no multipliers. The QP is condensed onto the actions (the first node
        is the observation): :meth:`_rti` builds it.
        """
        from .. import generated_casadi

        N = self.horizon
        seat = generated_casadi.seat_function()
        p = casadi.DM(self.model.vector)
        target = (self.target_x, self.target_y)
        x = casadi.SX.sym("x", 8)
        u = casadi.SX.sym("u", 4)
        position = seat(x, p)
        jacobian = casadi.jacobian(position, x)
        reward_hessian = convexified_reward_hessian(position, target, self.smoothing,
                                                    self.majorize)
        node_hessian = casadi.Function("mpc_rti_node_hessian", [x],
                                       [casadi.mtimes([jacobian.T, reward_hessian, jacobian])])
        next_state = self.step_function(x, u)
        linearized = casadi.Function("mpc_rti_linearized", [x, u],
                                     [casadi.jacobian(next_state, x),
                                      casadi.jacobian(next_state, u), next_state])
        hessians = node_hessian.map(N)(X[:, 1:])  # 8 x 8N
        hessians[:, 8 * (N - 1):] += 2.0 * casadi.DM(terminal_hessian)  # ∇² of δᵀ(wP)δ
        A, B, following = linearized.map(N)(X[:, :N], U)
        self._qp_data = casadi.Function(
            "mpc_rti_qp_data", [X, U],
            [casadi.gradient(cost, X), casadi.gradient(cost, U), casadi.densify(hessians),
             casadi.densify(A), casadi.densify(B), following - X[:, 1:]])
        n_u, n_rows = 4 * N, 8 * N
        options = {
            "qpoases": {"printLevel": "none", "error_on_fail": False},
            "osqp": {"osqp": {"verbose": False, "eps_abs": 1e-7, "eps_rel": 1e-7,
                              "polish": True, "max_iter": 10000},
                     "warm_start_primal": True, "error_on_fail": False},
            "daqp": {"error_on_fail": False},
        }[self.qp_solver]
        qp = casadi.conic("mpc_rti_qp", self.qp_solver,
                          {"h": casadi.Sparsity.dense(n_u, n_u),
                           "a": casadi.Sparsity.dense(n_rows, n_u)}, options | extra)
        self._qp = qp
        return self._iteration_function(qp, N)

    def _iteration_function(self, qp, N: int):
        """``iteration(X, U, x0) -> (X⁺, U⁺)``: one full Gauss-Newton step, as one
        ``casadi.Function`` (the condensing, the QP and the update in one call)."""
        X_in = casadi.MX.sym("X", 8, N + 1)
        U = casadi.MX.sym("U", 4, N)
        x0 = casadi.MX.sym("x0", 8)
        X = casadi.horzcat(x0, X_in[:, 1:])
        gx, gu, hessians, A, B, gaps = self._qp_data(X, U)
        n_u = 4 * N
        hessian = casadi.MX(casadi.DM.eye(n_u) * (2.0 * EFFORT_WEIGHT / 4 + self.damping))
        gradient = casadi.vec(gu)
        sensitivity = casadi.MX(8, n_u)  # dx_k = S_k dU + s_k, dx_0 = 0
        offset = casadi.MX(8, 1)
        rows, offsets = [], []
        for k in range(N):
            A_k = A[:, 8 * k:8 * k + 8]
            sensitivity = casadi.mtimes(A_k, sensitivity)
            sensitivity = casadi.horzcat(sensitivity[:, :4 * k],
                                         sensitivity[:, 4 * k:4 * k + 4] + B[:, 4 * k:4 * k + 4],
                                         sensitivity[:, 4 * k + 4:])
            offset = casadi.mtimes(A_k, offset) + gaps[:, k]
            H_k = hessians[:, 8 * k:8 * k + 8]
            hessian += casadi.mtimes([sensitivity.T, H_k, sensitivity])
            gradient += casadi.mtimes(sensitivity.T, casadi.mtimes(H_k, offset) + gx[:, k + 1])
            rows.append(sensitivity)
            offsets.append(offset)
        rows = casadi.vertcat(*rows)
        predicted = casadi.vec(X[:, 1:]) + casadi.vertcat(*offsets)
        low, high = self._lbx[8:self._n_x], self._ubx[8:self._n_x]
        solution = qp(h=hessian, g=gradient, a=rows, lba=low - predicted, uba=high - predicted,
                      lbx=-1.0 - casadi.vec(U), ubx=1.0 - casadi.vec(U))
        step = solution["x"]
        X_next = casadi.horzcat(x0, casadi.reshape(predicted + casadi.mtimes(rows, step), 8, N))
        U_next = U + casadi.reshape(step, 4, N)
        return casadi.Function("mpc_rti_iteration", [X_in, U, x0], [X_next, U_next])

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
        if self.solver_name == "rti":
            return self._rti(guess, state_fixed)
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

    def _rti(self, guess: np.ndarray, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``max_iter`` Gauss-Newton SQP iterations (full steps) from ``guess``, each one
        condensed QP in the action steps; ``max_iter=1`` is the real-time iteration."""
        N = self.horizon
        X = guess[:self._n_x].reshape(N + 1, 8).T
        U = guess[self._n_x:].reshape(N, 4).T
        for _ in range(self.max_iter):
            try:
                X_next, U_next = (np.asarray(v) for v in self._solver(X, U, state))
            except RuntimeError:  # the QP solver gave up (e.g. an infeasible QP)
                self.solver_failures += 1
                break
            # the QP's status does not leave the Function: a failed solve shows as a
            # non-finite step or one outside the action bounds
            if not (np.all(np.isfinite(X_next)) and np.all(np.isfinite(U_next))
                    and np.abs(U_next).max() <= 1.0 + 1e-6):
                self.solver_failures += 1
                break
            X, U = X_next, U_next
        X = X.T.copy()
        X[0] = state
        U = U.T.copy()
        self._plan = np.concatenate([X.ravel(), U.ravel()])
        return X, U

    def act(self, obs: np.ndarray) -> np.ndarray:
        start = time.perf_counter()
        _, actions = self.plan(obs)
        a = np.clip(actions[0], -1.0, 1.0)
        if self.physical_actions:
            a = a * self._q_max
        self.compute_times.append(time.perf_counter() - start)
        return a.astype(np.float32)

    def describe(self) -> str:
        """The variant in one line: solver, iterations, horizon (for result files)."""
        if self.solver_name == "rti":
            how = (f"real-time iteration, {self.max_iter} Gauss-Newton QP(s) per step "
                   f"({self.qp_solver}, damping {self.damping:g})")
        else:
            how = f"{self.solver_name} NLP solve, at most {self.max_iter} iterations per step"
        return (f"nonlinear MPC, multiple shooting, horizon {self.horizon} x {self.dt:g} s, "
                f"{how}")

    def __repr__(self) -> str:
        return (f"MPCController(target=({self.target_x}, {self.target_y}), dt={self.dt}, "
                f"horizon={self.horizon}, solver={self.solver_name!r}, "
                f"max_iter={self.max_iter})")
