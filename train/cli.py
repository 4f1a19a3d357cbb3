"""``python -m train [VERB] ...``: the one command line of the training package.

Each verb is one module that offers ``build_parser()`` (or ``parse_args(argv)``)
and ``run(args) -> int``; the module is imported only when its verb is used, so
``python -m train evaluate`` never imports Ray and ``python -m train --backend rllib``
never imports the self-play code. With no verb (or a first argument that is a
flag) the verb is ``fit``: ``python -m train --env DrubbleJuggle-v0`` trains that
env's default entry.

``fit --backend rllib`` trains with Ray RLlib instead of Stable-Baselines3 (with
``--self-play``, or on an env measured in whole games, ``DrubbleVolley-v0``, the RLlib
league: ``train/rllib/league.py``), and ``fit --self-play`` is ``selfplay train``;
``fit`` on an env whose profile trains by self-play (``DrubbleVolley-v0``,
``DrubbleDouble-v0``) runs that env's default entry, its stages in
``train/hyperparams/selfplay.yml`` (``train/selfplay/entry.py``). Input a verb refuses
(a ``ValueError``) ends the command with a one-line ``error:`` (exit status 1).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from dataclasses import dataclass

from train.profiles.registry import profile_for


@dataclass(frozen=True)
class Verb:
    """A verb of ``python -m train``: the module that parses and runs it, and its help."""

    module: str
    help: str
    #: the names of the module's parser and runner: ``<entry>build_parser``, ``<entry>run``
    entry: str = ""


VERBS: dict[str, Verb] = {
    "fit": Verb("train.pipeline", "train a policy (the default verb; --backend rllib, "
                                 "--self-play)"),
    "evaluate": Verb("train.evaluation.evaluate", "a run's return on the benchmark seeds"),
    "benchmark": Verb("train.evaluation.benchmark", "every controller on the same starts"),
    "protocol": Verb("train.evaluation.protocol", "the leaderboard's rows, one CSV each"),
    "ceiling": Verb("train.evaluation.ceiling", "the trajectory-optimization ceiling"),
    "leaderboard": Verb("train.leaderboard.page", "docs/leaderboard.md from the CSVs"),
    "selfplay": Verb("train.selfplay.cli", "self-play on Volley and Double: train, "
                                              "benchmark, select, ..."),
    "tune": Verb("train.rllib.tune", "Ray Tune ASHA sweeps"),
    "datasets": Verb("train.offline.datasets", "Minari datasets of the controllers"),
    "offline": Verb("train.offline.learn", "offline RL (d3rlpy) from a dataset"),
    "export": Verb("train.policies.export", "a run's policies as portable numpy files"),
    "ship": Verb("train.policies.ship", "a default entry's policy as its env's shipped agent"),
}

#: the trainers that ``fit`` hands a run to, by the flag (or env) that picks them
RLLIB = Verb("train.pipeline", "RLlib PPO", entry="rllib_")
RLLIB_LEAGUE = Verb("train.pipeline", "RLlib league self-play", entry="rllib_league_")
SELFPLAY_ENTRY = Verb("train.selfplay.entry", "a self-play env's default entry")


def split_verb(argv: list[str]) -> tuple[str, list[str]]:
    """The verb named by ``argv`` (``fit`` when none is) and the arguments after it."""
    if argv and argv[0] in VERBS:
        return argv[0], argv[1:]
    if argv and not argv[0].startswith("-"):
        raise SystemExit(f"error: unknown verb {argv[0]!r}; the verbs are "
                         f"{', '.join(VERBS)} (no verb: fit)")
    return "fit", argv


def trainer_for(argv: list[str]) -> tuple[Verb, list[str]]:
    """The module a ``fit`` command line trains with, and the arguments it parses."""
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--backend", choices=["sb3", "rllib"], default="sb3")
    pre.add_argument("--self-play", action="store_true")
    pre.add_argument("--env", default=None)
    known, rest = pre.parse_known_args(argv)
    games = False
    if known.env is not None:
        profile = profile_for(known.env)
        entry = profile.trainer == "selfplay" and not known.self_play
        games = profile.matches == "volley"
        rest = ["--env", known.env, *rest]
        if entry and known.backend == "sb3":  # the env's default entry: its stages
            return SELFPLAY_ENTRY, rest
    if known.backend == "rllib" and (known.self_play or games):
        return RLLIB_LEAGUE, rest
    if known.backend == "rllib":
        return RLLIB, rest
    if known.self_play:
        return VERBS["selfplay"], ["train", *rest]
    return VERBS["fit"], rest


def parse(module, argv: list[str], entry: str = "") -> argparse.Namespace:
    """``argv`` parsed by the verb module's own parser."""
    if hasattr(module, f"{entry}parse_args"):
        return getattr(module, f"{entry}parse_args")(argv)
    return getattr(module, f"{entry}build_parser")().parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in ("-h", "--help", "help") and len(argv) == 1:
        print(__doc__.strip().splitlines()[0])
        for name, verb in VERBS.items():
            print(f"  {name:12s} {verb.help}")
        print("python -m train VERB --help: that verb's flags")
        return 0
    name, rest = split_verb(argv)
    verb, rest = trainer_for(rest) if name == "fit" else (VERBS[name], rest)
    module = importlib.import_module(verb.module)
    try:
        return getattr(module, f"{verb.entry}run")(parse(module, rest, verb.entry))
    except ValueError as exc:  # bad input the verb refused: one line, no traceback
        raise SystemExit(f"error: {' '.join(str(exc).split())}") from None
