"""``MPCController`` on Drubble-v0 and the ceiling's trajectory optimizer.

* The discrete model the MPC plans with is the env's integrator.
* The MPC keeps every action in ``[-1, 1]``, stabilizes the seat at the target
  from a few starts, and its return is at least LQR's minus a margin.
* Bad arguments raise clear errors.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("casadi")

import drubble_gym  # noqa: E402,F401
from drubble_gym import Params, dynamics  # noqa: E402
from drubble_gym.controllers import LQRController  # noqa: E402
from drubble_gym.controllers.mpc import MPCController, rk4_step_function  # noqa: E402

# Measured with `python -m train ceiling --seeds 20 --mpc` (docs/mpc.md): the
# MPC's return is 0.13 to 10.3 above LQR's on each of seeds 0..19 (+10.3 on
# seed 0 and +7.8 on seed 5, the test's two starts); the test still lets it
# fall 2.0 below LQR, slack for the per-step iteration limit.
RETURN_MARGIN = 2.0


def _episode(env, controller, seed: int, steps: int = 500):
    obs, _ = env.reset(seed=seed)
    controller.reset()
    total, actions, errors = 0.0, [], []
    for _ in range(steps):
        a = controller.act(obs)
        actions.append(a)
        obs, reward, terminated, truncated, info = env.step(a)
        total += reward
        errors.append(info["seat_error"])
        assert not terminated, info.get("termination")
        if truncated:
            break
    return total, np.array(actions), np.array(errors)


@pytest.fixture(scope="module")
def env():
    return gym.make("Drubble-v0")


@pytest.fixture(scope="module")
def mpc(env):
    return MPCController.from_env(env, horizon=20)


def test_prediction_model_is_the_env_integrator():
    p = Params()
    step = rk4_step_function(p, 0.02, 4)
    rng = np.random.default_rng(3)
    for _ in range(20):
        state = dynamics.equilibrium(p) + rng.uniform(-0.3, 0.3, 8)
        a = rng.uniform(-1, 1, 4)
        expected = dynamics.rk4_step(state, a * p.q_max, p, dt=0.02, substeps=4)
        np.testing.assert_allclose(np.asarray(step(state, a)).ravel(), expected,
                                   rtol=1e-12, atol=1e-12)


def test_mpc_respects_bounds_and_stabilizes_the_seat(env, mpc):
    for seed in (3, 7):
        _, actions, errors = _episode(env, mpc, seed, steps=150)
        assert actions.dtype == np.float32 and actions.shape == (150, 4)
        assert np.all(np.abs(actions) <= 1.0)
        assert np.abs(actions).max() > 0.99  # the bounds are active, not just never reached
        assert errors[0] > 0.5  # a real start, not one already at the target
        assert errors[-25:].max() < 0.02, errors[-25:]  # held within 2 cm for the last 0.5 s
    assert len(mpc.compute_times) >= 300
    assert all(t > 0 for t in mpc.compute_times)


def test_mpc_return_is_at_least_lqr_minus_margin(env, mpc):
    lqr = LQRController.from_env(env)
    for seed in (0, 5):
        lqr_return, _, _ = _episode(env, lqr, seed)
        mpc_return, _, _ = _episode(env, mpc, seed)
        assert mpc_return >= lqr_return - RETURN_MARGIN, (seed, mpc_return, lqr_return)


def test_physical_actions_are_scaled(env):
    physical = gym.make("Drubble-v0", physical_actions=True)
    controller = MPCController.from_env(physical, horizon=5)
    obs, _ = physical.reset(seed=0)
    Q = controller.act(obs)
    assert np.all(np.abs(Q) <= physical.unwrapped.params.q_max * (1 + 1e-6))
    assert np.abs(Q).max() > 1.5  # in newtons, not a fraction


@pytest.mark.parametrize("kwargs, error", [
    ({"horizon": 0}, ValueError), ({"horizon": 2.5}, ValueError), ({"solver": "osqp"}, ValueError),
    ({"terminal_weight": -1.0}, ValueError), ({"max_iter": 0}, ValueError),
    ({"model_params": "nominal"}, TypeError),
])
def test_bad_arguments_raise(kwargs, error):
    with pytest.raises(error):
        MPCController(**kwargs)


def test_bad_observation_raises(mpc):
    with pytest.raises(ValueError, match="shape"):
        mpc.act(np.zeros(7))
    with pytest.raises(ValueError, match="finite"):
        mpc.act(np.full(8, np.nan))


def test_ceiling_replay_reproduces_a_rollout(env):
    """Replaying a controller's actions in the env gives back its return exactly."""
    from train.evaluation.ceiling import rollout

    lqr = LQRController.from_env(env)
    total, states, actions = rollout(env, 4, controller=lqr)
    replayed, replayed_states, _ = rollout(env, 4, actions=actions)
    assert replayed == total and np.array_equal(replayed_states, states)
    assert states.shape == (501, 8) and actions.shape == (500, 4)
    with pytest.raises(ValueError, match="exactly one"):
        rollout(env, 4)


def test_the_ceiling_bounds_are_the_env_limits_inside_its_margin():
    """The NLP's state bounds (they once named limits the env no longer had): the shell's
    limits on every state, ``STATE_MARGIN`` inside, ``x`` around the target."""
    from drubble_gym.envs.drubble import X_LIMIT
    from drubble_gym.shell import kernels
    from train.evaluation.ceiling import STATE_MARGIN, state_bounds

    low, high = state_bounds(1.5)
    limits = [(1.5 - X_LIMIT, 1.5 + X_LIMIT), kernels.LEG_LIMITS, kernels.ARM_LIMITS,
              (-kernels.THETA_LIMIT, kernels.THETA_LIMIT),
              *((-r, r) for r in kernels.RATE_LIMITS)]
    np.testing.assert_allclose(low, [lo for lo, _ in limits] + np.asarray(STATE_MARGIN))
    np.testing.assert_allclose(high, [hi for _, hi in limits] - np.asarray(STATE_MARGIN))


def test_ceiling_refuses_other_tasks_and_bad_arguments():
    from train.evaluation.ceiling import TrajectoryOptimizer, parse_args

    with pytest.raises(ValueError, match="nominal"):
        TrajectoryOptimizer(gym.make("Drubble-v0", observation_noise_std=0.01))
    assert parse_args(["--seeds", "3"]).seed_values == [0, 1, 2]
    assert parse_args(["--seed-list", "5,7"]).seed_values == [5, 7]
    for bad in (["--seeds", "0"], ["--seed-list", "a,b"], ["--max-iter", "0"]):
        with pytest.raises(SystemExit):
            parse_args(bad)


# -- the real-time-iteration variant (solver="rti") ------------------------------


@pytest.fixture(scope="module")
def rti(env):
    return MPCController.from_env(env, solver="rti")


def test_rti_respects_bounds_and_stabilizes_the_seat(env, rti):
    for seed in (3, 7):
        _, actions, errors = _episode(env, rti, seed, steps=150)
        assert np.all(np.abs(actions) <= 1.0)
        assert np.abs(actions).max() > 0.99
        assert errors[0] > 0.5
        assert errors[-25:].max() < 0.02, errors[-25:]
    assert rti.solver_failures == 0


def test_rti_return_is_at_least_lqr_minus_margin(env, rti):
    # measured (docs/mpc.md): RTI 477.7 against LQR 467.9 on seed 0
    lqr = LQRController.from_env(env)
    lqr_return, _, _ = _episode(env, lqr, 0)
    rti_return, _, _ = _episode(env, rti, 0)
    assert rti_return >= lqr_return - RETURN_MARGIN, (rti_return, lqr_return)


def test_rti_iterated_to_convergence_solves_the_ipopt_problem(env):
    """Gauss-Newton SQP steps repeated from one state reach IPOPT's optimal plan: the
    RTI approximates the same optimal-control problem, it does not pose another."""
    obs, _ = env.reset(seed=1)
    ipopt = MPCController.from_env(env, horizon=10, max_iter=200)
    sqp = MPCController.from_env(env, horizon=10, solver="rti", max_iter=60)
    states_ipopt, actions_ipopt = ipopt.plan(obs)
    states_sqp, actions_sqp = sqp.plan(obs)
    assert ipopt._solver.stats()["success"]
    np.testing.assert_allclose(actions_sqp, actions_ipopt, atol=2e-3)
    np.testing.assert_allclose(states_sqp, states_ipopt, atol=2e-3)


def test_rti_one_iteration_moves_from_the_guess(env):
    """One QP changes the plan: the first action differs from the LQR rollout's."""
    obs, _ = env.reset(seed=4)
    controller = MPCController.from_env(env, solver="rti", horizon=10)
    guess = controller._lqr_guess(obs)
    _, actions = controller.plan(obs)
    assert np.abs(actions[0] - guess[8 * 11:8 * 11 + 4]).max() > 1e-3


@pytest.mark.parametrize("qp_solver", ["daqp", "osqp"])
def test_rti_other_qp_solvers_agree_with_qpoases(env, qp_solver):
    obs, _ = env.reset(seed=2)
    reference = MPCController.from_env(env, solver="rti", horizon=10)
    other = MPCController.from_env(env, solver="rti", horizon=10, qp_solver=qp_solver)
    for _ in range(3):
        a_ref, a_other = reference.act(obs), other.act(obs)
        np.testing.assert_allclose(a_other, a_ref, atol=1e-3)
        obs, *_ = env.step(a_ref)


def _reward_term(seat, target):
    import casadi

    from drubble_gym.controllers.mpc import SMOOTHING

    error = seat - casadi.DM(target)
    return 1 - casadi.exp(-casadi.sqrt(casadi.sumsqr(error) + SMOOTHING**2) / 0.25)


def test_convexified_hessian_is_psd_and_exact_where_the_reward_is_convex():
    import casadi

    from drubble_gym.controllers.mpc import convexified_reward_hessian

    seat = casadi.SX.sym("seat", 2)
    target = (0.3, 3.0)
    exact = casadi.Function("exact", [seat],
                            [casadi.hessian(_reward_term(seat, target), seat)[0]])
    convex = casadi.Function("convex", [seat], [convexified_reward_hessian(seat, target,
                                                                          majorize=False)])
    rng = np.random.default_rng(0)
    negative_seen = False
    for radius in (0.0, 1e-4, 0.003, 0.02, 0.1, 0.5, 2.0):
        angle = rng.uniform(0, 2 * np.pi)
        point = np.array(target) + radius * np.array([np.cos(angle), np.sin(angle)])
        H_exact, H_convex = np.asarray(exact(point)), np.asarray(convex(point))
        eig_exact = np.linalg.eigvalsh(H_exact)
        assert np.linalg.eigvalsh(H_convex).min() >= -1e-9
        if eig_exact.min() >= 0:
            np.testing.assert_allclose(H_convex, H_exact, rtol=1e-6, atol=1e-9)
        else:  # the negative eigenvalue is raised to zero, the other one kept
            negative_seen = True
            np.testing.assert_allclose(np.linalg.eigvalsh(H_convex),
                                       [0.0, eig_exact.max()], rtol=1e-6, atol=1e-9)
    assert negative_seen


def test_majorizing_curvature_gives_a_quadratic_above_the_reward_term():
    """With the default curvature, the quadratic model about any point (exact value and
    gradient) lies above the reward term everywhere: the QP's step cannot overshoot."""
    import casadi

    from drubble_gym.controllers.mpc import convexified_reward_hessian

    seat = casadi.SX.sym("seat", 2)
    target = (0.3, 3.0)
    term = _reward_term(seat, target)
    f = casadi.Function("f", [seat], [term, casadi.gradient(term, seat),
                                      convexified_reward_hessian(seat, target)])
    rng = np.random.default_rng(1)
    tight = 0
    for _ in range(200):
        about = np.array(target) + rng.normal(0, 0.5, 2)
        value, grad, H = (np.asarray(v) for v in f(about))
        assert np.allclose(H, H[0, 0] * np.eye(2)) and H[0, 0] > 0
        for _ in range(20):
            point = np.array(target) + rng.normal(0, 0.5, 2)
            d = point - about
            model = value.item() + grad.ravel() @ d + 0.5 * d @ H @ d
            actual = np.asarray(f(point)[0]).item()
            assert model >= actual - 1e-12, (about, point, model, actual)
            tight += model - actual < 1e-2
    assert tight > 0  # the bound is not loose everywhere


def test_describe_names_the_variant(rti, mpc):
    assert "real-time iteration" in rti.describe() and "qpoases" in rti.describe()
    assert "ipopt" in mpc.describe()


def test_benchmark_builtins_build_both_variants(env):
    from drubble_gym.benchmark.controllers import build_controller

    rti, rti20 = build_controller("mpc_rti", env), build_controller("mpc_rti_h20", env)
    assert (rti.solver_name, rti.horizon, rti20.solver_name, rti20.horizon) == \
        ("rti", 10, "rti", 20)
    assert build_controller("mpc", env).solver_name == "ipopt"


@pytest.mark.parametrize("kwargs", [{"solver": "rti", "qp_solver": "gurobi"},
                                    {"solver": "rti", "damping": -0.1},
                                    {"smoothing": 0.0}])
def test_bad_rti_arguments_raise(kwargs):
    with pytest.raises(ValueError, match=next(k for k in kwargs if k != "solver")):
        MPCController(**kwargs)


def test_ceiling_add_returns_writes_a_controllers_returns_per_start(tmp_path, env):
    from train.evaluation.ceiling import add_returns, parse_args, rollout

    path = tmp_path / "ceiling.csv"
    path.write_text("seed,lqr_return,ceiling_return\n3,1.0,2.0\n5,1.0,2.0\n")
    rows = add_returns(path, [("mine", "--controller", "lqr")])
    lqr = LQRController.from_env(env)
    for row in rows:
        expected = rollout(env, int(row["seed"]), controller=lqr)[0]
        assert float(row["mine_return"]) == pytest.approx(expected, abs=1e-4)
        assert float(row["mine_ms_per_step"]) > 0
    header = path.read_text().splitlines()[0]
    assert header == "seed,lqr_return,ceiling_return,mine_return,mine_ms_per_step"
    add_returns(path, [("mine", "--controller", "zero")])  # replaces, does not duplicate
    assert path.read_text().splitlines()[0] == header
    for bad in (["--controller", "lqr"], ["--add-returns", "x.csv"],
                ["--add-returns", "x.csv", "--controller", "lqr"],
                ["--add-returns", "x.csv", "--controller", "a=lqr", "--policy", "a=run"]):
        with pytest.raises(SystemExit):
            parse_args(bad)


def test_rti_keeps_the_shifted_plan_when_the_qp_solver_raises():
    """Seen on the protocol's softer-springs level (stiffness x0.7, seed 112, step 32): the
    state at a bound makes the QP infeasible and qpOASES raises inside the Function."""
    from drubble_gym.benchmark import get_protocol
    from drubble_gym.benchmark.runner import make_level_env

    protocol = get_protocol("drubble-v1")
    level = next(lv for lv in protocol.axis("stiffness").levels if lv.label == "x0.7")
    env = make_level_env(protocol, level)
    controller = MPCController.from_env(make_level_env(protocol), solver="rti", horizon=20)
    obs, _ = env.reset(seed=112)
    controller.reset()
    for _ in range(40):
        a = controller.act(obs)
        assert a.shape == (4,) and np.all(np.isfinite(a)) and np.all(np.abs(a) <= 1.0)
        obs, _, terminated, _, _ = env.step(a)
        if terminated:
            break
    assert controller.solver_failures >= 1
