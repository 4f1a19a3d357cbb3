"""Keeping a self-play run's best policy: its pool's snapshots against the computer
player on seeds the benchmark never plays, the best copied to ``best_model.zip``."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path
from typing import Any

from drubble_gym.controllers.policy import PolicyController
from train.evaluation.matches import RALLY_TIME_LIMIT, check_rally_time_limit, play_points
from train.policies.export import export_run
from train.policies.load import load_snapshot, pool_snapshots
from train.runs.folder import atomic_write
from train.runs.layout import BEST_FILE, BEST_MODEL_FILE, BEST_STATS_FILE, MODEL_FILE, STATS_FILE
from train.runs.lock import RunLock


def snapshots(run: Path, serves: int, every: int,
              rally_time_limit: float = RALLY_TIME_LIMIT,
              first_seed: int = 0) -> list[dict[str, Any]]:
    """Every ``every``-th snapshot of the run's pool (the first among them) and the final
    policy against the computer player, ``serves`` points served by each side (seeds
    ``first_seed`` on; 0 on, as :func:`benchmark`): how the training moved the policy's
    level. Prints a Markdown table, writes it to ``snapshots.md`` in the run (with another
    rally limit, ``snapshots_<L>s.md``; from another first seed, ``snapshots_seed<S>.md``)
    and returns the rows."""
    if not (run / MODEL_FILE).is_file():
        raise ValueError(f"{run} is not a self-play run folder (no model.zip)")
    if not (isinstance(serves, int) and serves >= 1):
        raise ValueError(f"--serves must be a whole number >= 1, got {serves!r}")
    if not (isinstance(every, int) and every >= 1):
        raise ValueError(f"--every must be a whole number >= 1, got {every!r}")
    if not (isinstance(first_seed, int) and first_seed >= 0):
        raise ValueError(f"--first-seed must be a whole number >= 0, got {first_seed!r}")
    suffix = check_rally_time_limit(rally_time_limit) + (f"_seed{first_seed}" if first_seed
                                                          else "")
    players = [(p.stem, p) for p in pool_snapshots(run)[::every]] + [("final", None)]
    lines = [f"| player | won : lost against the computer player ({2 * serves} serves) | lets "
             f"| share of the decided points |", "|---|---|---|---|"]
    print("\n".join(lines), flush=True)
    rows = []
    for name, path in players:
        policy = load_snapshot(path) if path is not None else PolicyController.from_run(run)
        sides = [play_points(policy, "game_ai", serves, s, rally_time_limit, first_seed)
                 for s in (0, 1)]
        won, lost = sides[0]["won"] + sides[1]["won"], sides[0]["lost"] + sides[1]["lost"]
        lets = sides[0]["lets"] + sides[1]["lets"]
        share = won / (won + lost) if won + lost else math.nan
        rows.append({"player": name, "won": won, "lost": lost, "lets": lets, "share": share})
        lines.append(f"| {name} | {won} : {lost} | {lets} | "
                     f"{'–' if math.isnan(share) else f'{share:.0%}'} |")
        print(lines[-1], flush=True)
    (run / f"snapshots{suffix}.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {run / f'snapshots{suffix}.md'}")
    return rows


#: the selection's first seed unless told: clear of the benchmark's seeds 0..serves-1
SELECT_FIRST_SEED = 1000


def select(run: Path, serves: int = 100, every: int = 5, first_seed: int = SELECT_FIRST_SEED,
           rally_time_limit: float = RALLY_TIME_LIMIT) -> dict[str, Any]:
    """Keep the run's best policy by its points against the computer player on seeds the
    benchmark does not play, as the best model of a ``python -m train`` run is kept by its
    evaluations: every ``every``-th pool snapshot and the final policy play ``serves``
    points served by each side (seeds ``first_seed`` on, :func:`snapshots`), and the one
    with the largest share of the decided points (then the most points won; the earliest
    of equals) is copied to ``best_model.zip`` (with its statistics,
    ``best_vecnormalize.pkl``) and named in ``best.json`` with its figures and the seeds.
    ``benchmark(..., which="best")`` then plays it on seeds ``0..``, which it refuses when
    they overlap the selection's. The run folder is locked while the files are written
    (each atomically, the statistics first and ``best.json`` last)."""
    if not (run / MODEL_FILE).is_file():  # before the lock, which needs the folder
        raise ValueError(f"{run} is not a self-play run folder (no model.zip)")
    lock = RunLock(run).acquire()  # a training still writing the run refuses it here
    try:
        return _select(run, serves, every, first_seed, rally_time_limit)
    finally:
        lock.release()


def _select(run: Path, serves: int, every: int, first_seed: int,
            rally_time_limit: float) -> dict[str, Any]:
    rows = snapshots(run, serves, every, rally_time_limit, first_seed)
    decided = [r for r in rows if not math.isnan(r["share"])]
    if not decided:
        raise ValueError(f"no policy of {run} decided a point against the computer player on "
                         f"seeds {first_seed}..{first_seed + serves - 1}: nothing to select")
    best = max(decided, key=lambda r: (r["share"], r["won"]))  # max keeps the first of equals
    if best["player"] == "final":
        model, stats = run / MODEL_FILE, run / STATS_FILE
    else:
        model = run / "pool" / f"{best['player']}.zip"
        stats = model.with_suffix(".pkl")
    chosen = {"player": best["player"], "model": str(model.relative_to(run)),
              "won": best["won"], "lost": best["lost"], "lets": best["lets"],
              "share": round(best["share"], 4), "serves": serves, "first_seed": first_seed,
              "every": every, "rally_time_limit": rally_time_limit,
              "candidates": [{**r, "share": None if math.isnan(r["share"])
                              else round(r["share"], 4)} for r in rows]}
    if stats.is_file():
        atomic_write(run / BEST_STATS_FILE, lambda t: shutil.copyfile(stats, t))
    atomic_write(run / BEST_MODEL_FILE, lambda t: shutil.copyfile(model, t))
    atomic_write(run / BEST_FILE, lambda t: t.write_text(json.dumps(chosen, indent=2)))
    export_run(run, which="best")
    print(f"kept {best['player']} ({best['won']} : {best['lost']}, {best['share']:.0%} of the "
          f"decided points on seeds {first_seed}..{first_seed + serves - 1}) as "
          f"{run / 'best_model.zip'}")
    return chosen
