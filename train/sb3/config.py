"""Hyperparameter files (Zoo style, keyed by env id) and their overrides.

One file per algorithm, ``train/hyperparams/<algo>.yml`` (``ppo``, ``a2c``,
``sac``, ``td3``, ``ppo_lstm``); an entry holds the training keys of ``TRAIN_KEYS`` and the
algorithm's own constructor arguments.
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import yaml

from drubble_gym.controllers.run_files import ALGORITHMS
from train.runs.layout import HYPERPARAMS_DIR

#: the algorithms ``python -m train --algo`` trains: the names of the one registry,
#: :data:`drubble_gym.controllers.run_files.ALGORITHMS` (SB3's PPO, A2C, SAC, TD3 and
#: sb3-contrib's RecurrentPPO as ``ppo_lstm``)
ALGOS = tuple(ALGORITHMS)
#: off-policy algorithms, the ones that take ``action_noise``
OFF_POLICY = ("sac", "td3")
#: recurrent algorithms: their policy carries a state from step to step
RECURRENT = ("ppo_lstm",)
DEFAULT_CONFIG = HYPERPARAMS_DIR / "ppo.yml"
#: the values ``vec_env`` may take
VEC_ENVS = ("dummy", "subproc", "native")
#: the values ``noise_type`` may take
NOISE_TYPES = ("normal", "ornstein-uhlenbeck")


def default_config(algo: str) -> Path:
    """``train/hyperparams/<algo>.yml``; ``ValueError`` for an unknown algorithm."""
    if algo not in ALGOS:
        raise ValueError(f"unknown algorithm {algo!r}; use one of {', '.join(ALGOS)}")
    return HYPERPARAMS_DIR / f"{algo}.yml"

#: keys of a config entry that are not algorithm constructor arguments
TRAIN_KEYS = {
    "noise_type",
    "noise_std",
    "n_timesteps",
    "n_envs",
    "vec_env",
    "normalize",
    "env_kwargs",
    "eval_freq",
    "n_eval_episodes",
    "eval_seed_start",
    "benchmark_eval_episodes",
    "checkpoint_freq",
    "policy",
    "log_std_cap",
    "observation_history",
    "seed",
}

#: defaults for an env id absent from the file, and for missing keys
DEFAULTS = {
    "n_timesteps": 1_000_000,
    "n_envs": 8,
    "vec_env": "dummy",
    "policy": "MlpPolicy",
    "normalize": False,
    "env_kwargs": {},
    "eval_freq": 50_000,
    "n_eval_episodes": 10,
    "eval_seed_start": 1000,
    "checkpoint_freq": 100_000,
}

ACTIVATIONS = {"tanh": "Tanh", "relu": "ReLU", "elu": "ELU", "leaky_relu": "LeakyReLU"}


def entry_key(env_id: str, entry: str | None = None) -> str:
    """The key of an env's entry in a hyperparameter file: the env id for its default
    entry, ``<env id>/<entry>`` for another (``python -m train --entry NAME``)."""
    if entry is None:
        return env_id
    if not isinstance(entry, str) or not entry.strip() or "/" in entry or entry != entry.strip():
        raise ValueError(f"an entry name is a word without '/', not {entry!r}")
    return f"{env_id}/{entry}"


def entries_of(env_id: str, path: str | Path | None = None) -> list[str]:
    """The names of ``env_id``'s other entries in a hyperparameter file."""
    path = Path(path) if path is not None else DEFAULT_CONFIG
    table = yaml.safe_load(path.read_text()) or {}
    return sorted(k.split("/", 1)[1] for k in table if str(k).startswith(f"{env_id}/"))


def has_entry(env_id: str, path: str | Path | None = None) -> bool:
    """Whether a hyperparameter file has a default entry for ``env_id``."""
    path = Path(path) if path is not None else DEFAULT_CONFIG
    return env_id in (yaml.safe_load(path.read_text()) or {})


def load_hyperparams(env_id: str, path: str | Path | None = None) -> tuple[dict, bool]:
    """Return ``(config, found)``: the entry for ``env_id`` merged over DEFAULTS.

    ``found`` is False when the file has no entry for the env id (the defaults
    are then used as they are).
    """
    cfg = copy.deepcopy(DEFAULTS)
    entry = read_entry(Path(path) if path is not None else DEFAULT_CONFIG, env_id)
    if entry is not None:
        cfg.update(copy.deepcopy(entry))
    return cfg, entry is not None


def read_entry(path: Path, key: str) -> dict | None:
    """The entry ``key`` of the hyperparameter file ``path`` (None when it has none);
    ``FileNotFoundError`` or ``ValueError`` for a missing or malformed file or entry."""
    if not path.is_file():
        raise FileNotFoundError(f"hyperparameter file not found: {path}")
    table = yaml.safe_load(path.read_text()) or {}
    if not isinstance(table, dict):
        raise ValueError(f"{path}: expected a mapping of env ids to hyperparameters")
    entry = table.get(key)
    if entry is not None and not isinstance(entry, dict):
        raise ValueError(f"{path}: entry {key!r} must be a mapping")
    return entry


def parse_overrides(items: list[str] | None) -> dict:
    """``["n_steps=64", "policy_kwargs={net_arch: [8]}"]`` -> dict (values as YAML)."""
    out = {}
    for item in items or []:
        if "=" not in item:
            raise ValueError(f"hyperparameter override {item!r} is not of the form key=value")
        key, value = item.split("=", 1)
        key = key.strip()
        if not key:
            raise ValueError(f"hyperparameter override {item!r} has an empty key")
        out[key] = yaml.safe_load(value)
    return out


def linear_schedule(initial: float):
    def schedule(progress_remaining: float) -> float:
        return progress_remaining * initial

    return schedule


def algo_kwargs(cfg: dict) -> dict:
    """The algorithm's constructor arguments of a config (schedules and policy_kwargs
    resolved; ``noise_type``/``noise_std`` are left to ``action_noise``)."""
    import torch.nn as nn

    kwargs = {k: copy.deepcopy(v) for k, v in cfg.items() if k not in TRAIN_KEYS}
    for key in ("learning_rate", "clip_range"):
        value = kwargs.get(key)
        if isinstance(value, str):
            if value.startswith("lin_"):
                kwargs[key] = linear_schedule(float(value[4:]))
            else:
                kwargs[key] = float(value)
    pk = kwargs.get("policy_kwargs")
    if isinstance(pk, dict):
        pk = dict(pk)
        act = pk.get("activation_fn")
        if isinstance(act, str):
            name = ACTIVATIONS.get(act.lower())
            if name is None:
                raise ValueError(f"unknown activation_fn {act!r}; use one of {sorted(ACTIVATIONS)}")
            pk["activation_fn"] = getattr(nn, name)
        kwargs["policy_kwargs"] = pk
    elif pk is not None:
        raise ValueError("policy_kwargs must be a mapping, e.g. {net_arch: [64, 64]}")
    return kwargs


#: the former name of ``algo_kwargs`` (PPO was the only algorithm)
ppo_kwargs = algo_kwargs


def log_std_cap(cfg: dict):
    """The cap on the policy's log standard deviation as a function of SB3's
    ``progress_remaining`` (1 at the start of training, 0 at the end), or None
    without ``log_std_cap``.

    ``log_std_cap: [start, end]`` moves the cap linearly from ``start`` to
    ``end`` over the run; a single number is a constant cap. The policy still
    learns its log standard deviation; the cap only keeps it from exceeding the
    schedule (``ValueError`` for any other form).
    """
    value = cfg.get("log_std_cap")
    if value is None:
        return None
    if _is_number(value):
        start = end = float(value)
    elif (isinstance(value, (list, tuple)) and len(value) == 2
          and all(_is_number(v) for v in value)):
        start, end = (float(v) for v in value)
    else:
        raise ValueError(f"log_std_cap must be a number or a list [start, end] of two numbers, "
                         f"not {value!r}")
    if not (np.isfinite(start) and np.isfinite(end)):
        raise ValueError(f"log_std_cap must be finite, not {value!r}")

    def cap(progress_remaining: float) -> float:
        return end + (start - end) * progress_remaining

    return cap


def action_noise(cfg: dict, n_actions: int):
    """The SB3 action-noise object of ``noise_type``/``noise_std`` (None without
    ``noise_type``): ``normal`` is ``NormalActionNoise``, ``ornstein-uhlenbeck``
    ``OrnsteinUhlenbeckActionNoise``, both of mean 0 and standard deviation
    ``noise_std`` (default 0.1) in every action dimension."""
    from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise

    kind = cfg.get("noise_type")
    if kind is None:
        return None
    std = cfg.get("noise_std", 0.1)
    classes = {"normal": NormalActionNoise, "ornstein-uhlenbeck": OrnsteinUhlenbeckActionNoise}
    if kind not in classes:
        raise ValueError(f"noise_type must be one of {', '.join(NOISE_TYPES)}, not {kind!r}")
    if not _is_number(std) or std <= 0:
        raise ValueError(f"noise_std must be a positive number, not {std!r}")
    return classes[kind](mean=np.zeros(n_actions), sigma=float(std) * np.ones(n_actions))


def normalize_kwargs(cfg: dict) -> dict | None:
    """VecNormalize arguments, or None when the config does not normalize."""
    norm = cfg.get("normalize", False)
    if norm is False or norm is None:
        return None
    if norm is True:
        return {"norm_obs": True, "norm_reward": True, "gamma": cfg.get("gamma", 0.99)}
    if isinstance(norm, dict):
        out = {"gamma": cfg.get("gamma", 0.99)}
        out.update(norm)
        return out
    raise ValueError(f"normalize must be true, false or a mapping, not {norm!r}")


#: config keys that must be positive integers, and PPO arguments of the same kind
_POSITIVE_INTS = ("n_timesteps", "n_envs", "eval_freq", "n_eval_episodes", "checkpoint_freq",
                  "n_steps", "batch_size", "n_epochs")
#: PPO arguments that must be numbers
_NUMBERS = ("gamma", "gae_lambda", "ent_coef", "vf_coef", "max_grad_norm")


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def check_config(cfg: dict) -> None:
    """Raise ``ValueError`` naming the first entry of ``cfg`` of the wrong kind.

    Checks the training keys (``n_timesteps``, ``n_envs``, ``vec_env``,
    ``env_kwargs``, the evaluation and checkpoint frequencies, ``noise_type``,
    ``noise_std``, ``log_std_cap``) and the algorithm arguments whose type is known
    (``n_steps``, ``batch_size``, ``n_epochs``, ``gamma``, ...); ``algo_kwargs``
    and the algorithm itself check the rest.
    """
    for key in _POSITIVE_INTS:
        if key not in cfg:
            continue
        v = cfg[key]
        if not _is_number(v) or v != int(v) or v < 1:
            raise ValueError(f"{key} must be a positive integer, not {v!r}")
    for key in ("eval_seed_start", "benchmark_eval_episodes", "observation_history", "seed"):
        v = cfg.get(key, 0)
        if not _is_number(v) or v != int(v) or v < 0:
            raise ValueError(f"{key} must be a non-negative integer, not {v!r}")
    for key in _NUMBERS:
        if key in cfg and not _is_number(cfg[key]):
            raise ValueError(f"{key} must be a number, not {cfg[key]!r}")
    if str(cfg.get("vec_env", "dummy")).lower() not in VEC_ENVS:
        raise ValueError(f"vec_env must be one of {', '.join(VEC_ENVS)}, not {cfg['vec_env']!r}")
    if cfg.get("noise_type") is not None and cfg["noise_type"] not in NOISE_TYPES:
        raise ValueError(f"noise_type must be one of {', '.join(NOISE_TYPES)}, "
                         f"not {cfg['noise_type']!r}")
    if "noise_std" in cfg and (not _is_number(cfg["noise_std"]) or cfg["noise_std"] <= 0):
        raise ValueError(f"noise_std must be a positive number, not {cfg['noise_std']!r}")
    log_std_cap(cfg)
    if not isinstance(cfg.get("env_kwargs") or {}, dict):
        raise ValueError(f"env_kwargs must be a mapping, not {cfg['env_kwargs']!r}")
    if not isinstance(cfg.get("policy", "MlpPolicy"), str):
        raise ValueError(f"policy must be a policy name such as MlpPolicy, not {cfg['policy']!r}")
