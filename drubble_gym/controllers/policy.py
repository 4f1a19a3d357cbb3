"""``PolicyController``: a trained Stable-Baselines3 model as a controller.

Observations are normalized with the run's ``VecNormalize`` statistics (when
the run used them) exactly as during training, then fed to ``model.predict``;
an entry that never varied in training is held at its mean
(:func:`~drubble_gym.controllers.portable.held_entries`). A recurrent model
(sb3-contrib's ``RecurrentPPO``, ``algo`` ``ppo_lstm``) carries its LSTM state from
one ``act`` to the next; ``reset()`` clears it, as a new episode does in training.

``PolicyController.from_run(RUN)`` loads the run's portable export
(``RUN/policy.npz``, ``RUN/best_policy.npz`` for the best; written by ``python
-m train.policies.export RUN``) when it is there: a
:class:`~drubble_gym.controllers.portable.PortablePolicy`, which needs neither
torch nor the repository's ``train`` package and acts as the torch policy's
deterministic actions. A file exported from another model than the run's
present one is not used (a warning says so).
"""

from __future__ import annotations

import json
import pickle
import warnings
from pathlib import Path

import numpy as np

from ..wrappers import ControllerHistory
from .base import BaseController
from .portable import PortablePolicy, held_entries, stale_sources
from .run_files import (
    MODEL_FILES,
    POLICY_FILES,
    RUN_FILE,
    STATS_FILES,
    algorithm_class,
    check_which,
    fixed_observation,
    normalizes_observations,
    observation_history,
    run_algorithm,
)


def load_vecnormalize_stats(path):
    """Load a saved ``VecNormalize`` (``.pkl``) without needing a VecEnv.

    The returned object's ``normalize_obs`` works on its own (the statistics
    live in ``obs_rms``). Raises ``FileNotFoundError`` / ``ValueError`` with a
    clear message for a missing or unreadable file.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"normalization statistics not found: {path}")
    try:
        with open(path, "rb") as f:
            vn = pickle.load(f)
    except Exception as exc:  # pickle raises many types on garbage
        raise ValueError(f"corrupt normalization statistics file {path}: {exc}") from exc
    if not hasattr(vn, "normalize_obs"):
        raise ValueError(f"{path} does not hold VecNormalize statistics")
    vn.training = False
    return vn


def _run_record(run_dir: Path) -> dict:
    """The run's ``run.json`` (empty without a readable one)."""
    try:
        return json.loads((Path(run_dir) / RUN_FILE).read_text())
    except (OSError, ValueError):
        return {}


def _trained_with_normalization(run_dir: Path) -> bool:
    """Whether the run's ``run.json`` says it normalized observations (False without one)."""
    return normalizes_observations(_run_record(run_dir))


def load_sb3_model(path, algo: str = "ppo", device: str = "cpu"):
    """Load an SB3 model zip of the algorithm ``algo`` (a name of
    :data:`~drubble_gym.controllers.run_files.ALGORITHMS` or its class's name, e.g.
    ``ppo_lstm`` or ``RecurrentPPO``) with clear errors for a missing or corrupt file and
    for a model whose saved objects need a module that is not importable (``ValueError``
    naming it)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"model file not found: {path}")
    cls = algorithm_class(algo)
    try:
        return cls.load(str(path), device=device)
    except ModuleNotFoundError as exc:  # the file is fine: a class it names is not importable
        raise ValueError(f"cannot load model file {path}: it needs the Python module "
                         f"{exc.name!r}, which is not importable here (the file is not "
                         f"corrupt; run from where that module is, or install it)") from exc
    except Exception as exc:
        raise ValueError(f"corrupt or unreadable model file {path}: {exc}") from exc


class PolicyController(BaseController):
    """Wraps an SB3 model (and optionally its VecNormalize statistics).

    Parameters
    ----------
    model:
        an SB3 ``BaseAlgorithm`` or a path to its ``.zip``.
    vecnormalize:
        a ``VecNormalize`` object, a path to its ``.pkl``, or ``None`` when the
        model was trained on raw observations.
    deterministic:
        use the mean action (default) rather than sampling.
    algo:
        the algorithm of a model given as a path (default ``ppo``; ``from_run`` takes it
        from the run).
    fixed_observation:
        observation entries (index -> value) the policy is shown at fixed values
        (:func:`~drubble_gym.controllers.run_files.fixed_observation`; ``from_run``
        takes them from the run).
    observation_history:
        for a model trained on :class:`~drubble_gym.wrappers.ObservationHistory`'s
        stacked observation, its length: the controller then acts on the env's own
        observations and keeps the history itself (``reset()`` starts it anew); 0
        (default) for none. ``from_run`` takes it from the run.
    """

    name = "policy"

    def __init__(self, model, vecnormalize=None, deterministic: bool = True, algo: str = "ppo",
                 fixed_observation: dict[int, float] | None = None,
                 observation_history: int = 0):
        if isinstance(model, (str, Path)):
            model = load_sb3_model(model, algo=algo)
        if isinstance(vecnormalize, (str, Path)):
            vecnormalize = load_vecnormalize_stats(vecnormalize)
        self.model = model
        self.vecnormalize = vecnormalize
        self.deterministic = bool(deterministic)
        fixed = dict(fixed_observation or {})
        self._fixed_index = np.array(sorted(fixed), dtype=np.intp)
        self._fixed_value = np.array([fixed[i] for i in sorted(fixed)], dtype=np.float32)
        self._held_for: np.ndarray | None = None  # the variances the mask below is of
        self._held = np.zeros(0, dtype=bool)
        #: whether the model's policy carries a state between steps (an LSTM policy)
        policy = getattr(self.model, "policy", self.model)
        self.recurrent = getattr(policy, "lstm_hidden_state_shape", None) is not None
        self._state = None  # the LSTM's (hidden, cell) state; None: zeros, an episode's start
        self.history = None
        if observation_history:
            space = self.model.action_space
            stacked = int(np.prod(self.model.observation_space.shape))
            length = int(observation_history)
            self.history = ControllerHistory(length, stacked // length - space.shape[0], space)

    @classmethod
    def from_run(cls, run_dir, which: str = "final",
                 deterministic: bool = True) -> PolicyController | PortablePolicy:
        """The policy of a training run (``which``: ``final`` or ``best``).

        With ``deterministic`` and the run's portable file (``policy.npz``,
        ``best_policy.npz``) exported from the run's present model, that file's
        :class:`PortablePolicy`; else ``model.zip`` + ``vecnormalize.pkl`` (or
        ``best_model.zip`` + ``best_vecnormalize.pkl``) through SB3."""
        run_dir = Path(run_dir)
        portable = run_dir / POLICY_FILES[check_which(which)]
        record = _run_record(run_dir)
        fixed, history = fixed_observation(record), observation_history(record)
        if deterministic and portable.is_file():
            policy = PortablePolicy.load(portable)
            stale = stale_sources(policy.spec, run_dir)
            if policy.spec.fixed_observation != fixed:  # exported before the rule
                stale.append("fixed observation entries")
            if policy.spec.observation_history != history:
                stale.append("observation history")
            if not stale:
                return policy
            warnings.warn(f"{portable} was exported from another {', '.join(stale)} than the "
                          f"run's present one: not used (export it again: python -m "
                          f"train.policies.export {run_dir})", stacklevel=2)
        model_path, vn_path = run_dir / MODEL_FILES[which], run_dir / STATS_FILES[which]
        vn = vn_path if vn_path.is_file() else None
        if vn is None and _trained_with_normalization(run_dir):
            raise ValueError(f"{run_dir} was trained with observation normalization but its "
                             f"statistics {vn_path.name} are missing: the policy would see "
                             "raw observations it never saw in training")
        return cls(model_path, vn, deterministic=deterministic, algo=run_algorithm(record),
                   fixed_observation=fixed, observation_history=history)

    @property
    def fixed_observation(self) -> dict[int, float]:
        """The entries shown at fixed values (index -> value)."""
        return {int(i): float(v) for i, v in zip(self._fixed_index, self._fixed_value)}

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float32)
        if self._fixed_index.size:
            obs = obs.copy()
            obs[..., self._fixed_index] = self._fixed_value
        if self.vecnormalize is None:
            return obs
        u = self.vecnormalize.normalize_obs(obs).astype(np.float32)
        held = self._held_entries()
        if held.any():  # entries constant in training: at their mean, as in training
            u[..., held] = 0.0
        return u

    def _held_entries(self) -> np.ndarray:
        """:func:`held_entries` of the statistics, computed again only when their variance
        array is a new one (live statistics that were updated)."""
        var = self.vecnormalize.obs_rms.var
        if var is not self._held_for:
            self._held = held_entries(var, self.vecnormalize.epsilon)
            self._held_for = var
        return self._held

    def reset(self) -> None:
        """A new episode: the observation history (if any) starts again and a recurrent
        policy's state is cleared."""
        if self.history is not None:
            self.history.restart()
        self._state = None

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The action for ``obs`` (one observation, or for a policy without state or
        history a batch ``(n, obs_dim)``); a recurrent policy then carries its state on."""
        # SB3's predict already clips to the model's action space (physical units with
        # physical_actions=True): no second clip to [-1, 1] here.
        seen = obs if self.history is None else self.history.stacked(obs)
        u = self.normalize(seen)
        if self.recurrent and u.shape != self.model.observation_space.shape:
            raise ValueError(f"a recurrent policy acts on one env's observation of shape "
                             f"{self.model.observation_space.shape} at a time, got {u.shape}")
        # predict starts the LSTM from zeros for the state None (an episode's first step),
        # as training does at an episode start; a policy without state returns it as given
        action, state = self.model.predict(u, state=self._state,
                                           deterministic=self.deterministic)
        if self.recurrent:
            self._state = state
        action = self.finish_action(np.asarray(action, dtype=np.float32), obs)
        if self.history is not None:
            self.history.record(action)
        return action

    def finish_action(self, action: np.ndarray, obs: np.ndarray) -> np.ndarray:
        """The action sent for the network's ``action`` at the env's observation ``obs``:
        the network's own here; a subclass may add to it."""
        return action

    def __repr__(self) -> str:
        return f"PolicyController(deterministic={self.deterministic})"
