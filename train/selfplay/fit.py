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
from dataclasses import replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from drubble_gym.controllers.policy import PolicyController
from train.evaluation.matches import play_points
from train.policies.export import export_run
from train.profiles.players import ENV_ID, computer_for
from train.runs.folder import folder_entries, machine_record, undo_new_run, write_run
from train.runs.layout import ARTEFACTS, MODEL_FILE, STATS_FILE
from train.runs.lock import RunLock
from train.sb3.vec_env import GymVectorVecEnv
from train.selfplay.pool import BatchPoolOpponents, check_share
from train.selfplay.settings import SelfPlaySettings

#: what a self-play run writes into its folder while it trains
RUN_ARTEFACTS = ARTEFACTS["selfplay"]


class _InfoKeeper(gym.vector.VectorWrapper):
    """A vector env that keeps the info dict of its last step (``last_info``)."""

    last_info: dict[str, Any] = {}

    def step(self, actions: Any):
        result = self.env.step(actions)
        self.last_info = result[4]
        return result


class TallyingVecEnv(GymVectorVecEnv):
    """SB3's view of the native vector env (:class:`GymVectorVecEnv`) that redraws the
    opponents of the envs whose episode ended and tallies, per kind of opponent, the
    points won and lost (Volley) or the rewards (Double), and player 0's seat contacts."""

    def __init__(self, venv: Any, opponents: BatchPoolOpponents, env_id: str) -> None:
        super().__init__(_InfoKeeper(venv), info_keys=())
        self.opponents, self.env_id = opponents, env_id
        self.tally = _new_tally()

    def step_wait(self):
        computer = self.opponents.is_computer()
        obs, rewards, dones, infos = super().step_wait()
        info = self.venv.last_info
        for name, rows in (("computer", computer), ("pool", ~computer)):
            t = self.tally[name]
            if self.env_id == ENV_ID:
                t["won"] += int(np.sum(rows & (info["point_winner"] == 0)))
                t["lost"] += int(np.sum(rows & (info["point_winner"] == 1)))
                t["touches"] += int(np.sum(rows & info["impact"] & (info["ball"][:, 0] < 0)))
            else:
                t["scored"] += float(np.sum(rewards[rows]))
            t["episodes"] += int(np.sum(rows & dones))
        return obs, rewards, dones, infos

    def _finish_episodes(self, obs, info, dones, infos):
        self.opponents.redraw(np.flatnonzero(dones))
        return super()._finish_episodes(obs, info, dones, infos)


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


def train(out: Path, settings: SelfPlaySettings | None = None, **overrides: Any
          ) -> dict[str, Any]:
    """PPO against the pool (module docstring) with ``settings`` (any of their fields
    may be given as keywords instead, over the defaults); stops after ``timesteps`` or,
    if given, ``max_minutes`` of wall-clock, whichever comes first. Returns what
    ``run.json`` holds (:class:`SelfPlaySettings` says what each setting does)."""
    s = replace(settings or SelfPlaySettings(), **overrides)
    s.check()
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
        return _train(out, s)
    except BaseException:
        if not (out / "run.json").is_file():  # a failed start leaves nothing behind
            undo_new_run(out, lock, created, RUN_ARTEFACTS)
        raise
    finally:
        lock.release()


def _warm_start(model: Any, stats: Any, s: SelfPlaySettings, expert: Any,
                env_kwargs: dict[str, Any]) -> dict[str, Any] | None:
    """The policy's start (``s.warm_start``): the computer player cloned (and the clone
    played against it), an earlier run's policy, or none; what ``run.json`` records of it.
    ``stats`` is the VecNormalize the observations go through (None without)."""
    from train.selfplay import warmstart

    warm: dict[str, Any] | None = None
    if s.warm_start == "computer":
        warm = warmstart.warm_start(
            model, stats, s.env_id, expert,
            samples=s.bc_samples, dagger_rounds=s.dagger_rounds, epochs=s.bc_epochs,
            env_kwargs=env_kwargs, n_envs=s.n_envs, expert_noise=s.bc_noise, seed=s.seed,
            other_players=s.bc_other_players)
        if s.bc_eval_serves and s.env_id == ENV_ID:
            clone = PolicyController(model, stats)
            sides = [play_points(clone, "game_ai", s.bc_eval_serves, side) for side in (0, 1)]
            warm["clone_against_computer"] = {
                "serves_each_side": s.bc_eval_serves,
                **{k: sides[0][k] + sides[1][k] for k in ("won", "lost", "lets", "touched",
                                                          "sent_over")},
                "rally_mean": round((sides[0]["rally_mean"] + sides[1]["rally_mean"]) / 2, 2)}
            print(f"warm start: the clone against the computer: "
                  f"{warm['clone_against_computer']}", flush=True)
    elif s.warm_start != "none":
        warm = warmstart.load_warm_start(model, stats, Path(s.warm_start),
                                         s.log_std_init)
    return warm


def _train(out: Path, s: SelfPlaySettings) -> dict[str, Any]:
    """The training of :func:`train` in the (locked, empty) folder ``out``: the pool's
    players and env, the PPO model and its warm start, ``model.learn`` with the pool
    callback, then the model, ``run.json`` and the portable export; ``run.json``'s dict."""
    import numba
    import torch
    from stable_baselines3.common.vec_env import VecNormalize

    from train.sb3.checkpoints import save_model
    from train.selfplay import warmstart

    share_end = _share_end(s)
    torch.set_num_threads(1)
    numba.set_num_threads(1)
    (out / "pool").mkdir(exist_ok=True)
    pool: list[Path] = []
    computer, expert = _computer_players(s, share_end)
    opponents = BatchPoolOpponents(s.n_envs, pool, s.seed, computer, s.computer_share, s.slots)
    env_kwargs = _env_kwargs(s)
    venv = warmstart.vector_env(s.env_id, s.n_envs, env_kwargs, opponents)
    adapter = TallyingVecEnv(venv, opponents, s.env_id)
    env = VecNormalize(adapter, gamma=0.995) if s.normalize else adapter
    stats = env if s.normalize else None
    model = _ppo_model(s, env)
    warm = _warm_start(model, stats, s, expert, env_kwargs)
    actor_params = warmstart.actor_parameters(model.policy) + [model.policy.log_std]
    anchor = (warmstart.ComputerAnchor(model.policy, stats, expert, s.bc_anchor_steps,
                                       lr=s.learning_rate, seed=s.seed)
              if s.bc_anchor_steps else None)
    state = PoolTraining(out, model, pool, opponents, adapter, anchor, actor_params)
    state.save_snapshot()
    join = JoinPool(state, timesteps=s.timesteps, join_every=s.join_every, log_every=s.log_every,
                    share_start=s.computer_share, share_end=share_end,
                    value_warmup_updates=s.value_warmup_updates, max_minutes=s.max_minutes)
    env.seed(s.seed)
    t0 = time.perf_counter()
    model.learn(total_timesteps=s.timesteps, callback=join)
    save_model(model, out / MODEL_FILE, out / STATS_FILE)
    run = _run_record(s, model, share_end, env_kwargs, pool, warm, state.log,
                      time.perf_counter() - t0)
    write_run(out, run)
    print(json.dumps({k: v for k, v in run.items() if k != "log"}))
    print(f"portable policy: {export_run(out)}")
    return run


def _share_end(s: SelfPlaySettings) -> float:
    """The computer player's share at the end of the run (``ValueError`` for a bad one or
    a budget ``max_minutes`` that is not positive)."""
    if s.max_minutes is not None and not s.max_minutes > 0:
        raise ValueError(f"max_minutes must be positive, got {s.max_minutes}")
    share_end = s.computer_share if s.computer_share_end is None else s.computer_share_end
    check_share(share_end, "computer")
    return share_end


def _computer_players(s: SelfPlaySettings, share_end: float) -> tuple[Any, Any]:
    """``(computer, expert)``: one computer player (it acts on each observation alone) for
    all that need it (the pool's computer games, the warm start, the anchor; None when none
    does), and the player cloned and anchored to: the computer, or the computer with
    ``s.expert_settings``."""
    needs_computer = (max(s.computer_share, share_end) > 0.0 or s.warm_start == "computer"
                      or s.bc_anchor_steps > 0)
    computer = computer_for(s.env_id) if needs_computer else None
    expert = computer_for(s.env_id, s.expert_settings) if s.expert_settings else computer
    return computer, expert


def _env_kwargs(s: SelfPlaySettings) -> dict[str, Any]:
    """The env's keywords: Volley's shaping weight (Double's shaping on or off) and
    Volley's points per game (``ValueError`` for Double)."""
    env_kwargs: dict[str, Any] = {"shaping": s.shaping if s.env_id == ENV_ID else bool(s.shaping)}
    if s.points_to_win is not None:
        if s.env_id != ENV_ID:
            raise ValueError(f"points_to_win is a {ENV_ID} keyword")
        env_kwargs["points_to_win"] = s.points_to_win
    return env_kwargs


def _policy_kwargs(s: SelfPlaySettings) -> dict[str, Any]:
    """The PPO policy's network and initial log standard deviation."""
    return {"net_arch": list(s.net_arch), "log_std_init": float(s.log_std_init)}


def _ppo_model(s: SelfPlaySettings, env: Any) -> Any:
    """The (new, seeded) PPO model of the settings on ``env`` (γ = 0.995, on the CPU)."""
    from stable_baselines3 import PPO

    return PPO("MlpPolicy", env, n_steps=s.n_steps,
               batch_size=min(s.batch_size, s.n_steps * s.n_envs),
               gamma=0.995, seed=s.seed, verbose=0, device="cpu", policy_kwargs=_policy_kwargs(s),
               learning_rate=s.learning_rate, n_epochs=s.n_epochs, target_kl=s.target_kl)


def _run_record(s: SelfPlaySettings, model: Any, share_end: float, env_kwargs: dict[str, Any],
                pool: list[Path], warm: dict[str, Any] | None, log: list,
                wall_clock_s: float) -> dict[str, Any]:
    """What ``run.json`` holds of a finished self-play run."""
    return {"env_id": s.env_id, "algo": "PPO", "self_play": True, "timesteps": s.timesteps,
            "timesteps_done": int(model.num_timesteps), "n_envs": s.n_envs,
            "join_every": s.join_every, "seed": s.seed, "n_steps": s.n_steps,
            "batch_size": s.batch_size, "computer_share": s.computer_share,
            "computer_share_end": share_end, "slots": s.slots, "env_kwargs": env_kwargs,
            "max_minutes": s.max_minutes, "pool": [p.name for p in pool],
            "wall_clock_s": round(wall_clock_s, 1), "machine": machine_record(),
            "hyperparams": {"normalize": bool(s.normalize), "policy_kwargs": _policy_kwargs(s),
                            "learning_rate": s.learning_rate, "n_epochs": s.n_epochs,
                            "target_kl": s.target_kl, "bc_anchor_steps": s.bc_anchor_steps,
                            "value_warmup_updates": s.value_warmup_updates,
                            "expert_settings": s.expert_settings},
            "warm_start": warm, "log": log}
