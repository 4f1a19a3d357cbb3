"""``python -m train.benchmark``: every controller on the same fixed starts.

Each controller runs from ``reset(seed=s)`` for ``s = 0 .. --seeds - 1`` on
Drubble-v0 (nominal plant), then again under three disturbances (the env's own
options, all off by default):

==============  =============================================================
``nominal``     the plant the controllers were designed for
``mismatch``    ``param_spread=0.2``: every physical parameter of the plant
                scaled by U(0.8, 1.2) at each reset; the controllers keep the
                nominal model
``obs_noise``   ``observation_noise_std`` Gaussian noise on every observation
``pushes``      random horizontal pushes on the player (``push_rate`` per
                second, ``push_impulse`` N*s each)
==============  =============================================================

Metrics per controller and condition (means over the starts unless stated):

* ``return`` mean ± std of the episode return (max 500);
* ``success`` fraction of episodes that run to the end with the seat within
  0.1 m of the target at every step of the last 2 s;
* ``rms_err`` RMS seat error over the episode (m);
* ``effort`` control effort ``∫‖a‖² dt`` with ``a`` the normalized action (s);
* ``max|Qx|`` .. ``max|Qth|`` the largest physical force of each channel over
  all episodes (N, N, N, N*m);
* ``settle`` time from which the seat stays within 0.1 m until the end (s); an
  episode that never settles, or terminates early, counts as the full 10 s;
* ``length`` episode length (steps).

Writes ``benchmark.csv`` (one row per condition and controller, every column),
``benchmark.md`` (the printed tables) and ``seat_error.png`` (seat error against
time of every controller from one start) into ``--out``. ``--policy OUT`` adds
the trained run in ``OUT`` as a row.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from pathlib import Path

import numpy as np

from . import common

SUCCESS_RADIUS = 0.1  # m
SUCCESS_WINDOW = 2.0  # s

CONDITIONS = {
    "nominal": {},
    "mismatch": {"param_spread": 0.2},
    "obs_noise": {"observation_noise_std": 0.01},
    "pushes": {"push_rate": 0.5, "push_impulse": 25.0},
}

COLUMNS = [
    "condition",
    "controller",
    "n",
    "return_mean",
    "return_std",
    "success_rate",
    "rms_seat_error_m",
    "effort_s",
    "max_abs_Qx_N",
    "max_abs_Qy_N",
    "max_abs_Ql_N",
    "max_abs_Qth_Nm",
    "settle_time_s",
    "episode_length",
]


def episode_metrics(ep: dict, dt: float, max_steps: int) -> dict:
    """Metrics of one episode (a ``common.run_episode`` result)."""
    err = ep["seat_error"]
    n = ep["length"]
    window = int(round(SUCCESS_WINDOW / dt))
    full = not ep["terminated"] and n >= window
    success = bool(full and np.all(err[-window:] <= SUCCESS_RADIUS))
    outside = np.nonzero(err > SUCCESS_RADIUS)[0]
    if ep["terminated"]:
        settle = max_steps * dt
    elif len(outside) == 0:
        settle = 0.0
    elif outside[-1] == n - 1:
        settle = max_steps * dt
    else:
        settle = (outside[-1] + 1) * dt
    q = np.abs(ep["Q"]) if ep["Q"].size else np.full((1, 4), np.nan)
    return {
        "return": ep["return"],
        "success": success,
        "rms": float(np.sqrt(np.mean(err**2))),
        "effort": float(np.sum(ep["actions"] ** 2) * dt),
        "maxQ": q.max(axis=0),
        "settle": settle,
        "length": n,
    }


def aggregate(rows: list[dict]) -> dict:
    ret = np.array([r["return"] for r in rows])
    maxq = np.max(np.stack([r["maxQ"] for r in rows]), axis=0)
    return {
        "n": len(rows),
        "return_mean": float(ret.mean()),
        "return_std": float(ret.std()),
        "success_rate": float(np.mean([r["success"] for r in rows])),
        "rms_seat_error_m": float(np.mean([r["rms"] for r in rows])),
        "effort_s": float(np.mean([r["effort"] for r in rows])),
        "max_abs_Qx_N": float(maxq[0]),
        "max_abs_Qy_N": float(maxq[1]),
        "max_abs_Ql_N": float(maxq[2]),
        "max_abs_Qth_Nm": float(maxq[3]),
        "settle_time_s": float(np.mean([r["settle"] for r in rows])),
        "episode_length": float(np.mean([r["length"] for r in rows])),
    }


def make_controllers(env, names, policy_run=None, policy_which="final"):
    """Controllers designed on the env's nominal plant (``env.unwrapped.params``)."""
    from drubble_gym.controllers import (
        LQRController,
        PDController,
        PolicyController,
        RandomController,
        ZeroController,
    )

    u = env.unwrapped
    nominal = u.params
    out = {}
    for name in names:
        if name == "zero":
            out[name] = ZeroController()
        elif name == "random":
            out[name] = RandomController(seed=0)
        elif name == "pd":
            out[name] = PDController(params=nominal, target_x=u.target_x, target_y=u.target_y)
        elif name == "lqr":
            out[name] = LQRController(
                params=nominal, target_x=u.target_x, target_y=u.target_y, dt=u.dt,
                model_params=nominal,
            )
        else:
            raise SystemExit(f"error: unknown controller {name!r}; use zero, random, pd, lqr")
    if policy_run is not None:
        label = "policy" if policy_which == "final" else "policy (best)"
        out[label] = PolicyController.from_run(policy_run, which=policy_which)
    return out


def run_benchmark(env_id="Drubble-v0", seeds=range(common.BENCHMARK_SEEDS),
                  controllers=("zero", "random", "pd", "lqr"), policy_run=None,
                  policy_which="final", conditions=None, env_kwargs=None,
                  progress=print):
    """Return ``(rows, traces, dt)``: one aggregate row per condition and controller,
    and the seat-error trace of each controller from the first seed (nominal)."""
    conditions = CONDITIONS if conditions is None else conditions
    seeds = [int(s) for s in seeds]
    env_kwargs = dict(env_kwargs or {})
    rows, traces, dt = [], {}, None
    for cname, extra in conditions.items():
        env = common.make_env(env_id, **env_kwargs, **extra)
        dt = float(env.unwrapped.dt)
        max_steps = env.spec.max_episode_steps if env.spec and env.spec.max_episode_steps else 500
        ctrls = make_controllers(env, controllers, policy_run, policy_which)
        for name, ctrl in ctrls.items():
            t0 = time.time()
            per_ep = []
            for s in seeds:
                ep = common.run_episode(env, ctrl, seed=s)
                per_ep.append(episode_metrics(ep, dt, max_steps))
                if cname == "nominal" and s == seeds[0]:
                    traces[name] = ep["seat_error"]
            row = {"condition": cname, "controller": name, **aggregate(per_ep)}
            rows.append(row)
            if progress:
                progress(f"  {cname:9s} {name:14s} return {row['return_mean']:7.1f} "
                         f"± {row['return_std']:5.1f}  ({time.time() - t0:.1f} s)")
        env.close()
    return rows, traces, dt


def _fmt(v, digits=3):
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        return f"{v:.{digits}g}" if abs(v) < 1000 else f"{v:.0f}"
    return str(v)


def markdown_tables(rows, n_seeds) -> str:
    lines = [f"### Nominal plant, {n_seeds} starts (seeds 0..{n_seeds - 1})", ""]
    head = ["controller", "return", "success", "RMS err (m)", "effort ∫‖a‖²dt (s)",
            "max \\|Qx\\| (N)", "max \\|Qy\\| (N)", "max \\|Ql\\| (N)", "max \\|Qθ\\| (N·m)",
            "settle (s)",
            "length"]
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "---|" * len(head))
    for r in rows:
        if r["condition"] != "nominal":
            continue
        cells = [r["controller"], f"{r['return_mean']:.1f} ± {r['return_std']:.1f}",
                 f"{100 * r['success_rate']:.0f} %", f"{r['rms_seat_error_m']:.3f}",
                 f"{r['effort_s']:.2f}", f"{r['max_abs_Qx_N']:.0f}", f"{r['max_abs_Qy_N']:.0f}",
                 f"{r['max_abs_Ql_N']:.0f}", f"{r['max_abs_Qth_Nm']:.0f}",
                 f"{r['settle_time_s']:.2f}", f"{r['episode_length']:.0f}"]
        lines.append("| " + " | ".join(cells) + " |")
    others = [r for r in rows if r["condition"] != "nominal"]
    if others:
        lines += ["", "### Robustness (same starts)", ""]
        desc = {k: ", ".join(f"{a}={b}" for a, b in v.items()) or "-"
                for k, v in CONDITIONS.items()}
        head = ["condition", "controller", "return", "success", "RMS err (m)", "effort (s)",
                "settle (s)", "length"]
        lines.append("| " + " | ".join(head) + " |")
        lines.append("|" + "---|" * len(head))
        for r in others:
            cells = [f"{r['condition']} ({desc.get(r['condition'], '')})", r["controller"],
                     f"{r['return_mean']:.1f} ± {r['return_std']:.1f}",
                     f"{100 * r['success_rate']:.0f} %", f"{r['rms_seat_error_m']:.3f}",
                     f"{r['effort_s']:.2f}", f"{r['settle_time_s']:.2f}",
                     f"{r['episode_length']:.0f}"]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_csv(rows, path) -> None:
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{r[k]:.6g}" if isinstance(r[k], float) else r[k]) for k in COLUMNS})


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m train.benchmark",
                                description="Benchmark every controller on the same starts.")
    p.add_argument("--env", default="Drubble-v0")
    p.add_argument("--seeds", type=int, default=common.BENCHMARK_SEEDS,
                   help="starts reset(seed=s), s = 0..N-1 (default 100)")
    p.add_argument("--controllers", default="zero,random,pd,lqr",
                   help="comma-separated subset of zero,random,pd,lqr")
    p.add_argument("--policy", metavar="OUT", default=None, help="add the trained run in OUT")
    p.add_argument("--policy-best", action="store_true", help="use OUT/best_model.zip")
    p.add_argument("--no-robustness", action="store_true", help="nominal plant only")
    p.add_argument("--out", default="runs/benchmark", help="folder for CSV, Markdown and PNG")
    p.add_argument("--quiet", action="store_true")
    args = p.parse_args(argv)
    if args.seeds < 1:
        raise SystemExit("error: --seeds must be at least 1")
    import torch

    torch.set_num_threads(1)
    env_id = common.check_env_id(args.env)
    if not common.is_drubble(env_id):
        raise SystemExit(f"error: the benchmark needs a Drubble env, not {env_id}")
    if env_id.startswith("DrubbleJuggle"):
        # The juggling game has its own metrics (bounces, distance, height, score).
        from . import juggle_benchmark

        forwarded = ["--env", env_id, "--seeds", str(args.seeds), "--out", args.out]
        if args.policy is not None:
            forwarded += ["--policy", args.policy] + (["--policy-best"] if args.policy_best else [])
        return juggle_benchmark.main(forwarded + (["--quiet"] if args.quiet else []))
    env_kwargs = {}
    if args.policy is not None:
        try:
            run = common.read_run(args.policy)
        except (FileNotFoundError, ValueError) as exc:
            raise SystemExit(f"error: --policy: {exc}") from exc
        if run["env_id"] != env_id:
            raise SystemExit(f"error: --policy run was trained on {run['env_id']}, not {env_id}")
        env_kwargs = dict(run["hyperparams"].get("env_kwargs") or {})
    conditions = {"nominal": {}} if args.no_robustness else CONDITIONS
    names = [c.strip() for c in args.controllers.split(",") if c.strip()]
    t0 = time.time()
    try:
        rows, traces, dt = run_benchmark(
            env_id, range(args.seeds), names, args.policy,
            "best" if args.policy_best else "final", conditions, env_kwargs,
            progress=None if args.quiet else print,
        )
    except (FileNotFoundError, ValueError) as exc:
        raise SystemExit(f"error: {exc}") from exc
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    table = markdown_tables(rows, args.seeds)
    write_csv(rows, out / "benchmark.csv")
    (out / "benchmark.md").write_text(table)
    from .plots import seat_error_plot

    seat_error_plot(traces, dt, out / "seat_error.png",
                    title=f"{env_id}: seat error from the start of seed 0")
    print()
    print(table)
    print(f"wrote {out / 'benchmark.csv'}, {out / 'benchmark.md'}, {out / 'seat_error.png'} "
          f"({time.time() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
