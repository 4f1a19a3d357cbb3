"""``python -m train benchmark``: every controller on the same fixed starts.

Each controller runs from ``reset(seed=s)`` for ``s = 0 .. --seeds - 1``, on
the nominal env and then under the disturbance conditions of the env's task
profile (``train/profiles/registry.py``; the env's own keywords, all off by default):

==============  =============================================================
``nominal``     the plant the controllers were designed for
``mismatch``    ``param_spread=0.2``: every physical parameter of the plant
                scaled by U(0.8, 1.2) at each reset; the controllers keep the
                nominal model
``obs_noise``   ``observation_noise_std`` Gaussian noise on every observation
``pushes``      random horizontal pushes on the player (``push_rate`` per
                second, ``push_impulse`` N*s each)
==============  =============================================================

A condition whose keywords the env refuses is skipped with a note.
``--no-robustness`` runs the nominal env only.

``Drubble-v0`` (controllers zero, random, pd, lqr), means over the starts
unless stated:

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
time of every controller from one start).

``DrubbleJuggle-v0`` (controllers zero, random, game_ai, game_ai_game_tilt;
``--difficulty`` picks the game's difficulty): scored stool bounces (mean ±
std), the game's distance, max height and score at the end of the episode,
the length in steps and in game seconds, the return and the fraction of
episodes that ended with the ball dropped. Writes ``juggle_benchmark.csv``
and ``juggle_benchmark.md``.

``--policy OUT`` adds the trained run in ``OUT`` as a row; its env keywords
(e.g. ``physical_actions``) are the benchmark's, and a run trained on an env
with other observation or action spaces is refused before anything runs.
``--controller [NAME=]SPEC`` (repeatable) adds any controller: a built-in
name or ``package.module:Name`` (a class, a factory ``f(env)`` or a callable
``obs -> action``; see ``drubble_gym.benchmark.controllers``);
``--rllib CHECKPOINT`` adds an RLlib checkpoint (``train/rllib/backend.py``,
needs ray). A controller that raises or returns an action of the wrong shape
or a non-finite one is reported with the condition, start and step it
failed at; the others' rows are still written and the exit status is 1.

The scored robustness protocol with its leaderboard is
``python -m drubble_gym.benchmark`` (``python -m train protocol`` for the
leaderboard's standard rows).
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from drubble_gym.benchmark import CheckedController, ControllerError, build_controller
from drubble_gym.benchmark.cli import split_name
from train.profiles import episodes
from train.profiles.envs import BENCHMARK_SEEDS, make_env
from train.profiles.registry import (
    DISTURBANCES,
    SEAT,
    Cell,
    TaskProfile,
    aggregate,
    check_env_id,
    profile_for,
    seat_figures,
)
from train.runs.folder import read_run

#: the conditions of the Drubble-v0 benchmark
CONDITIONS = DISTURBANCES
#: the columns of benchmark.csv for Drubble-v0
COLUMNS = ["condition", "controller", *(c.key for c in SEAT.columns)]


def episode_metrics(ep: dict, dt: float, max_steps: int) -> dict:
    """Figures of one ``Drubble-v0`` episode (see ``tasks.seat_figures``)."""
    return seat_figures(ep, dt, max_steps)


def resolve_controller(controller: Any, env: gym.Env):
    """A controller (``act``/``reset``) for ``env`` from anything
    ``drubble_gym.benchmark.build_controller`` accepts: a controller, a class, a
    factory ``f(env)``, a callable ``obs -> action``, a spec or a built-in name."""
    return build_controller(controller, env)


def benchmark_rows(env_id: str, controllers: Mapping[str, Any], seeds: Iterable[int],
                   conditions: Mapping[str, Mapping[str, Any]] | None = None,
                   env_kwargs: Mapping[str, Any] | None = None,
                   progress: Callable[[str], None] | None = None,
                   failures: list[str] | None = None,
                   ) -> tuple[list[dict], dict, gym.Env | None]:
    """Run every controller on the same starts under every condition.

    ``controllers`` maps a row name to a controller or a factory
    ``f(env) -> controller`` (called once per condition with that condition's
    env; anything ``resolve_controller`` takes). Returns ``(rows, traces,
    nominal_env)``: one row per condition and controller (``condition``,
    ``controller`` and the profile's columns), the profile's per-step trace of
    each controller from the first seed on the nominal env, and the (closed)
    nominal env for its attributes. A failing controller raises
    ``ControllerError``; with a ``failures`` list, its message is appended there
    instead and the controller is left out of the remaining conditions.
    """
    if not controllers:
        raise ValueError("give at least one controller")
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("give at least one seed")
    profile = profile_for(env_id)
    conditions = {"nominal": {}} if conditions is None else conditions
    base_kwargs = dict(env_kwargs or {})
    rows, traces, nominal_env = [], {}, None
    failed: set[str] = set()
    for cname, extra in conditions.items():
        env = _condition_env(env_id, base_kwargs, cname, extra, progress)
        if env is None:
            continue
        try:
            for name, c in controllers.items():
                if name in failed:
                    continue
                ctrl = CheckedController(resolve_controller(c, env), env.action_space, name)
                t0 = time.time()
                try:
                    row = _controller_row(profile, env, cname, name, ctrl, seeds, traces)
                except ControllerError as exc:
                    if failures is None:
                        raise
                    failures.append(str(exc))
                    failed.add(name)
                    if progress:
                        progress(f"  {cname:9s} {name:18s} FAILED: {exc}")
                    continue
                rows.append(row)
                if progress:
                    progress(_row_line(profile, row, time.time() - t0))
        finally:
            env.close()
        if cname == "nominal":
            nominal_env = env
    return rows, traces, nominal_env


def _condition_env(env_id: str, kwargs: Mapping[str, Any], cname: str,
                   extra: Mapping[str, Any],
                   progress: Callable[[str], None] | None) -> gym.Env | None:
    """The env of condition ``cname`` (``kwargs`` and the condition's ``extra``), or None
    (reported to ``progress``) when the env refuses the condition's keywords; a refused
    nominal env raises."""
    try:
        return make_env(env_id, **kwargs, **extra)
    except (TypeError, ValueError) as exc:
        if cname == "nominal":
            raise
        if progress:
            progress(f"  {cname:9s} skipped: {env_id} refuses {dict(extra)} ({exc})")
        return None


def _controller_row(profile: TaskProfile, env: gym.Env, cname: str, name: str,
                    ctrl: CheckedController, seeds: list[int], traces: dict) -> dict:
    """The row of controller ``name`` under condition ``cname``: its episodes from each
    seed, the profile's figures aggregated. On the nominal condition the first seed's
    trace (when the profile has one) goes into ``traces[name]``. A failing controller
    raises ``ControllerError``."""
    figures = []
    for s in seeds:
        ep = episodes.run_episode(env, ctrl, seed=s, where=f"condition {cname}")
        figures.append(profile.episode_figures(ep, env))
        if cname == "nominal" and s == seeds[0] and profile.trace:
            traces[name] = ep[profile.trace]
    return {"condition": cname, "controller": name, **aggregate(profile.columns, figures)}


def _row_line(profile: TaskProfile, row: dict, seconds: float) -> str:
    """The progress line of a finished row: its condition, controller, the profile's
    first two figures and the time it took."""
    return (f"  {row['condition']:9s} {row['controller']:18s} "
            + "  ".join(cell.header + " " + cell.text(row) for cell in profile.cells[1:3])
            + f"  ({seconds:.1f} s)")


def nominal_rows(env_id: str, controllers: Mapping[str, Any], seeds: Iterable[int],
                 env_kwargs: Mapping[str, Any] | None = None,
                 progress: Callable[[str], None] | None = None) -> list[dict[str, Any]]:
    """Each controller on the env's nominal starts ``reset(seed=s)``; one row per
    controller with the profile's columns (``controller`` first), no robustness block."""
    profile = profile_for(env_id)
    rows, _, _ = benchmark_rows(env_id, controllers, seeds, None, env_kwargs, progress)
    keys = ["controller", *(c.key for c in profile.columns)]
    return [{k: r[k] for k in keys} for r in rows]


def markdown_table(rows: list[dict], cells: Iterable[Cell], title: str | None = None) -> str:
    """The rows as one Markdown table, one column per cell."""
    cells = list(cells)
    lines = [f"### {title}", ""] if title else []
    lines.append("| " + " | ".join(c.header for c in cells) + " |")
    lines.append("|" + "---|" * len(cells))
    for r in rows:
        lines.append("| " + " | ".join(c.text(r) for c in cells) + " |")
    return "\n".join(lines) + "\n"


def markdown_tables(rows: list[dict], profile: TaskProfile, title: str,
                    conditions: Mapping[str, Mapping[str, Any]]) -> str:
    """The nominal table, then the robustness table when other conditions ran."""
    nominal = [r for r in rows if r["condition"] == "nominal"]
    others = [r for r in rows if r["condition"] != "nominal"]
    text = markdown_table(nominal, profile.cells, title)
    if others:
        desc = {k: ", ".join(f"{a}={b}" for a, b in v.items()) or "-"
                for k, v in conditions.items()}
        cond = Cell("condition", lambda r: f"{r['condition']} ({desc.get(r['condition'], '')})")
        text += "\n" + markdown_table(others, [cond, *profile.robust_cells],
                                      "Robustness (same starts)")
    return text


def write_csv(rows: list[dict], columns: Iterable[str], path) -> None:
    """The rows as CSV, the given columns in order (floats to 6 significant digits)."""
    columns = list(columns)
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns)
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{r[k]:.6g}" if isinstance(r[k], float) else r[k])
                        for k in columns})


def policy_factory(run_dir, which: str = "final") -> tuple[Any, str, dict]:
    """``(factory, env_id, env_kwargs)`` of a trained run: the factory returns
    the run's policy after checking that the env it is given has the spaces the
    policy was trained on (``ValueError`` if not)."""
    from train.policies.load import check_policy_fits, load_run_policy

    policy = load_run_policy(run_dir, which=which)
    run = read_run(Path(run_dir))

    def factory(env: gym.Env):
        check_policy_fits(policy, env)
        return policy

    return factory, run["env_id"], dict(run["hyperparams"].get("env_kwargs") or {})


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m train benchmark",
                                description="Benchmark every controller on the same starts.")
    p.add_argument("--env", default="Drubble-v0")
    p.add_argument("--seeds", type=int, default=BENCHMARK_SEEDS,
                   help="starts reset(seed=s), s = 0..N-1 (default 100)")
    p.add_argument("--controllers", default=None,
                   help="comma-separated subset of the env's controllers "
                        "(Drubble-v0: zero,random,pd,lqr; "
                        "DrubbleJuggle-v0: zero,random,game_ai,game_ai_game_tilt)")
    p.add_argument("--difficulty", default=None, choices=["easy", "hard", "silly"],
                   help="DrubbleJuggle-v0's difficulty (default: the --policy run's, else hard)")
    p.add_argument("--policy", metavar="OUT", default=None, help="add the trained run in OUT")
    p.add_argument("--policy-best", action="store_true", help="use OUT/best_model.zip")
    p.add_argument("--controller", action="append", default=[], metavar="[NAME=]SPEC",
                   help="add a controller: a built-in name or package.module:Name (a class, "
                        "a factory f(env) or a callable obs -> action); repeatable")
    p.add_argument("--rllib", action="append", default=[], metavar="[NAME=]CHECKPOINT",
                   help="add an RLlib checkpoint (needs ray and train/rllib/backend.py)")
    p.add_argument("--no-robustness", action="store_true", help="nominal env only")
    p.add_argument("--out", default=None,
                   help="folder for CSV, Markdown and PNG (default: runs/benchmark)")
    p.add_argument("--quiet", action="store_true")
    return p


def _matches(profile: TaskProfile, args: argparse.Namespace) -> int:
    """The two-player env's benchmark (``evaluation.matches``): Volley in whole games to
    5, ``--policy``'s run against the computer player at every level, random and zero
    (``--seeds`` games each) and the Elo league, or without a run the levels' league;
    Double: the computer pair and the run with the computer partner."""
    from train.evaluation import matches

    run = None if args.policy is None else Path(args.policy)
    matches.report(profile.matches, run, args.seeds, "best" if args.policy_best else "final")
    return 0


def run(args: argparse.Namespace) -> int:
    if args.seeds < 1:
        raise SystemExit("error: --seeds must be at least 1")
    if args.out is not None and not args.out.strip():
        raise SystemExit("error: --out must not be empty")
    import torch

    torch.set_num_threads(1)
    env_id = check_env_id(args.env)
    profile = profile_for(env_id)
    if profile.matches is not None:  # points or games of a pair, not returns
        return _matches(profile, args)
    if not profile.benchmark:
        from train.profiles.registry import PROFILES

        raise SystemExit(f"error: no benchmark for {env_id}; the benchmark knows "
                         f"{', '.join(PROFILES)}")
    controllers, env_kwargs = _controllers(args, profile)
    conditions = {"nominal": {}} if args.no_robustness else profile.conditions
    t0 = time.time()
    failures: list[str] = []
    try:
        rows, traces, env = benchmark_rows(env_id, controllers, range(args.seeds), conditions,
                                           env_kwargs, progress=None if args.quiet else print,
                                           failures=failures)
    except (FileNotFoundError, ValueError) as exc:
        raise SystemExit(f"error: {exc}") from exc
    if not rows:
        raise SystemExit("error: every controller failed:\n  " + "\n  ".join(failures))
    out = Path(args.out if args.out is not None else "runs/benchmark")
    title = profile.title(args.seeds, env_kwargs)
    table = markdown_tables(rows, profile, title, conditions)
    written = _write(out, profile, rows, table, traces, env)
    print()
    print(table)
    print(f"wrote {', '.join(map(str, written))} ({time.time() - t0:.0f} s)")
    if failures:
        print(f"{len(failures)} controller(s) failed, left out:\n  " + "\n  ".join(failures),
              file=sys.stderr)
        return 1
    return 0


def _controllers(args: argparse.Namespace, profile: TaskProfile
                 ) -> tuple[dict[str, Any], dict[str, Any]]:
    """The rows the command line asks for (the profile's controllers by name, ``--policy``,
    ``--controller``, ``--rllib``) and the env keywords they play with; a policy of other
    spaces is refused before anything runs."""
    env_id = profile.env_id
    names = (profile.default_controllers if args.controllers is None
             else [c.strip() for c in args.controllers.split(",") if c.strip()])
    unknown = [n for n in names if n not in profile.controllers]
    if unknown or not names:
        raise SystemExit(f"error: unknown controller(s) {', '.join(unknown) or '(none given)'} "
                         f"for {env_id}; use a subset of {','.join(profile.controllers)}")
    controllers: dict[str, Any] = {n: profile.controllers[n] for n in names}
    env_kwargs: dict[str, Any] = {}
    factory = None
    if args.policy is not None:
        try:
            factory, run_env_id, run_kwargs = policy_factory(
                args.policy, "best" if args.policy_best else "final")
        except (FileNotFoundError, ValueError) as exc:
            raise SystemExit(f"error: --policy: {exc}") from exc
        if run_env_id == env_id:  # the run's env keywords (e.g. physical_actions) apply
            env_kwargs = run_kwargs
        controllers["policy" if not args.policy_best else "policy (best)"] = factory
    for text in args.controller:
        name, spec = split_name(text)
        controllers[name or spec.split(":")[-1].split(".")[-1]] = spec
    for text in args.rllib:
        name, ckpt = split_name(text)
        from train.rllib.backend import rllib_factory

        try:
            controllers[name or f"rllib-{Path(ckpt).name}"] = rllib_factory(ckpt)
        except ValueError as exc:
            raise SystemExit(f"error: {exc}") from exc
    if args.difficulty is not None:
        if "difficulty" not in profile.benchmark_options:
            raise SystemExit(f"error: --difficulty does not apply to {env_id}")
        env_kwargs["difficulty"] = args.difficulty
    if factory is not None:
        probe = make_env(env_id, **env_kwargs)
        try:
            factory(probe)
        except ValueError as exc:
            raise SystemExit(f"error: --policy: {exc}") from exc
        finally:
            probe.close()
    return controllers, env_kwargs


def _write(out: Path, profile: TaskProfile, rows: list[dict], table: str, traces: dict,
           env: gym.Env) -> list[Path]:
    """The benchmark's CSV and Markdown (and the seat-error plot) in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    csv_path, md_path = out / f"{profile.benchmark_file}.csv", out / f"{profile.benchmark_file}.md"
    write_csv(rows, ["condition", "controller", *(c.key for c in profile.columns)], csv_path)
    md_path.write_text(table)
    written = [csv_path, md_path]
    if profile.trace == "seat_error":
        png = out / "seat_error.png"
        seat_error_plot(traces, float(env.unwrapped.task.dt), png,
                        title=f"{profile.env_id}: seat error from the start of seed 0")
        written.append(png)
    return written


def seat_error_plot(traces: dict, dt: float, path, title="") -> Path:
    """Seat error against time, one line per controller (``traces[name] = errors``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2))
    for name, err in traces.items():
        err = np.asarray(err)
        ax.plot(np.arange(1, len(err) + 1) * dt, err, label=name)
    ax.axhline(0.1, color="k", ls=":", lw=0.8, label="0.1 m (success band)")
    ax.set_yscale("log")
    ax.set_ylim(bottom=1e-4)  # below 0.1 mm is numerical noise of a settled controller
    ax.set_xlabel("time (s)")
    ax.set_ylabel("seat error |p_seat - p_target| (m)")
    ax.set_title(title)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
