"""Self-play training on DrubbleVolley-v0 and DrubbleDouble-v0 (``python -m train selfplay``).

    python -m train selfplay train --timesteps 200000 --out runs/volley_selfplay
    python -m train selfplay train --warm-start computer --normalize --net-arch 256,256 \
        --log-std-init -2 --points-to-win 1 --timesteps 0 --out runs/clone
    python -m train selfplay benchmark --policy runs/volley_selfplay --serves 100
    python -m train selfplay snapshots --policy runs/volley_selfplay --serves 100 --every 10
    python -m train selfplay select --policy runs/volley_selfplay --serves 100 --every 5
    python -m train selfplay benchmark --policy runs/volley_selfplay --serves 100 --which best
    python -m train selfplay computer --serves 100
    python -m train selfplay train --env DrubbleDouble-v0 --computer-share 1 --out runs/double
    python -m train selfplay double-benchmark --policy runs/double --seeds 20 --self-partner

``train``: SB3 PPO against a pool of its own past snapshots (the Volley opponent or the
Double partner), on one native vector env. The pool starts with the untrained policy;
every ``--join-every`` PPO updates the latest policy is saved into ``<out>/pool/`` and
joins the pool. Each episode of each env is played against the computer player (at the
``--computer-share``, which may change linearly to ``--computer-share-end``) or one of
the pool's policies picked for the rollout (:class:`BatchPoolOpponents`). The run folder
holds ``model.zip``, ``run.json`` and ``pool/snapshot_<k>.zip`` (with ``--normalize``,
``vecnormalize.pkl`` and ``pool/snapshot_<k>.pkl``, the statistics each snapshot was
trained with). ``--warm-start computer`` first clones the computer player into the policy
(:mod:`train.selfplay.warmstart`: behaviour cloning with DAgger), which then starts the pool;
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

import json
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from drubble_gym.controllers.policy import PolicyController
from train.evaluation.matches import play_points
from train.profiles.players import DOUBLE_ID, ENV_ID, computer_for
from train.runs.folder import folder_entries, undo_new_run, write_run
from train.runs.lock import RunLock
from train.selfplay.pool import BatchPoolOpponents, check_share

#: what a self-play run writes into its folder while it trains
RUN_ARTEFACTS = ("pool", "model.zip", "vecnormalize.pkl", "run.json")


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


class PoolTraining:
    """What the pool's callback works on while PPO trains: the model, its pool and the
    opponents drawn from it, the computer anchor, the tally and the log."""

    def __init__(self, out: Path, model: Any, pool: list[Path], opponents: BatchPoolOpponents,
                 adapter: Any, anchor: Any, actor_params: list[Any]) -> None:
        self.out, self.model, self.pool = out, model, pool
        self.opponents, self.adapter, self.anchor = opponents, adapter, anchor
        self.actor_params = actor_params
        self.anchor_mse: list[float] = []
        self.log: list[dict[str, Any]] = []

    def freeze_actor(self, frozen: bool) -> None:
        for param in self.actor_params:
            param.requires_grad_(not frozen)

    def save_snapshot(self) -> None:
        """The policy now, saved (atomically, statistics first) into the pool, which it
        joins."""
        from train.sb3.checkpoints import save_model

        path = self.out / "pool" / f"snapshot_{len(self.pool)}.zip"
        save_model(self.model, path, path.with_suffix(".pkl"))
        self.pool.append(path)
        self.opponents.refresh()

    def log_row(self, minutes: float) -> dict[str, Any]:
        """The log's row now: timesteps, minutes, the computer's share, the tally since the
        last row, the last PPO update's statistics and the anchor's mean MSE."""
        opponents, model = self.opponents, self.model
        row = {"timesteps": int(model.num_timesteps), "minutes": round(minutes, 2),
               "computer_share": round(opponents.computer_share, 3), **{
                   f"{k}_{m}": v for k, t in self.adapter.tally.items() for m, v in t.items()
                   if v}}
        # the last PPO update's statistics (SB3's logger keeps them until its dump)
        for key in ("approx_kl", "clip_fraction", "explained_variance", "std"):
            value = model.logger.name_to_value.get(f"train/{key}")
            if value is not None:
                row[key] = round(float(value), 4)
        if self.anchor_mse:
            row["anchor_mse"] = round(float(np.mean(self.anchor_mse)), 5)
            self.anchor_mse.clear()
        self.adapter.tally = _new_tally()
        return row


class JoinPool(BaseCallback):
    """The pool's side of PPO: after every ``join_every`` updates the policy joins the
    pool (else the opponents are redrawn from it), the computer's share moves linearly
    to ``share_end``, the actor is frozen for the first ``value_warmup_updates``, the
    anchor fits before each rollout, a log row every ``log_every`` updates; the
    training stops after ``max_minutes`` of wall-clock."""

    def __init__(self, state: PoolTraining, *, timesteps: int, join_every: int,
                 log_every: int, share_start: float, share_end: float,
                 value_warmup_updates: int, max_minutes: float | None) -> None:
        super().__init__()
        self.state, self.timesteps = state, timesteps
        self.join_every, self.log_every = join_every, log_every
        self.share_start, self.share_end = share_start, share_end
        self.value_warmup_updates, self.max_minutes = value_warmup_updates, max_minutes
        self.updates = 0
        self.t0 = time.perf_counter()

    def _minutes(self) -> float:
        return (time.perf_counter() - self.t0) / 60.0

    def _on_step(self) -> bool:
        return self.max_minutes is None or self._minutes() < self.max_minutes

    def _on_training_start(self) -> None:
        self.t0 = time.perf_counter()
        self.state.freeze_actor(self.value_warmup_updates > 0)

    def _on_rollout_start(self) -> None:
        # after the previous PPO update: the anchor's steps on that rollout
        anchor = self.state.anchor
        if anchor is not None and self.updates > self.value_warmup_updates:
            self.state.anchor_mse.append(anchor.fit())

    def _on_rollout_end(self) -> None:
        state = self.state
        self.updates += 1
        if self.updates == self.value_warmup_updates + 1:
            state.freeze_actor(False)
        if state.anchor is not None:
            state.anchor.remember(self.model.rollout_buffer.observations)
        frac = min(1.0, self.model.num_timesteps / self.timesteps)
        state.opponents.computer_share = (self.share_start
                                          + frac * (self.share_end - self.share_start))
        if self.updates % self.join_every == 0:
            state.save_snapshot()
        else:
            state.opponents.refresh()
        if self.updates % self.log_every == 0:
            row = state.log_row(self._minutes())
            state.log.append(row)
            print(json.dumps(row), flush=True)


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
    (:func:`train.selfplay.warmstart.warm_start`: ``bc_samples`` expert steps with action noise
    ``bc_noise``, then ``dagger_rounds`` DAgger rounds of as many steps, ``bc_epochs``
    epochs per fit, each round also ``bc_other_players`` (random, zero, self) as the other
    player; with ``normalize`` the expert data sets the observation statistics, frozen),
    plays the clone against the computer on ``bc_eval_serves`` serves from each side, and
    starts the pool with it; ``run.json`` records both under ``warm_start``. A run folder
    as ``warm_start`` starts from its policy instead
    (:func:`train.selfplay.warmstart.load_warm_start`, the same ``net_arch``). During the
    first ``value_warmup_updates`` PPO updates the actor (and ``log_std``) is frozen, so
    that only the critic learns the clone's returns. ``timesteps=0`` stops after the warm
    start. With ``bc_anchor_steps``, after each PPO update the actor takes that many Adam
    steps (PPO's ``learning_rate``) of the MSE to the computer player's actions on 4096
    observations of the rollout (:class:`train.selfplay.warmstart.ComputerAnchor`), which keeps it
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
        computer_for(env_id, expert_settings)  # raises for a setting it does not take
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
    from stable_baselines3.common.vec_env import VecNormalize

    from train.sb3.checkpoints import save_model
    from train.selfplay import warmstart

    if max_minutes is not None and not max_minutes > 0:
        raise ValueError(f"max_minutes must be positive, got {max_minutes}")
    share_end = computer_share if computer_share_end is None else computer_share_end
    check_share(share_end, "computer")
    torch.set_num_threads(1)
    numba.set_num_threads(1)
    (out / "pool").mkdir(exist_ok=True)
    pool: list[Path] = []
    # one computer player (it acts on each observation alone) for all that need it
    needs_computer = (max(computer_share, share_end) > 0.0 or warm_start == "computer"
                      or bc_anchor_steps > 0)
    computer = computer_for(env_id) if needs_computer else None
    # the player cloned and anchored to: the computer, or the computer with other settings
    expert = computer_for(env_id, expert_settings) if expert_settings else computer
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
    state = PoolTraining(out, model, pool, opponents, adapter, anchor, actor_params)
    state.save_snapshot()
    join = JoinPool(state, timesteps=timesteps, join_every=join_every, log_every=log_every,
                    share_start=computer_share, share_end=share_end,
                    value_warmup_updates=value_warmup_updates, max_minutes=max_minutes)
    env.seed(seed)
    t0 = time.perf_counter()
    model.learn(total_timesteps=timesteps, callback=join)
    log = state.log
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
