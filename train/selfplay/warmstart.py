"""Warm start of a self-play PPO policy by behaviour cloning of the computer player, with DAgger.

The Volley computer player (:class:`~drubble_gym.controllers.volley_ai.VolleyAIController`)
and the Double one are functions of a player's own observation alone, so any visited
observation can be labelled with the action the computer would take there. The warm start
fits the actor mean of an SB3 PPO ``MlpPolicy`` (the one the trainer then fine-tunes, with
its net arch and its ``VecNormalize``) to those actions by mean squared error:

1. **Expert data.** ``samples`` steps of a native vector env (``n_envs`` envs, the other
   player the computer) in which player 0 is the computer too, its actions perturbed by
   Gaussian noise of standard deviation ``expert_noise`` (clipped to ``[-1, 1]``) so that the
   data also holds states just off the computer's own path; each visited observation is
   labelled with the computer's unperturbed action. The observation statistics of this data
   become the ``VecNormalize`` statistics (mean and variance) of the PPO run, frozen there.
2. **Fit.** ``epochs`` passes of Adam (``lr``, minibatches of ``batch_size``) over the data
   (a held-out tenth is kept for the reported MSE).
3. **DAgger rounds** (``dagger_rounds``): ``samples`` steps played by the current clone (its
   mean action), each observation labelled by the computer, added to the data; refit. With
   ``other_players`` (``"random"``, ``"zero"``, ``"self"``: the clone itself) each round also
   plays ``samples // 4`` steps against (in Double: beside) each of them. The computer's
   action does not depend on the other player, the clone's may: this shows it the states
   of other players than the computer.

:func:`warm_start` returns the record the trainer stores in ``run.json``
(``warm_start``): the data size, the held-out MSE of the untrained policy and after each
fit, and the wall-clock.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from train.runs.layout import MODEL_FILE, STATS_FILE

WARM_STARTS = ("none", "computer")


def check_warm_start(warm_start: str, samples: int, dagger_rounds: int, epochs: int,
                     expert_noise: float, value_warmup_updates: int = 0) -> None:
    """Raise ``ValueError`` naming the flag for a bad warm-start setting (``warm_start``:
    ``"none"``, ``"computer"`` or a run folder holding a ``model.zip``)."""
    if str(warm_start) not in WARM_STARTS and not (Path(warm_start) / MODEL_FILE).is_file():
        raise ValueError(f"--warm-start must be one of {', '.join(WARM_STARTS)} or a run "
                         f"folder with a model.zip, got {str(warm_start)!r}")
    for flag, value, low in (("--bc-samples", samples, 1), ("--dagger-rounds", dagger_rounds, 0),
                             ("--bc-epochs", epochs, 1),
                             ("--value-warmup-updates", value_warmup_updates, 0)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
            raise ValueError(f"{flag} must be a whole number >= {low}, got {value!r}")
    if not (isinstance(expert_noise, (int, float)) and 0.0 <= expert_noise <= 1.0):
        raise ValueError(f"--bc-noise must be in [0, 1], got {expert_noise!r}")


OTHER_PLAYERS = ("game_ai", "random", "zero", "self")


def check_other_players(other_players: Any) -> None:
    """``--bc-other-players``: each one of random, zero or self (the computer is always played)."""
    for other in other_players:
        if other not in OTHER_PLAYERS[1:]:
            raise ValueError(f"--bc-other-players: each must be random, zero or self, "
                             f"got {other!r}")


class _BatchActor:
    """A batch actor (observations to actions) as a controller the vector env asks once a step."""

    acts_on_batches = True

    def __init__(self, actor: Callable[[np.ndarray], np.ndarray]) -> None:
        self.actor = actor

    def reset(self) -> None:
        pass

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.actor(np.asarray(obs, dtype=np.float32))


def vector_env(env_id: str, n_envs: int, env_kwargs: dict[str, Any],
               other: Any = "game_ai") -> Any:
    """The native vector env of ``env_id`` with ``other`` as the Volley opponent or the
    Double partner."""
    keyword = "opponent" if env_id == "DrubbleVolley-v0" else "partner"
    return gym.make_vec(env_id, num_envs=n_envs, vectorization_mode="vector_entry_point",
                        **{keyword: other}, **env_kwargs)


def collect(env_id: str, expert: Any, steps: int, n_envs: int, seed: int,
            env_kwargs: dict[str, Any] | None = None,
            actor: Callable[[np.ndarray], np.ndarray] | None = None,
            noise: float = 0.0, other: str = "game_ai") -> tuple[np.ndarray, np.ndarray]:
    """``(observations, labels)``: about ``steps`` player-0 observations (``steps // n_envs``
    vector steps) and the ``expert``'s action at each. Player 0 plays ``actor`` (a batch of
    observations to a batch of actions) or, if None, the expert itself; ``noise`` is the
    standard deviation of the Gaussian noise added to player 0's actions (then clipped);
    ``other`` is the other player (``"game_ai"``, the computer, ``"random"``, ``"zero"`` or
    ``"self"``: ``actor``, which must then be given)."""
    if steps < 1 or n_envs < 1:
        raise ValueError(f"steps and n_envs must be >= 1, got {steps} and {n_envs}")
    if other not in OTHER_PLAYERS:
        raise ValueError(f"--bc-other-players: each must be one of {', '.join(OTHER_PLAYERS)}, "
                         f"got {other!r}")
    if other == "self" and actor is None:
        raise ValueError("other='self' needs an actor")
    venv = vector_env(env_id, n_envs, dict(env_kwargs or {}),
                       _BatchActor(actor) if other == "self" else other)
    rng = np.random.default_rng(seed)
    obs, _ = venv.reset(seed=seed)
    rounds = max(1, steps // n_envs)
    observations = np.empty((rounds, n_envs, obs.shape[1]), dtype=np.float32)
    labels = np.empty((rounds, n_envs, 4), dtype=np.float32)
    for k in range(rounds):
        observations[k] = obs
        labels[k] = np.stack([expert.act(o) for o in obs])
        action = labels[k] if actor is None else actor(obs)
        if noise > 0.0:
            action = action + rng.normal(0.0, noise, action.shape)
        obs, *_ = venv.step(np.clip(action, -1.0, 1.0).astype(np.float32))
    venv.close()
    return observations.reshape(-1, obs.shape[1]), labels.reshape(-1, 4)


FROZEN_COUNT = 1e12  # a sample count that makes VecNormalize's running updates vanish


def set_obs_statistics(vecnormalize: Any, observations: np.ndarray) -> None:
    """Make ``observations``' mean and variance the ``VecNormalize``'s observation statistics,
    frozen (:func:`freeze_obs_statistics`)."""
    rms = vecnormalize.obs_rms
    rms.mean = observations.mean(axis=0).astype(np.float64)
    rms.var = observations.var(axis=0).astype(np.float64)
    freeze_obs_statistics(vecnormalize)


def freeze_obs_statistics(vecnormalize: Any) -> None:
    """Keep the ``VecNormalize``'s observation statistics where they are while it trains (its
    running mean and variance are given a sample count of ``FROZEN_COUNT``, so that the
    batches PPO adds move them by less than 1e-9 of a batch's offset); the reward
    statistics still update. A clone is fitted to fixed statistics: letting them follow the
    observations of the fine-tuning changes what the network sees."""
    vecnormalize.obs_rms.count = FROZEN_COUNT


def normalized(vecnormalize: Any, observations: np.ndarray) -> np.ndarray:
    """The observations as the policy sees them (``VecNormalize.normalize_obs``; raw if None)."""
    if vecnormalize is None:
        return np.asarray(observations, dtype=np.float32)
    return np.asarray(vecnormalize.normalize_obs(observations), dtype=np.float32)


def actor_mean(policy: Any, obs: Any) -> Any:
    """The actor's mean action (a torch tensor, unclipped) for normalized observations."""
    features = policy.extract_features(obs, policy.pi_features_extractor)
    return policy.action_net(policy.mlp_extractor.forward_actor(features))


def actor_parameters(policy: Any) -> list[Any]:
    """The parameters of the actor mean (:func:`actor_mean`): the features extractor (none in
    an ``MlpPolicy``), the actor layers and ``action_net``; not ``log_std``."""
    return (list(policy.pi_features_extractor.parameters())
            + list(policy.mlp_extractor.policy_net.parameters())
            + list(policy.action_net.parameters()))


def clone_mse(policy: Any, obs: np.ndarray, labels: np.ndarray) -> float:
    """Mean squared error of the actor's mean action, clipped to ``[-1, 1]`` as the env
    clips it, against ``labels`` on normalized observations ``obs``."""
    import torch

    with torch.no_grad():
        mean = actor_mean(policy, torch.as_tensor(obs, dtype=torch.float32)).clamp(-1.0, 1.0)
        return float(((mean - torch.as_tensor(labels)) ** 2).mean())


def fit_actor(policy: Any, obs: np.ndarray, labels: np.ndarray, epochs: int, lr: float = 1e-3,
              batch_size: int = 1024, seed: int = 0) -> float:
    """Fit the actor mean (features extractor, actor layers, ``action_net``) to ``labels``
    on normalized observations ``obs`` by MSE with Adam; returns the last epoch's mean loss.
    The critic and ``log_std`` are left as they are."""
    import torch

    optimizer = torch.optim.Adam(actor_parameters(policy), lr=lr)
    x = torch.as_tensor(obs, dtype=torch.float32)
    y = torch.as_tensor(labels, dtype=torch.float32)
    generator = torch.Generator().manual_seed(seed)
    last = float("nan")
    for epoch in range(epochs):
        # the step size falls linearly to a tenth over the epochs
        for group in optimizer.param_groups:
            group["lr"] = lr * (1.0 - 0.9 * epoch / max(1, epochs - 1))
        order = torch.randperm(len(x), generator=generator)
        total = 0.0
        for start in range(0, len(x), batch_size):
            idx = order[start:start + batch_size]
            loss = ((actor_mean(policy, x[idx]) - y[idx]) ** 2).mean()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            total += float(loss.detach()) * len(idx)
        last = total / len(x)
    return last


def clone_actor(policy: Any, vecnormalize: Any) -> Callable[[np.ndarray], np.ndarray]:
    """The policy's mean action (clipped to ``[-1, 1]``) on a batch of raw observations."""
    import torch

    def act(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            x = torch.as_tensor(normalized(vecnormalize, obs))
            return actor_mean(policy, x).clamp(-1.0, 1.0).numpy()

    return act


def warm_start(model: Any, vecnormalize: Any, env_id: str, expert: Any, *, samples: int,
               dagger_rounds: int, epochs: int, env_kwargs: dict[str, Any] | None = None,
               n_envs: int = 32, expert_noise: float = 0.1, seed: int = 0,
               lr: float = 1e-3, batch_size: int = 1024, other_players: tuple[str, ...] = (),
               log: Callable[[str], None] = print) -> dict[str, Any]:
    """Clone ``expert`` into ``model.policy``'s actor (module docstring); with a
    ``vecnormalize``, its observation statistics are set from the expert data. Returns the
    record for ``run.json``."""
    check_warm_start("computer", samples, dagger_rounds, epochs, expert_noise)
    check_other_players(other_players)
    t0 = time.perf_counter()
    policy = model.policy
    policy.set_training_mode(False)
    obs, labels = collect(env_id, expert, samples, n_envs, seed, env_kwargs, noise=expert_noise)
    if vecnormalize is not None:
        set_obs_statistics(vecnormalize, obs)
    held = np.random.default_rng(seed).random(len(obs)) < 0.1
    test_obs, test_labels = normalized(vecnormalize, obs[held]), labels[held]
    train_obs, train_labels = [obs[~held]], [labels[~held]]
    record: dict[str, Any] = {"source": "computer", "samples_per_round": samples,
                              "dagger_rounds": dagger_rounds, "epochs": epochs,
                              "expert_noise": expert_noise, "lr": lr,
                              "other_players": list(other_players),
                              "held_out": int(held.sum()),
                              "untrained_mse": round(clone_mse(policy, test_obs, test_labels), 5),
                              "rounds": []}
    for round_ in range(dagger_rounds + 1):
        row: dict[str, Any] = {"round": round_}
        if round_ > 0:
            new_obs, new_labels = collect(env_id, expert, samples, n_envs, seed + round_,
                                          env_kwargs, actor=clone_actor(policy, vecnormalize))
            for k, other in enumerate(other_players):  # a quarter as many steps each
                more_obs, more_labels = collect(
                    env_id, expert, max(1, samples // 4), n_envs, seed + 1000 * (k + 1) + round_,
                    env_kwargs, actor=clone_actor(policy, vecnormalize), other=other)
                new_obs = np.concatenate([new_obs, more_obs])
                new_labels = np.concatenate([new_labels, more_labels])
            # the clone's own states, labelled: how far it strays from the expert there
            row["own_states_mse"] = round(clone_mse(
                policy, normalized(vecnormalize, new_obs), new_labels), 5)
            train_obs.append(new_obs)
            train_labels.append(new_labels)
        x = normalized(vecnormalize, np.concatenate(train_obs))
        y = np.concatenate(train_labels)
        loss = fit_actor(policy, x, y, epochs, lr=lr, batch_size=batch_size, seed=seed + round_)
        row.update({"train_samples": int(len(x)), "train_mse": round(loss, 5),
                    "held_out_mse": round(clone_mse(policy, test_obs, test_labels), 5),
                    "minutes": round((time.perf_counter() - t0) / 60.0, 2)})
        record["rounds"].append(row)
        log(f"warm start: {row}")
    record["train_samples"] = int(sum(len(o) for o in train_obs))
    record["wall_clock_s"] = round(time.perf_counter() - t0, 1)
    return record


def load_warm_start(model: Any, vecnormalize: Any, run: Path, log_std_init: float
                    ) -> dict[str, Any]:
    """Copy the policy of the run folder ``run`` (``model.zip``, the same net arch) into
    ``model.policy``, its ``log_std`` reset to ``log_std_init``, and, with a
    ``vecnormalize``, that run's observation statistics (``vecnormalize.pkl``). Returns
    the record for ``run.json``: the source and that run's own ``warm_start`` record."""
    import torch
    from stable_baselines3 import PPO

    from drubble_gym.controllers.policy import load_vecnormalize_stats

    run = Path(run)
    source = PPO.load(str(run / MODEL_FILE), device="cpu")
    try:
        model.policy.load_state_dict(source.policy.state_dict())
    except RuntimeError as exc:
        raise ValueError(f"--warm-start {run}: its policy does not match this run's net arch "
                         f"({exc})") from exc
    with torch.no_grad():
        model.policy.log_std.fill_(float(log_std_init))
    if vecnormalize is not None:
        stats = load_vecnormalize_stats(run / STATS_FILE)
        vecnormalize.obs_rms = stats.obs_rms.copy()
        freeze_obs_statistics(vecnormalize)
    record: dict[str, Any] = {"source": "run", "from": str(run)}
    try:
        earlier = json.loads((run / "run.json").read_text()).get("warm_start")
    except (OSError, ValueError):
        earlier = None
    if earlier:
        record["run_warm_start"] = earlier
    return record


class ComputerAnchor:
    """Keeps a fine-tuned actor near the computer player: :meth:`remember` keeps (at most
    ``samples`` of) a rollout's normalized observations, labelled with the ``expert``'s
    actions at the raw observations (``VecNormalize.unnormalize_obs``); :meth:`fit` then
    takes ``steps`` Adam steps (``lr``, minibatches of ``batch_size``) of the clone's MSE on
    them and returns the MSE before those steps (NaN before anything was remembered)."""

    def __init__(self, policy: Any, vecnormalize: Any, expert: Any, steps: int,
                 lr: float = 3e-5, batch_size: int = 512, samples: int = 4096,
                 seed: int = 0) -> None:
        import torch

        if not (isinstance(steps, int) and steps >= 1):
            raise ValueError(f"--bc-anchor-steps must be a whole number >= 1, got {steps!r}")
        self.policy, self.vecnormalize, self.expert = policy, vecnormalize, expert
        self.steps, self.batch_size, self.samples = steps, batch_size, samples
        self.optimizer = torch.optim.Adam(actor_parameters(policy), lr=lr)
        self.rng = np.random.default_rng(seed)
        self.obs: np.ndarray | None = None
        self.labels: np.ndarray | None = None

    def remember(self, normalized_obs: np.ndarray) -> None:
        flat = np.asarray(normalized_obs, dtype=np.float32).reshape(-1, normalized_obs.shape[-1])
        pick = self.rng.choice(len(flat), min(self.samples, len(flat)), replace=False)
        self.obs = flat[pick]
        raw = (self.obs if self.vecnormalize is None
               else self.vecnormalize.unnormalize_obs(self.obs))
        self.labels = np.stack([self.expert.act(o) for o in raw]).astype(np.float32)

    def fit(self) -> float:
        import torch

        if self.obs is None:
            return float("nan")
        before = clone_mse(self.policy, self.obs, self.labels)
        x, y = torch.as_tensor(self.obs), torch.as_tensor(self.labels)
        for _ in range(self.steps):
            idx = torch.as_tensor(self.rng.integers(0, len(x), self.batch_size))
            loss = ((actor_mean(self.policy, x[idx]) - y[idx]) ** 2).mean()
            self.optimizer.zero_grad()
            loss.backward()
            self.optimizer.step()
        return before
