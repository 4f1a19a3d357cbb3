"""``python -m train [fit]``: an env's default entry, trained and then reported on.

The training is :mod:`train.sb3.fit` (its flags) or, with ``--backend rllib``,
:mod:`train.rllib.backend` (with ``--self-play`` too, or on an env measured in whole
games, :mod:`train.rllib.league`). A run that trains to its end is reported on
(:func:`train.evaluation.report.finish`: the baseline on the evaluation seeds, the
time to reach it, the learning curve, the GIF, the final evaluation on the benchmark
seeds) and its policies exported as portable numpy files
(:func:`train.policies.export.export_all`), which ``drubble_gym`` loads alone.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from train.evaluation.report import finish
from train.policies.export import export_all
from train.sb3 import fit


def build_parser() -> argparse.ArgumentParser:
    return fit.build_parser()


def run(args: argparse.Namespace) -> int:
    return fit.run(args, finish_and_export)


def finish_and_export(out: Path, run: dict, args: argparse.Namespace) -> None:
    """The report on a finished SB3 run, then its portable export."""
    finish(out, run, args)
    export(out)


def rllib_build_parser() -> argparse.ArgumentParser:
    from train.rllib import backend

    return backend.build_parser()


def rllib_run(args: argparse.Namespace) -> int:
    """The RLlib trainer; a run that trained to its end is exported too."""
    from train.rllib import backend

    status = backend.run(args)
    if status == 0 and args.measure_sampling is None:
        export(Path(args.resume) if args.resume else backend.default_out(args))
    return status


def rllib_league_build_parser() -> argparse.ArgumentParser:
    from train.rllib import league

    return league.build_parser()


def rllib_league_run(args: argparse.Namespace) -> int:
    """League self-play on RLlib (:mod:`train.rllib.league`)."""
    from train.rllib import league

    return league.run(args)


def export(out: Path) -> None:
    """Write the run's portable policy files, naming each."""
    for path in export_all(out):
        print(f"portable policy: {path}")
