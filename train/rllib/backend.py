"""PPO with Ray RLlib (current API stack) on the drubble envs, locally or on a Ray cluster.

``python -m train --backend rllib --env Drubble-v0`` trains RLlib's PPO (RLModule,
Learner and EnvRunner classes, configured through ``PPOConfig``) and leaves in
``--out`` (default ``runs/rllib-<env id>``):

    run.json            backend, env id, hyperparameters, seed, env steps so far
    checkpoints/        ``algo.save_to_path`` folders ``iter_<n>``; ``latest`` names the newest
    progress.csv        per training iteration: env steps, mean episode return, wall time,
                        sampling and learner-update seconds
    learning_curve.png  mean training episode return against env steps (+ LQR line)
    final_eval.json     the final policy (deterministic) and LQR on seeds 0..N-1

How the envs reach the workers: the creator ``create_env`` is registered with
``ray.tune.registry.register_env`` under :data:`RLLIB_ENV_NAME`; it imports
``drubble_gym`` inside the worker process (Ray's workers do not see the
Gymnasium registry of the driver) and calls ``gymnasium.make(env_id, **env_kwargs)``
with ``env_id``/``env_kwargs`` taken from the env config.

numba: the package's kernels are compiled with ``cache=True``. Before Ray starts,
:func:`warm_numba_cache` builds and steps the env once in the driver, which
writes numba's on-disk cache; the workers inherit ``NUMBA_CACHE_DIR`` (when it
is set, it is also passed to them explicitly through the runtime env) and load
the compiled kernels from that cache instead of compiling them again.

Observations go through RLlib's ``MeanStdFilter`` connector (the counterpart of
SB3's ``VecNormalize`` on observations) unless the config says
``normalize: false``; its statistics are part of the checkpoint and
:class:`RLlibController` applies them.

Checkpoints are written atomically: into a temporary folder next to
``checkpoints/``, renamed into place when complete, and only then named in
``checkpoints/latest`` (itself replaced atomically). An interrupted save leaves
the previous checkpoint as the one ``--resume`` uses. Ctrl-C saves a checkpoint
and exits with status 130.
"""

from __future__ import annotations

import argparse
import copy
import csv
import json
import os
import shutil
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from train.profiles.envs import BENCHMARK_SEEDS
from train.profiles.episodes import mean_return
from train.profiles.registry import check_env_id
from train.runs.curves import rllib_learning_curve
from train.runs.folder import atomic_write, one_line, prepare_out, undo_new_run, write_run
from train.runs.layout import ARTEFACTS, REPO_ROOT, RUN_FILE, run_folder_name
from train.runs.lock import RunInUseError, RunLock

RLLIB_ENV_NAME = "drubble_gym_env"
CHECKPOINTS = "checkpoints"
LATEST = "latest"
KEEP_CHECKPOINTS = 2
#: per checkpoint, its return on the benchmark seeds (``benchmark_eval_episodes``)
EVALUATIONS = "evaluations.csv"

#: ``PPOConfig.training`` arguments a config may set
TRAINING_KEYS = {
    "lr", "gamma", "lambda_", "clip_param", "vf_clip_param", "vf_loss_coeff",
    "entropy_coeff", "kl_coeff", "kl_target", "use_kl_loss", "num_epochs",
    "minibatch_size", "grad_clip",
}
#: ``DefaultModelConfig`` fields a config may set (RLlib's own PPO module)
MODEL_KEYS = {"fcnet_hiddens", "fcnet_activation", "vf_share_layers", "free_log_std"}
#: the other keys of a config entry
RUN_KEYS = {
    "n_timesteps", "train_batch_size", "env_kwargs", "normalize", "checkpoint_every",
    "rollout_fragment_length", "module", "vec_env", "num_envs_per_env_runner",
    "benchmark_eval_episodes",
}
ALLOWED_KEYS = TRAINING_KEYS | MODEL_KEYS | RUN_KEYS
#: how an EnvRunner builds its envs: ``native`` is the package's vector env (all envs in
#: one compiled kernel, ``gym.make_vec(..., vectorization_mode="vector_entry_point")``),
#: ``sync`` Gymnasium's ``SyncVectorEnv`` over single envs
VEC_ENVS = {"native": "vector_entry_point", "sync": "sync"}

#: the RLlib entries, one per env id (``<env id>/<name>`` for another entry), as
#: ``train/hyperparams/ppo.yml`` holds the SB3 ones
DEFAULT_CONFIG = REPO_ROOT / "train" / "hyperparams" / "rllib.yml"

#: defaults for an env id absent from the file, and for missing keys
DEFAULTS: dict[str, Any] = {
    "n_timesteps": 1_000_000,
    "train_batch_size": 4000,
    "minibatch_size": 256,
    "num_epochs": 10,
    "lr": 3e-4,
    "gamma": 0.99,
    "lambda_": 0.95,
    "clip_param": 0.2,
    # Returns reach a few hundred; RLlib's default value-loss clip (10) would
    # cut the critic's gradient on almost every sample.
    "vf_clip_param": 1000.0,
    "entropy_coeff": 0.0,
    "normalize": True,
    "env_kwargs": {},
    "checkpoint_every": 10,
    "rollout_fragment_length": "auto",
    "module": None,
    "vec_env": "sync",
    "num_envs_per_env_runner": 1,
    "benchmark_eval_episodes": 0,
}
#: RLlib's default model, for an entry without ``module``
DEFAULT_MODEL: dict[str, Any] = {"fcnet_hiddens": [64, 64], "fcnet_activation": "tanh",
                                 "vf_share_layers": False}


# --------------------------------------------------------------------------- env


def create_env(env_config: dict):
    """Env creator registered with Ray: ``gymnasium.make(env_id, **env_kwargs)``, or with
    ``num_envs`` in ``env_config`` (RLlib asks so for ``vec_env: native``) the package's
    vector env of that many envs, ``gymnasium.make_vec(..., "vector_entry_point")``.

    Runs inside Ray's worker processes, so it imports ``drubble_gym`` itself
    (that import registers the env ids in the worker's Gymnasium registry).
    """
    import gymnasium as gym

    import drubble_gym  # noqa: F401

    env_id = env_config.get("env_id", "Drubble-v0")
    kwargs = dict(env_config.get("env_kwargs") or {})
    if "num_envs" in env_config:  # an EnvRunner's vector env (vec_env: native)
        return gym.make_vec(env_id, num_envs=int(env_config["num_envs"]),
                            vectorization_mode="vector_entry_point", **kwargs)
    return gym.make(env_id, **kwargs)


def warm_numba_cache(env_id: str, env_kwargs: dict | None = None) -> float:
    """Build ``env_id`` and step it once so numba compiles (or loads) and caches its kernels.

    Returns the seconds it took. Called in the driver before any worker starts,
    so that workers find every kernel in numba's on-disk cache.
    """
    t0 = time.perf_counter()
    env = create_env({"env_id": env_id, "env_kwargs": env_kwargs or {}})
    env.reset(seed=0)
    env.step(env.action_space.sample())
    env.close()
    return time.perf_counter() - t0


def numba_cache_stats() -> dict[str, Any]:
    """numba's cache hits and misses (compilations) so far in this process, over the
    kernels of ``drubble_gym``'s modules, and the cache folders they use."""
    import sys

    from numba.core.registry import CPUDispatcher

    hits = misses = 0
    paths = set()
    modules = [module for name, module in list(sys.modules.items())
               if name == "drubble_gym" or name.startswith("drubble_gym.")]
    for module in modules:
        for obj in vars(module).values():
            if isinstance(obj, CPUDispatcher):
                stats = obj.stats
                hits += sum(stats.cache_hits.values())
                misses += sum(stats.cache_misses.values())
                paths.add(stats.cache_path)
    return {"hits": hits, "misses": misses, "cache_paths": sorted(paths)}


def worker_env_vars() -> dict[str, str]:
    """Environment variables the Ray workers get through the runtime env.

    ``NUMBA_CACHE_DIR`` when the driver has it (the workers then read the cache
    the driver warmed), ``PYTHONPATH`` with the repository root (so that workers
    on other nodes, with the repository at the same path, can import ``train``),
    and one OpenMP/MKL thread per worker.
    """
    repo_root = str(REPO_ROOT)
    path = os.environ.get("PYTHONPATH")
    env = {
        "PYTHONPATH": repo_root if not path else f"{repo_root}{os.pathsep}{path}",
        "OMP_NUM_THREADS": "1",
        "MKL_NUM_THREADS": "1",
    }
    if os.environ.get("NUMBA_CACHE_DIR"):
        env["NUMBA_CACHE_DIR"] = os.environ["NUMBA_CACHE_DIR"]
    return env


def init_ray(address: str | None = None, num_cpus: int | None = 2) -> None:
    """Start a local Ray (``address`` None; ``num_cpus`` CPUs) or join a running cluster.

    ``address="auto"`` joins the cluster this node belongs to (``ray start``);
    a ``host:port`` joins that head node. Registers :func:`create_env` under
    :data:`RLLIB_ENV_NAME` afterwards (the registry lives in the cluster).
    """
    import ray
    from ray.tune.registry import register_env

    if not ray.is_initialized():
        kwargs: dict[str, Any] = {
            "runtime_env": {"env_vars": worker_env_vars()},
            "include_dashboard": False,
            "log_to_driver": False,
        }
        if address is None:
            kwargs["num_cpus"] = num_cpus
        else:
            kwargs["address"] = address
        ray.init(**kwargs)
    register_env(RLLIB_ENV_NAME, create_env)


def warn_missing_resources(requested: dict[str, float] | None) -> list[str]:
    """Warn (on stderr) about requested runner resources that no node of the cluster has now.

    Returns their names. Ray then keeps the EnvRunners pending until a node with
    them joins (an autoscaler may add one), so this is a warning, not an error.
    """
    import ray

    total = ray.cluster_resources()
    missing = sorted(name for name, amount in (requested or {}).items()
                     if amount > 0 and total.get(name, 0.0) < amount)
    if missing:
        print(f"warning: no node of the Ray cluster offers {missing} now; the env runners "
              "wait until one does (ray start --resources)", file=sys.stderr)
    return missing


# --------------------------------------------------------------------------- config


def hyperparams_for(env_id: str, path: str | Path | None = None,
                    overrides: dict | None = None, entry: str | None = None) -> dict:
    """DEFAULTS, then the entry of :data:`DEFAULT_CONFIG` for ``env_id`` (``<env
    id>/<entry>`` with ``entry``), the file ``path``'s entry, then ``overrides``; checked.

    ``path`` is a Zoo-style YAML file keyed by env id (what ``python -m train tune
    --backend rllib`` writes). An entry without ``module`` uses RLlib's default model
    (:data:`DEFAULT_MODEL` under its ``fcnet_*`` keys); one with ``module`` the
    :class:`train.rllib.modules.SeparateMLPModule`, and then no ``fcnet_*`` key. Unknown
    keys, a missing named entry and bad values raise ``ValueError``.
    """
    from train.sb3.config import entry_key, read_entry

    key = entry_key(env_id, entry)
    cfg = copy.deepcopy(DEFAULTS)
    found = read_entry(DEFAULT_CONFIG, key)
    if found is None and entry is not None:
        raise ValueError(f"{DEFAULT_CONFIG.relative_to(REPO_ROOT)} has no entry {key!r}")
    cfg.update(copy.deepcopy(found or {}))
    if path is not None:
        cfg.update(copy.deepcopy(read_entry(Path(path), env_id) or {}))
    cfg.update(copy.deepcopy(overrides or {}))
    return _checked(cfg)


def _checked(cfg: dict) -> dict:
    """``cfg`` with its integers and model checked (see :func:`hyperparams_for`)."""
    from train.rllib.modules import check_module_config

    unknown = sorted(set(cfg) - ALLOWED_KEYS)
    if unknown:
        raise ValueError(
            f"unknown RLlib hyperparameters {unknown}; allowed: {sorted(ALLOWED_KEYS)}")
    for key in ("n_timesteps", "train_batch_size", "minibatch_size", "num_epochs",
                "checkpoint_every", "num_envs_per_env_runner", "benchmark_eval_episodes"):
        value = cfg[key]
        if isinstance(value, float) and value.is_integer():
            cfg[key] = int(value)
        low = 0 if key == "benchmark_eval_episodes" else 1
        if not isinstance(cfg[key], int) or isinstance(cfg[key], bool) or cfg[key] < low:
            raise ValueError(f"{key} must be an integer >= {low}, not {value!r}")
    if cfg["minibatch_size"] > cfg["train_batch_size"]:
        raise ValueError(f"minibatch_size ({cfg['minibatch_size']}) exceeds train_batch_size "
                         f"({cfg['train_batch_size']})")
    if not isinstance(cfg["env_kwargs"], dict):
        raise ValueError(f"env_kwargs must be a mapping, not {cfg['env_kwargs']!r}")
    if cfg["vec_env"] not in VEC_ENVS:
        raise ValueError(f"vec_env must be one of {sorted(VEC_ENVS)}, not {cfg['vec_env']!r}")
    learning_rate(cfg["lr"], cfg["n_timesteps"])
    if cfg["module"] is None:
        cfg.update({k: v for k, v in DEFAULT_MODEL.items() if k not in cfg})
    else:
        given = sorted(k for k in MODEL_KEYS if k in cfg)
        if given:
            raise ValueError(f"{given} set RLlib's default model, but the entry has a module "
                             "(set module=null to use RLlib's default model)")
        cfg["module"] = check_module_config(cfg["module"])
    return cfg


def learning_rate(value: Any, n_timesteps: int) -> float | list[list[float]]:
    """``lr`` as ``PPOConfig`` takes it: a number, or for ``"lin_<x>"`` the schedule falling
    linearly from ``x`` at step 0 to 0 at ``n_timesteps`` (SB3's ``lin_`` entries)."""
    if isinstance(value, str) and value.startswith("lin_"):
        try:
            start = float(value[4:])
        except ValueError:
            start = float("nan")
        if not np.isfinite(start) or start <= 0:
            raise ValueError(f"lr {value!r}: lin_<x> needs a positive number x")
        return [[0, start], [int(n_timesteps), 0.0]]
    if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
        raise ValueError(f"lr must be a positive number or 'lin_<x>', not {value!r}")
    return float(value)


def mean_std_filter_connector(env=None, spaces=None, device=None):
    """The env-to-module connector normalizing observations (a picklable factory)."""
    from ray.rllib.connectors.env_to_module import MeanStdFilter

    return MeanStdFilter()


def build_config(env_id: str, cfg: dict, seed: int = 0, num_env_runners: int = 0,
                 num_envs_per_env_runner: int | None = None,
                 custom_resources_per_env_runner: dict[str, float] | None = None):
    """The ``PPOConfig`` for ``env_id`` and hyperparameters ``cfg`` (see ``hyperparams_for``);
    ``num_envs_per_env_runner`` None takes the entry's.

    ``custom_resources_per_env_runner`` (e.g. ``{"sampler": 1}``) is what every remote
    EnvRunner requests besides its CPU: Ray places the runners on the nodes that
    offer those resources (``ray start --resources``).
    """
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    from train.rllib.modules import SeparateMLPModule

    if num_envs_per_env_runner is None:
        num_envs_per_env_runner = cfg["num_envs_per_env_runner"]
    if num_env_runners < 0:
        raise ValueError(f"num_env_runners must be >= 0, not {num_env_runners}")
    if num_envs_per_env_runner < 1:
        raise ValueError(f"num_envs_per_env_runner must be >= 1, not {num_envs_per_env_runner}")
    runner_kwargs: dict[str, Any] = {
        "num_env_runners": num_env_runners,
        "num_envs_per_env_runner": num_envs_per_env_runner,
        "gym_env_vectorize_mode": VEC_ENVS[cfg["vec_env"]],
        "rollout_fragment_length": cfg["rollout_fragment_length"],
        # one CPU's worth of work per runner; the driver keeps the learner
        "num_cpus_per_env_runner": 1,
        "custom_resources_per_env_runner": dict(custom_resources_per_env_runner or {}),
    }
    if cfg["normalize"]:
        runner_kwargs["env_to_module_connector"] = mean_std_filter_connector
    training = {k: cfg[k] for k in TRAINING_KEYS if k in cfg}
    training["lr"] = learning_rate(cfg["lr"], cfg["n_timesteps"])
    if cfg["module"] is None:
        module = {"model_config": DefaultModelConfig(
            **{k: cfg[k] for k in MODEL_KEYS if k in cfg})}
    else:
        module = {"rl_module_spec": RLModuleSpec(module_class=SeparateMLPModule,
                                                 model_config=dict(cfg["module"]))}
    return (
        PPOConfig()
        .environment(RLLIB_ENV_NAME, env_config={"env_id": env_id, "env_kwargs": cfg["env_kwargs"]},
                     clip_actions=True)
        .framework("torch")
        .env_runners(**runner_kwargs)
        .learners(num_learners=0)
        .training(train_batch_size_per_learner=cfg["train_batch_size"], **training)
        .rl_module(**module)
        .debugging(seed=seed, log_level="ERROR")
    )


# --------------------------------------------------------------------------- checkpoints


def latest_checkpoint(run_dir: str | Path) -> Path:
    """The checkpoint folder ``checkpoints/latest`` names; FileNotFoundError if there is none."""
    folder = Path(run_dir) / CHECKPOINTS
    pointer = folder / LATEST
    if not pointer.is_file():
        raise FileNotFoundError(f"no RLlib checkpoint in {run_dir} (missing {pointer})")
    path = folder / pointer.read_text().strip()
    if not path.is_dir():
        raise FileNotFoundError(f"{pointer} names {path.name}, which does not exist")
    return path


def save_checkpoint(algo, run_dir: str | Path, iteration: int, env_steps: int) -> Path:
    """``algo.save_to_path`` into ``checkpoints/iter_<iteration>``, atomically.

    The checkpoint is written to a temporary folder, renamed into place, and then
    recorded in ``checkpoints/latest`` (replaced with ``os.replace``). Keeps the
    newest :data:`KEEP_CHECKPOINTS` checkpoints. Saving an iteration that already
    has a folder replaces that folder (there is then a moment without it).
    """
    folder = Path(run_dir) / CHECKPOINTS
    folder.mkdir(parents=True, exist_ok=True)
    name = f"iter_{iteration:06d}"
    final = folder / name
    tmp = folder / f".tmp-{name}-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    algo.save_to_path(str(tmp.resolve()))
    (tmp / "drubble_progress.json").write_text(
        json.dumps({"iteration": iteration, "env_steps": env_steps}))
    if final.exists():
        shutil.rmtree(final)
    tmp.rename(final)
    pointer_tmp = folder / f".{LATEST}.tmp"
    pointer_tmp.write_text(name)
    os.replace(pointer_tmp, folder / LATEST)
    old = sorted(p for p in folder.glob("iter_*") if p.is_dir())[:-KEEP_CHECKPOINTS]
    for path in old:
        shutil.rmtree(path, ignore_errors=True)
    return final


def checkpoint_progress(path: str | Path) -> dict:
    """``{"iteration": .., "env_steps": ..}`` recorded with a checkpoint."""
    meta = Path(path) / "drubble_progress.json"
    if not meta.is_file():
        raise FileNotFoundError(f"{path} is not a checkpoint of this backend (no {meta.name})")
    return json.loads(meta.read_text())


# --------------------------------------------------------------------------- controller


class RLlibController:
    """A trained RLlib PPO checkpoint as a controller: ``act(obs) -> action``, ``reset()``.

    Applies the checkpoint's ``MeanStdFilter`` statistics (frozen) to the
    observation, runs the RLModule's ``forward_inference`` and returns the
    action distribution's deterministic action (the Gaussian's mean), clipped
    to ``[-1, 1]``, as ``float32``.
    """

    name = "rllib"

    def __init__(self, module, obs_mean: np.ndarray | None = None,
                 obs_std: np.ndarray | None = None, clip: float | None = 10.0):
        self.module = module
        self.obs_mean = None if obs_mean is None else np.asarray(obs_mean, dtype=np.float64)
        self.obs_std = None if obs_std is None else np.asarray(obs_std, dtype=np.float64)
        self.clip = clip
        self._dist_cls = module.get_inference_action_dist_cls()

    @classmethod
    def from_checkpoint(cls, path: str | Path) -> RLlibController:
        """Load an ``algo.save_to_path`` folder, or a run folder's latest checkpoint."""
        from ray.rllib.core import (
            COMPONENT_ENV_RUNNER,
            COMPONENT_ENV_TO_MODULE_CONNECTOR,
            COMPONENT_LEARNER,
            COMPONENT_LEARNER_GROUP,
            COMPONENT_RL_MODULE,
            DEFAULT_MODULE_ID,
        )
        from ray.rllib.core.rl_module.rl_module import RLModule

        path = Path(path)
        if not path.is_dir():
            raise FileNotFoundError(f"RLlib checkpoint not found: {path}")
        if (path / CHECKPOINTS / LATEST).is_file():
            path = latest_checkpoint(path)
        module_dir = (path / COMPONENT_LEARNER_GROUP / COMPONENT_LEARNER / COMPONENT_RL_MODULE
                      / DEFAULT_MODULE_ID)
        if not module_dir.is_dir():
            raise ValueError(f"{path} is not an RLlib algorithm checkpoint (no {module_dir})")
        module = RLModule.from_checkpoint(str(module_dir.resolve()))
        module.eval()
        mean = std = None
        clip = None
        connector_dir = path / COMPONENT_ENV_RUNNER / COMPONENT_ENV_TO_MODULE_CONNECTOR
        if connector_dir.is_dir():
            mean, std, clip = _filter_statistics(connector_dir)
        return cls(module, mean, std, clip)

    def reset(self) -> None:
        """Nothing to reset: the policy is memoryless."""

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float64)
        if self.obs_mean is not None:
            x = (x - self.obs_mean) / (self.obs_std + 1e-8)
            if self.clip:
                x = np.clip(x, -self.clip, self.clip)
        return x.astype(np.float32)

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.act_batch(np.asarray(obs)[None])[0]

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """:meth:`act` for a batch of observations ``(n, obs_dim) -> (n, act_dim)``."""
        import torch
        from ray.rllib.core import Columns

        x = torch.from_numpy(self.normalize(obs))
        with torch.no_grad():
            out = self.module.forward_inference({Columns.OBS: x})
            dist = self._dist_cls.from_logits(out[Columns.ACTION_DIST_INPUTS])
            action = dist.to_deterministic().sample().numpy()
        return np.clip(action.astype(np.float32), -1.0, 1.0)

    def __repr__(self) -> str:
        return f"RLlibController(normalized={self.obs_mean is not None})"


def rllib_factory(checkpoint: str) -> Callable[[Any], Any]:
    """A factory ``f(env)`` of the RLlib checkpoint's controller
    (:meth:`RLlibController.from_checkpoint`); ``ValueError`` when ray is missing."""
    try:
        import ray.rllib  # noqa: F401
    except ModuleNotFoundError as exc:
        raise ValueError("--rllib needs ray: pip install 'ray[rllib]' "
                         f"(import failed: {exc})") from exc

    def factory(env):
        return RLlibController.from_checkpoint(checkpoint)

    return factory


def _filter_statistics(connector_dir: Path):
    """``(mean, std, clip)`` of the MeanStdFilter in a saved env-to-module pipeline, or Nones."""
    from ray.rllib.connectors.env_to_module import EnvToModulePipeline

    return pipeline_statistics(EnvToModulePipeline.from_checkpoint(str(connector_dir.resolve())))


def pipeline_statistics(pipeline: Any):
    """``(mean, std, clip)`` of the MeanStdFilter in an env-to-module pipeline, or Nones."""
    from ray.rllib.connectors.env_to_module import MeanStdFilter
    from ray.rllib.utils.filter import RunningStat

    for connector in pipeline.connectors:
        if isinstance(connector, MeanStdFilter):
            state = next(iter(connector.get_state().values()))
            (stats,) = state["running_stats"]
            running = RunningStat.from_state(stats)
            return np.asarray(running.mean), np.asarray(running.std), state["clip_by_value"]
    return None, None, None


def live_controller(algo: Any) -> RLlibController:
    """The algorithm's current policy as a controller: its learner's module and the
    observation statistics of its local EnvRunner (the one that samples when the
    algorithm has no remote runners)."""
    module = algo.get_module()
    mean, std, clip = pipeline_statistics(algo.env_runner._env_to_module)
    return RLlibController(module, mean, std, clip)


# --------------------------------------------------------------------------- evaluation


def evaluate_controller(env_id: str, controller, seeds, env_kwargs: dict | None = None,
                        compare_lqr: bool = True) -> dict:
    """Mean ± std return of ``controller`` from ``reset(seed=s)`` for ``s`` in ``seeds``
    (the benchmark runner's episode loop, :func:`train.profiles.episodes.mean_return`).

    On ``Drubble-v0`` (any env whose unwrapped class has an LQR model) also the
    LQR controller's on the same seeds (``lqr_mean``, ``lqr_std``).
    """
    from drubble_gym.controllers import LQRController

    seeds = [int(s) for s in seeds]
    env = create_env({"env_id": env_id, "env_kwargs": env_kwargs or {}})
    mean, std, returns = mean_return(env, controller, seeds)
    result: dict[str, Any] = {
        "env_id": env_id,
        "controller": repr(controller),
        "seeds": [seeds[0], seeds[-1]] if seeds else [],
        "n": len(seeds),
        "mean": mean,
        "std": std,
        "returns": returns,
    }
    if compare_lqr and env_id.startswith("Drubble-"):
        lqr_mean, lqr_std, _ = mean_return(env, LQRController.from_env(env), seeds)
        result.update(lqr_mean=lqr_mean, lqr_std=lqr_std)
    env.close()
    return result


def seed_returns(env_id: str, controller: RLlibController, seeds: Sequence[int],
                 env_kwargs: dict | None = None) -> np.ndarray:
    """The controller's return from each of ``seeds``, all played at once in a vector env
    of one env per seed (the native one where the env has it; the benchmark runner's
    batched loop)."""
    import gymnasium as gym

    from drubble_gym.benchmark.runner import run_vector_episodes

    seeds = [int(s) for s in seeds]
    spec = gym.spec(env_id)
    mode = "vector_entry_point" if spec.vector_entry_point is not None else "sync"
    env = gym.make_vec(env_id, num_envs=len(seeds), vectorization_mode=mode,
                       **(env_kwargs or {}))
    try:
        played = run_vector_episodes(env, controller.act_batch, seeds, name="rllib",
                                     where="evaluation")
    finally:
        env.close()
    return np.asarray(played["returns"], dtype=float)


def record_benchmark(out: Path, run: dict, ckpt: Path, iteration: int, env_steps: int,
                     time_s: float) -> float:
    """The checkpoint ``ckpt`` on the benchmark seeds (``benchmark_eval_episodes`` of them),
    appended as a row of ``evaluations.csv``; returns the mean."""
    n = run["hyperparams"]["benchmark_eval_episodes"]
    returns = seed_returns(run["env_id"], RLlibController.from_checkpoint(ckpt), range(n),
                                run["hyperparams"]["env_kwargs"])
    path = out / EVALUATIONS
    new_file = not path.is_file()
    with open(path, "a", newline="") as f:
        writer = csv.writer(f)
        if new_file:
            writer.writerow(["iteration", "env_steps", "time_s", "mean", "std"])
        writer.writerow([iteration, env_steps, round(time_s, 2), float(returns.mean()),
                         float(returns.std())])
    return float(returns.mean())


# --------------------------------------------------------------------------- training


def read_progress_steps(result: dict) -> tuple[int, float, float, float]:
    """From an ``algo.train()`` result: ``(env steps sampled this iteration, mean episode
    return, sampling seconds, learner-update seconds)``; the timings are RLlib's
    running means over recent iterations, NaN when absent."""
    runners = result.get("env_runners", {})
    steps = int(runners.get("num_env_steps_sampled", 0))
    ret = runners.get("episode_return_mean", float("nan"))
    timers = result.get("timers", {})
    sample_s = timers.get("env_runner_sampling_timer", float("nan"))
    learn_s = timers.get("learner_update_timer", float("nan"))
    return (steps, float(ret) if ret is not None else float("nan"), float(sample_s),
            float(learn_s))


def read_run(out: Path, backend: str, what: str) -> dict:
    """``run.json`` of the run folder ``out``, which must be a run of ``backend`` (``what``
    names such a run in messages); ``ValueError`` otherwise."""
    run_path = Path(out) / RUN_FILE
    if not run_path.is_file():
        raise ValueError(f"{out} is not {what} (no {RUN_FILE})")
    try:
        run = json.loads(run_path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"corrupt {run_path}: {exc}") from exc
    if run.get("backend") != backend:
        raise ValueError(f"{out} is not {what} (backend {run.get('backend')!r})")
    return run


def resume_point(out: Path) -> tuple[Path, dict]:
    """``(checkpoint, progress)`` a run resumes from: its latest checkpoint and what it
    had trained by then; ``ValueError`` when there is none to resume from."""
    try:
        start = latest_checkpoint(out)
        return start, checkpoint_progress(start)
    except (FileNotFoundError, ValueError, json.JSONDecodeError) as exc:
        raise ValueError(f"cannot resume {out}: {exc}") from exc


def _resumed(args: argparse.Namespace) -> tuple[Path, str, dict, int, Path, dict]:
    """``(out, env_id, cfg, seed, checkpoint, progress)`` of the RLlib run ``--resume``
    names (its settings, with ``--hyperparams`` over them)."""
    from train.sb3.config import parse_overrides

    out = Path(args.resume)
    try:
        run = read_run(out, "rllib", "an RLlib run")
        env_id, cfg, seed = run["env_id"], run["hyperparams"], int(run["seed"])
        if args.hyperparams:
            cfg = hyperparams_for(env_id, None, {**cfg, **parse_overrides(args.hyperparams)})
        start, done = resume_point(out)
    except ValueError as exc:
        raise SystemExit(f"error: {exc}") from exc
    return out, env_id, cfg, seed, start, done


def _new(args: argparse.Namespace) -> tuple[Path, str, dict, int]:
    """``(out, env_id, cfg, seed)`` of a new run (the folder not made yet)."""
    from train.sb3.config import parse_overrides

    try:
        env_id = check_env_id(args.env)
        cfg = hyperparams_for(env_id, args.config, parse_overrides(args.hyperparams),
                              entry=args.entry)
    except (ValueError, FileNotFoundError) as exc:
        raise SystemExit(f"error: {exc}") from exc
    return default_out(args, env_id), env_id, cfg, args.seed


def default_out(args: argparse.Namespace, env_id: str | None = None) -> Path:
    """The run folder of a new run: ``--out``, by default ``runs/rllib-<env id>``."""
    if args.out:
        return Path(args.out)
    return Path("runs") / run_folder_name(env_id or args.env, getattr(args, "entry", None),
                                          "rllib")


def train(args: argparse.Namespace) -> int:
    """Train (or resume) per the parsed CLI ``args``, the run folder locked meanwhile;
    return the exit status."""
    import torch

    torch.set_num_threads(max(1, int(getattr(args, "threads", 1))))
    try:
        if args.resume:
            out, env_id, cfg, seed, start, done = _resumed(args)
            lock = RunLock(out).acquire()
        else:
            out, env_id, cfg, seed = _new(args)
            lock, created = prepare_out(out, "rllib", args.overwrite)
            start, done = None, {"iteration": 0, "env_steps": 0}
    except (ValueError, RunInUseError) as exc:
        raise SystemExit(f"error: {exc}") from None
    try:
        if args.timesteps is not None:
            cfg["n_timesteps"] = int(args.timesteps)
        run = {"backend": "rllib", "env_id": env_id, "hyperparams": cfg, "seed": seed,
               "env_steps": done["env_steps"], "iteration": done["iteration"]}
        write_run(out, run)
        try:
            status, ckpt = _iterate(args, out, run, start, done)
        except Exception as exc:
            if start is None and not (out / "progress.csv").exists():  # failed to start
                undo_new_run(out, lock, created, ARTEFACTS["rllib"])
                raise SystemExit(f"error: the RLlib run did not start: {one_line(exc)}") from exc
            raise
        if status:
            return status
        _final_evaluation(out, run, ckpt, args.final_eval_seeds)
        return 0
    finally:
        lock.release()


def _iterate(args: argparse.Namespace, out: Path, run: dict, start: Path | None,
             done: dict) -> tuple[int, Path]:
    """PPO iterations to the run's timesteps, one ``progress.csv`` row each (``time_s``:
    seconds of training, the benchmark evaluations left out), checkpoints every
    ``checkpoint_every`` (each evaluated on the benchmark seeds when the entry asks) and at
    the end (or at Ctrl-C: status 130); returns the status and the last checkpoint."""
    env_id, cfg = run["env_id"], run["hyperparams"]
    compile_s = warm_numba_cache(env_id, cfg["env_kwargs"])
    print(f"numba kernels ready in the driver in {compile_s:.2f} s (cached for the workers)")
    init_ray(args.address, args.num_cpus)
    if args.num_env_runners:
        warn_missing_resources(args.custom_resources_per_env_runner)
    config = build_config(env_id, cfg, run["seed"], args.num_env_runners,
                          args.num_envs_per_env_runner, args.custom_resources_per_env_runner)
    algo = config.build_algo()
    if start is not None:
        algo.restore_from_path(str(start.resolve()))
        print(f"resumed from {start} at {done['env_steps']} env steps")
    progress = out / "progress.csv"
    new_file = not progress.is_file()
    iteration, env_steps = done["iteration"], done["env_steps"]
    saved_iteration = iteration if start is not None else -1
    t0 = time.perf_counter()
    evaluating = 0.0  # seconds in benchmark evaluations, left out of time_s
    status = 0
    try:
        with open(progress, "a", newline="") as f:
            writer = csv.writer(f)
            if new_file:
                writer.writerow(["iteration", "env_steps", "episode_return_mean", "time_s",
                                 "sample_s", "learn_s"])
            while env_steps < cfg["n_timesteps"]:
                steps, ret, sample_s, learn_s = read_progress_steps(algo.train())
                iteration += 1
                env_steps += steps
                trained_s = time.perf_counter() - t0 - evaluating
                writer.writerow([iteration, env_steps, ret, round(trained_s, 2),
                                 round(sample_s, 3), round(learn_s, 3)])
                f.flush()
                print(f"iter {iteration:4d}  env steps {env_steps:8d}  episode return {ret:8.2f}")
                if iteration % cfg["checkpoint_every"] == 0:
                    ckpt = save_checkpoint(algo, out, iteration, env_steps)
                    saved_iteration = iteration
                    e0 = time.perf_counter()
                    _benchmark(out, run, ckpt, iteration, env_steps, trained_s)
                    evaluating += time.perf_counter() - e0
    except KeyboardInterrupt:
        status = 130
        print("interrupted: saving a checkpoint", file=sys.stderr)
    if iteration != saved_iteration:
        ckpt = save_checkpoint(algo, out, iteration, env_steps)
    else:  # nothing trained since the last save: keep it rather than replace it
        ckpt = latest_checkpoint(out)
    run.update(env_steps=env_steps, iteration=iteration, checkpoint=ckpt.name)
    write_run(out, run)
    algo.stop()
    return status, ckpt


def _benchmark(out: Path, run: dict, ckpt: Path, iteration: int, env_steps: int,
               time_s: float) -> None:
    """:func:`record_benchmark` when the entry asks for it, with a line of output."""
    if run["hyperparams"]["benchmark_eval_episodes"]:
        mean = record_benchmark(out, run, ckpt, iteration, env_steps, time_s)
        n = run["hyperparams"]["benchmark_eval_episodes"]
        print(f"    benchmark seeds 0..{n - 1}: {mean:.2f}")


def _final_evaluation(out: Path, run: dict, ckpt: Path, seeds: int) -> None:
    """The final policy (and LQR) on the benchmark seeds ``0..seeds-1`` into
    ``final_eval.json`` (none for 0), and the learning curve."""
    env_id, env_kwargs = run["env_id"], run["hyperparams"]["env_kwargs"]
    baseline = None
    if seeds > 0:
        result = evaluate_controller(env_id, RLlibController.from_checkpoint(ckpt),
                                     range(seeds), env_kwargs)
        result["checkpoint"] = str(ckpt.relative_to(out))
        result["env_steps"] = run["env_steps"]
        text = json.dumps(result, indent=2, sort_keys=True, default=str)
        atomic_write(out / "final_eval.json", lambda tmp: tmp.write_text(text))
        baseline = result.get("lqr_mean")
        line = f"final policy on seeds 0..{seeds - 1}: {result['mean']:.1f} ± {result['std']:.1f}"
        if baseline is not None:
            line += f"  (LQR {baseline:.1f} ± {result['lqr_std']:.1f})"
        print(line)
    rllib_learning_curve(out, out / "learning_curve.png", baseline, env_id)
    print(f"run folder: {out}")


def measure_sampling(env_id: str, runner_counts: list[int],
                     num_envs_per_env_runner: int | None = None,
                     batch: int = 4000, rounds: int = 5,
                     custom_resources: list[dict[str, float] | None] | None = None,
                     ) -> list[dict[str, Any]]:
    """Sampled env steps per second of RLlib's EnvRunners, for each count in ``runner_counts``.

    Builds one PPO algorithm per count, warms each up with one sample, then
    times ``rounds`` rounds in which every algorithm in turn samples ``batch``
    env steps synchronously (the call PPO makes each iteration, without the
    learner update); reports each count's best round. The counts alternate
    within every round, so a change in the machine's load hits all of them
    alike. Needs :func:`init_ray` with at least ``sum(runner_counts)`` CPUs
    (only one algorithm samples at a time; the others' runners wait idle).
    ``custom_resources``, one entry per count, is each algorithm's
    ``custom_resources_per_env_runner`` (which nodes its runners go to); each
    row's ``node_ids`` are the Ray node ids its remote runners reported.
    """
    import ray
    from ray.rllib.execution.rollout_ops import synchronous_parallel_sample

    cfg = hyperparams_for(env_id, overrides={"train_batch_size": batch,
                                             "minibatch_size": min(256, batch)})
    per_runner = num_envs_per_env_runner or cfg["num_envs_per_env_runner"]
    custom_resources = custom_resources or [None] * len(runner_counts)
    if len(custom_resources) != len(runner_counts):
        raise ValueError(f"{len(custom_resources)} custom resources for "
                         f"{len(runner_counts)} runner counts")
    algos, nodes = [], []
    best = [0.0] * len(runner_counts)
    try:
        for count, resources in zip(runner_counts, custom_resources):
            algos.append(build_config(env_id, cfg, 0, count, per_runner,
                                      resources).build_algo())
            nodes.append(algos[-1].env_runner_group.foreach_env_runner(
                lambda runner: ray.get_runtime_context().get_node_id(),
                local_env_runner=False))
        for i in range(rounds + 1):
            for k, algo in enumerate(algos):
                t0 = time.perf_counter()
                episodes = synchronous_parallel_sample(
                    worker_set=algo.env_runner_group, max_env_steps=batch,
                    _uses_new_env_runners=True)
                rate = sum(len(e) for e in episodes) / (time.perf_counter() - t0)
                if i > 0:  # round 0 warms up the runners
                    best[k] = max(best[k], rate)
    finally:
        for algo in algos:
            algo.stop()
    return [{"num_env_runners": count, "num_envs_per_env_runner": per_runner,
             "env_steps_per_s": rate, "ratio": rate / best[0], "node_ids": ids}
            for count, rate, ids in zip(runner_counts, best, nodes)]


def add_rllib_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The RLlib-only flags (for ``python -m train --backend rllib`` too)."""
    p.add_argument("--num-env-runners", type=int, default=0,
                   help="remote EnvRunner actors (0: sample in the driver; default 0)")
    p.add_argument("--num-envs-per-env-runner", type=int, default=None,
                   help="envs each EnvRunner steps as a vector env (default: the entry's "
                        "num_envs_per_env_runner)")
    p.add_argument("--address", default=None,
                   help="Ray cluster to join ('auto' or host:port; default: start a local Ray)")
    p.add_argument("--num-cpus", type=int, default=2,
                   help="CPUs of the local Ray (ignored with --address; default 2)")
    p.add_argument("--custom-resources-per-env-runner", type=resource_mapping, default=None,
                   metavar="JSON",
                   help='Ray resources each remote EnvRunner requests besides its CPU, e.g. '
                        '\'{"sampler": 1}\' (runners then go to nodes started with them)')
    return p


def resource_mapping(text: str) -> dict[str, float]:
    """``--custom-resources-per-env-runner``'s JSON object of resource names and amounts.

    Raises ``argparse.ArgumentTypeError`` unless it is an object of non-empty names
    and non-negative numbers; ``CPU``/``GPU`` are refused (each runner takes one CPU).
    """
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise argparse.ArgumentTypeError(f"not JSON ({exc}): {text!r}") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"expected a JSON object of resources, not {text!r}")
    for name, amount in value.items():
        if not name or name in ("CPU", "GPU"):
            raise argparse.ArgumentTypeError(f"not a custom resource name: {name!r}")
        if isinstance(amount, bool) or not isinstance(amount, (int, float)) or amount < 0:
            raise argparse.ArgumentTypeError(
                f"resource {name!r} needs a non-negative number, not {amount!r}")
    return {name: float(amount) for name, amount in value.items()}


#: flags of the SB3 trainer that have no meaning here: refused by name
SB3_ONLY = ("--algo", "--residual", "--zero-action-head", "--n-envs", "--subproc",
            "--numba-threads", "--verbose")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m train --backend rllib",
                                description="Train RLlib PPO on a Drubble env (CPU).")
    p.add_argument("--env", default="Drubble-v0", help="env id (default: Drubble-v0)")
    p.add_argument("--timesteps", type=int, default=None,
                   help="total env steps (config: n_timesteps)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    p.add_argument("--out", default=None, help="output folder (default: runs/rllib-<env id>)")
    p.add_argument("--config", default=None,
                   help="Zoo-style YAML of RLlib hyperparameters keyed by env id, over the "
                        "entry of train/hyperparams/rllib.yml")
    p.add_argument("--entry", default=None, metavar="NAME",
                   help="train rllib.yml's entry <env id>/NAME instead of the env's default "
                        "(its run folder: runs/rllib-<env id>-NAME)")
    p.add_argument("--hyperparams", nargs="+", metavar="KEY=VALUE", default=None,
                   help="override config entries, values parsed as YAML, e.g. lr=1e-4")
    p.add_argument("--resume", metavar="OUT", default=None, help="continue the run in OUT")
    p.add_argument("--overwrite", action="store_true", help="replace a run already in --out")
    p.add_argument("--final-eval-seeds", type=int, default=BENCHMARK_SEEDS,
                   help="benchmark seeds 0..N-1 for the final evaluation (0: skip)")
    p.add_argument("--measure-sampling", type=int, nargs="+", metavar="N", default=None,
                   help="instead of training: sampled env steps/s with N env runners, "
                        "for each N given (e.g. 0 1 2)")
    p.add_argument("--no-progress", action="store_true",
                   help="accepted as in the SB3 trainer (this one prints a line an iteration)")
    p.add_argument("--no-tensorboard", action="store_true",
                   help="accepted as in the SB3 trainer (this one writes no TensorBoard log)")
    p.add_argument("--video-steps", type=int, default=0,
                   help="accepted as in the SB3 trainer (this one records no GIF)")
    p.add_argument("--threads", type=int, default=1, help="torch threads of the driver")
    for flag in SB3_ONLY:
        p.add_argument(flag, nargs="?", const=True, default=None, help=argparse.SUPPRESS)
    return add_rllib_arguments(p)


def run(args: argparse.Namespace) -> int:
    given = [f for f in SB3_ONLY if getattr(args, f[2:].replace("-", "_")) is not None]
    if given:
        raise SystemExit(f"error: {', '.join(given)} applies to the Stable-Baselines3 trainer "
                         "only; drop it or --backend rllib")
    if args.measure_sampling is not None:
        if min(args.measure_sampling) < 0:
            raise SystemExit("error: --measure-sampling counts must be >= 0")
        warm_numba_cache(args.env)
        init_ray(args.address, max(args.num_cpus, sum(args.measure_sampling)))
        try:
            rows = measure_sampling(check_env_id(args.env), args.measure_sampling,
                                    args.num_envs_per_env_runner)
        finally:
            import ray

            ray.shutdown()
        print(f"| env runners | sampled env steps/s ({args.env}, "
              f"{rows[0]['num_envs_per_env_runner']} env(s) per runner) | ratio to the first |")
        print("|---|---|---|")
        for row in rows:
            print(f"| {row['num_env_runners']} | {row['env_steps_per_s']:,.0f} "
                  f"| {row['ratio']:.2f} |")
        return 0
    for flag in ("num_env_runners", "final_eval_seeds"):
        if getattr(args, flag) < 0:
            raise SystemExit(f"error: --{flag.replace('_', '-')} must be >= 0")
    if args.num_envs_per_env_runner is not None and args.num_envs_per_env_runner < 1:
        raise SystemExit("error: --num-envs-per-env-runner must be >= 1")
    if args.timesteps is not None and args.timesteps < 1:
        raise SystemExit("error: --timesteps must be >= 1")
    try:
        return train(args)
    finally:
        import ray

        if ray.is_initialized():
            ray.shutdown()
