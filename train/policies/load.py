"""A trained run's policy as a controller, loaded with the checks a benchmark needs.

``load_run_policy(run_dir)`` reads ``run.json``, the model and (when the run
has them) its ``VecNormalize`` statistics; a run that normalized its
observations (:func:`~drubble_gym.controllers.run_files.normalizes_observations`)
but whose statistics file is missing is refused, since its raw observations
would score as a different, much worse policy. A reward-only normalized run
loads without them. ``check_policy_fits(policy, env)`` refuses
an env whose observation or action space differs from the one the policy was
trained on. The policy's actions are the model's, within the model's action
space (``±Q_max`` for a ``physical_actions=True`` run), never clipped to ±1.

The model is loaded with the class of the run's algorithm (``run.json``'s
``algo``: ppo, a2c, sac, td3 or ppo_lstm; ppo when absent). A recurrent policy
(``ppo_lstm``, sb3-contrib's ``RecurrentPPO``) carries its LSTM state from one ``act``
to the next and clears it on ``reset()``, the start of each episode. The policy of a residual run
(``"residual": "lqr"``) acts as the residual env did in training: its action is
``clip(lqr(obs) + model_action, low, high)``, with ``lqr`` the LQR controller
of the run's env (its ``env_kwargs``) and ``low``/``high`` the env's action
bounds, so it runs on the plain env beside other controllers.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np

from drubble_gym.controllers.policy import PolicyController
from drubble_gym.controllers.run_files import (
    MODEL_FILES,
    RUN_FILE,
    STATS_FILES,
    check_which,
    fixed_observation,
    normalizes_observations,
    observation_history,
    run_algorithm,
)
from train.profiles.envs import make_env
from train.runs.folder import read_run


class RunPolicy(PolicyController):
    """``PolicyController`` whose actions are the model's own (SB3's ``predict``
    keeps them inside the model's action space), not clipped to ±1."""

    def __init__(self, model, vecnormalize=None, deterministic: bool = True,
                 run_dir: Path | None = None, env_id: str | None = None,
                 algo: str = "ppo", residual_env: gym.Env | None = None) -> None:
        run = read_run(run_dir) if run_dir is not None and (Path(run_dir) / RUN_FILE).is_file() \
            else {}
        super().__init__(model, vecnormalize, deterministic=deterministic, algo=algo,
                         fixed_observation=fixed_observation(run),
                         observation_history=observation_history(run))
        self.run_dir = run_dir
        self.env_id = env_id
        self.algo = algo
        self.residual_lqr = None
        if residual_env is not None:
            from train.sb3.residual import lqr_for

            self.residual_lqr = lqr_for(residual_env)
            self._low = residual_env.action_space.low
            self._high = residual_env.action_space.high

    def finish_action(self, action: np.ndarray, obs: np.ndarray) -> np.ndarray:
        if self.residual_lqr is not None:  # as train.residual.ResidualLQRWrapper applies it
            action = np.clip(self.residual_lqr.act(obs) + action, self._low, self._high)
        return np.asarray(action, dtype=np.float32)


def load_run_policy(run_dir, which: str = "final", deterministic: bool = True) -> RunPolicy:
    """The policy of the training run in ``run_dir`` (``which``: final or best).

    Raises ``FileNotFoundError`` for a missing folder, run file or model, and
    ``ValueError`` for a corrupt file or an observation-normalized run without its
    statistics. The statistics are used when the file is there.
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise FileNotFoundError(f"run folder not found: {run_dir}")
    run = read_run(run_dir)
    if run.get("backend") == "rllib":  # python -m train --backend rllib
        if which != "final":
            raise ValueError(f"{run_dir} is an RLlib run: it has no best model, only the final one")
        from train.rllib.backend import RLlibController

        policy = RLlibController.from_checkpoint(run_dir)
        policy.run_dir, policy.env_id = run_dir, run.get("env_id")
        return policy
    check_which(which)
    model_path, stats_path = run_dir / MODEL_FILES[which], run_dir / STATS_FILES[which]
    if not model_path.is_file():
        raise FileNotFoundError(f"model file not found: {model_path}")
    try:
        algo = run_algorithm(run)
    except ValueError as exc:
        raise ValueError(f"{run_dir}: {exc}") from None
    residual_env = None
    if run.get("residual") == "lqr":
        kwargs = dict((run.get("hyperparams") or {}).get("env_kwargs") or {})
        residual_env = make_env(run["env_id"], **kwargs)
        residual_env.close()  # only its LQR controller and action bounds are kept
    elif run.get("residual") is not None:
        raise ValueError(f"{run_dir}: run.json names an unknown residual {run['residual']!r}")
    stats = stats_path if stats_path.is_file() else None
    if stats is None and normalizes_observations(run):
        raise ValueError(
            f"{run_dir} was trained with observation normalization but its statistics "
            f"{stats_path.name} are missing; the model cannot be run without them")
    return RunPolicy(model_path, stats, deterministic=deterministic, run_dir=run_dir,
                     env_id=run.get("env_id"), algo=algo, residual_env=residual_env)


def check_policy_fits(policy: RunPolicy, env: gym.Env) -> None:
    """Raise ``ValueError`` when ``env``'s spaces differ from the policy's."""
    where = f"the policy of {policy.run_dir} (trained on {policy.env_id})"
    env_id = env.spec.id if env.spec is not None else type(env.unwrapped).__name__
    if not hasattr(policy, "model"):  # an RLlib module: its spaces are its env's
        if policy.env_id != env_id:
            raise ValueError(f"{where} cannot act in {env_id}")
        return
    got, want = env.observation_space.shape, policy.model.observation_space.shape
    if policy.history is not None:  # the env's own observation, the history kept aside
        want = (policy.history.obs_dim,)
    if got != want:
        raise ValueError(f"{where} takes observations of shape {want}, "
                         f"but {env_id} gives {got}")
    got, want = env.action_space, policy.model.action_space
    if isinstance(got, gym.spaces.Box) and isinstance(want, gym.spaces.Box):
        same = (got.shape == want.shape and np.allclose(got.low, want.low)
                and np.allclose(got.high, want.high))
    else:
        same = got == want
    if not same:
        raise ValueError(f"{where} acts in {want}, but {env_id} takes {got}")


def load_snapshot(path: Path) -> PolicyController:
    """A pool snapshot ``snapshot_<k>.zip`` as a controller, with the observation
    normalization it was trained with (``snapshot_<k>.pkl`` next to it) when there is one."""
    stats = Path(path).with_suffix(".pkl")
    run_file = Path(path).parent.parent / RUN_FILE  # the run whose pool it is
    run = read_run(run_file.parent) if run_file.is_file() else {}
    return PolicyController(path, stats if stats.is_file() else None,
                            fixed_observation=fixed_observation(run))


def pool_snapshots(run: Path) -> list[Path]:
    """The run's pool snapshots in the order they joined."""
    return sorted((run / "pool").glob("snapshot_*.zip"), key=lambda p: int(p.stem.split("_")[1]))
