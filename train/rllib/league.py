"""League self-play on Volley with Ray RLlib (new API stack), through the PettingZoo form.

``python -m train --backend rllib --self-play --env DrubbleVolley-v0`` trains RLlib's
PPO on ``drubble_gym.multiagent.volley_v0`` wrapped in RLlib's
``ParallelPettingZooEnv``, with the settings of ``train/hyperparams/rllib_league.yml``
(:func:`league_settings`), and leaves in ``--out`` (default
``runs/rllib-league-DrubbleVolley-v0``):

    run.json            backend ``rllib-league``, env id, settings, seed, the observation
                        statistics, env steps and training seconds so far
    checkpoints/        ``algo.save_to_path`` folders ``iter_<n>`` (atomic, as the
                        single-agent backend's); ``latest`` names the newest
    progress.csv        per iteration: env steps, wall seconds, pool size, and the main
                        module's games won and lost against the computer and the pool
    final_eval.json     whole games to 5 against the computer player (below)
    games.md            the same as a table

The league (a ``MultiRLModule``): ``main``, the one trained module, plays both sides
(each PettingZoo agent sees its own mirrored view, own half at ``x < 0``, so no
mirroring is added here); ``computer``, the game's computer player
(``VolleyAIController``) as a non-trained RLModule that returns actions; and
``main_v<iteration>``, frozen copies of ``main`` that :class:`LeagueCallback` adds every
``snapshot_every`` iterations (``Algorithm.add_module``, the newest ``pool_max`` kept).
:class:`LeagueMapping`, the ``policy_mapping_fn``, draws per episode from its id which
side ``main`` plays and its opponent: the computer, ``main`` itself, or a snapshot.
Only ``main`` is in ``policies_to_train``.

``main`` is RLlib's default PPO module with a fixed input transform
(:class:`NormalizedPPOModule`): the observation entries that
``fixed_observation`` names (the score, in one-point training games) held at their
values, then ``(obs - mean) / std`` clipped to ±10, the statistics measured once before
training (:func:`observation_statistics`) and stored in the module, so that its
snapshots and its checkpoint play alone (the computer module sees the raw observation;
no normalizing connector sits in front of the modules).

The final evaluation plays whole games with :func:`drubble_gym.benchmark.games.match`
(the env's defaults: first to 5), ``main`` deterministic as player 0, against the
computer player at each of ``eval_levels``, on seeds ``eval_first_seed ..``; a run whose
training envs could reset with one of those seeds is refused.
"""

from __future__ import annotations

import argparse
import copy
import csv
import json
import math
import sys
import time
import zlib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from ray.rllib.algorithms.ppo.torch.default_ppo_torch_rl_module import DefaultPPOTorchRLModule
from ray.rllib.callbacks.callbacks import RLlibCallback
from ray.rllib.core.columns import Columns
from ray.rllib.core.rl_module.rl_module import RLModule

from train.rllib.backend import (
    CHECKPOINTS,
    init_ray,
    latest_checkpoint,
    read_run,
    resume_point,
    save_checkpoint,
)
from train.runs.folder import atomic_write, prepare_out, write_run
from train.runs.layout import HYPERPARAMS_DIR
from train.runs.lock import RunInUseError, RunLock

SETTINGS_FILE = HYPERPARAMS_DIR / "rllib_league.yml"
BACKEND = "rllib-league"
LEAGUE_ENV_NAME = "drubble_gym_league"
AGENTS = ("player_0", "player_1")
MAIN, COMPUTER, SNAPSHOT = "main", "computer", "main_v"
OBS_CLIP = 10.0

#: ``PPOConfig.training`` arguments of an entry
PPO_KEYS = ("lr", "gamma", "lambda_", "clip_param", "vf_clip_param", "entropy_coeff",
            "num_epochs", "minibatch_size")
#: ``DefaultModelConfig`` fields of an entry
MODEL_KEYS = ("fcnet_hiddens", "fcnet_activation")
#: keys that must be whole numbers >= 1 (``eval_games`` may be 0: no evaluation)
POSITIVE_INTS = ("n_timesteps", "train_batch_size", "minibatch_size", "num_epochs",
                 "snapshot_every", "pool_max", "checkpoint_every", "stats_steps")
LEAGUE_KEYS = (*PPO_KEYS, *MODEL_KEYS, *POSITIVE_INTS, "max_minutes", "env_kwargs",
               "computer_share", "self_share", "computer_level", "eval_games",
               "eval_first_seed", "eval_levels")
OUTCOME_COLUMNS = ("won_vs_computer", "lost_vs_computer", "won_vs_pool", "lost_vs_pool",
                   "games_vs_self")


# --------------------------------------------------------------------------- settings


def league_settings(env_id: str, overrides: dict | None = None,
                    path: str | Path = SETTINGS_FILE) -> dict[str, Any]:
    """The league entry of ``env_id`` in ``path`` with ``overrides`` over it, checked.

    Every key of :data:`LEAGUE_KEYS` must be given (the file is the one owner of the
    values); an unknown key, a value out of its range or an env without an entry raise
    ``ValueError`` naming it.
    """
    import yaml

    from drubble_gym.controllers.volley_ai import VOLLEY_LEVELS

    path = Path(path)
    table = yaml.safe_load(path.read_text()) or {}
    if env_id not in table:
        raise ValueError(f"league self-play on RLlib trains {sorted(table)} "
                         f"({path.name}), not {env_id!r}")
    cfg = copy.deepcopy(table[env_id])
    cfg.update(copy.deepcopy(overrides or {}))
    unknown = sorted(set(cfg) - set(LEAGUE_KEYS))
    if unknown:
        raise ValueError(f"unknown league settings {unknown}; allowed: {sorted(LEAGUE_KEYS)}")
    missing = sorted(set(LEAGUE_KEYS) - set(cfg))
    if missing:
        raise ValueError(f"{path.name} entry {env_id!r} lacks {missing}")
    for key in POSITIVE_INTS:
        value = cfg[key]
        if isinstance(value, float) and value.is_integer():
            cfg[key] = value = int(value)
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{key} must be a whole number >= 1, got {value!r}")
    for key in ("eval_games", "eval_first_seed"):
        if isinstance(cfg[key], bool) or not isinstance(cfg[key], int) or cfg[key] < 0:
            raise ValueError(f"{key} must be a whole number >= 0, got {cfg[key]!r}")
    if cfg["minibatch_size"] > cfg["train_batch_size"]:
        raise ValueError(f"minibatch_size ({cfg['minibatch_size']}) exceeds train_batch_size "
                         f"({cfg['train_batch_size']})")
    minutes = cfg["max_minutes"]
    if minutes is not None and (isinstance(minutes, bool) or not isinstance(minutes, (int, float))
                                or not minutes > 0):
        raise ValueError(f"max_minutes must be a positive number or null, got {minutes!r}")
    for key in ("computer_share", "self_share"):
        if isinstance(cfg[key], bool) or not isinstance(cfg[key], (int, float)) \
                or not 0.0 <= cfg[key] <= 1.0:
            raise ValueError(f"{key} must be in [0, 1], got {cfg[key]!r}")
    if cfg["computer_share"] + cfg["self_share"] > 1.0:
        raise ValueError(f"computer_share + self_share must be at most 1, got "
                         f"{cfg['computer_share']} + {cfg['self_share']}")
    levels = [cfg["computer_level"], *cfg["eval_levels"]]
    bad = [lv for lv in levels if lv not in VOLLEY_LEVELS]
    if bad:
        raise ValueError(f"unknown computer level(s) {bad}; the levels are {list(VOLLEY_LEVELS)}")
    if not isinstance(cfg["env_kwargs"], dict):
        raise ValueError(f"env_kwargs must be a mapping, got {cfg['env_kwargs']!r}")
    return cfg


def training_seeds(seed: int, num_env_runners: int, num_envs_per_env_runner: int) -> range:
    """The seeds the training envs reset with first (RLlib seeds runner ``i``'s vector env
    with ``seed + i`` and Gymnasium its sub-envs consecutively; later resets draw from
    the env's own generator), and the seed of the observation statistics (``seed``)."""
    return range(seed, seed + (num_env_runners + 1) * num_envs_per_env_runner + 1)


def check_evaluation_seeds(cfg: dict, used: range) -> None:
    """``ValueError`` when the evaluation's seeds overlap the training's ``used`` ones."""
    first, last = cfg["eval_first_seed"], cfg["eval_first_seed"] + cfg["eval_games"]
    if cfg["eval_games"] and first < used.stop and used.start < last:
        raise ValueError(f"the evaluation seeds {first}..{last - 1} overlap the training seeds "
                         f"{used.start}..{used.stop - 1}: choose another --seed or "
                         f"eval_first_seed")


# --------------------------------------------------------------------------- env and modules


def create_league_env(env_config: dict):
    """Env creator registered with Ray: ``ParallelPettingZooEnv(volley_v0.parallel_env(
    **env_kwargs))`` (imported in the worker process)."""
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    from drubble_gym.multiagent import volley_v0

    return ParallelPettingZooEnv(volley_v0.parallel_env(**dict(env_config.get("env_kwargs")
                                                                or {})))


def fixed_entries(env_id: str, env_kwargs: dict) -> dict[int, float]:
    """The observation entries the policy is shown at fixed values (``fixed_observation``
    of a run with these ``env_kwargs``: the score in one-point games), by index."""
    from drubble_gym.controllers.run_files import fixed_observation

    return fixed_observation({"env_id": env_id, "env_kwargs": env_kwargs})


def observation_statistics(env_kwargs: dict, steps: int, seed: int = 0, noise: float = 0.3
                           ) -> tuple[list[float], list[float]]:
    """Mean and standard deviation of both players' observations over ``steps`` agent
    observations of the computer player against itself, each action with Gaussian noise
    of ``noise``, from ``reset(seed=seed)`` on (an entry that never varies gets std 1)."""
    from drubble_gym.controllers.volley_ai import VolleyAIController
    from drubble_gym.multiagent import volley_v0

    env = volley_v0.parallel_env(**env_kwargs)
    players = {agent: VolleyAIController() for agent in AGENTS}
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    rows: list[np.ndarray] = []
    while len(rows) < steps:
        rows.extend(obs[agent] for agent in AGENTS)
        actions = {agent: np.clip(players[agent].act(obs[agent]) + noise * rng.normal(size=4),
                                  -1.0, 1.0).astype(np.float32) for agent in AGENTS}
        obs, _, terminated, truncated, _ = env.step(actions)
        if any(terminated.values()) or any(truncated.values()):
            obs, _ = env.reset()
    env.close()
    x = np.asarray(rows[:steps], dtype=np.float64)
    mean, std = x.mean(axis=0), x.std(axis=0)
    std[std < 1e-6] = 1.0
    return mean.tolist(), std.tolist()


class NormalizedPPOModule(DefaultPPOTorchRLModule):
    """RLlib's default PPO module behind a fixed input transform: the entries of
    ``model_config["fixed"]`` (index -> value) set to their values, then ``(obs -
    obs_mean) / obs_std`` (``model_config``'s lists) clipped to ±10. The statistics are
    buffers of the module, so its state, snapshots and checkpoints carry them."""

    def setup(self) -> None:
        import torch

        super().setup()
        cfg = self.model_config
        fixed = {int(k): float(v) for k, v in (cfg.get("fixed") or {}).items()}
        self.register_buffer("obs_mean", torch.tensor(cfg["obs_mean"], dtype=torch.float32))
        self.register_buffer("obs_std", torch.tensor(cfg["obs_std"], dtype=torch.float32))
        self.register_buffer("fixed_index", torch.tensor(sorted(fixed), dtype=torch.long))
        self.register_buffer("fixed_value", torch.tensor([fixed[k] for k in sorted(fixed)],
                                                         dtype=torch.float32))

    def transform(self, obs):
        """The observations as the network sees them (class docstring)."""
        import torch

        x = obs.to(torch.float32).clone()
        if self.fixed_index.numel():
            x[..., self.fixed_index] = self.fixed_value
        return torch.clamp((x - self.obs_mean) / self.obs_std, -OBS_CLIP, OBS_CLIP)

    def _normalized(self, batch: dict) -> dict:
        return {**batch, Columns.OBS: self.transform(batch[Columns.OBS])}

    def _forward(self, batch: dict, **kwargs) -> dict:
        return super()._forward(self._normalized(batch), **kwargs)

    def _forward_train(self, batch: dict, **kwargs) -> dict:
        return super()._forward_train(self._normalized(batch), **kwargs)

    def compute_values(self, batch: dict, embeddings: Any = None):
        if embeddings is None:
            batch = self._normalized(batch)
        return super().compute_values(batch, embeddings)


class ComputerRLModule(RLModule):
    """The game's computer player (``VolleyAIController(level=model_config["level"])``)
    as an RLModule: its forward passes return the controller's action for each row of
    the observation batch (``Columns.ACTIONS``). It is never trained, has no weights
    (an empty state) and is no ``torch.nn.Module``, so that the Torch learner gives it
    no optimizer (as RLlib's heuristic example modules)."""

    def setup(self) -> None:
        from drubble_gym.controllers.volley_ai import VolleyAIController

        self.controller = VolleyAIController(level=self.model_config.get("level", "normal"))

    def _forward(self, batch: dict, **kwargs) -> dict:
        import torch

        obs = batch[Columns.OBS].detach().cpu().numpy()
        actions = np.stack([self.controller.act(o) for o in obs]).astype(np.float32)
        return {Columns.ACTIONS: torch.from_numpy(actions)}

    def _forward_train(self, batch: dict, **kwargs) -> dict:
        raise NotImplementedError("the computer player's module is not trained")

    def get_state(self, *args: Any, **kwargs: Any) -> dict:
        return {}

    def set_state(self, state: dict) -> None:
        """Nothing to set: the computer player has no weights."""

    def compile(self, *args: Any, **kwargs: Any) -> None:
        """Nothing to compile (RLlib's heuristic example modules define it too)."""


@dataclass(frozen=True)
class LeagueMapping:
    """The league's ``policy_mapping_fn``: per episode (drawn from a hash of its id, so
    both agents' calls agree) the side ``main`` plays and its opponent: ``computer`` with
    probability ``computer_share``, ``main`` with ``self_share``, else one of
    ``snapshots`` uniformly (the computer while there are none)."""

    snapshots: tuple[str, ...] = ()
    computer_share: float = 0.4
    self_share: float = 0.2

    def match(self, episode_id: str) -> tuple[int, str]:
        """``(main's side, 0 or 1; the opponent's module id)`` of the episode."""
        rng = np.random.default_rng(zlib.crc32(str(episode_id).encode()))
        side, u = int(rng.integers(2)), float(rng.random())
        if u < self.computer_share:
            return side, COMPUTER
        if u < self.computer_share + self.self_share:
            return side, MAIN
        if not self.snapshots:
            return side, COMPUTER
        return side, self.snapshots[int(rng.integers(len(self.snapshots)))]

    def __call__(self, agent_id: str, episode: Any, **kwargs: Any) -> str:
        side, opponent = self.match(episode.id_)
        return MAIN if AGENTS.index(agent_id) == side else opponent


def episode_outcome(episode: Any) -> tuple[str, float] | None:
    """``(opponent kind: "computer", "pool" or "self"; main's last reward)`` of a finished
    multi-agent episode (the last reward is the last point's: +1 won, -1 lost, 0 a time
    limit); None for an episode ``main`` did not play."""
    modules = {agent: episode.module_for(agent) for agent in AGENTS}
    mains = [agent for agent in AGENTS if modules[agent] == MAIN]
    if not mains:
        return None
    if len(mains) == 2:
        return "self", 0.0
    (agent,) = mains
    other = modules[AGENTS[1 - AGENTS.index(agent)]]
    rewards = episode.agent_episodes[agent].get_rewards()
    last = float(rewards[-1]) if len(rewards) else 0.0
    return ("computer" if other == COMPUTER else "pool"), last


class LeagueCallback(RLlibCallback):
    """Counts ``main``'s games by opponent (``env_runners/league/won_vs_computer`` ...,
    summed per iteration) and, every ``snapshot_every`` iterations, adds a frozen copy of
    ``main`` (``main_v<iteration>``) to the league, dropping the oldest beyond
    ``pool_max``; ``mapping`` (a :class:`LeagueMapping`) then samples from the new pool.
    ``iteration`` counts the iterations done (a resumed run starts from its own)."""

    def __init__(self, snapshot_every: int, pool_max: int, mapping: LeagueMapping,
                 iteration: int = 0) -> None:
        super().__init__()
        self.snapshot_every, self.pool_max = int(snapshot_every), int(pool_max)
        self.mapping = mapping
        self.iteration = int(iteration)

    def on_episode_end(self, *, episode: Any, metrics_logger: Any = None, **kwargs: Any) -> None:
        outcome = episode_outcome(episode)
        if outcome is None or metrics_logger is None:
            return
        kind, last = outcome
        if kind == "self":
            metrics_logger.log_value(("league", "games_vs_self"), 1, reduce="sum")
            return
        metrics_logger.log_value(("league", f"won_vs_{kind}"), int(last > 0), reduce="sum")
        metrics_logger.log_value(("league", f"lost_vs_{kind}"), int(last < 0), reduce="sum")

    def on_train_result(self, *, algorithm: Any, result: dict, **kwargs: Any) -> None:
        self.iteration += 1
        if self.iteration % self.snapshot_every == 0:
            self.add_snapshot(algorithm)
        result["league_pool"] = list(self.mapping.snapshots)

    def add_snapshot(self, algorithm: Any) -> str:
        """Add ``main``'s current weights to the league as a frozen module; its id."""
        from ray.rllib.core.rl_module.rl_module import RLModuleSpec

        new_id = f"{SNAPSHOT}{self.iteration:06d}"
        pool = (*self.mapping.snapshots, new_id)
        dropped, pool = pool[:-self.pool_max], pool[-self.pool_max:]
        mapping = replace(self.mapping, snapshots=pool)
        state = algorithm.learner_group.get_state(components=f"learner/rl_module/{MAIN}")
        weights = state["learner"]["rl_module"][MAIN]
        spec = RLModuleSpec.from_module(algorithm.get_module(MAIN))
        spec.inference_only = False
        algorithm.add_module(module_id=new_id, module_spec=spec,
                             new_agent_to_module_mapping_fn=mapping)
        algorithm.set_state({"learner_group": {"learner": {"rl_module": {new_id: weights}}}})
        push_to_env_runners(algorithm, (new_id,))
        for old in dropped:
            algorithm.remove_module(old, new_agent_to_module_mapping_fn=mapping)
        self.mapping = mapping
        return new_id


def push_to_env_runners(algorithm: Any, module_ids: tuple[str, ...]) -> None:
    """Copy the learner's weights of ``module_ids`` into every EnvRunner's modules.

    PPO syncs only the modules it trained (and an EnvRunner ignores weights whose
    sequence number it has already seen), so a frozen module added to the league, or
    restored from a checkpoint, would otherwise sample with the weights it was built with.
    """
    if not module_ids:
        return
    components = [f"learner/rl_module/{mid}" for mid in module_ids]
    state = algorithm.learner_group.get_state(components=components)["learner"]["rl_module"]
    weights = {mid: {k: np.asarray(v) for k, v in state[mid].items()} for mid in module_ids}

    def load(runner: Any) -> None:
        for mid, w in weights.items():
            runner.module[mid].set_state(w)

    algorithm.env_runner_group.foreach_env_runner(load, local_env_runner=True)


def main_spec(cfg: dict, stats: dict) -> Any:
    """The ``RLModuleSpec`` of ``main`` (and of its snapshots)."""
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    model = {k: cfg[k] for k in MODEL_KEYS}
    model.update(obs_mean=stats["mean"], obs_std=stats["std"],
                 fixed={str(k): v for k, v in stats["fixed"].items()})
    return RLModuleSpec(module_class=NormalizedPPOModule, model_config=model)


def build_league_config(cfg: dict, stats: dict, seed: int = 0, num_env_runners: int = 0,
                        num_envs_per_env_runner: int = 1, snapshots: tuple[str, ...] = (),
                        iteration: int = 0):
    """The ``PPOConfig`` of the league: ``main``, ``computer`` and the frozen
    ``snapshots``, :class:`LeagueMapping` as the mapping, :class:`LeagueCallback`
    (starting after ``iteration`` iterations) as the callback, only ``main`` trained."""
    from functools import partial

    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    if num_env_runners < 0:
        raise ValueError(f"num_env_runners must be >= 0, not {num_env_runners}")
    if num_envs_per_env_runner < 1:
        raise ValueError(f"num_envs_per_env_runner must be >= 1, not {num_envs_per_env_runner}")
    mapping = LeagueMapping(tuple(snapshots), float(cfg["computer_share"]),
                            float(cfg["self_share"]))
    specs = {MAIN: main_spec(cfg, stats),
             COMPUTER: RLModuleSpec(module_class=ComputerRLModule,
                                    model_config={"level": cfg["computer_level"]})}
    specs.update({sid: main_spec(cfg, stats) for sid in snapshots})
    return (
        PPOConfig()
        .environment(LEAGUE_ENV_NAME, env_config={"env_kwargs": cfg["env_kwargs"]},
                     clip_actions=True)
        .framework("torch")
        .env_runners(num_env_runners=num_env_runners,
                     num_envs_per_env_runner=num_envs_per_env_runner,
                     num_cpus_per_env_runner=1)
        .learners(num_learners=0)
        .multi_agent(policies={*specs}, policy_mapping_fn=mapping, policies_to_train=[MAIN])
        .callbacks(partial(LeagueCallback, cfg["snapshot_every"], cfg["pool_max"], mapping,
                           iteration))
        .training(train_batch_size_per_learner=cfg["train_batch_size"],
                  **{k: cfg[k] for k in PPO_KEYS})
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs=specs))
        .debugging(seed=seed, log_level="ERROR")
    )


def start_ray(address: str | None, num_cpus: int) -> None:
    """:func:`train.rllib.backend.init_ray`, and the league env registered."""
    from ray.tune.registry import register_env

    init_ray(address, num_cpus)
    register_env(LEAGUE_ENV_NAME, create_league_env)


# --------------------------------------------------------------------------- the policy


def snapshots_in(checkpoint: str | Path) -> tuple[str, ...]:
    """The frozen snapshots' module ids in an algorithm checkpoint, oldest first."""
    from ray.rllib.core import COMPONENT_LEARNER, COMPONENT_LEARNER_GROUP, COMPONENT_RL_MODULE

    folder = Path(checkpoint) / COMPONENT_LEARNER_GROUP / COMPONENT_LEARNER / COMPONENT_RL_MODULE
    return tuple(sorted(p.name for p in folder.glob(f"{SNAPSHOT}*") if p.is_dir()))


def league_controller(path: str | Path, module_id: str = MAIN):
    """A league checkpoint's module (``main`` by default; a run folder means its latest
    checkpoint) as a controller, :class:`train.rllib.backend.RLlibController` (its
    deterministic action; the module normalizes by itself)."""
    from ray.rllib.core import COMPONENT_LEARNER, COMPONENT_LEARNER_GROUP, COMPONENT_RL_MODULE
    from ray.rllib.core.rl_module.rl_module import RLModule

    from train.rllib.backend import RLlibController

    path = Path(path)
    if (path / CHECKPOINTS).is_dir():
        path = latest_checkpoint(path)
    folder = path / COMPONENT_LEARNER_GROUP / COMPONENT_LEARNER / COMPONENT_RL_MODULE / module_id
    if not folder.is_dir():
        raise ValueError(f"{path} is not a league checkpoint with module {module_id!r} "
                         f"(no {folder})")
    module = RLModule.from_checkpoint(str(folder.resolve()))
    module.eval()
    return RLlibController(module, clip=None)


def evaluate_games(controller: Any, cfg: dict) -> dict[str, dict[str, Any]]:
    """``eval_games`` whole games to 5 (``drubble_gym.benchmark.games.match``, the env's
    defaults) of ``controller`` against the computer player at each of ``eval_levels``,
    seeds ``eval_first_seed ..``; the match figures by opponent name."""
    from drubble_gym.benchmark.games import match
    from drubble_gym.controllers.volley_ai import VolleyAIController

    return {f"computer ({level})": match(controller, VolleyAIController(level=level),
                                         cfg["eval_games"], cfg["eval_first_seed"])
            for level in cfg["eval_levels"]}


def games_table(rows: dict[str, dict[str, Any]], cfg: dict) -> str:
    """The evaluation as the whole-game table of ``python -m train benchmark``."""
    from drubble_gym.benchmark.games import games_table as table

    lines = table(rows, cfg["eval_games"], cfg["eval_first_seed"])
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- training


def default_out(env_id: str) -> Path:
    """The run folder of a new league run: ``runs/rllib-league-<env id>``."""
    return Path("runs") / f"rllib-league-{env_id}"


def _resumed(args: argparse.Namespace) -> tuple[Path, dict, Path, dict]:
    """``(out, run, checkpoint, progress)`` of the league run ``--resume`` names."""
    from train.sb3.config import parse_overrides

    out = Path(args.resume)
    run = read_run(out, BACKEND, "an RLlib league run")
    if args.hyperparams:
        run["settings"] = league_settings(run["env_id"], {**run["settings"],
                                                         **parse_overrides(args.hyperparams)})
    start, done = resume_point(out)
    return out, run, start, done


def train(args: argparse.Namespace) -> int:
    """Train (or resume) the league per the parsed ``args``, the run folder locked
    meanwhile, then evaluate it (module docstring); returns the exit status."""
    import torch

    from train.sb3.config import parse_overrides

    torch.set_num_threads(max(1, int(args.threads)))
    if args.resume:
        out, run, start, done = _resumed(args)
        lock = RunLock(out).acquire()
    else:
        env_id = args.env
        cfg = league_settings(env_id, parse_overrides(args.hyperparams))
        check_evaluation_seeds(cfg, training_seeds(args.seed, args.num_env_runners,
                                                   args.num_envs_per_env_runner))
        out = Path(args.out) if args.out else default_out(env_id)
        lock, _ = prepare_out(out, BACKEND, args.overwrite)
        run = {"backend": BACKEND, "env_id": env_id, "settings": cfg, "seed": args.seed,
               "env_steps": 0, "iteration": 0, "train_s": 0.0}
        start, done = None, {"iteration": 0, "env_steps": 0}
    try:
        cfg = run["settings"]
        check_evaluation_seeds(cfg, training_seeds(run["seed"], args.num_env_runners,
                                                   args.num_envs_per_env_runner))
        if args.timesteps is not None:
            cfg["n_timesteps"] = int(args.timesteps)
        if args.max_minutes is not None:
            cfg["max_minutes"] = float(args.max_minutes)
        if "obs_stats" not in run:
            t0 = time.perf_counter()
            mean, std = observation_statistics(cfg["env_kwargs"], cfg["stats_steps"],
                                               run["seed"])
            fixed = fixed_entries(run["env_id"], cfg["env_kwargs"])
            run["obs_stats"] = {"mean": mean, "std": std, "fixed": fixed}
            print(f"observation statistics from {cfg['stats_steps']} computer-player "
                  f"observations in {time.perf_counter() - t0:.1f} s")
        run["obs_stats"]["fixed"] = {int(k): v for k, v in run["obs_stats"]["fixed"].items()}
        write_run(out, run)
        status, ckpt = _iterate(args, out, run, start, done)
        if status:
            return status
        if cfg["eval_games"]:
            _final_evaluation(out, run, ckpt)
        print(f"run folder: {out}")
        return 0
    finally:
        lock.release()


def _iterate(args: argparse.Namespace, out: Path, run: dict, start: Path | None,
             done: dict) -> tuple[int, Path]:
    """PPO iterations until ``n_timesteps`` env steps or ``max_minutes`` of training (this
    session's and the earlier ones'), one ``progress.csv`` row each, checkpoints every
    ``checkpoint_every`` and at the end (or at Ctrl-C: status 130)."""
    cfg = run["settings"]
    start_ray(args.address, max(args.num_cpus, args.num_env_runners + 1))
    snapshots = snapshots_in(start) if start is not None else ()
    config = build_league_config(cfg, run["obs_stats"], run["seed"], args.num_env_runners,
                                 args.num_envs_per_env_runner, snapshots, done["iteration"])
    algo = config.build_algo()
    if start is not None:
        algo.restore_from_path(str(start.resolve()))
        push_to_env_runners(algo, snapshots)
        print(f"resumed from {start} at {done['env_steps']} env steps, pool {list(snapshots)}")
    progress = out / "progress.csv"
    new_file = not progress.is_file()
    iteration, env_steps = done["iteration"], done["env_steps"]
    saved = iteration if start is not None else -1
    budget = math.inf if cfg["max_minutes"] is None else 60.0 * cfg["max_minutes"]
    trained_before, t0 = float(run.get("train_s", 0.0)), time.perf_counter()
    status = 0
    try:
        with open(progress, "a", newline="") as f:
            writer = csv.writer(f)
            if new_file:
                writer.writerow(["iteration", "env_steps", "time_s", "pool_size",
                                 *OUTCOME_COLUMNS, "sample_s", "learn_s"])
            while (env_steps < cfg["n_timesteps"]
                   and trained_before + time.perf_counter() - t0 < budget):
                result = algo.train()
                runners = result.get("env_runners", {})
                league = runners.get("league", {})
                iteration += 1
                env_steps += int(runners.get("num_env_steps_sampled", 0))
                timers = result.get("timers", {})
                outcomes = [_count(league.get(c)) for c in OUTCOME_COLUMNS]
                elapsed = trained_before + time.perf_counter() - t0
                writer.writerow([iteration, env_steps, round(elapsed, 2),
                                 len(result.get("league_pool", [])), *outcomes,
                                 round(float(timers.get("env_runner_sampling_timer", math.nan)), 3),
                                 round(float(timers.get("learner_update_timer", math.nan)), 3)])
                f.flush()
                print(f"iter {iteration:4d}  env steps {env_steps:8d}  pool "
                      f"{len(result.get('league_pool', [])):2d}  vs computer "
                      f"{outcomes[0]}:{outcomes[1]}  vs pool {outcomes[2]}:{outcomes[3]}")
                if iteration % cfg["checkpoint_every"] == 0:
                    _save(algo, out, run, iteration, env_steps, elapsed)
                    saved = iteration
    except KeyboardInterrupt:
        status = 130
        print("interrupted: saving a checkpoint", file=sys.stderr)
    elapsed = trained_before + time.perf_counter() - t0
    ckpt = (_save(algo, out, run, iteration, env_steps, elapsed) if iteration != saved
            else latest_checkpoint(out))
    algo.stop()
    return status, ckpt


def _count(value: Any) -> int:
    """A summed count of the results (NaN or absent when nothing was counted: 0)."""
    return int(value) if value is not None and math.isfinite(float(value)) else 0


def _save(algo: Any, out: Path, run: dict, iteration: int, env_steps: int,
          train_s: float) -> Path:
    """A checkpoint (atomic) and ``run.json`` brought up to it."""
    ckpt = save_checkpoint(algo, out, iteration, env_steps)
    run.update(env_steps=env_steps, iteration=iteration, train_s=round(train_s, 1),
               checkpoint=ckpt.name)
    write_run(out, run)
    return ckpt


def _final_evaluation(out: Path, run: dict, ckpt: Path) -> dict[str, Any]:
    """Whole games of the checkpoint's ``main`` (:func:`evaluate_games`) into
    ``final_eval.json`` and ``games.md``; returns the figures."""
    cfg = run["settings"]
    t0 = time.perf_counter()
    rows = evaluate_games(league_controller(ckpt), cfg)
    result = {"checkpoint": str(ckpt.relative_to(out)), "env_steps": run["env_steps"],
              "iteration": run["iteration"], "train_s": run["train_s"],
              "eval_s": round(time.perf_counter() - t0, 1), "against": rows}
    text = json.dumps(result, indent=2, sort_keys=True, default=float)
    atomic_write(out / "final_eval.json", lambda tmp: tmp.write_text(text))
    table = games_table(rows, cfg)
    atomic_write(out / "games.md", lambda tmp: tmp.write_text(table))
    print(table)
    return result


# --------------------------------------------------------------------------- measurement


def measure_league_sampling(cfg: dict, stats: dict, runner_counts: list[int],
                            num_envs_per_env_runner: int = 1, batch: int = 4000,
                            rounds: int = 5) -> list[dict[str, Any]]:
    """Sampled env steps per second of the league's EnvRunners for each count in
    ``runner_counts``, as :func:`train.rllib.backend.measure_sampling` times the
    single-agent ones: one algorithm per count, a warm-up sample, then ``rounds`` rounds
    in which each algorithm in turn samples ``batch`` env steps; each count's best round.
    Needs :func:`start_ray` with at least ``sum(runner_counts)`` CPUs."""
    from ray.rllib.execution.rollout_ops import synchronous_parallel_sample

    cfg = {**cfg, "train_batch_size": batch, "minibatch_size": min(cfg["minibatch_size"], batch)}
    algos = [build_league_config(cfg, stats, 0, count, num_envs_per_env_runner).build_algo()
             for count in runner_counts]
    best = [0.0] * len(algos)
    try:
        for i in range(rounds + 1):
            for k, algo in enumerate(algos):
                t0 = time.perf_counter()
                episodes = synchronous_parallel_sample(
                    worker_set=algo.env_runner_group, max_env_steps=batch,
                    _uses_new_env_runners=True)
                rate = sum(e.env_steps() for e in episodes) / (time.perf_counter() - t0)
                if i > 0:  # round 0 warms the runners up
                    best[k] = max(best[k], rate)
    finally:
        for algo in algos:
            algo.stop()
    return [{"num_env_runners": count, "env_steps_per_s": rate, "ratio": rate / best[0]}
            for count, rate in zip(runner_counts, best)]


# --------------------------------------------------------------------------- command line


def build_parser() -> argparse.ArgumentParser:
    from train.rllib.backend import add_rllib_arguments

    p = argparse.ArgumentParser(prog="python -m train --backend rllib --self-play",
                                description="League self-play PPO with RLlib on Volley "
                                            "(train/hyperparams/rllib_league.yml).")
    p.add_argument("--env", default="DrubbleVolley-v0", help="env id (default: DrubbleVolley-v0)")
    p.add_argument("--timesteps", type=int, default=None,
                   help="total env steps (setting n_timesteps)")
    p.add_argument("--max-minutes", type=float, default=None,
                   help="wall-clock budget of the training (setting max_minutes)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    p.add_argument("--out", default=None,
                   help="output folder (default: runs/rllib-league-<env id>)")
    p.add_argument("--hyperparams", nargs="+", metavar="KEY=VALUE", default=None,
                   help="override league settings, values parsed as YAML, e.g. pool_max=4")
    p.add_argument("--resume", metavar="OUT", default=None, help="continue the run in OUT")
    p.add_argument("--overwrite", action="store_true", help="replace a run already in --out")
    p.add_argument("--measure-sampling", type=int, nargs="+", metavar="N", default=None,
                   help="instead of training: sampled env steps/s of league self-play with "
                        "N env runners, for each N given (e.g. 0 1 2)")
    p.add_argument("--threads", type=int, default=1, help="torch threads of the driver")
    return add_rllib_arguments(p)


def run(args: argparse.Namespace) -> int:
    """The command: a league training, or ``--measure-sampling``; bad input raises
    ``ValueError`` (the CLI's one-line error)."""
    from train.profiles.registry import check_env_id

    check_env_id(args.env)
    for flag in ("num_env_runners", "num_cpus"):
        if getattr(args, flag) < 0:
            raise ValueError(f"--{flag.replace('_', '-')} must be >= 0")
    if args.num_envs_per_env_runner is None:  # the flag's default: one env per runner
        args.num_envs_per_env_runner = 1
    if args.num_envs_per_env_runner < 1:
        raise ValueError("--num-envs-per-env-runner must be >= 1")
    if args.timesteps is not None and args.timesteps < 1:
        raise ValueError(f"--timesteps must be >= 1, got {args.timesteps}")
    if args.max_minutes is not None and not args.max_minutes > 0:
        raise ValueError(f"--max-minutes must be positive, got {args.max_minutes}")
    try:
        if args.measure_sampling is not None:
            return _measure(args)
        return train(args)
    except RunInUseError as exc:
        raise ValueError(str(exc)) from None
    finally:
        import ray

        if ray.is_initialized():
            ray.shutdown()


def _measure(args: argparse.Namespace) -> int:
    from train.sb3.config import parse_overrides

    if min(args.measure_sampling) < 0:
        raise ValueError("--measure-sampling counts must be >= 0")
    cfg = league_settings(args.env, parse_overrides(args.hyperparams))
    mean, std = observation_statistics(cfg["env_kwargs"], cfg["stats_steps"], args.seed)
    stats = {"mean": mean, "std": std, "fixed": fixed_entries(args.env, cfg["env_kwargs"])}
    start_ray(args.address, max(args.num_cpus, sum(args.measure_sampling)))
    rows = measure_league_sampling(cfg, stats, args.measure_sampling,
                                   args.num_envs_per_env_runner)
    print(f"| env runners | sampled env steps/s (league self-play, {args.env}, "
          f"{args.num_envs_per_env_runner} env(s) per runner) | ratio to the first |")
    print("|---|---|---|")
    for row in rows:
        print(f"| {row['num_env_runners']} | {row['env_steps_per_s']:,.0f} | {row['ratio']:.2f} |")
    return 0
