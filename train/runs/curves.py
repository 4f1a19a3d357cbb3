"""A run's learning curves, drawn from what its folder holds (matplotlib, Agg backend):
the SB3 runs' monitors and evaluations, the RLlib runs' ``progress.csv``."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def read_monitors(run_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    """Training episodes of a run as ``(timesteps, returns)``, in wall-clock order.

    Reads every ``monitor/**/*.monitor.csv`` (one folder per training segment),
    orders episodes by their absolute end time and counts timesteps cumulatively.
    """
    import json

    t_all, l_all, r_all = [], [], []
    for path in sorted(Path(run_dir, "monitor").rglob("*.monitor.csv")):
        with open(path, newline="") as f:
            header = f.readline()
            if not header.startswith("#"):
                continue
            t_start = float(json.loads(header[1:]).get("t_start", 0.0))
            for row in csv.DictReader(f):
                try:
                    r, ln, t = float(row["r"]), int(row["l"]), float(row["t"])
                except (KeyError, TypeError, ValueError):
                    continue  # a line cut short by an interruption
                t_all.append(t + t_start)
                l_all.append(ln)
                r_all.append(r)
    if not t_all:
        return np.zeros(0), np.zeros(0)
    order = np.argsort(t_all, kind="stable")
    return np.cumsum(np.asarray(l_all)[order]), np.asarray(r_all)[order]


def learning_curve(run_dir, path, baseline=None, title="", window=50,
                   baseline_label: str = "baseline", benchmark_baseline=None,
                   ceiling: dict | None = None) -> Path:
    """Episode return against timesteps: training episodes (moving mean), the
    evaluations on the fixed seeds (mean ± std) and the baseline controller's
    return on those seeds as a dashed line (``baseline_label`` names it).

    When ``eval/evaluations.npz`` records the wall-clock of each evaluation
    (``wall_s``), a top axis gives the wall-clock seconds (interpolated between
    evaluations) and a dotted vertical line marks the first evaluation whose
    mean reached the baseline, labelled with its time. When it also records
    evaluations on the benchmark seeds (``benchmark_results``), their means are
    drawn too, with ``benchmark_baseline`` (the baseline's mean on those seeds)
    and the first evaluation that reached it.

    With ``ceiling`` (``train.leaderboard.load_ceiling``: the best returns found
    by trajectory optimization from a subset of the benchmark seeds) and those
    benchmark evaluations, a lower panel compares like with like: the policy's
    mean on the ceiling's seeds at each evaluation, the ceiling, and the other
    controllers' means on the same seeds."""
    plt = _plt()
    run_dir = Path(run_dir)
    npz = run_dir / "eval" / "evaluations.npz"
    data = np.load(npz) if npz.is_file() else None
    bench = (np.asarray(data["benchmark_results"], dtype=float)
             if data is not None and "benchmark_results" in data.files else None)
    panel = (ceiling is not None and bench is not None and len(bench)
             and max(ceiling["seeds"]) < bench.shape[1])
    if panel:
        fig, (ax, low) = plt.subplots(2, 1, figsize=(7, 7.2), sharex=True,
                                      gridspec_kw={"height_ratios": [3, 2]})
    else:
        fig, ax = plt.subplots(figsize=(7, 4.6))
    _training_episodes(ax, run_dir, window)
    if data is not None and len(data["timesteps"]):
        _evaluations(ax, data, bench, baseline, benchmark_baseline, baseline_label)
    if baseline is not None:
        ax.axhline(baseline, color="C3", ls="--",
                   label=f"{baseline_label or 'baseline'}, evaluation seeds ({baseline:.1f})")
    if benchmark_baseline is not None:
        ax.axhline(benchmark_baseline, color="C2", ls="--",
                   label=f"{baseline_label or 'baseline'}, benchmark seeds "
                         f"({benchmark_baseline:.1f})")
    ax.set_ylabel("episode return")
    ax.set_title(f"learning curve {title}".strip())
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    if panel:
        _ceiling_panel(low, np.asarray(data["timesteps"], dtype=float), bench, ceiling)
        low.set_xlabel("timesteps")
    else:
        ax.set_xlabel("timesteps")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def _training_episodes(ax, run_dir: Path, window: int) -> None:
    """The training episodes' returns and their moving mean."""
    steps, returns = read_monitors(run_dir)
    if len(returns):
        ax.plot(steps, returns, ".", ms=1.5, alpha=0.25, color="C0")
        w = min(window, len(returns))
        smooth = np.convolve(returns, np.ones(w) / w, mode="valid")
        ax.plot(steps[w - 1 :], smooth, color="C0", label=f"training episodes (mean of {w})")


def _evaluations(ax, data, bench: np.ndarray | None, baseline: float | None,
                 benchmark_baseline: float | None, baseline_label: str) -> None:
    """The evaluations (fixed seeds, and the benchmark seeds when recorded), the wall-clock
    axis and the first evaluations that reached the baseline."""
    ts = np.asarray(data["timesteps"], dtype=float)
    m, s = data["results"].mean(axis=1), data["results"].std(axis=1)
    ax.errorbar(ts, m, yerr=s, fmt="o-", ms=3, color="C1",
                capsize=2, label="evaluation, fixed seeds (deterministic)")
    wall = np.asarray(data["wall_s"], dtype=float) if "wall_s" in data.files else None
    timed = wall is not None and len(wall) == len(ts)
    if timed:
        _wall_clock_axis(ax, ts, wall)
        if baseline is not None:
            _mark_reached(ax, ts, wall, m, baseline, "C3",
                          f"{baseline_label or 'baseline'} reached")
    if bench is not None and len(bench) == len(ts):
        mb = bench.mean(axis=1)
        ax.plot(ts, mb, "s-", ms=3, color="C2",
                label=f"evaluation, benchmark seeds 0..{bench.shape[1] - 1}")
        if benchmark_baseline is not None and timed:
            _mark_reached(ax, ts, wall, mb, benchmark_baseline, "C2",
                          f"{baseline_label or 'baseline'} reached on the benchmark seeds")


def _ceiling_panel(ax, timesteps: np.ndarray, bench: np.ndarray, ceiling: dict) -> None:
    """The policy's mean on the ceiling's seeds against the ceiling and the other
    controllers' means there; the y range starts 30 below the ceiling, where the
    differences are."""
    seeds = list(ceiling["seeds"])
    mean = bench[:, seeds].mean(axis=1)
    label = _seeds_label(seeds)
    ax.plot(timesteps, mean, "s-", ms=3, color="C2", label=f"policy, seeds {label}")
    ax.axhline(ceiling["mean"], color="k", ls="-", lw=1.2,
               label=f"ceiling (trajectory optimization), {ceiling['mean']:.1f}")
    styles = {"lqr": ("C3", "LQR"), "mpc_ipopt": ("C4", "MPC (IPOPT)"),
              "mpc_rti_h20": ("C5", "MPC (RTI, horizon 20)")}
    for name, (color, text) in styles.items():
        if name in ceiling.get("controllers", {}):
            value = ceiling["controllers"][name]["mean"]
            ax.axhline(value, color=color, ls="--", lw=1, label=f"{text}, {value:.1f}")
    top = ceiling["mean"] + 3
    ax.set_ylim(top - 33, top)
    ax.set_ylabel(f"mean return, seeds {label}")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=7)


def _seeds_label(seeds: list[int]) -> str:
    if seeds == list(range(seeds[0], seeds[-1] + 1)):
        return f"{seeds[0]}..{seeds[-1]}"
    return ", ".join(str(s) for s in seeds)


def first_reached(means: np.ndarray, level: float, wall: np.ndarray) -> int | None:
    """The index of the first evaluation whose mean is at least ``level``, or None when
    none is or that evaluation's wall-clock is unknown (NaN: a run from before the
    wall-clock was recorded)."""
    hit = np.flatnonzero(np.asarray(means) >= level)
    if not len(hit) or not np.isfinite(wall[hit[0]]):
        return None
    return int(hit[0])


def _mark_reached(ax, ts: np.ndarray, wall: np.ndarray, means: np.ndarray, level: float,
                  color: str, what: str) -> None:
    """A dotted vertical line at :func:`first_reached`'s evaluation."""
    i = first_reached(means, level, wall)
    if i is not None:
        ax.axvline(ts[i], color=color, ls=":", lw=1.2,
                   label=f"{what} at {wall[i]:.0f} s ({int(ts[i])} steps)")


def _wall_clock_axis(ax, timesteps: np.ndarray, wall: np.ndarray) -> None:
    """A top axis of wall-clock seconds, linear between the evaluations' (timesteps,
    wall) and extended beyond them with the slope of the first and last interval."""
    ok = np.isfinite(wall)
    ts, wall = timesteps[ok], wall[ok]
    if len(ts) < 2 or np.any(np.diff(ts) <= 0) or np.any(np.diff(wall) <= 0):
        return
    top = ax.secondary_xaxis("top", functions=(lambda t: _extrapolating_interp(t, ts, wall),
                                               lambda w: _extrapolating_interp(w, wall, ts)))
    top.set_xlabel("wall-clock (s), interpolated between the evaluations", fontsize=8)


def _extrapolating_interp(x, xp: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """``np.interp``, continued linearly outside ``xp`` (``xp`` increasing, 2+ points)."""
    x = np.asarray(x, dtype=float)
    y = np.interp(x, xp, fp)
    lo, hi = x < xp[0], x > xp[-1]
    y = np.where(lo, fp[0] + (x - xp[0]) * (fp[1] - fp[0]) / (xp[1] - xp[0]), y)
    return np.where(hi, fp[-1] + (x - xp[-1]) * (fp[-1] - fp[-2]) / (xp[-1] - xp[-2]), y)


def _finite_column(path: Path, column: str) -> tuple[list[int], list[float]]:
    """``(env_steps, values)`` of a CSV's rows whose ``column`` is a finite number."""
    steps, values = [], []
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            value = float(row[column])
            if math.isfinite(value):
                steps.append(int(row["env_steps"]))
                values.append(value)
    return steps, values


def rllib_learning_curve(run_dir: str | Path, path: str | Path, baseline: float | None = None,
                       title: str = "") -> Path:
    """Mean training episode return per iteration against env steps (``progress.csv``),
    and the checkpoints' mean return on the benchmark seeds (``evaluations.csv``, when
    the run has one)."""
    plt = _plt()
    steps, returns = _finite_column(Path(run_dir) / "progress.csv", "episode_return_mean")
    fig, ax = plt.subplots(figsize=(7, 4.2))
    ax.plot(steps, returns, "o-", ms=3, color="C0",
            label="training episodes (mean per iteration)")
    evaluations = Path(run_dir) / "evaluations.csv"
    if evaluations.is_file():
        steps, returns = _finite_column(evaluations, "mean")
        ax.plot(steps, returns, "s-", ms=4, color="C1",
                label="checkpoints, deterministic, benchmark seeds")
    if baseline is not None:
        ax.axhline(baseline, color="C3", ls="--", label=f"LQR, benchmark seeds ({baseline:.1f})")
    ax.set_xlabel("env steps")
    ax.set_ylabel("episode return")
    ax.set_title(f"RLlib PPO learning curve {title}".strip())
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
