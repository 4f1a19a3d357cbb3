"""Self-play training and the benchmarks for DrubbleVolley-v0 and DrubbleDouble-v0.

    python -m train.selfplay train --timesteps 200000 --out runs/volley_selfplay
    python -m train.selfplay train --warm-start computer --normalize --net-arch 256,256 \
        --log-std-init -2 --points-to-win 1 --timesteps 0 --out runs/clone
    python -m train.selfplay benchmark --policy runs/volley_selfplay --serves 100
    python -m train.selfplay snapshots --policy runs/volley_selfplay --serves 100 --every 10
    python -m train.selfplay select --policy runs/volley_selfplay --serves 100 --every 5
    python -m train.selfplay benchmark --policy runs/volley_selfplay --serves 100 --which best
    python -m train.selfplay computer --serves 100
    python -m train.selfplay train --env DrubbleDouble-v0 --computer-share 1 --out runs/double
    python -m train.selfplay double-benchmark --policy runs/double --seeds 20 --self-partner

``train``: SB3 PPO against a pool of its own past snapshots (the Volley opponent or the
Double partner), on one native vector env. The pool starts with the untrained policy;
every ``--join-every`` PPO updates the latest policy is saved into ``<out>/pool/`` and
joins the pool. Each episode of each env is played against the computer player (at the
``--computer-share``, which may change linearly to ``--computer-share-end``) or one of
the pool's policies picked for the rollout (:class:`BatchPoolOpponents`). The run folder
holds ``model.zip``, ``run.json`` and ``pool/snapshot_<k>.zip`` (with ``--normalize``,
``vecnormalize.pkl`` and ``pool/snapshot_<k>.pkl``, the statistics each snapshot was
trained with). ``--warm-start computer`` first clones the computer player into the policy
(:mod:`train.warmstart`: behaviour cloning with DAgger), which then starts the pool;
``--warm-start RUN`` starts from an earlier run's policy.

``benchmark``: points a Volley policy wins over ``--serves`` serves from each side (one
point per episode: ``points_to_win=1``, seeds ``0..serves-1``) against the computer
player, a random and a zero opponent, and a round-robin of the pool's snapshots with Elo
ratings (``elo.md`` and ``elo.png`` in the run).

``snapshots``: every ``--every``-th snapshot of a Volley run's pool and its final policy
against the computer player, as ``benchmark`` plays it.

``select``: the same on seeds the benchmark does not play (``--first-seed``, default
1000); the policy with the largest share of the decided points becomes the run's
``best_model.zip``, which ``benchmark --which best`` plays on the benchmark's seeds.

``computer``: the Volley computer player against itself: points won by the server and by
player 0 from each serving side, and the rally lengths (seat contacts);
``--player0-settings max_send_speed=8.5`` changes player 0's settings. In ``train``,
``--expert-settings`` does the same for the computer player that is cloned and anchored to.

``double-benchmark``: Double games on fixed seeds, the computer-player pair and each
policy with the computer partner (and with itself): bounces, score and game time.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import drubble_gym  # noqa: F401
from drubble_gym.controllers.policy import PolicyController
from train.runs.folder import atomic_write, folder_entries, undo_new_run, write_run
from train.runs.lock import RunLock

ENV_ID = "DrubbleVolley-v0"
DOUBLE_ID = "DrubbleDouble-v0"
#: what a self-play run writes into its folder while it trains
RUN_ARTEFACTS = ("pool", "model.zip", "vecnormalize.pkl", "run.json")


def _check_share(computer_share: float, computer: Any) -> None:
    if not 0.0 <= computer_share <= 1.0:
        raise ValueError(f"computer_share must be in [0, 1], got {computer_share}")
    if computer_share > 0.0 and computer is None:
        raise ValueError("computer_share > 0 needs a computer controller")


def load_snapshot(path: Path) -> PolicyController:
    """A pool snapshot ``snapshot_<k>.zip`` as a controller, with the observation
    normalization it was trained with (``snapshot_<k>.pkl`` next to it) when there is one."""
    stats = Path(path).with_suffix(".pkl")
    return PolicyController(path, stats if stats.is_file() else None)


class BatchPoolOpponents:
    """The opponents of ``n_envs`` envs of one native vector env, asked for all their
    actions at once (``acts_on_batches``).

    ``refresh()`` picks at most ``slots`` policies of the pool (the newest always among
    them, the others drawn uniformly); ``redraw(envs)`` gives each of those envs, for its
    next episode, the ``computer`` with probability ``computer_share``, else one of the
    picked policies. ``act`` evaluates each policy once on the observations of the envs
    it plays (each with its own normalization statistics) and the computer env by env.
    ``reset()`` (which the vector env calls on every reset, full or partial) only makes
    the first draw: the trainer redraws the envs whose episode ended."""

    acts_on_batches = True

    def __init__(self, n_envs: int, pool: list[Path], seed: int = 0, computer: Any = None,
                 computer_share: float = 0.0, slots: int = 4) -> None:
        _check_share(computer_share, computer)
        if not (isinstance(slots, int) and slots >= 1):
            raise ValueError(f"slots must be a whole number >= 1, got {slots!r}")
        self.n_envs = int(n_envs)
        self.pool = pool
        self.rng = np.random.default_rng(seed)
        self.computer = computer
        self.computer_share = float(computer_share)
        self.slots = slots
        self._loaded: dict[Path, PolicyController] = {}
        self.picked: list[PolicyController] = []
        self.assignment = np.full(self.n_envs, -2, dtype=np.int64)  # -1: computer, -2: none

    def refresh(self) -> None:
        newest = self.pool[-1]
        others = self.pool[:-1]
        k = min(self.slots - 1, len(others))
        chosen = [newest] + [others[i] for i in self.rng.choice(len(others), k, replace=False)]
        for path in chosen:
            if path not in self._loaded:
                self._loaded[path] = load_snapshot(path)
        self.picked = [self._loaded[p] for p in chosen]
        # envs keep their slot index; an index past the new list is redrawn
        stale = np.flatnonzero(self.assignment >= len(self.picked))
        if stale.size:
            self.redraw(stale)

    def redraw(self, envs: Any) -> None:
        if not self.picked:
            self.refresh()
        envs = np.asarray(envs, dtype=np.int64)
        computer = self.rng.random(envs.size) < self.computer_share
        slot = self.rng.integers(0, len(self.picked), envs.size)
        self.assignment[envs] = np.where(computer, -1, slot)

    def is_computer(self) -> np.ndarray:
        """Which envs play the computer this episode (bool per env)."""
        return self.assignment == -1

    def reset(self) -> None:
        if (self.assignment == -2).any():
            self.redraw(np.flatnonzero(self.assignment == -2))

    def act(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float32)
        actions = np.zeros((obs.shape[0], 4), dtype=np.float64)
        self.reset()  # draws for any env not drawn yet
        for k in np.unique(self.assignment):
            envs = np.flatnonzero(self.assignment == k)
            if k == -1:
                for i in envs:
                    actions[i] = self.computer.act(obs[i])
            else:
                actions[envs] = self.picked[k].act(obs[envs])
        return actions


def parse_settings(text: str) -> dict[str, float]:
    """``"name=value,name=value"`` (the ``--expert-settings`` and ``--player0-settings``
    flags) as a dict of floats; raises ``ValueError`` for an item that is not
    ``name=number``."""
    settings: dict[str, float] = {}
    for item in (part.strip() for part in text.split(",")):
        if not item:
            continue
        name, sep, value = item.partition("=")
        try:
            number = float(value)
        except ValueError:
            number = math.nan
        if not sep or not name.strip() or not math.isfinite(number):
            raise ValueError(f"a computer-player setting must be name=number, got {item!r}")
        settings[name.strip()] = number
    return settings


def _settings_argument(text: str) -> dict[str, float]:
    try:
        return parse_settings(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def _computer_for(env_id: str, settings: dict[str, float] | None = None,
                  flag: str = "--expert-settings", env_kwargs: dict | None = None) -> Any:
    """The computer player of ``env_id`` (made with ``env_kwargs``) with keyword
    ``settings`` (e.g. ``{"max_send_speed": 8.5}``); a setting it does not take raises
    ``ValueError`` naming ``flag``."""
    from drubble_gym.controllers.volley_ai import DoubleAIController, VolleyAIController

    kwargs = dict(env_kwargs or {})
    cls, env = ((DoubleAIController, gym.make(DOUBLE_ID, partner="zero", **kwargs))
                if env_id == DOUBLE_ID
                else (VolleyAIController, gym.make(ENV_ID, opponent="zero", **kwargs)))
    try:
        return cls.from_env(env, **(settings or {}))
    except TypeError as err:
        raise ValueError(f"{flag}: {cls.__name__} has no such setting ({err})") from None


class _InfoKeeper(gym.vector.VectorWrapper):
    """A vector env that keeps the info dict of its last step (``last_info``)."""

    last_info: dict[str, Any] = {}

    def step(self, actions: Any):
        result = self.env.step(actions)
        self.last_info = result[4]
        return result


def _tallying_vec_env(venv: Any, opponents: BatchPoolOpponents, env_id: str) -> Any:
    """SB3's view of the native vector env (train.vec_env.GymVectorVecEnv) that redraws the
    opponents of the envs whose episode ended and tallies, per kind of opponent, the
    points won and lost (Volley) or the rewards (Double), and player 0's seat contacts."""
    from train.sb3.vec_env import GymVectorVecEnv

    class Tallying(GymVectorVecEnv):
        def __init__(self) -> None:
            super().__init__(_InfoKeeper(venv), info_keys=())
            self.tally = _new_tally()

        def step_wait(self):
            computer = opponents.is_computer()
            obs, rewards, dones, infos = super().step_wait()
            info = self.venv.last_info
            for name, rows in (("computer", computer), ("pool", ~computer)):
                t = self.tally[name]
                if env_id == ENV_ID:
                    t["won"] += int(np.sum(rows & (info["point_winner"] == 0)))
                    t["lost"] += int(np.sum(rows & (info["point_winner"] == 1)))
                    t["touches"] += int(np.sum(rows & info["impact"] & (info["ball"][:, 0] < 0)))
                else:
                    t["scored"] += float(np.sum(rewards[rows]))
                t["episodes"] += int(np.sum(rows & dones))
            return obs, rewards, dones, infos

        def _finish_episodes(self, obs, info, dones, infos):
            opponents.redraw(np.flatnonzero(dones))
            return super()._finish_episodes(obs, info, dones, infos)

    return Tallying()


def _new_tally() -> dict[str, dict[str, float]]:
    return {k: {"won": 0, "lost": 0, "touches": 0, "scored": 0.0, "episodes": 0}
            for k in ("computer", "pool")}


def train(out: Path, timesteps: int, n_envs: int, join_every: int, seed: int,
          computer_share: float = 0.0, max_minutes: float | None = None,
          n_steps: int = 512, *, env_id: str = ENV_ID, computer_share_end: float | None = None,
          shaping: float = 0.0, points_to_win: int | None = None, normalize: bool = False,
          slots: int = 4, batch_size: int = 256, log_every: int = 10,
          net_arch: tuple[int, ...] = (64, 64), log_std_init: float = 0.0,
          learning_rate: float = 3e-4, warm_start: str = "none", bc_samples: int = 200_000,
          dagger_rounds: int = 2, bc_epochs: int = 20, bc_noise: float = 0.1,
          bc_eval_serves: int = 20, value_warmup_updates: int = 0, n_epochs: int = 10,
          target_kl: float | None = None, bc_anchor_steps: int = 0,
          bc_other_players: tuple[str, ...] = (),
          expert_settings: dict[str, float] | None = None) -> dict[str, Any]:
    """PPO against the pool (module docstring); stops after ``timesteps`` or, if given,
    ``max_minutes`` of wall-clock, whichever comes first. Returns what ``run.json`` holds.

    All ``n_envs`` envs step in one native vector env; the opponents are a
    :class:`BatchPoolOpponents` (``slots`` policies of the pool refreshed at every
    rollout, the computer at a share going linearly from ``computer_share`` to
    ``computer_share_end`` over ``timesteps``). ``shaping`` is passed to the env
    (Double: on if nonzero), ``points_to_win`` too (Volley only). With ``normalize`` the
    observations and rewards go through SB3's ``VecNormalize`` and every snapshot is saved
    with its statistics (``snapshot_<k>.pkl``), which its copy in the pool uses.

    ``warm_start="computer"`` first clones the computer player into the policy's actor
    (:func:`train.warmstart.warm_start`: ``bc_samples`` expert steps with action noise
    ``bc_noise``, then ``dagger_rounds`` DAgger rounds of as many steps, ``bc_epochs``
    epochs per fit, each round also ``bc_other_players`` (random, zero, self) as the other
    player; with ``normalize`` the expert data sets the observation statistics, frozen),
    plays the clone against the computer on ``bc_eval_serves`` serves from each side, and
    starts the pool with it; ``run.json`` records both under ``warm_start``. A run folder
    as ``warm_start`` starts from its policy instead (:func:`train.warmstart.load_warm_start`,
    the same ``net_arch``). During the
    first ``value_warmup_updates`` PPO updates the actor (and ``log_std``) is frozen, so
    that only the critic learns the clone's returns. ``timesteps=0`` stops after the warm
    start. With ``bc_anchor_steps``, after each PPO update the actor takes that many Adam
    steps (PPO's ``learning_rate``) of the MSE to the computer player's actions on 4096
    observations of the rollout (:class:`train.warmstart.ComputerAnchor`), which keeps it
    near the computer while PPO changes it. ``expert_settings`` (keywords of the computer
    player, e.g. ``{"max_send_speed": 8.5}``) change the computer player that is cloned and
    that the anchor pulls toward; the computer opponent (or partner) stays the default. A
    run that fails before it is written removes the folder it created."""
    from train.selfplay import warmstart

    warmstart.check_warm_start(warm_start, bc_samples, dagger_rounds, bc_epochs, bc_noise,
                               value_warmup_updates)
    if not (isinstance(bc_eval_serves, int) and bc_eval_serves >= 0):
        raise ValueError(f"--bc-eval-serves must be a whole number >= 0, got {bc_eval_serves!r}")
    if not (isinstance(n_epochs, int) and n_epochs >= 1):
        raise ValueError(f"--n-epochs must be a whole number >= 1, got {n_epochs!r}")
    if target_kl is not None and not target_kl > 0:
        raise ValueError(f"--target-kl must be positive, got {target_kl}")
    warmstart.check_other_players(bc_other_players)
    if not (isinstance(bc_anchor_steps, int) and bc_anchor_steps >= 0):
        raise ValueError(f"--bc-anchor-steps must be a whole number >= 0, got {bc_anchor_steps!r}")
    if not learning_rate > 0:
        raise ValueError(f"--learning-rate must be positive, got {learning_rate}")
    if not (isinstance(timesteps, int) and timesteps >= 0):
        raise ValueError(f"--timesteps must be a whole number >= 0, got {timesteps!r}")
    if env_id not in (ENV_ID, DOUBLE_ID):
        raise ValueError(f"env_id must be {ENV_ID} or {DOUBLE_ID}, got {env_id!r}")
    if expert_settings:
        if warm_start != "computer" and not bc_anchor_steps:
            raise ValueError("--expert-settings needs --warm-start computer or "
                             "--bc-anchor-steps: nothing else uses the expert")
        _computer_for(env_id, expert_settings)  # raises for a setting it does not take
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"output path {out} exists and is not a folder")
    if out.is_dir() and folder_entries(out):
        what = "holds another run" if (out / "run.json").is_file() else "is not empty"
        raise ValueError(f"output folder {out} {what}; choose another --out (a self-play run "
                         f"is never written over)")
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    lock = RunLock(out).acquire()
    try:
        return _train(out, timesteps, n_envs, join_every, seed, computer_share, max_minutes,
                      n_steps, env_id=env_id, computer_share_end=computer_share_end,
                      shaping=shaping, points_to_win=points_to_win, normalize=normalize,
                      slots=slots, batch_size=batch_size, log_every=log_every,
                      net_arch=net_arch, log_std_init=log_std_init,
                      learning_rate=learning_rate, warm_start=warm_start,
                      bc_samples=bc_samples, dagger_rounds=dagger_rounds, bc_epochs=bc_epochs,
                      bc_noise=bc_noise, bc_eval_serves=bc_eval_serves,
                      value_warmup_updates=value_warmup_updates, n_epochs=n_epochs,
                      target_kl=target_kl, bc_anchor_steps=bc_anchor_steps,
                      bc_other_players=tuple(bc_other_players),
                      expert_settings=dict(expert_settings or {}))
    except BaseException:
        if not (out / "run.json").is_file():  # a failed start leaves nothing behind
            undo_new_run(out, lock, created, RUN_ARTEFACTS)
        raise
    finally:
        lock.release()


def _train(out: Path, timesteps: int, n_envs: int, join_every: int, seed: int,
           computer_share: float, max_minutes: float | None, n_steps: int, *, env_id: str,
           computer_share_end: float | None, shaping: float, points_to_win: int | None,
           normalize: bool, slots: int, batch_size: int, log_every: int,
           net_arch: tuple[int, ...], log_std_init: float, learning_rate: float,
           warm_start: str, bc_samples: int, dagger_rounds: int, bc_epochs: int,
           bc_noise: float, bc_eval_serves: int, value_warmup_updates: int, n_epochs: int,
           target_kl: float | None, bc_anchor_steps: int,
           bc_other_players: tuple[str, ...],
           expert_settings: dict[str, float]) -> dict[str, Any]:
    import numba
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import VecNormalize

    from train.sb3.fit import save_model
    from train.selfplay import warmstart

    if max_minutes is not None and not max_minutes > 0:
        raise ValueError(f"max_minutes must be positive, got {max_minutes}")
    share_end = computer_share if computer_share_end is None else computer_share_end
    _check_share(share_end, "computer")
    torch.set_num_threads(1)
    numba.set_num_threads(1)
    (out / "pool").mkdir(exist_ok=True)
    pool: list[Path] = []
    # one computer player (it acts on each observation alone) for all that need it
    needs_computer = (max(computer_share, share_end) > 0.0 or warm_start == "computer"
                      or bc_anchor_steps > 0)
    computer = _computer_for(env_id) if needs_computer else None
    # the player cloned and anchored to: the computer, or the computer with other settings
    expert = _computer_for(env_id, expert_settings) if expert_settings else computer
    opponents = BatchPoolOpponents(n_envs, pool, seed, computer, computer_share, slots)
    env_kwargs: dict[str, Any] = {"shaping": shaping if env_id == ENV_ID else bool(shaping)}
    if points_to_win is not None:
        if env_id != ENV_ID:
            raise ValueError(f"points_to_win is a {ENV_ID} keyword")
        env_kwargs["points_to_win"] = points_to_win
    venv = warmstart.vector_env(env_id, n_envs, env_kwargs, opponents)
    adapter = _tallying_vec_env(venv, opponents, env_id)
    env = VecNormalize(adapter, gamma=0.995) if normalize else adapter
    policy_kwargs = {"net_arch": list(net_arch), "log_std_init": float(log_std_init)}
    model = PPO("MlpPolicy", env, n_steps=n_steps, batch_size=min(batch_size, n_steps * n_envs),
                gamma=0.995, seed=seed, verbose=0, device="cpu", policy_kwargs=policy_kwargs,
                learning_rate=learning_rate, n_epochs=n_epochs, target_kl=target_kl)
    log: list[dict[str, Any]] = []
    warm: dict[str, Any] | None = None
    if warm_start == "computer":
        warm = warmstart.warm_start(
            model, env if normalize else None, env_id, expert,
            samples=bc_samples, dagger_rounds=dagger_rounds, epochs=bc_epochs,
            env_kwargs=env_kwargs, n_envs=n_envs, expert_noise=bc_noise, seed=seed,
            other_players=bc_other_players)
        if bc_eval_serves and env_id == ENV_ID:
            clone = PolicyController(model, env if normalize else None)
            sides = [play_points(clone, "game_ai", bc_eval_serves, s) for s in (0, 1)]
            warm["clone_against_computer"] = {
                "serves_each_side": bc_eval_serves,
                **{k: sides[0][k] + sides[1][k] for k in ("won", "lost", "lets", "touched",
                                                          "sent_over")},
                "rally_mean": round((sides[0]["rally_mean"] + sides[1]["rally_mean"]) / 2, 2)}
            print(f"warm start: the clone against the computer: "
                  f"{warm['clone_against_computer']}", flush=True)
    elif warm_start != "none":
        warm = warmstart.load_warm_start(model, env if normalize else None, Path(warm_start),
                                         log_std_init)
    actor_params = warmstart.actor_parameters(model.policy) + [model.policy.log_std]

    anchor = (warmstart.ComputerAnchor(model.policy, env if normalize else None,
                                       expert, bc_anchor_steps,
                                       lr=learning_rate, seed=seed)
              if bc_anchor_steps else None)
    anchor_mse: list[float] = []

    def freeze_actor(frozen: bool) -> None:
        for param in actor_params:
            param.requires_grad_(not frozen)

    def save_snapshot() -> None:
        path = out / "pool" / f"snapshot_{len(pool)}.zip"
        save_model(model, path, path.with_suffix(".pkl"))  # atomically, statistics first
        pool.append(path)
        opponents.refresh()

    save_snapshot()

    class JoinPool(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.updates = 0

        def _on_step(self) -> bool:
            return max_minutes is None or time.perf_counter() - t0 < 60.0 * max_minutes

        def _on_training_start(self) -> None:
            freeze_actor(value_warmup_updates > 0)

        def _on_rollout_start(self) -> None:
            # after the previous PPO update: the anchor's steps on that rollout
            if anchor is not None and self.updates > value_warmup_updates:
                anchor_mse.append(anchor.fit())

        def _on_rollout_end(self) -> None:
            self.updates += 1
            if self.updates == value_warmup_updates + 1:
                freeze_actor(False)
            if anchor is not None:
                anchor.remember(self.model.rollout_buffer.observations)
            frac = min(1.0, self.model.num_timesteps / timesteps)
            opponents.computer_share = computer_share + frac * (share_end - computer_share)
            if self.updates % join_every == 0:
                save_snapshot()
            else:
                opponents.refresh()
            if self.updates % log_every == 0:
                row = {"timesteps": int(self.model.num_timesteps),
                       "minutes": round((time.perf_counter() - t0) / 60.0, 2),
                       "computer_share": round(opponents.computer_share, 3), **{
                           f"{k}_{m}": v for k, t in adapter.tally.items() for m, v in t.items()
                           if v}}
                # the last PPO update's statistics (SB3's logger keeps them until its dump)
                for key in ("approx_kl", "clip_fraction", "explained_variance", "std"):
                    value = self.model.logger.name_to_value.get(f"train/{key}")
                    if value is not None:
                        row[key] = round(float(value), 4)
                if anchor_mse:
                    row["anchor_mse"] = round(float(np.mean(anchor_mse)), 5)
                    anchor_mse.clear()
                log.append(row)
                print(json.dumps(row), flush=True)
                adapter.tally = _new_tally()

    env.seed(seed)
    t0 = time.perf_counter()
    model.learn(total_timesteps=timesteps, callback=JoinPool())
    save_model(model, out / "model.zip", out / "vecnormalize.pkl")
    run = {"env_id": env_id, "algo": "PPO", "self_play": True, "timesteps": timesteps,
           "timesteps_done": int(model.num_timesteps), "n_envs": n_envs,
           "join_every": join_every, "seed": seed, "n_steps": n_steps,
           "batch_size": batch_size, "computer_share": computer_share,
           "computer_share_end": share_end, "slots": slots, "env_kwargs": env_kwargs,
           "max_minutes": max_minutes, "pool": [p.name for p in pool],
           "wall_clock_s": round(time.perf_counter() - t0, 1),
           "hyperparams": {"normalize": bool(normalize), "policy_kwargs": policy_kwargs,
                           "learning_rate": learning_rate, "n_epochs": n_epochs,
                           "target_kl": target_kl, "bc_anchor_steps": bc_anchor_steps,
                           "value_warmup_updates": value_warmup_updates,
                           "expert_settings": expert_settings},
           "warm_start": warm, "log": log}
    write_run(out, run)
    print(json.dumps({k: v for k, v in run.items() if k != "log"}))
    return run


RALLY_TIME_LIMIT = 30.0  # s: DrubbleVolley-v0's default, the benchmarks' unless told
POOL_MAX = 12  # players in the benchmark's round-robin unless told (66 pairs)
POOL_SERVES = 10  # serves each way of every pair of the round-robin unless told


def _check_rally_time_limit(rally_time_limit: Any) -> str:
    """Raise ``ValueError`` unless the limit is a positive number of seconds; returns the
    suffix of the tables written with it (none for the default)."""
    if not (isinstance(rally_time_limit, (int, float)) and rally_time_limit > 0):
        raise ValueError(f"--rally-time-limit must be a positive number of seconds, "
                         f"got {rally_time_limit!r}")
    return "" if rally_time_limit == RALLY_TIME_LIMIT else f"_{rally_time_limit:g}s"


def play_points(player: Any, opponent: Any, serves: int, server: int,
                rally_time_limit: float = RALLY_TIME_LIMIT, first_seed: int = 0
                ) -> dict[str, Any]:
    """``serves`` points (seeds ``first_seed`` on) served by ``server``, each played until a
    point is won or the rally becomes a let (``rally_time_limit`` s without a point): points
    won by player 0 and by player 1, lets, the rally lengths (seat contacts), and in how
    many points player 0's seat touched the ball (``touched``) and player 0 sent the ball
    over the net (``sent_over``: the ball went from its half to the other)."""
    env = gym.make(ENV_ID, opponent=opponent, points_to_win=1,
                   rally_time_limit=rally_time_limit)
    won, lost, lets, rallies, touched, sent_over = 0, 0, 0, [], 0, 0
    for seed in range(first_seed, first_seed + serves):
        obs, _ = env.reset(seed=seed, options={"server": [server]})
        player.reset()
        rally = 0
        x = env.unwrapped.ball[0]
        touch = over = False
        while True:
            obs, r, term, trunc, info = env.step(player.act(obs))
            rally = max(rally, info["rally_hits"])
            touch |= bool(info["impact"]) and info["ball"][0] < 0.0
            over |= x < 0.0 <= info["ball"][0]
            x = info["ball"][0]
            if info["let"] or term or trunc:
                break
        won += r > 0
        lost += r < 0
        lets += r == 0
        rallies.append(rally)
        touched += touch
        sent_over += over
    return {"won": int(won), "lost": int(lost), "lets": int(lets), "served": serves,
            "rally_mean": float(np.mean(rallies)), "rally_max": int(np.max(rallies)),
            "touched": int(touched), "sent_over": int(sent_over)}


def computer(serves: int, player0_settings: dict[str, float] | None = None,
             rally_time_limit: float = RALLY_TIME_LIMIT) -> list[dict[str, Any]]:
    """The computer player against itself, ``serves`` points from each side (printed as a
    Markdown table); returns the two :func:`play_points` results. ``player0_settings``
    changes player 0's computer player (:class:`VolleyAIController` keywords, e.g.
    ``{"max_send_speed": 8.5}``); player 1 stays the default. A rally lasting
    ``rally_time_limit`` s without a point is a let."""
    player0 = _computer_for(ENV_ID, player0_settings, "--player0-settings")
    print("| server | won by player 0 | won by player 1 | won by the server | lets | "
          "mean rally (contacts) | max |")
    print("|---|---|---|---|---|---|---|")
    results = []
    for server in (0, 1):
        res = play_points(player0, _computer_for(ENV_ID), serves, server, rally_time_limit)
        by_server = res["won"] if server == 0 else res["lost"]
        print(f"| player {server} | {res['won']} | {res['lost']} | {by_server}/{serves} | "
              f"{res['lets']} | {res['rally_mean']:.1f} | {res['rally_max']} |")
        results.append(res)
    return results


def _elo(names: list[str], results: dict[tuple[int, int], float], rounds: int = 200) -> list[float]:
    """Elo ratings (mean 1000) fitted to the pairwise point shares by repeated updates."""
    ratings = np.full(len(names), 1000.0)
    for _ in range(rounds):
        for (i, j), share in results.items():
            expected = 1.0 / (1.0 + 10 ** ((ratings[j] - ratings[i]) / 400.0))
            ratings[i] += 8.0 * (share - expected)
            ratings[j] -= 8.0 * (share - expected)
    return list(ratings - ratings.mean() + 1000.0)


def _evenly_spaced(items: list[Any], most: int | None) -> list[Any]:
    """At most ``most`` of ``items``, evenly spaced, the first and last kept (all if None)."""
    if most is None or len(items) <= most:
        return list(items)
    if most < 2:
        raise ValueError(f"pool_max must be at least 2, got {most}")
    picks = np.linspace(0, len(items) - 1, most).round().astype(int)
    return [items[k] for k in sorted(set(picks.tolist()))]


def benchmark(run: Path, serves: int, pool_serves: int,
              pool_max: int | None = POOL_MAX,
              rally_time_limit: float = RALLY_TIME_LIMIT,
              which: str = "final") -> dict[str, Any]:
    """The run's final policy (``which="best"``: the one :func:`select` kept) against the
    computer player, random and zero opponents (``serves`` points from each side, seeds
    ``0..serves-1``), and the pool's round-robin (``pool_serves`` from each side a pair; at
    most ``pool_max`` players, the policy and evenly spaced snapshots, None for all) with
    Elo ratings, a rally of ``rally_time_limit`` s without a point being a let. Writes
    ``benchmark.md``, ``elo.md`` and ``elo.png`` into the run (with another limit,
    ``benchmark_<L>s.md``, ``elo_<L>s.md`` and ``elo_<L>s.png``; for the best policy,
    ``benchmark_best.md`` and so on, so that the default tables stay); returns the
    figures. The best policy is refused when its selection played any of these seeds."""
    from drubble_gym.controllers import RandomController, ZeroController

    if not (run / "model.zip").is_file():
        raise ValueError(f"{run} is not a self-play run folder (no model.zip)")
    suffix = _check_rally_time_limit(rally_time_limit)
    if pool_max is not None and pool_max < 3:
        raise ValueError(f"pool_max must be at least 3 (the pool's first and last snapshots "
                         f"and the policy), got {pool_max}")
    if which == "best":
        chosen = read_best(run)
        seen = range(chosen["first_seed"], chosen["first_seed"] + chosen["serves"])
        if seen.start < serves:
            raise ValueError(f"{run}'s best policy was selected on seeds {seen.start}.."
                             f"{seen.stop - 1}, which overlap the benchmark's 0..{serves - 1}: "
                             f"select it again with a higher --first-seed")
        suffix = "_best" + suffix
    elif which != "final":
        raise ValueError(f"which must be 'final' or 'best', not {which!r}")
    policy = PolicyController.from_run(run, which)
    lines = [f"| opponent | points won (of {2 * serves}) | lost | lets | serving | receiving "
             f"| mean rally (contacts) | touched | sent over |",
             "|---|---|---|---|---|---|---|---|---|"]
    against: dict[str, dict[str, Any]] = {}
    for name, opponent in (("computer player", "game_ai"), ("random", RandomController()),
                           ("zero", ZeroController())):
        a = play_points(policy, opponent, serves, 0, rally_time_limit)
        b = play_points(policy, opponent, serves, 1, rally_time_limit)
        won = a["won"] + b["won"]
        touched, over = a["touched"] + b["touched"], a["sent_over"] + b["sent_over"]
        against[name] = {"won": won, "lost": a["lost"] + b["lost"],
                         "lets": a["lets"] + b["lets"], "serving": a["won"],
                         "receiving": b["won"], "points": 2 * serves, "touched": touched,
                         "sent_over": over}
        lines.append(f"| {name} | {won} ({won / (2 * serves):.0%}) | {a['lost'] + b['lost']} | "
                     f"{a['lets'] + b['lets']} | {a['won']}/{serves} | {b['won']}/{serves} | "
                     f"{(a['rally_mean'] + b['rally_mean']) / 2:.1f} | {touched} | {over} |")
    (run / f"benchmark{suffix}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    picked = _evenly_spaced(_pool(run), None if pool_max is None else pool_max - 1)
    names = [p.stem for p in picked] + [which]
    players = [load_snapshot(p) for p in picked] + [policy]
    results: dict[tuple[int, int], float] = {}
    for i in range(len(players)):
        for j in range(i + 1, len(players)):
            games = [play_points(players[i], players[j], pool_serves, s, rally_time_limit)
                     for s in (0, 1)]
            results[i, j] = sum(g["won"] + 0.5 * g["lets"] for g in games) / (2 * pool_serves)
    ratings = _elo(names, results)
    if not math.isfinite(sum(ratings)):
        raise RuntimeError("non-finite Elo ratings")
    lines = ["| player | Elo |", "|---|---|"] + [f"| {n} | {r:.0f} |"
                                                 for n, r in zip(names, ratings)]
    (run / f"elo{suffix}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3))
    ax.plot(range(len(names)), ratings, "o-")
    ax.set_xticks(range(len(names)), names, rotation=45, ha="right")
    ax.set_ylabel("Elo")
    ax.set_title(f"Round-robin of the pool ({2 * pool_serves} serves a pair)")
    fig.tight_layout()
    fig.savefig(run / f"elo{suffix}.png", dpi=100)
    plt.close(fig)
    print(f"wrote {run / f'benchmark{suffix}.md'}, {run / f'elo{suffix}.md'} and "
          f"{run / f'elo{suffix}.png'}")
    return {"against": against, "elo": dict(zip(names, ratings)), "pairs": results}


def _pool(run: Path) -> list[Path]:
    """The run's pool snapshots in the order they joined."""
    return sorted((run / "pool").glob("snapshot_*.zip"), key=lambda p: int(p.stem.split("_")[1]))


def snapshots(run: Path, serves: int, every: int,
              rally_time_limit: float = RALLY_TIME_LIMIT,
              first_seed: int = 0) -> list[dict[str, Any]]:
    """Every ``every``-th snapshot of the run's pool (the first among them) and the final
    policy against the computer player, ``serves`` points served by each side (seeds
    ``first_seed`` on; 0 on, as :func:`benchmark`): how the training moved the policy's
    level. Prints a Markdown table, writes it to ``snapshots.md`` in the run (with another
    rally limit, ``snapshots_<L>s.md``; from another first seed, ``snapshots_seed<S>.md``)
    and returns the rows."""
    if not (run / "model.zip").is_file():
        raise ValueError(f"{run} is not a self-play run folder (no model.zip)")
    if not (isinstance(serves, int) and serves >= 1):
        raise ValueError(f"--serves must be a whole number >= 1, got {serves!r}")
    if not (isinstance(every, int) and every >= 1):
        raise ValueError(f"--every must be a whole number >= 1, got {every!r}")
    if not (isinstance(first_seed, int) and first_seed >= 0):
        raise ValueError(f"--first-seed must be a whole number >= 0, got {first_seed!r}")
    suffix = _check_rally_time_limit(rally_time_limit) + (f"_seed{first_seed}" if first_seed
                                                          else "")
    players = [(p.stem, p) for p in _pool(run)[::every]] + [("final", None)]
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


BEST_FILE = "best.json"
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
    if not (run / "model.zip").is_file():  # before the lock, which needs the folder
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
        model, stats = run / "model.zip", run / "vecnormalize.pkl"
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
        atomic_write(run / "best_vecnormalize.pkl", lambda t: shutil.copyfile(stats, t))
    atomic_write(run / "best_model.zip", lambda t: shutil.copyfile(model, t))
    atomic_write(run / BEST_FILE, lambda t: t.write_text(json.dumps(chosen, indent=2)))
    print(f"kept {best['player']} ({best['won']} : {best['lost']}, {best['share']:.0%} of the "
          f"decided points on seeds {first_seed}..{first_seed + serves - 1}) as "
          f"{run / 'best_model.zip'}")
    return chosen


def read_best(run: Path) -> dict[str, Any]:
    """``best.json`` of a run that :func:`select` has chosen from; ``ValueError`` when it has
    not (or the file is not one ``select`` wrote)."""
    path = Path(run) / BEST_FILE
    if not (path.is_file() and (Path(run) / "best_model.zip").is_file()):
        raise ValueError(f"{run} has no best policy: run python -m train.selfplay select "
                         f"--policy {run} first")
    try:
        chosen = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"corrupt {path}: {exc}") from exc
    if not isinstance(chosen, dict) or not {"first_seed", "serves", "player"} <= set(chosen):
        raise ValueError(f"{path} does not name a selected policy and its seeds")
    return chosen


def play_double(player: Any, partner: Any, seeds: int) -> dict[str, float]:
    """``seeds`` DrubbleDouble-v0 games (seeds ``0..seeds-1``), ``player`` as player 0 and
    ``partner`` as player 1: the mean and standard deviation of the bounces (both players'
    scored seat bounces) and of the game's score, and the mean game time (s)."""
    env = gym.make(DOUBLE_ID, partner=partner)
    step_time = env.unwrapped.task.step_time
    bounces, scores, times = [], [], []
    for seed in range(seeds):
        obs, _ = env.reset(seed=seed)
        player.reset()
        steps = 0
        while True:
            obs, _, term, trunc, info = env.step(player.act(obs))
            steps += 1
            if term or trunc:
                break
        bounces.append(info["bounces"])
        scores.append(info["score"])
        times.append(steps * step_time)
    return {"bounces": float(np.mean(bounces)), "bounces_std": float(np.std(bounces)),
            "score": float(np.mean(scores)), "score_std": float(np.std(scores)),
            "time": float(np.mean(times)), "games": seeds}


def double_benchmark(runs: list[Path], seeds: int, self_partner: bool = False
                     ) -> list[dict[str, Any]]:
    """The computer-player pair, then each run's policy with the computer partner (and,
    with ``self_partner``, with itself) on DrubbleDouble-v0's seeds ``0..seeds-1``; prints
    a Markdown table and returns its rows."""
    pairs: list[tuple[str, Any, Any]] = [("computer player", _computer_for(DOUBLE_ID), "game_ai")]
    for run in runs:
        if not (Path(run) / "model.zip").is_file():
            raise ValueError(f"{run} is not a training run folder (no model.zip)")
        pairs.append((f"{Path(run).name}", PolicyController.from_run(run), "game_ai"))
        if self_partner:
            pairs.append((f"{Path(run).name}", PolicyController.from_run(run),
                          PolicyController.from_run(run)))
    print(f"| player 0 | player 1 | bounces (mean ± sd, {seeds} games) | score (mean ± sd) "
          "| game time (s) |")
    print("|---|---|---|---|---|")
    rows = []
    for name, player, partner in pairs:
        res = play_double(player, partner, seeds)
        mate = "computer player" if partner == "game_ai" else "itself"
        print(f"| {name} | {mate} | {res['bounces']:.2f} ± {res['bounces_std']:.2f} | "
              f"{res['score']:.0f} ± {res['score_std']:.0f} | {res['time']:.1f} |")
        rows.append({"player": name, "partner": mate, **res})
    return rows


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m train selfplay",
                                     description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    t = sub.add_parser("train")
    t.add_argument("--env", choices=[ENV_ID, DOUBLE_ID], default=ENV_ID,
                   help="Volley (opponents) or Double (partners)")
    t.add_argument("--out", type=Path, default=Path("runs/volley_selfplay"))
    t.add_argument("--timesteps", type=int, default=200_000)
    t.add_argument("--n-envs", type=int, default=8)
    t.add_argument("--join-every", type=int, default=5, help="PPO updates between snapshots")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--computer-share", type=float, default=0.0,
                   help="share of episodes played against the computer player (at the start)")
    t.add_argument("--computer-share-end", type=float, default=None,
                   help="the share at the end of --timesteps (linear; default: no change)")
    t.add_argument("--max-minutes", type=float, default=None, help="wall-clock budget")
    t.add_argument("--n-steps", type=int, default=512, help="PPO rollout steps per env")
    t.add_argument("--batch-size", type=int, default=256)
    t.add_argument("--shaping", type=float, default=0.0,
                   help="DrubbleVolley-v0's shaping weight (0: the plain game)")
    t.add_argument("--points-to-win", type=int, default=None,
                   help="DrubbleVolley-v0 points per game (default: the env's 5)")
    t.add_argument("--normalize", action="store_true",
                   help="VecNormalize observations and rewards (snapshots keep their stats)")
    t.add_argument("--slots", type=int, default=4,
                   help="pool policies playing in each rollout (the newest among them)")
    t.add_argument("--net-arch", type=lambda v: tuple(int(x) for x in v.split(",")),
                   default=(64, 64), help="hidden layer sizes, e.g. 128,128")
    t.add_argument("--log-std-init", type=float, default=0.0,
                   help="initial log standard deviation of the actions")
    t.add_argument("--learning-rate", type=float, default=3e-4, help="PPO's Adam step size")
    t.add_argument("--warm-start", default="none",
                   help="'computer': clone the computer player (with DAgger) before PPO; "
                        "a run folder: start from its policy and observation statistics")
    t.add_argument("--bc-samples", type=int, default=200_000,
                   help="warm start: env steps of data per round (expert, then each DAgger)")
    t.add_argument("--dagger-rounds", type=int, default=2, help="warm start: DAgger rounds")
    t.add_argument("--bc-epochs", type=int, default=20, help="warm start: epochs per fit")
    t.add_argument("--bc-noise", type=float, default=0.1,
                   help="warm start: std of the noise on the expert's actions while collecting")
    t.add_argument("--bc-other-players", type=lambda v: tuple(x for x in v.split(",") if x),
                   default=(), help="warm start: DAgger rounds also play these (random,zero,self), "
                                    "a quarter of --bc-samples each")
    t.add_argument("--bc-eval-serves", type=int, default=20,
                   help="warm start: serves from each side the clone plays against the computer")
    t.add_argument("--n-epochs", type=int, default=10, help="PPO epochs per update")
    t.add_argument("--target-kl", type=float, default=None,
                   help="PPO stops an update's epochs once the KL to the old policy passes this")
    t.add_argument("--bc-anchor-steps", type=int, default=0,
                   help="after each PPO update, Adam steps of the actor toward the computer "
                        "player's actions on that rollout's observations (0: none)")
    t.add_argument("--expert-settings", type=_settings_argument, default={},
                   help="the computer player cloned and anchored to, with these keyword "
                        "settings (name=value,...; e.g. max_send_speed=8.5); the computer "
                        "opponent stays the default")
    t.add_argument("--value-warmup-updates", type=int, default=0,
                   help="first PPO updates with the actor frozen (only the critic learns)")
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
    e = sub.add_parser("select")
    e.add_argument("--policy", type=Path, required=True, help="the run folder")
    e.add_argument("--serves", type=int, default=100)
    e.add_argument("--every", type=int, default=5, help="every this many-th pool snapshot")
    e.add_argument("--first-seed", type=int, default=SELECT_FIRST_SEED,
                   help="the selection's seeds start here (keep them clear of the benchmark's)")
    e.add_argument("--rally-time-limit", type=float, default=RALLY_TIME_LIMIT,
                   help="s of a rally without a point before it is a let")
    n = sub.add_parser("snapshots")
    n.add_argument("--policy", type=Path, required=True, help="the run folder")
    n.add_argument("--serves", type=int, default=100)
    n.add_argument("--every", type=int, default=10, help="every this many-th pool snapshot")
    n.add_argument("--first-seed", type=int, default=0,
                   help="seeds from this one on (the benchmark's: 0), e.g. 1000 for held-out")
    n.add_argument("--rally-time-limit", type=float, default=RALLY_TIME_LIMIT,
                   help="s of a rally without a point before it is a let")
    c = sub.add_parser("computer")
    c.add_argument("--serves", type=int, default=100)
    c.add_argument("--player0-settings", type=_settings_argument, default={},
                   help="player 0's computer player with these keyword settings "
                        "(name=value,...); player 1 stays the default")
    c.add_argument("--rally-time-limit", type=float, default=RALLY_TIME_LIMIT,
                   help="s of a rally without a point before it is a let")
    d = sub.add_parser("double-benchmark")
    d.add_argument("--policy", type=Path, nargs="*", default=[],
                   help="run folders of DrubbleDouble-v0 policies")
    d.add_argument("--seeds", type=int, default=100)
    d.add_argument("--self-partner", action="store_true",
                   help="also play each policy with itself as partner")
    return parser


def run(args: argparse.Namespace) -> int:
    import torch

    torch.set_num_threads(1)  # one core each: the machine is shared
    if args.command == "train":
        train(args.out, args.timesteps, args.n_envs, args.join_every, args.seed,
              args.computer_share, args.max_minutes, args.n_steps, env_id=args.env,
              computer_share_end=args.computer_share_end, shaping=args.shaping,
              points_to_win=args.points_to_win, normalize=args.normalize, slots=args.slots,
              batch_size=args.batch_size, net_arch=args.net_arch, log_std_init=args.log_std_init,
              learning_rate=args.learning_rate, warm_start=args.warm_start,
              bc_samples=args.bc_samples, dagger_rounds=args.dagger_rounds,
              bc_epochs=args.bc_epochs, bc_noise=args.bc_noise,
              bc_eval_serves=args.bc_eval_serves,
              value_warmup_updates=args.value_warmup_updates, n_epochs=args.n_epochs,
              target_kl=args.target_kl, bc_anchor_steps=args.bc_anchor_steps,
              bc_other_players=args.bc_other_players,
              expert_settings=args.expert_settings)
    elif args.command == "benchmark":
        benchmark(args.policy, args.serves, args.pool_serves, args.pool_max,
                  args.rally_time_limit, args.which)
    elif args.command == "select":
        select(args.policy, args.serves, args.every, args.first_seed, args.rally_time_limit)
    elif args.command == "snapshots":
        snapshots(args.policy, args.serves, args.every, args.rally_time_limit,
                  args.first_seed)
    elif args.command == "double-benchmark":
        double_benchmark(args.policy, args.seeds, args.self_partner)
    else:
        computer(args.serves, args.player0_settings, args.rally_time_limit)
    return 0


