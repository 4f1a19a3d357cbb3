"""The default entry of a self-play env: ``python -m train --env DrubbleVolley-v0``.

The entry (``train/hyperparams/selfplay.yml``) is a list of stages, each a self-play
run (:func:`train.selfplay.fit.train`) in its own folder under ``--out``; a stage
whose ``warm_start`` names an earlier stage starts from that stage's policy. With a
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
from dataclasses import fields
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
REPORT_GAMES = 100  # the benchmark's seeds 0..99


def load_entry(env_id: str, path: Path = ENTRIES) -> tuple[dict[str, SelfPlaySettings], dict]:
    """The entry of ``env_id``: its stages' settings by name, in order (a stage's
    ``warm_start`` naming an earlier stage left as that name) and its ``select`` block
    (empty without one); ``ValueError`` naming what is wrong."""
    table = yaml.safe_load(Path(path).read_text()) or {}
    entry = table.get(env_id)
    if not isinstance(entry, dict) or not isinstance(entry.get("stages"), dict):
        raise ValueError(f"{path} has no self-play entry with stages for {env_id!r}")
    known = {f.name for f in fields(SelfPlaySettings)}
    stages: dict[str, SelfPlaySettings] = {}
    for name, given in entry["stages"].items():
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
    chosen = dict(entry.get("select") or {})
    if set(chosen) - SELECT_KEYS:
        raise ValueError(f"{path}: select takes {sorted(SELECT_KEYS)}, got {sorted(chosen)}")
    return stages, chosen


def run_entry(env_id: str, out: Path, seed: int | None = None,
              path: Path = ENTRIES, report_games: int = REPORT_GAMES,
              league_games: int = 20) -> Path:
    """Every stage of ``env_id``'s entry into ``out/<stage>`` (``seed`` over the stages'
    own), then the selection, the export and the benchmark (``report_games`` games a
    row, ``league_games`` a pair in Volley's league); returns the last stage's run
    folder."""
    stages, chosen = load_entry(env_id, path)
    done: dict[str, Path] = {}
    for name, settings in stages.items():
        start = settings.warm_start
        overrides: dict[str, Any] = {}
        if start in done:
            overrides["warm_start"] = str(done[start])
        if seed is not None:
            overrides["seed"] = seed
        print(f"stage {name}: {out / name}", flush=True)
        fit.train(out / name, settings, **overrides)
        done[name] = out / name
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
