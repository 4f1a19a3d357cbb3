"""The callbacks of an SB3 training run, each a class of its own.

:func:`make_callbacks` assembles them for a run folder: checkpoints, the fixed-seed
evaluations (with the run's wall-clock and, optionally, the benchmark seeds), the
statistics of the best model, the mirror-symmetric policy's sync, the ``log_std``
cap and the phase timing.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, EvalCallback
from stable_baselines3.common.vec_env import sync_envs_normalization

from train.runs.folder import atomic_write
from train.runs.layout import BEST_STATS_FILE
from train.sb3.checkpoints import CKPT_PREFIX, save_checkpoint
from train.sb3.config import log_std_cap
from train.sb3.envs import eval_seeds
from train.sb3.symmetry import POLICY_NAME, MirrorSync


class PhaseTimer:
    """Wall-clock seconds of a training segment spent collecting rollouts, in the
    periodic evaluations, and in the updates between rollouts (gradient steps,
    checkpoints, logging)."""

    def __init__(self) -> None:
        self.rollout = self.evaluation = self.update = 0.0
        self.mark: float | None = None
        self.evaluation_at_mark = 0.0

    def finish(self) -> None:
        """Close the last update (the one after the last rollout)."""
        if self.mark is not None:
            self.update += time.perf_counter() - self.mark
            self.mark = None

    def as_dict(self) -> dict:
        return {"rollout_s": round(self.rollout, 3), "evaluation_s": round(self.evaluation, 3),
                "update_s": round(self.update, 3)}


def native_vector_env(venv: Any) -> tuple[Any, Any] | None:
    """``(normalize, vector_env)`` when ``venv`` is a native vector env as training builds
    it (:class:`~train.sb3.vec_env.GymVectorVecEnv`, optionally under the residual wrapper
    :class:`~train.sb3.residual.ResidualLQRVecEnvWrapper`, optionally under
    ``VecNormalize``): the ``VecNormalize`` (None without) and the Gymnasium ``VectorEnv``
    that steps as ``venv`` does. That is the adapter's vector env, and for the residual
    wrapper that vector env in :class:`~train.sb3.residual.ResidualLQRVectorWrapper` with
    the SB3 wrapper's LQR controller and scale, so that an action applies
    ``clip(lqr(obs) + scale * action)`` with LQR on the vector env's raw observations, as
    in training. None for any other ``VecEnv`` (e.g. a ``DummyVecEnv``)."""
    from stable_baselines3.common.vec_env import VecNormalize

    from train.sb3.residual import ResidualLQRVecEnvWrapper, ResidualLQRVectorWrapper
    from train.sb3.vec_env import GymVectorVecEnv

    normalize = venv if isinstance(venv, VecNormalize) else None
    inner = venv.venv if normalize is not None else venv
    if isinstance(inner, ResidualLQRVecEnvWrapper) and isinstance(inner.venv, GymVectorVecEnv):
        return normalize, ResidualLQRVectorWrapper(inner.venv.venv, inner.scale, lqr=inner.lqr)
    return (normalize, inner.venv) if isinstance(inner, GymVectorVecEnv) else None


def policy_episodes(model: Any, venv: Any, first_seed: int) -> dict[str, Any]:
    """The deterministic policy's first episode in each env of the native vector env
    ``venv`` (see :func:`native_vector_env`; residual or not), env ``i`` from seed
    ``first_seed + i``: :func:`drubble_gym.benchmark.runner.run_vector_episodes` on the
    Gymnasium vector env :func:`native_vector_env` finds, with the policy seeing the
    observations as ``venv`` gives them to it (the observation space's dtype, then
    ``VecNormalize``'s normalization with its current statistics)."""
    from drubble_gym.benchmark.runner import run_vector_episodes

    found = native_vector_env(venv)
    if found is None:
        raise TypeError(f"{type(venv).__name__} is not a native vector env (GymVectorVecEnv, "
                        "optionally under ResidualLQRVecEnvWrapper and VecNormalize)")
    normalize, vector_env = found
    actor = PolicyActor(model, normalize, vector_env.single_observation_space.dtype)
    seeds = range(first_seed, first_seed + vector_env.num_envs)
    return run_vector_episodes(vector_env, actor.act_batch, seeds, name="policy",
                               where="evaluation")


class PolicyActor:
    """The deterministic policy of an SB3 ``model`` as training's envs show it the
    observations: cast to ``dtype``, normalized with ``normalize`` (a ``VecNormalize``
    with its current statistics, or None), then predicted. ``act_batch`` for the benchmark
    runner's batched loop, ``act`` (one observation) for its :func:`run_episode`. Unlike
    ``drubble_gym.controllers.PolicyController`` it holds no entries at fixed values:
    the policy sees exactly what training's ``VecNormalize`` gives it.

    A recurrent model (``RecurrentPPO``) carries its LSTM state from call to call, one
    row per env of the batch; it starts from zeros (an episode's start, as in training)
    at the first call and after ``reset()``. The batched loop plays each env's first
    episode only, so the state needs no other reset."""

    def __init__(self, model: Any, normalize: Any, dtype: Any) -> None:
        self.model, self.normalize, self.dtype = model, normalize, dtype
        self.state = None

    def reset(self) -> None:
        """A new episode: a recurrent policy's state starts from zeros again."""
        self.state = None

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        o = np.asarray(obs, dtype=self.dtype)
        if self.normalize is not None:
            o = self.normalize.normalize_obs(o)
        action, state = self.model.predict(o, state=self.state, deterministic=True)
        if getattr(self.model.policy, "lstm_hidden_state_shape", None) is not None:
            self.state = state
        return action

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.act_batch(np.asarray(obs)[None])[0]


def single_env_episodes(model: Any, venv: Any, n_episodes: int) -> dict[str, np.ndarray]:
    """``n_episodes`` episodes of the deterministic policy, one after the other, on the one
    env of ``venv`` (a ``DummyVecEnv`` of one env, optionally under ``VecNormalize``, as
    :func:`~train.sb3.envs.build_eval_env` builds it when the run does not train on the
    native vector env), each through the benchmark runner's
    :func:`~drubble_gym.benchmark.runner.run_episode`. The env's
    :class:`~train.profiles.envs.FixedSeedsWrapper` chooses the starts (the messages name
    its seeds). ``returns`` and ``lengths`` in the order played."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from drubble_gym.benchmark.runner import run_episode

    normalize = venv if isinstance(venv, VecNormalize) else None
    inner = venv.venv if normalize is not None else venv
    if not isinstance(inner, DummyVecEnv) or inner.num_envs != 1:
        raise TypeError(f"{type(inner).__name__} of {inner.num_envs} envs: the one-env "
                        "evaluation needs a DummyVecEnv of one env")
    env = inner.envs[0]
    actor = PolicyActor(model, normalize, env.observation_space.dtype)
    seeds = inner.env_method("get_wrapper_attr", "seeds")[0]
    played = [run_episode(env, actor, seeds[i % len(seeds)], name="policy",
                          where="evaluation") for i in range(n_episodes)]
    return {"returns": np.array([e["return"] for e in played], dtype=float),
            "lengths": np.array([e["length"] for e in played], dtype=np.int64)}


def first_episode_returns(model, venv) -> np.ndarray:
    """The deterministic policy's return in the first episode of each env of the native
    vector env ``venv`` (residual or not, see :func:`native_vector_env`), env ``i`` from
    seed ``i``, in env order: column ``i`` of ``benchmark_results`` is seed ``i``."""
    return policy_episodes(model, venv, 0)["returns"]


class SaveBestStats(BaseCallback):
    """On a new best evaluation: save the matching VecNormalize statistics
    (``best_vecnormalize.pkl`` in ``out``)."""

    def __init__(self, out: Path) -> None:
        super().__init__()
        self.out = Path(out)

    def _on_step(self) -> bool:
        vn = self.model.get_vec_normalize_env()
        if vn is not None:
            atomic_write(self.out / BEST_STATS_FILE, lambda t: vn.save(str(t)))
        return True


class FixedSeedEval(EvalCallback):
    """EvalCallback whose every evaluation starts from the same seeds, records the run's
    wall-clock (``clock()``) at the end of each evaluation as ``wall_s``, and, with a
    ``benchmark_env``, the returns from the benchmark seeds as ``benchmark_results``
    (for the record only: never for choosing the best model). The evaluation time
    is added to ``timer``.

    The episodes run on the benchmark runner's loops, never SB3's ``evaluate_policy``:
    with ``first_seed`` on a native vector env (residual or not, see
    :func:`native_vector_env`) of one env per evaluation episode, env ``i`` from
    ``first_seed + i`` in the batched loop (:func:`policy_episodes`); otherwise, on the
    one-env ``DummyVecEnv`` of the evaluation seeds rewound by ``restart()``, one episode
    after the other (:func:`single_env_episodes`). The records are ``EvalCallback``'s
    (``evaluations.npz``'s keys, the ``eval/`` log entries, ``best_model.zip``,
    ``callback_on_new_best``, ``callback_after_eval``)."""

    def __init__(self, eval_env: Any, *, first_seed: int | None,
                 clock: Callable[[], float] | None = None, benchmark_env: Any = None,
                 timer: PhaseTimer | None = None, **kwargs: Any) -> None:
        super().__init__(eval_env, **kwargs)
        self.first_seed = first_seed
        self.clock = clock
        self.benchmark_env = benchmark_env
        self.timer = timer
        self.wall_s: list[float] = []
        self.benchmark_results: list[list[float]] = []

    def restore(self, npz: Path) -> None:
        """Continue the evaluations of a resumed run from its ``evaluations.npz``."""
        data = np.load(npz)
        self.evaluations_timesteps = list(data["timesteps"])
        self.evaluations_results = [list(r) for r in data["results"]]
        self.evaluations_length = [list(r) for r in data["ep_lengths"]]
        n = len(data["timesteps"])
        wall = list(data["wall_s"]) if "wall_s" in data.files else []
        self.wall_s = [float(w) for w in wall[:n]] + [float("nan")] * (n - len(wall[:n]))
        if "benchmark_results" in data.files and len(data["benchmark_results"]) == n:
            self.benchmark_results = [list(r) for r in data["benchmark_results"]]
        elif self.benchmark_env is not None and n:
            self.benchmark_env = None  # earlier evaluations lack them: keep the file consistent
        if len(data["results"]):
            self.best_mean_reward = float(np.max(np.mean(data["results"], axis=1)))

    def _on_step(self) -> bool:
        if not (self.eval_freq > 0 and self.n_calls % self.eval_freq == 0):
            return super()._on_step()
        started = time.perf_counter()
        keep_going = self._evaluate()
        if self.benchmark_env is not None and len(self.evaluations_timesteps) > len(
                self.benchmark_results):
            sync_envs_normalization(self.training_env, self.benchmark_env)
            self.benchmark_results.append(list(first_episode_returns(
                self.model, self.benchmark_env)))
        if self.timer is not None:
            self.timer.evaluation += time.perf_counter() - started
        if len(self.evaluations_timesteps) > len(self.wall_s):
            self._record_wall_clock()
        return keep_going

    def _native(self) -> bool:
        """Whether the evaluation runs on the benchmark runner's batched loop: a first
        seed, a native vector env and one episode per env."""
        found = None if self.first_seed is None else native_vector_env(self.eval_env)
        return found is not None and found[1].num_envs == self.n_eval_episodes

    def _evaluate(self) -> bool:
        """``EvalCallback``'s evaluation with the benchmark runner's episodes in place of
        ``evaluate_policy``'s: the eval env's normalization synced from training, the
        returns (rounded to 6 decimals, as ``Monitor`` records them) and lengths listed in
        the order the episodes ended (as ``evaluate_policy`` lists them), the logger's
        ``eval/`` entries dumped, ``best_model.zip`` saved and ``callback_on_new_best``
        called on a new best mean return, then ``callback_after_eval``."""
        if self.model.get_vec_normalize_env() is not None:
            sync_envs_normalization(self.training_env, self.eval_env)
        self._is_success_buffer = []
        if self._native():
            ep = policy_episodes(self.model, self.eval_env, self.first_seed)
            order = np.argsort(ep["lengths"], kind="stable")
        else:
            self.eval_env.env_method("restart")
            ep = single_env_episodes(self.model, self.eval_env, self.n_eval_episodes)
            order = np.arange(len(ep["lengths"]))
        episode_rewards = [round(float(ep["returns"][i]), 6) for i in order]
        episode_lengths = [int(ep["lengths"][i]) for i in order]
        if self.log_path is not None:
            self.evaluations_timesteps.append(self.num_timesteps)
            self.evaluations_results.append(episode_rewards)
            self.evaluations_length.append(episode_lengths)
        mean_reward, std_reward = np.mean(episode_rewards), np.std(episode_rewards)
        mean_length, std_length = np.mean(episode_lengths), np.std(episode_lengths)
        self.last_mean_reward = float(mean_reward)
        if self.verbose >= 1:
            print(f"Eval num_timesteps={self.num_timesteps}, "
                  f"episode_reward={mean_reward:.2f} +/- {std_reward:.2f}")
            print(f"Episode length: {mean_length:.2f} +/- {std_length:.2f}")
        self.logger.record("eval/mean_reward", float(mean_reward))
        self.logger.record("eval/mean_ep_length", mean_length)
        self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
        self.logger.dump(self.num_timesteps)
        continue_training = True
        if mean_reward > self.best_mean_reward:
            if self.verbose >= 1:
                print("New best mean reward!")
            if self.best_model_save_path is not None:
                self.model.save(os.path.join(self.best_model_save_path, "best_model"))
            self.best_mean_reward = float(mean_reward)
            if self.callback_on_new_best is not None:
                continue_training = self.callback_on_new_best.on_step()
        if self.callback is not None:
            continue_training = continue_training and self._on_event()
        return continue_training

    def _record_wall_clock(self) -> None:
        now = float(self.clock()) if self.clock is not None else float("nan")
        self.wall_s = self.wall_s + [now] * (len(self.evaluations_timesteps) - len(self.wall_s))
        if self.log_path is None:
            return
        extra = {}
        if self.evaluations_successes:
            extra["successes"] = self.evaluations_successes
        if self.benchmark_results:
            extra["benchmark_results"] = np.asarray(self.benchmark_results)
        np.savez(self.log_path, timesteps=self.evaluations_timesteps,
                 results=self.evaluations_results, ep_lengths=self.evaluations_length,
                 wall_s=np.asarray(self.wall_s, dtype=float), **extra)


class AtomicCheckpoint(BaseCallback):
    """Every ``save_freq`` calls: ``save_checkpoint`` (model and statistics) into ``out``."""

    def __init__(self, save_freq: int, out: Path, prefix: str = CKPT_PREFIX) -> None:
        super().__init__()
        self.save_freq = save_freq
        self.out = Path(out)
        self.prefix = prefix

    def _on_step(self) -> bool:
        if self.n_calls % self.save_freq == 0:
            save_checkpoint(self.model, self.out, self.prefix)
        return True


class LogStdCap(BaseCallback):
    """Before each rollout: clamp the policy's log standard deviation to the
    ``log_std_cap`` schedule at the run's progress (the rollout and the
    update that follows start from the capped noise)."""

    def __init__(self, cap: Callable[[float], float]) -> None:
        super().__init__()
        self.cap = cap

    def _on_rollout_start(self) -> None:
        import torch

        progress = 1.0 - self.model.num_timesteps / max(self.model._total_timesteps, 1)
        with torch.no_grad():
            self.model.policy.log_std.clamp_(max=self.cap(max(progress, 0.0)))

    def _on_step(self) -> bool:
        return True


class PhaseTiming(BaseCallback):
    """Adds the wall-clock of each rollout (evaluations excluded) and of each
    update (everything between two rollouts) to ``timer``."""

    def __init__(self, timer: PhaseTimer) -> None:
        super().__init__()
        self.timer = timer

    def _on_rollout_start(self) -> None:
        timer, now = self.timer, time.perf_counter()
        if timer.mark is not None:
            timer.update += now - timer.mark
        timer.mark = now
        timer.evaluation_at_mark = timer.evaluation

    def _on_rollout_end(self) -> None:
        timer, now = self.timer, time.perf_counter()
        timer.rollout += (now - timer.mark) - (timer.evaluation - timer.evaluation_at_mark)
        timer.mark = now

    def _on_step(self) -> bool:
        return True


def make_callbacks(out: Path, cfg: dict, n_envs: int, eval_env, prefix: str = CKPT_PREFIX,
                   clock=None, benchmark_env=None, timer: PhaseTimer | None = None):
    """Checkpoints every ``checkpoint_freq`` and evaluations every ``eval_freq``
    timesteps (a resumed run's earlier evaluations kept), in that order, after the
    mirror-symmetric policy's :class:`MirrorSync` when the config uses it; then the
    ``log_std`` cap and, with ``timer``, the phase timing."""
    native_eval = str(cfg.get("vec_env", "dummy")).lower() == "native"
    evalcb = FixedSeedEval(
        eval_env, first_seed=eval_seeds(cfg)[0] if native_eval else None, clock=clock,
        benchmark_env=benchmark_env, timer=timer,
        n_eval_episodes=int(cfg["n_eval_episodes"]),
        eval_freq=max(int(cfg["eval_freq"]) // n_envs, 1), log_path=str(out / "eval"),
        best_model_save_path=str(out), deterministic=True,
        callback_on_new_best=SaveBestStats(out), verbose=0)
    npz = out / "eval" / "evaluations.npz"
    if npz.is_file():
        evalcb.restore(npz)
    callbacks = [AtomicCheckpoint(max(int(cfg["checkpoint_freq"]) // n_envs, 1), out, prefix),
                 evalcb]
    if cfg.get("policy") == POLICY_NAME:
        callbacks.insert(0, MirrorSync())  # before the checkpoint and the evaluation
    cap = log_std_cap(cfg)
    if cap is not None:
        callbacks.append(LogStdCap(cap))
    if timer is not None:
        callbacks.append(PhaseTiming(timer))
    return CallbackList(callbacks)
