"""``python -m train selfplay COMMAND``: self-play training and its measures.

``train`` (``selfplay.fit``), ``select`` and ``snapshots`` (``selfplay.select``),
``benchmark``, ``computer`` and ``double-benchmark`` (``evaluation.matches``).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from train.evaluation import matches
from train.evaluation.matches import POOL_MAX, POOL_SERVES, RALLY_TIME_LIMIT
from train.profiles.players import DOUBLE_ID, ENV_ID, parse_settings
from train.selfplay import fit, select
from train.selfplay.select import SELECT_FIRST_SEED
from train.selfplay.settings import SelfPlaySettings, settings_from_args


def _settings_argument(text: str) -> dict[str, float]:
    try:
        return parse_settings(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


#: the settings a flag left out keeps
DEFAULTS = SelfPlaySettings()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m train selfplay",
                                     description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    _train_parser(sub)
    _benchmark_parser(sub)
    _select_parser(sub)
    _snapshots_parser(sub)
    _computer_parser(sub)
    _double_benchmark_parser(sub)
    return parser


def _train_parser(sub: Any) -> None:
    """The ``train`` command's flags."""
    t = sub.add_parser("train")
    _run_flags(t)
    _rollout_flags(t)
    _warm_start_flags(t)
    _update_flags(t)


def _run_flags(t: argparse.ArgumentParser) -> None:
    """``train``: the env, the run folder, its length and seed, the snapshots' pace and the
    share of games against the computer player."""
    t.add_argument("--env", choices=[ENV_ID, DOUBLE_ID], default=ENV_ID,
                   help="Volley (opponents) or Double (partners)")
    t.add_argument("--out", type=Path, default=Path("runs/volley_selfplay"))
    t.add_argument("--timesteps", type=int, default=DEFAULTS.timesteps)
    t.add_argument("--n-envs", type=int, default=DEFAULTS.n_envs)
    t.add_argument("--join-every", type=int, default=DEFAULTS.join_every,
                   help="PPO updates between snapshots")
    t.add_argument("--seed", type=int, default=DEFAULTS.seed)
    t.add_argument("--computer-share", type=float, default=DEFAULTS.computer_share,
                   help="share of episodes played against the computer player (at the start)")
    t.add_argument("--computer-share-end", type=float, default=None,
                   help="the share at the end of --timesteps (linear; default: no change)")
    t.add_argument("--max-minutes", type=float, default=None, help="wall-clock budget")


def _rollout_flags(t: argparse.ArgumentParser) -> None:
    """``train``: the rollouts (steps, batch, the env's shaping and points, normalization,
    the pool's slots) and the policy network (layers, initial log std, step size)."""
    t.add_argument("--n-steps", type=int, default=DEFAULTS.n_steps,
                   help="PPO rollout steps per env")
    t.add_argument("--batch-size", type=int, default=DEFAULTS.batch_size)
    t.add_argument("--shaping", type=float, default=DEFAULTS.shaping,
                   help="DrubbleVolley-v0's shaping weight (0: the plain game)")
    t.add_argument("--points-to-win", type=int, default=None,
                   help="DrubbleVolley-v0 points per game (default: the env's 5)")
    t.add_argument("--normalize", action="store_true",
                   help="VecNormalize observations and rewards (snapshots keep their stats)")
    t.add_argument("--slots", type=int, default=DEFAULTS.slots,
                   help="pool policies playing in each rollout (the newest among them)")
    t.add_argument("--net-arch", type=lambda v: tuple(int(x) for x in v.split(",")),
                   default=DEFAULTS.net_arch, help="hidden layer sizes, e.g. 128,128")
    t.add_argument("--log-std-init", type=float, default=DEFAULTS.log_std_init,
                   help="initial log standard deviation of the actions")
    t.add_argument("--learning-rate", type=float, default=DEFAULTS.learning_rate,
                   help="PPO's Adam step size")


def _warm_start_flags(t: argparse.ArgumentParser) -> None:
    """``train``: the warm start (clone the computer player with DAgger, or start from a
    run)."""
    t.add_argument("--warm-start", default=DEFAULTS.warm_start,
                   help="'computer': clone the computer player (with DAgger) before PPO; "
                        "a run folder: start from its policy and observation statistics")
    t.add_argument("--bc-samples", type=int, default=DEFAULTS.bc_samples,
                   help="warm start: env steps of data per round (expert, then each DAgger)")
    t.add_argument("--dagger-rounds", type=int, default=DEFAULTS.dagger_rounds,
                   help="warm start: DAgger rounds")
    t.add_argument("--bc-epochs", type=int, default=DEFAULTS.bc_epochs,
                   help="warm start: epochs per fit")
    t.add_argument("--bc-noise", type=float, default=DEFAULTS.bc_noise,
                   help="warm start: std of the noise on the expert's actions while collecting")
    t.add_argument("--bc-other-players", type=lambda v: tuple(x for x in v.split(",") if x),
                   default=(), help="warm start: DAgger rounds also play these (random,zero,self), "
                                    "a quarter of --bc-samples each")
    t.add_argument("--bc-eval-serves", type=int, default=DEFAULTS.bc_eval_serves,
                   help="warm start: serves from each side the clone plays against the computer")


def _update_flags(t: argparse.ArgumentParser) -> None:
    """``train``: each PPO update (epochs, KL stop, the anchor toward the computer player and
    the settings of the expert cloned and anchored to, the critic-only first updates)."""
    t.add_argument("--n-epochs", type=int, default=DEFAULTS.n_epochs, help="PPO epochs per update")
    t.add_argument("--target-kl", type=float, default=None,
                   help="PPO stops an update's epochs once the KL to the old policy passes this")
    t.add_argument("--bc-anchor-steps", type=int, default=DEFAULTS.bc_anchor_steps,
                   help="after each PPO update, Adam steps of the actor toward the computer "
                        "player's actions on that rollout's observations (0: none)")
    t.add_argument("--expert-settings", type=_settings_argument, default={},
                   help="the computer player cloned and anchored to, with these keyword "
                        "settings (name=value,...; e.g. max_send_speed=8.5); the computer "
                        "opponent stays the default")
    t.add_argument("--value-warmup-updates", type=int, default=DEFAULTS.value_warmup_updates,
                   help="first PPO updates with the actor frozen (only the critic learns)")

def _benchmark_parser(sub: Any) -> None:
    """The ``benchmark`` command's flags."""
    b = sub.add_parser("benchmark")
    b.add_argument("--env", choices=[ENV_ID], default=ENV_ID, help="the only self-play env")
    b.add_argument("--policy", type=Path, required=True, help="the run folder")
    b.add_argument("--serves", type=int, default=100)
    b.add_argument("--pool-serves", type=int, default=POOL_SERVES)
    b.add_argument("--pool-max", type=int, default=POOL_MAX,
                   help="at most this many players in the round-robin (evenly spaced; "
                        "the final policy among them)")
    b.add_argument("--rally-time-limit", type=float, default=RALLY_TIME_LIMIT,
                   help="s of a rally without a point before it is a let")
    b.add_argument("--which", choices=["final", "best"], default="final",
                   help="the final policy or the one `select` kept (best_model.zip)")


def _select_parser(sub: Any) -> None:
    """The ``select`` command's flags."""
    e = sub.add_parser("select")
    e.add_argument("--policy", type=Path, required=True, help="the run folder")
    e.add_argument("--serves", type=int, default=100)
    e.add_argument("--every", type=int, default=5, help="every this many-th pool snapshot")
    e.add_argument("--first-seed", type=int, default=SELECT_FIRST_SEED,
                   help="the selection's seeds start here (keep them clear of the benchmark's)")
    e.add_argument("--rally-time-limit", type=float, default=RALLY_TIME_LIMIT,
                   help="s of a rally without a point before it is a let")


def _snapshots_parser(sub: Any) -> None:
    """The ``snapshots`` command's flags."""
    n = sub.add_parser("snapshots")
    n.add_argument("--policy", type=Path, required=True, help="the run folder")
    n.add_argument("--serves", type=int, default=100)
    n.add_argument("--every", type=int, default=10, help="every this many-th pool snapshot")
    n.add_argument("--first-seed", type=int, default=0,
                   help="seeds from this one on (the benchmark's: 0), e.g. 1000 for held-out")
    n.add_argument("--rally-time-limit", type=float, default=RALLY_TIME_LIMIT,
                   help="s of a rally without a point before it is a let")


def _computer_parser(sub: Any) -> None:
    """The ``computer`` command's flags."""
    c = sub.add_parser("computer")
    c.add_argument("--serves", type=int, default=100)
    c.add_argument("--player0-settings", type=_settings_argument, default={},
                   help="player 0's computer player with these keyword settings "
                        "(name=value,...); player 1 stays the default")
    c.add_argument("--rally-time-limit", type=float, default=RALLY_TIME_LIMIT,
                   help="s of a rally without a point before it is a let")


def _double_benchmark_parser(sub: Any) -> None:
    """The ``double-benchmark`` command's flags."""
    d = sub.add_parser("double-benchmark")
    d.add_argument("--policy", type=Path, nargs="*", default=[],
                   help="run folders of DrubbleDouble-v0 policies")
    d.add_argument("--seeds", type=int, default=100)
    d.add_argument("--self-partner", action="store_true",
                   help="also play each policy with itself as partner")


def run(args: argparse.Namespace) -> int:
    import torch

    torch.set_num_threads(1)  # one core each: the machine is shared
    if args.command == "train":
        fit.train(args.out, settings_from_args(args))
    elif args.command == "benchmark":
        matches.benchmark(args.policy, args.serves, args.pool_serves, args.pool_max,
                  args.rally_time_limit, args.which)
    elif args.command == "select":
        select.select(args.policy, args.serves, args.every, args.first_seed, args.rally_time_limit)
    elif args.command == "snapshots":
        select.snapshots(args.policy, args.serves, args.every, args.rally_time_limit,
                  args.first_seed)
    elif args.command == "double-benchmark":
        matches.double_benchmark(args.policy, args.seeds, args.self_partner)
    else:
        matches.computer(args.serves, args.player0_settings, args.rally_time_limit)
    return 0
