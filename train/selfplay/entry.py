"""The default entry of a self-play env: ``python -m train --env DrubbleVolley-v0``.

The entry (``train/hyperparams/selfplay.yml``) is a list of stages, each a self-play
run (:func:`train.selfplay.fit.train`) in its own folder under ``--out``; a stage
whose ``warm_start`` names an earlier stage starts from that stage's policy. With a
``max_training_minutes`` the stages share one wall-clock budget: a stage starts with
what is left of it and stops within it (its own ``max_minutes`` is cut to what
remains), so the entry's training never runs longer. With a
``select`` block the last stage's best policy is then kept
(:func:`train.selfplay.select.select`, on seeds the benchmark never plays) as its
``best_model.zip``. The last stage's policies are then exported as portable files and
benchmarked (:func:`train.evaluation.matches.report`: Volley's whole games against
every computer level with the kept policy, Double's pairs, on seeds ``0..99``, which
neither training nor the selection plays), its table in the run's ``games.md``: the
entry's result is that run.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import yaml

from train.evaluation import matches
from train.policies.export import export_all
from train.profiles.registry import profile_for
from train.runs.layout import HYPERPARAMS_DIR
from train.selfplay import fit, select
from train.selfplay.settings import SelfPlaySettings

ENTRIES = HYPERPARAMS_DIR / "selfplay.yml"
SELECT_KEYS = {"serves", "every", "first_seed"}
ENTRY_KEYS = {"stages", "select", "max_training_minutes"}
REPORT_GAMES = 100  # the benchmark's seeds 0..99


@dataclass(frozen=True)
class Entry:
    """A self-play env's entry: its stages' settings by name, in order (a stage's
    ``warm_start`` naming an earlier stage left as that name), its ``select`` block
    (empty without one) and the stages' shared budget in minutes (``None``: none)."""

    stages: dict[str, SelfPlaySettings]
    select: dict
    max_training_minutes: float | None = None


def load_entry(env_id: str, path: Path = ENTRIES) -> Entry:
    """The entry of ``env_id`` in ``path``; ``ValueError`` naming what is wrong."""
    table = yaml.safe_load(Path(path).read_text()) or {}
    entry = table.get(env_id)
    if not isinstance(entry, dict) or not isinstance(entry.get("stages"), dict):
        raise ValueError(f"{path} has no self-play entry with stages for {env_id!r}")
    if set(entry) - ENTRY_KEYS:
        raise ValueError(f"{path}: an entry takes {sorted(ENTRY_KEYS)}, {env_id}'s has "
                         f"{sorted(set(entry) - ENTRY_KEYS)}")
    return Entry(_load_stages(env_id, entry["stages"], path), _load_select(entry, path),
                 _load_budget(env_id, entry, path))


def _load_stages(env_id: str, given_stages: dict, path: Path) -> dict[str, SelfPlaySettings]:
    known = {f.name for f in fields(SelfPlaySettings)}
    stages: dict[str, SelfPlaySettings] = {}
    for name, given in given_stages.items():
        unknown = sorted(set(given or {}) - known)
        if unknown:
            raise ValueError(f"{path}: stage {name!r} of {env_id} has unknown settings "
                             f"{unknown}; known: {sorted(known)}")
        values = {k: tuple(v) if isinstance(v, list) else v for k, v in (given or {}).items()}
        settings = SelfPlaySettings(**{"env_id": env_id, **values})
        start = settings.warm_start
        if start not in ("none", "computer") and start not in stages:
            raise ValueError(f"{path}: stage {name!r} starts from {start!r}, which is not an "
                             f"earlier stage of {env_id} ({', '.join(stages) or 'none'})")
        stages[name] = settings
    return stages


def _load_select(entry: dict, path: Path) -> dict:
    chosen = dict(entry.get("select") or {})
    if set(chosen) - SELECT_KEYS:
        raise ValueError(f"{path}: select takes {sorted(SELECT_KEYS)}, got {sorted(chosen)}")
    return chosen


def _load_budget(env_id: str, entry: dict, path: Path) -> float | None:
    budget = entry.get("max_training_minutes")
    if budget is None:
        return None
    if isinstance(budget, bool) or not isinstance(budget, (int, float)) or not budget > 0:
        raise ValueError(f"{path}: {env_id}'s max_training_minutes must be a positive "
                         f"number, got {budget!r}")
    return float(budget)


def stage_budget(settings: SelfPlaySettings, minutes_left: float | None) -> SelfPlaySettings:
    """``settings`` with ``max_minutes`` cut to ``minutes_left`` (the entry's budget that
    remains; ``None``: no budget). A stage that only clones (``timesteps`` 0) is not
    cut: its warm start has no wall-clock stop."""
    if minutes_left is None or settings.timesteps == 0:
        return settings
    own = settings.max_minutes
    # a stage reached with the budget spent still gets a moment: it writes its run
    left = max(minutes_left, 1.0 / 60.0)
    return replace(settings, max_minutes=left if own is None else min(own, left))


def run_entry(env_id: str, out: Path, seed: int | None = None,
              path: Path = ENTRIES, report_games: int = REPORT_GAMES,
              league_games: int = 20) -> Path:
    """Every stage of ``env_id``'s entry into ``out/<stage>`` (``seed`` over the stages'
    own), then the selection, the export and the benchmark (``report_games`` games a
    row, ``league_games`` a pair in Volley's league); returns the last stage's run
    folder."""
    entry = load_entry(env_id, path)
    stages, chosen = entry.stages, entry.select
    done: dict[str, Path] = {}
    started = time.perf_counter()
    for name, given in stages.items():
        left = (None if entry.max_training_minutes is None else
                entry.max_training_minutes - (time.perf_counter() - started) / 60.0)
        settings = stage_budget(given, left)
        start = settings.warm_start
        overrides: dict[str, Any] = {}
        if start in done:
            overrides["warm_start"] = str(done[start])
        if seed is not None:
            overrides["seed"] = seed
        print(f"stage {name}: {out / name}", flush=True)
        fit.train(out / name, settings, **overrides)
        done[name] = out / name
    minutes = (time.perf_counter() - started) / 60.0
    budget = ("" if entry.max_training_minutes is None
              else f" (budget {entry.max_training_minutes:g} min)")
    print(f"the entry's training: {minutes:.1f} min{budget}", flush=True)
    last = done[list(stages)[-1]]
    if chosen:
        select.select(last, **chosen)
    for path in export_all(last):
        print(f"portable policy: {path}", flush=True)
    matches.report(profile_for(env_id).matches, last, report_games,
                   "best" if chosen else "final", league_games)
    return last


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m train --env ID",
                                description="the self-play env's default entry: its stages "
                                            "(train/hyperparams/selfplay.yml), then its "
                                            "selection")
    p.add_argument("--env", required=True, help="DrubbleVolley-v0 or DrubbleDouble-v0")
    p.add_argument("--out", type=Path, default=None, help="default runs/<env id>")
    p.add_argument("--seed", type=int, default=None, help="over the stages' own seeds")
    p.add_argument("--config", type=Path, default=ENTRIES, help="the entries' file")
    return p


def run(args: argparse.Namespace) -> int:
    import torch

    torch.set_num_threads(1)  # one core each: the machine is shared
    out = args.out if args.out is not None else Path("runs") / args.env
    last = run_entry(args.env, out, args.seed, args.config)
    print(f"the entry's run: {last}")
    return 0
