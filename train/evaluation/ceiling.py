"""``python -m train ceiling``: the best return found on each benchmark start, offline.

For each start ``env.reset(seed=s)`` of ``Drubble-v0``, ``s = 0 .. --seeds - 1``
(or the seeds listed with ``--seed-list``), the whole 500-step episode is
optimized as one nonlinear program, with no real-time limit:

* the unknowns are the 501 states and the 500 normalized actions (multiple
  shooting), the first state fixed to the start;
* the env's exact integrator links consecutive states: classical RK4 with the
  env's substeps (4) per control period and the action held, on the CasADi
  model generated from the SymPy model (:mod:`drubble_gym.generated_casadi`);
* the actions are bounded to ``[-1, 1]`` (the saturations) and the states to
  the env's non-terminal set (with a small margin), so the episode runs its
  full length;
* the objective is the task's own return, ``Σ exp(−‖seat − target‖/0.25) −
  0.05·mean(a²)``; the seat distance is smoothed, ``√(‖e‖² + δ²)``, to give
  IPOPT a differentiable problem, solved first with ``δ = 1 cm`` and then,
  warm-started, with ``δ = 1 mm``;
* the initial guess is the LQR controller's rollout from the same start.

Each optimized open-loop action sequence is then replayed in the real env
(``gym.make("Drubble-v0")``, ``reset(seed=s)``, the actions stepped in order):
the reported ceiling is the better of that replayed return and the LQR's own
return (the initial guess, should the optimizer end below it), never the
optimizer's objective; ``ceiling_from`` says which.
``--mpc`` also runs :class:`~drubble_gym.controllers.mpc.MPCController` from
every start. One CSV row per start goes to ``--out``.

``--add-returns CSV --controller NAME=SPEC --policy NAME=RUN`` optimizes
nothing: it runs each given controller (a benchmark spec, as
``python -m drubble_gym.benchmark --controller``, or an SB3 run folder) from
every start already in ``CSV`` and writes its return and mean ``act`` time
into new columns ``<NAME>_return`` and ``<NAME>_ms_per_step`` of that file
(replacing columns of the same name), so that other controllers are set
against the same ceiling start by start.
"""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

CSV_COLUMNS = ["seed", "lqr_return", "mpc_ipopt_return", "mpc_ipopt_ms_per_step",
               "ceiling_return", "ceiling_from", "optimized_return", "ceiling_objective",
               "ceiling_iterations", "ceiling_status", "ceiling_seconds"]
EPISODE_STEPS = 500
SMOOTHING_SCHEDULE = (0.01, 0.001)  # m: δ of each successive solve
# The non-terminal set with a small margin (the env's limits are in its module).
STATE_MARGIN = 1e-3


def rollout(env: gym.Env, seed: int, controller=None,
            actions: np.ndarray | None = None) -> tuple[float, np.ndarray, np.ndarray]:
    """Run one episode from ``reset(seed=seed)``, either with ``controller`` or replaying
    ``actions``; the return, the full-precision states (T + 1, 8) and the actions (T, 4)."""
    if (controller is None) == (actions is None):
        raise ValueError("give exactly one of controller and actions")
    obs, _ = env.reset(seed=seed)
    if controller is not None:
        controller.reset()
    states, taken, total = [env.unwrapped.state], [], 0.0
    for k in range(EPISODE_STEPS):
        a = controller.act(obs) if controller is not None else actions[k]
        obs, reward, terminated, truncated, _ = env.step(a)
        total += reward
        states.append(env.unwrapped.state)
        taken.append(np.asarray(a, dtype=np.float64))
        if terminated or truncated:
            break
    return total, np.array(states), np.array(taken)


def state_bounds(target_x: float) -> tuple[np.ndarray, np.ndarray]:
    """The NLP's bounds on each of the 8 states: the env's limits (``x`` within
    ``X_LIMIT`` of the target, the shell's leg, arm, tilt and rate limits), each
    ``STATE_MARGIN`` inside."""
    from drubble_gym.envs import drubble
    from drubble_gym.shell import kernels

    low = np.array([target_x - drubble.X_LIMIT, kernels.LEG_LIMITS[0], kernels.ARM_LIMITS[0],
                    -kernels.THETA_LIMIT, *(-r for r in kernels.RATE_LIMITS)]) + STATE_MARGIN
    high = np.array([target_x + drubble.X_LIMIT, kernels.LEG_LIMITS[1], kernels.ARM_LIMITS[1],
                     kernels.THETA_LIMIT, *kernels.RATE_LIMITS]) - STATE_MARGIN
    return low, high


class TrajectoryOptimizer:
    """The whole-episode NLP for one env configuration; :meth:`solve` for one start."""

    def __init__(self, env: gym.Env, max_iter: int = 300) -> None:
        import casadi

        from drubble_gym import generated_casadi
        from drubble_gym.controllers.mpc import rk4_step_function, smoothed_reward_cost

        base = env.unwrapped
        task = base.task
        if task.physical_actions or task.param_spread or task.push_rate \
                or task.observation_noise_std:
            raise ValueError("the ceiling is defined for the nominal, noise-free Drubble-v0 "
                             "with normalized actions")
        self.casadi = casadi
        T = EPISODE_STEPS
        step = rk4_step_function(base.params, task.dt, task.substeps)
        seat = generated_casadi.seat_function()
        p = casadi.DM(base.params.vector)
        X = casadi.SX.sym("X", 8, T + 1)
        U = casadi.SX.sym("U", 4, T)
        delta = casadi.SX.sym("delta")
        seats = seat.map(T)(X[:, 1:], p)
        target = (task.target_x, task.target_y)
        cost = 0
        for k in range(T):
            cost += smoothed_reward_cost(seats[:, k], U[:, k], target, delta)
        shooting = step.map(T)(X[:, :T], U) - X[:, 1:]
        nlp = {"x": casadi.veccat(X, U), "f": cost, "g": casadi.vec(shooting), "p": delta}
        self.solver = casadi.nlpsol("ceiling", "ipopt", nlp, {
            "ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
            "ipopt.max_iter": max_iter, "ipopt.tol": 1e-8,
            # Start close to the (feasible) guess instead of recentring it in the
            # bounds: a default barrier start pulled far starts away from the LQR
            # rollout and into hundreds of iterations.
            "ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-4,
            "ipopt.warm_start_bound_push": 1e-6, "ipopt.warm_start_mult_bound_push": 1e-6,
        })
        low, high = state_bounds(task.target_x)
        self._lbx = np.concatenate([np.tile(low, T + 1), -np.ones(4 * T)])
        self._ubx = np.concatenate([np.tile(high, T + 1), np.ones(4 * T)])
        self._n_x = 8 * (T + 1)

    def solve(self, start: np.ndarray, states: np.ndarray,
              actions: np.ndarray) -> tuple[np.ndarray, float, int, str]:
        """Optimize from ``start`` with the guess ``states`` (501, 8), ``actions`` (500, 4);
        the optimized actions, the objective (the smoothed return), the total IPOPT
        iterations and the last solve's status."""
        if states.shape != (EPISODE_STEPS + 1, 8) or actions.shape != (EPISODE_STEPS, 4):
            raise ValueError(f"the guess must cover the whole episode, got {states.shape} "
                             f"states and {actions.shape} actions")
        lbx, ubx = self._lbx.copy(), self._ubx.copy()
        lbx[:8] = ubx[:8] = start
        guess = np.concatenate([np.clip(states, lbx[:self._n_x].reshape(-1, 8),
                                        ubx[:self._n_x].reshape(-1, 8)).ravel(),
                                np.clip(actions, -1.0, 1.0).ravel()])
        iterations, status, multipliers = 0, "", {}
        for delta in SMOOTHING_SCHEDULE:
            result = self.solver(x0=guess, lbx=lbx, ubx=ubx, lbg=0.0, ubg=0.0, p=delta,
                                 **multipliers)
            stats = self.solver.stats()
            iterations += stats["iter_count"]
            status = stats["return_status"]
            guess = np.asarray(result["x"]).ravel()
            multipliers = {"lam_x0": result["lam_x"], "lam_g0": result["lam_g"]}
        optimized = np.clip(guess[self._n_x:].reshape(EPISODE_STEPS, 4), -1.0, 1.0)
        # The cost is Σ (1 − reward): the smoothed return is T − cost.
        return optimized, EPISODE_STEPS - float(result["f"]), iterations, status


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m train ceiling",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20,
                        help="optimize the starts reset(seed=0 .. N-1) (default 20)")
    parser.add_argument("--seed-list", type=str, default=None,
                        help="comma-separated seeds instead of --seeds")
    parser.add_argument("--mpc", action="store_true", help="also run the MPC from each start")
    parser.add_argument("--max-iter", type=int, default=300,
                        help="IPOPT iteration limit per solve (default 300)")
    parser.add_argument("--out", type=Path, default=Path("runs/ceiling.csv"),
                        help="CSV, one row per start (default runs/ceiling.csv)")
    parser.add_argument("--add-returns", type=Path, default=None, metavar="CSV",
                        help="optimize nothing: add the returns of --controller/--policy "
                             "on the starts of this ceiling CSV as new columns")
    parser.add_argument("--controller", action="append", default=[], metavar="NAME=SPEC",
                        help="with --add-returns: a benchmark controller spec; repeatable")
    parser.add_argument("--policy", action="append", default=[], metavar="NAME=RUN",
                        help="with --add-returns: an SB3 training run folder; repeatable")
    args = parser.parse_args(argv)
    entries = []
    for flag, values in (("--controller", args.controller), ("--policy", args.policy)):
        for text in values:
            name, sep, spec = text.partition("=")
            if not sep or not name or not spec or not name.replace("_", "").isalnum():
                parser.error(f"{flag} must be NAME=VALUE with a name of letters, digits and "
                             f"_, got {text!r}")
            entries.append((name, flag, spec))
    if entries and args.add_returns is None:
        parser.error("--controller and --policy need --add-returns")
    if args.add_returns is not None and not entries:
        parser.error("--add-returns needs at least one --controller or --policy")
    if len({name for name, _, _ in entries}) != len(entries):
        parser.error("two --controller/--policy entries share a name")
    args.entries = entries
    if args.seed_list is not None:
        try:
            args.seed_values = [int(s) for s in args.seed_list.split(",") if s.strip()]
        except ValueError:
            parser.error(f"--seed-list must be comma-separated integers, got {args.seed_list!r}")
    else:
        if args.seeds < 1:
            parser.error(f"--seeds must be positive, got {args.seeds}")
        args.seed_values = list(range(args.seeds))
    if args.max_iter < 1:
        parser.error(f"--max-iter must be positive, got {args.max_iter}")
    return args


def add_returns(path: Path, entries: list[tuple[str, str, str]]) -> list[dict]:
    """Run each ``(name, flag, spec)`` from every start of the ceiling CSV ``path`` and
    write ``<name>_return`` and ``<name>_ms_per_step`` into it; the updated rows."""
    from drubble_gym.benchmark import cli as bench_cli
    from drubble_gym.benchmark.controllers import build_controller

    with path.open(newline="") as handle:
        reader = csv.DictReader(handle)
        fields, rows = list(reader.fieldnames or []), list(reader)
    if "seed" not in fields or not rows:
        raise ValueError(f"{path} has no 'seed' column or no rows")
    env = gym.make("Drubble-v0")
    for name, flag, spec in entries:
        source = bench_cli.policy_factory(spec) if flag == "--policy" else spec
        controller = build_controller(source, env)
        for row in rows:
            seed = int(row["seed"])
            times: list[float] = []
            timed = _Timed(controller, times)
            total, _, actions = rollout(env, seed, controller=timed)
            if len(actions) < EPISODE_STEPS:
                print(f"{name}: the episode from seed {seed} terminated after "
                      f"{len(actions)} steps", flush=True)
            row[f"{name}_return"] = f"{total:.4f}"
            row[f"{name}_ms_per_step"] = f"{1e3 * float(np.mean(times)):.4g}"
            print(f"{name}: seed {seed} return {total:.4f}, "
                  f"{row[f'{name}_ms_per_step']} ms/step", flush=True)
        for column in (f"{name}_return", f"{name}_ms_per_step"):
            if column not in fields:
                fields.append(column)
    with path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)
    return rows


class _Timed:
    """A controller whose ``act`` calls are timed into ``times`` (s)."""

    def __init__(self, controller, times: list[float]) -> None:
        self.controller, self.times = controller, times

    def reset(self) -> None:
        self.controller.reset()

    def act(self, obs: np.ndarray) -> np.ndarray:
        start = time.perf_counter()
        action = self.controller.act(obs)
        self.times.append(time.perf_counter() - start)
        return action


def run(args: argparse.Namespace) -> int:
    """``python -m train ceiling``: with ``--add-returns``, other controllers' returns
    added to an existing CSV (:func:`add_returns`); else the ceiling of each start, a
    CSV row as each ends, and the means."""
    import drubble_gym  # noqa: F401  (registers the env ids)

    if args.add_returns is not None:
        _print_added_returns(add_returns(args.add_returns, args.entries), args.entries,
                             args.add_returns)
        return 0
    from drubble_gym.controllers import LQRController

    env = gym.make("Drubble-v0")
    lqr = LQRController.from_env(env)
    optimizer = TrajectoryOptimizer(env, max_iter=args.max_iter)
    mpc = None
    if args.mpc:
        from drubble_gym.controllers.mpc import MPCController

        mpc = MPCController.from_env(env)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    rows = []
    with args.out.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=CSV_COLUMNS)
        writer.writeheader()
        for seed in args.seed_values:
            row = _ceiling_row(env, seed, lqr, optimizer, mpc)
            writer.writerow(row)
            handle.flush()
            rows.append(row)
            print(", ".join(f"{k}={v}" for k, v in row.items()), flush=True)
    _print_means(rows, mpc is not None)
    print(f"; CSV in {args.out}")
    return 0


def _print_added_returns(rows: list[dict], entries: list[tuple[str, str, str]],
                         path: Path) -> None:
    """Each added controller's mean return beside the rows' ceiling."""
    ceiling = np.mean([float(r["ceiling_return"]) for r in rows])
    for name, _, _ in entries:
        mean = np.mean([float(r[f"{name}_return"]) for r in rows])
        print(f"{name}: {len(rows)} starts, mean return {mean:.2f}, ceiling {ceiling:.2f} "
              f"(gap {ceiling - mean:.2f}); columns added to {path}")


def _ceiling_row(env: gym.Env, seed: int, lqr: Any, optimizer: TrajectoryOptimizer,
                 mpc: Any = None) -> dict:
    """The CSV row of one start: the LQR's return (its actions the initial guess), the
    IPOPT MPC's return and time per step when ``mpc`` is given, then the optimized
    sequence's replayed return and the ceiling (the better of the two)."""
    lqr_return, states, actions = rollout(env, seed, controller=lqr)
    if len(actions) < EPISODE_STEPS:
        raise RuntimeError(f"LQR terminated from seed {seed}: no full initial guess")
    row: dict = {"seed": seed, "lqr_return": round(lqr_return, 4)}
    if mpc is not None:
        mpc.compute_times.clear()
        row["mpc_ipopt_return"] = round(rollout(env, seed, controller=mpc)[0], 4)
        row["mpc_ipopt_ms_per_step"] = round(1e3 * float(np.mean(mpc.compute_times)), 2)
    start = time.perf_counter()
    optimized, objective, iterations, status = optimizer.solve(states[0], states, actions)
    elapsed = time.perf_counter() - start
    replayed, _, _ = rollout(env, seed, actions=optimized)
    # The best return found: the optimized sequence, or the LQR's own
    # actions (the initial guess) if the optimizer ended below them.
    best, source = max((replayed, "optimized"), (lqr_return, "lqr_guess"))
    return row | {"ceiling_return": round(best, 4), "ceiling_from": source,
                  "optimized_return": round(replayed, 4),
                  "ceiling_objective": round(objective, 4),
                  "ceiling_iterations": iterations, "ceiling_status": status,
                  "ceiling_seconds": round(elapsed, 1)}


def _print_means(rows: list[dict], with_mpc: bool) -> None:
    """The mean LQR return and ceiling over the rows (and the MPC's), without a newline."""
    lqr_mean = np.mean([r["lqr_return"] for r in rows])
    ceiling_mean = np.mean([r["ceiling_return"] for r in rows])
    print(f"{len(rows)} starts: LQR {lqr_mean:.2f}, ceiling {ceiling_mean:.2f} "
          f"(gap {ceiling_mean - lqr_mean:.2f})", end="")
    if with_mpc:
        mpc_mean = np.mean([r["mpc_ipopt_return"] for r in rows])
        print(f", MPC {mpc_mean:.2f} (gap {ceiling_mean - mpc_mean:.2f}), "
              f"MPC {np.mean([r['mpc_ipopt_ms_per_step'] for r in rows]):.1f} ms/step", end="")
