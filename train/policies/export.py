"""``python -m train export RUN``: a run's policies as portable numpy files.

Writes the policies of a run folder as files that
:class:`drubble_gym.controllers.portable.PortablePolicy` runs with numpy alone
(the format is described there): ``policy.npz`` for the final policy,
``best_policy.npz`` for the best one kept (when the run has one) and, for a
self-play run, ``pool/snapshot_<k>.npz`` beside each pool snapshot. Every
file is written atomically. ``PolicyController.from_run(RUN)`` then loads the
run without torch or this package.

What is exported, for each kind of run this project trains:

* SB3 ``MlpPolicy`` of PPO and A2C (gSDE too), SAC and TD3 actors: the actor
  network, the ``VecNormalize`` observation statistics, and the processing of
  ``predict(deterministic=True)`` (the Gaussian's mean clipped to the action
  space; SAC's ``tanh`` and the rescaling of SAC and TD3 to the action space);
* sb3-contrib's ``MlpLstmPolicy`` of ``RecurrentPPO`` (``ppo_lstm``): the actor's
  LSTM layers, then its MLP and action head as for PPO (the critic's LSTM is not
  needed to act);
* ``MirrorSymmetricPolicy`` (``train/symmetry.py``): the network and the
  mirror as it acts on the normalized observation (the policy's own
  ``mirror_offset`` buffer, so the export does what the saved model does);
* residual runs (``run.json``: ``"residual": "lqr"``): the policy plus the
  name of its base; the action is ``clip(lqr(obs) + policy(obs))``, as
  :class:`train.policies.load.RunPolicy` does;
* RLlib runs (``"backend": "rllib"``): the RLModule's actor encoder and pi
  head (the mean half), the ``MeanStdFilter`` statistics, the clip to ±1 of
  :class:`train.rllib.backend.RLlibController`;
* self-play runs (``"self_play": true``): the final and best policies and every
  pool snapshot with the statistics it was saved with.

Before a file is written, its actions are compared with the torch
controller's on observations of a short rollout of that controller in the
run's env; a difference above :data:`TOLERANCE` of the action bound refuses the
export (``ValueError``). A recurrent policy is compared over whole episodes
(:data:`CHECK_EPISODES`), each policy carrying its own state from the episode's start,
to :data:`RECURRENT_TOLERANCE`. The file records where it came from: the run's command, the
commit, the run's figures when it has them, and the SHA-256 of each source
file, by which ``PolicyController.from_run`` recognises a file exported from an
older model.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import importlib
import json
import subprocess
import sys
from collections.abc import Callable, Iterable, Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from drubble_gym.controllers.portable import (
    RUN_POLICY_FILES,
    Layer,
    LSTMLayer,
    Mirror,
    Normalization,
    PolicySpec,
    PortablePolicy,
    file_digest,
    save_spec,
)
from drubble_gym.controllers.run_files import (
    MODEL_FILES,
    STATS_FILES,
    check_which,
    fixed_observation,
    normalizes_observations,
    observation_history,
)
from train.profiles.envs import make_env
from train.runs.folder import read_run
from train.runs.layout import (
    BEST_MODEL_FILE,
    POOL_DIR,
    REPO_ROOT,
    RUN_FILE,
)

__all__ = ["build_parser", "export_all", "export_model", "export_run", "legacy_module_names",
           "rllib_spec", "rollout_episodes", "run", "sb3_lstm", "sb3_spec",
           "sequential_layers"]

#: an export whose actions differ from the torch controller's by more than this fraction
#: of the action bound is refused: a wrong export differs by far more, while torch's own
#: float32 rounding stays below it (docs/speed.md has the figures)
TOLERANCE = 1e-5
#: steps of the rollout whose observations check an export
CHECK_STEPS = 300
#: the largest difference allowed for a recurrent policy, whose state each side carries
#: on over whole episodes, as a fraction of the action bound
RECURRENT_TOLERANCE = 1e-6
#: whole episodes of the rollout whose observations check a recurrent policy's export
CHECK_EPISODES = 2
_ACTIVATIONS = {"Tanh": "tanh", "ReLU": "relu", "ELU": "elu"}
#: modules of the classes saved in models before train/ became subpackages, and where those
#: classes are now (a model.zip names its policy class by module)
LEGACY_MODULES = {"train.symmetry": "train.sb3.symmetry"}


@contextlib.contextmanager
def legacy_module_names() -> Iterator[None]:
    """While open, the modules of :data:`LEGACY_MODULES` import as their new homes, so
    that models saved before the move load (``MirrorSymmetricPolicy`` runs name
    ``train.symmetry``)."""
    added = []
    for old, new in LEGACY_MODULES.items():
        if old not in sys.modules:
            sys.modules[old] = importlib.import_module(new)
            added.append(old)
    try:
        yield
    finally:
        for old in added:
            sys.modules.pop(old, None)


# --------------------------------------------------------------------------- networks


def _activation_name(module: Any) -> str:
    name = _ACTIVATIONS.get(type(module).__name__)
    if name is None or (name == "elu" and getattr(module, "alpha", 1.0) != 1.0):
        raise ValueError(f"cannot export a {module!r} layer: portable policies know "
                         f"{', '.join(_ACTIVATIONS)} (ELU with alpha 1)")
    return name


def sequential_layers(modules: Iterable[Any]) -> list[Layer]:
    """The dense layers of a sequence of torch modules (``Linear``, each optionally
    followed by one activation; ``Identity`` and ``Flatten`` are skipped)."""
    import torch

    layers: list[Layer] = []
    for module in modules:
        if isinstance(module, torch.nn.Linear):
            weight = module.weight.detach().cpu().double().numpy()
            bias = (np.zeros(weight.shape[0]) if module.bias is None
                    else module.bias.detach().cpu().double().numpy())
            layers.append(Layer(weight, bias))
        elif isinstance(module, (torch.nn.Identity, torch.nn.Flatten)):
            continue
        else:
            name = _activation_name(module)
            if not layers or layers[-1].activation != "identity":
                raise ValueError(f"a {type(module).__name__} that follows no linear layer")
            layers[-1].activation = name
    return layers


def _check_flat_features(extractor: Any) -> None:
    from stable_baselines3.common.torch_layers import FlattenExtractor

    if not isinstance(extractor, FlattenExtractor):
        raise ValueError(f"cannot export a policy with a {type(extractor).__name__} features "
                         "extractor (portable policies take flat Box observations)")


def sb3_network(policy: Any) -> tuple[list[Layer], str, str]:
    """``(layers, squash, output)`` of an SB3 policy's deterministic action."""
    from stable_baselines3.common.policies import ActorCriticPolicy

    if isinstance(policy, ActorCriticPolicy):
        _check_flat_features(policy.pi_features_extractor)
        layers = sequential_layers([*policy.mlp_extractor.policy_net, policy.action_net])
        if policy.squash_output:  # gSDE with squashed actions
            return layers, "tanh", "rescale"
        return layers, "none", "clip"
    actor = getattr(policy, "actor", None)
    if actor is not None and hasattr(actor, "latent_pi"):  # SAC: tanh of the mean
        _check_flat_features(actor.features_extractor)
        return sequential_layers([*actor.latent_pi, actor.mu]), "tanh", "rescale"
    if actor is not None and hasattr(actor, "mu"):  # TD3: the MLP ends in its tanh
        _check_flat_features(actor.features_extractor)
        return sequential_layers(actor.mu), "none", "rescale"
    raise ValueError(f"cannot export a {type(policy).__name__}: not an actor-critic, "
                     "SAC or TD3 policy")


def sb3_lstm(policy: Any) -> list[LSTMLayer]:
    """The actor's LSTM layers of an sb3-contrib recurrent policy (``lstm_actor``, a
    ``torch.nn.LSTM``); empty for a policy without one. ``ValueError`` for an LSTM the
    portable policies do not compute (bidirectional, projected, batch-first)."""
    lstm = getattr(policy, "lstm_actor", None)
    if lstm is None:
        return []
    if lstm.bidirectional or getattr(lstm, "proj_size", 0) or lstm.batch_first:
        raise ValueError(f"cannot export a {lstm!r}: portable policies compute a one-way "
                         "LSTM without projections")

    def array(name: str, k: int) -> np.ndarray:
        value = getattr(lstm, f"{name}_l{k}", None)
        if value is None:  # bias=False
            return np.zeros(4 * lstm.hidden_size)
        return value.detach().cpu().double().numpy()

    return [LSTMLayer(array("weight_ih", k), array("weight_hh", k), array("bias_ih", k),
                      array("bias_hh", k)) for k in range(lstm.num_layers)]


def sb3_mirror(policy: Any) -> Mirror | None:
    """The mirror of a ``MirrorSymmetricPolicy`` on its (normalized) input, else None."""
    from train.sb3.symmetry import MirrorSymmetricPolicy

    if not isinstance(policy, MirrorSymmetricPolicy):
        return None
    return Mirror(np.diag(policy.observation_signs.cpu().double().numpy()),
                  policy.mirror_offset.cpu().double().numpy(),
                  np.diag(policy.action_signs.cpu().double().numpy()))


def vecnormalize_statistics(vecnormalize: Any) -> Normalization | None:
    """The observation statistics of an SB3 ``VecNormalize`` (None when it leaves
    observations alone)."""
    if vecnormalize is None or not vecnormalize.norm_obs:
        return None
    rms = vecnormalize.obs_rms
    if isinstance(rms, dict):
        raise ValueError("cannot export the statistics of dict observations")
    clip = float(vecnormalize.clip_obs)
    return Normalization(rms.mean, rms.var, float(vecnormalize.epsilon),
                         clip if np.isfinite(clip) else None)


def _box(space: Any, what: str) -> gym.spaces.Box:
    if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
        raise ValueError(f"portable policies take flat Box {what}s, not {space}")
    return space


def sb3_spec(model: Any, vecnormalize: Any = None, *, env_id: str,
             env_kwargs: dict | None = None, residual: str | None = None,
             provenance: dict | None = None,
             fixed_observation: dict[int, float] | None = None,
             observation_history: int = 0) -> PolicySpec:
    """The portable form of an SB3 model (or its policy) and its ``VecNormalize`` (and
    the observation entries its controller shows at fixed values, and the steps of
    observation history it was trained on)."""
    policy = getattr(model, "policy", model)
    obs_space = _box(policy.observation_space, "observation")
    act_space = _box(policy.action_space, "action")
    layers, squash, output = sb3_network(policy)
    package = "sb3-contrib" if type(policy).__module__.startswith("sb3_contrib") \
        else "stable-baselines3"
    source = f"{package} {type(model).__name__} {type(policy).__name__}"
    return PolicySpec(
        env_id=env_id, env_kwargs=dict(env_kwargs or {}),
        observation_low=obs_space.low, observation_high=obs_space.high,
        action_low=act_space.low, action_high=act_space.high, layers=layers,
        normalization=vecnormalize_statistics(vecnormalize), mirror=sb3_mirror(policy),
        squash=squash, output=output, residual=residual,
        fixed_observation=dict(fixed_observation or {}),
        observation_history=int(observation_history), lstm=sb3_lstm(policy),
        provenance={"source": source, **(provenance or {})})


def rllib_spec(controller: Any, *, env_id: str, env_kwargs: dict | None = None,
               provenance: dict | None = None) -> PolicySpec:
    """The portable form of a :class:`train.rllib.backend.RLlibController`."""
    module = controller.module
    try:
        if hasattr(module, "encoder"):  # RLlib's default PPO module
            encoder = module.encoder
            actor = getattr(encoder, "actor_encoder", None) or getattr(encoder, "encoder",
                                                                        encoder)
            layers = sequential_layers([*actor.net.mlp, *module.pi.net.mlp])
        else:  # train.rllib.modules.SeparateMLPModule: the action mean's MLP
            layers = sequential_layers(module.pi)
    except (AttributeError, TypeError) as exc:
        raise ValueError(f"cannot export a {type(module).__name__}: not RLlib's default MLP "
                         f"encoder and pi head ({exc})") from None
    if "DiagGaussian" not in getattr(controller._dist_cls, "__name__", ""):
        raise ValueError(f"cannot export an RLlib policy with {controller._dist_cls}")
    act_space = _box(module.action_space, "action")
    obs_space = _box(module.observation_space, "observation")
    n, last = act_space.shape[0], layers[-1]
    if last.weight.shape[0] == 2 * n:  # mean and log-std: the mean is the action
        layers[-1] = Layer(last.weight[:n], last.bias[:n], last.activation)
    elif last.weight.shape[0] != n:
        raise ValueError(f"the pi head gives {last.weight.shape[0]} outputs for {n} actions")
    norm = None
    if controller.obs_mean is not None:
        norm = Normalization(controller.obs_mean, np.square(controller.obs_std), 1e-8,
                             float(controller.clip) if controller.clip else None,
                             scale_rule="sqrt(var)+epsilon")
    return PolicySpec(
        env_id=env_id, env_kwargs=dict(env_kwargs or {}),
        observation_low=obs_space.low, observation_high=obs_space.high,
        action_low=act_space.low, action_high=act_space.high, layers=layers,
        normalization=norm, output="clip", output_low=-np.ones(n), output_high=np.ones(n),
        provenance={"source": f"rllib {type(module).__name__}", **(provenance or {})})


# --------------------------------------------------------------------------- checks


def rollout_observations(controller: Any, env_id: str, env_kwargs: dict | None = None,
                         steps: int = CHECK_STEPS, seed: int = 0) -> np.ndarray:
    """Observations of ``controller`` acting in the env (reset on each episode's end)."""
    env = make_env(env_id, **(env_kwargs or {}))
    try:
        obs, _ = env.reset(seed=seed)
        getattr(controller, "reset", lambda: None)()
        seen = []
        for _ in range(steps):
            seen.append(obs)
            action = np.clip(controller.act(obs), env.action_space.low, env.action_space.high)
            obs, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                seed += 1
                obs, _ = env.reset(seed=seed)
                getattr(controller, "reset", lambda: None)()
        return np.asarray(seen, dtype=np.float32)
    finally:
        env.close()


def rollout_episodes(controller: Any, env_id: str, env_kwargs: dict | None = None,
                     episodes: int = CHECK_EPISODES, seed: int = 0
                     ) -> tuple[np.ndarray, np.ndarray]:
    """``(observations, starts)``: the observations of ``episodes`` whole episodes of
    ``controller`` acting in the env, from seeds ``seed, seed + 1, ...`` (the controller
    reset at each start), and the index of each episode's first observation."""
    env = make_env(env_id, **(env_kwargs or {}))
    seen, starts = [], []
    try:
        for k in range(episodes):
            obs, _ = env.reset(seed=seed + k)
            getattr(controller, "reset", lambda: None)()
            starts.append(len(seen))
            done = False
            while not done:
                seen.append(obs)
                action = np.clip(controller.act(obs), env.action_space.low,
                                 env.action_space.high)
                obs, _, terminated, truncated, _ = env.step(action)
                done = terminated or truncated
        return np.asarray(seen, dtype=np.float32), np.asarray(starts, dtype=np.int64)
    finally:
        env.close()


def largest_difference(spec: PolicySpec, controller: Any, observations: np.ndarray,
                       starts: Iterable[int] = (0,)) -> float:
    """The largest difference between the portable policy's and ``controller``'s actions
    on ``observations``, as a fraction of the action bound (at least 1). Both are reset
    before the observations at the indices ``starts`` (each episode's first; by default
    only the first observation): a recurrent policy carries its state on in between."""
    history = getattr(controller, "history", None)
    # With an observation history both networks see the controller's stacked observation:
    # each policy's own history would carry its own rounding into its next inputs.
    portable = PortablePolicy(replace(spec, observation_history=0) if history else spec)
    scale = np.maximum(1.0, np.maximum(np.abs(spec.action_low), np.abs(spec.action_high)))
    worst = 0.0
    starts = {int(i) for i in starts} | {0}
    for k, obs in enumerate(observations):
        if k in starts:
            getattr(controller, "reset", lambda: None)()
            portable.reset()
        expected = np.asarray(controller.act(obs), dtype=np.float64)
        got = portable.act(history.current() if history else obs)
        worst = max(worst, float(np.max(np.abs(got - expected) / scale)))
    return worst


def checked(spec: PolicySpec, controller: Any) -> PolicySpec:
    """``spec`` with the check's figures in its provenance; ``ValueError`` when its actions
    differ from the controller's by more than :data:`TOLERANCE` of the action bound."""
    if spec.lstm:  # whole episodes, each side carrying its own state
        observations, starts = rollout_episodes(controller, spec.env_id, spec.env_kwargs)
        tolerance = RECURRENT_TOLERANCE
    else:
        observations = rollout_observations(controller, spec.env_id, spec.env_kwargs)
        starts, tolerance = np.zeros(1, dtype=np.int64), TOLERANCE
    worst = largest_difference(spec, controller, observations, starts)
    if not worst <= tolerance:
        raise ValueError(f"the exported policy's actions differ from the torch policy's by "
                         f"{worst:.3g} of the action bound (at most {tolerance:g} allowed)")
    spec.provenance["check"] = {"observations": len(observations),
                                **({"episodes": len(starts)} if spec.lstm else {}),
                                "largest_difference": worst, "tolerance": tolerance}
    return spec


# --------------------------------------------------------------------------- provenance


def _commit() -> str | None:
    try:
        out = subprocess.run(["git", "-C", str(REPO_ROOT), "rev-parse", "HEAD"], check=True,
                             capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def _digests(folder: Path, names: Iterable[str]) -> dict[str, str]:
    return {name: file_digest(folder / name) for name in names if (folder / name).is_file()}


def _run_metrics(run_dir: Path, which: str) -> dict[str, Any]:
    path = run_dir / "final_eval.json"
    if which != "final" or not path.is_file():
        return {}
    try:
        ev = json.loads(path.read_text())
    except ValueError:
        return {}
    keys = ("mean", "std", "n", "seeds", "baseline", "baseline_mean")
    return {f"final_eval_{k}": ev[k] for k in keys if k in ev}


def _provenance(run: dict, run_dir: Path, which: str, sources: dict[str, str]) -> dict:
    return {"run_command": run.get("command"), "commit": _commit(),
            "timesteps": run.get("timesteps_done"), "which": which,
            "metrics": _run_metrics(run_dir, which), "source_files": sources,
            "exported_by": "python -m train export",
            "exported_at": datetime.datetime.now(datetime.timezone.utc).isoformat(
                timespec="seconds")}


# --------------------------------------------------------------------------- run folders


def _env_kwargs(run: dict) -> dict:
    hyper = run.get("hyperparams") or {}
    return dict(hyper.get("env_kwargs") or run.get("env_kwargs") or {})


def _rllib_run_spec(run_dir: Path, run: dict, which: str) -> tuple[PolicySpec, Any]:
    from train.rllib.backend import RLlibController

    if which != "final":
        raise ValueError(f"{run_dir} is an RLlib run: it has no best model, only the final one")
    controller = RLlibController.from_checkpoint(run_dir)
    sources = _digests(run_dir, ["checkpoints/latest"])
    spec = rllib_spec(controller, env_id=run["env_id"], env_kwargs=_env_kwargs(run),
                      provenance=_provenance(run, run_dir, which, sources))
    return spec, controller


def _self_play_run_spec(run_dir: Path, run: dict, which: str) -> tuple[PolicySpec, Any]:
    from drubble_gym.controllers.policy import PolicyController

    which = check_which(which)
    model, stats = run_dir / MODEL_FILES[which], run_dir / STATS_FILES[which]
    if not model.is_file():
        raise FileNotFoundError(f"model file not found: {model}")
    if normalizes_observations(run) and not stats.is_file():
        raise ValueError(f"{run_dir} trained with observation normalization but its "
                         f"statistics {stats.name} are missing")
    controller = PolicyController(model, stats if stats.is_file() else None,
                                  fixed_observation=fixed_observation(run))
    sources = _digests(run_dir, [model.name, stats.name])
    spec = sb3_spec(controller.model, controller.vecnormalize, env_id=run["env_id"],
                    env_kwargs=_env_kwargs(run),
                    provenance=_provenance(run, run_dir, which, sources),
                    fixed_observation=controller.fixed_observation)
    return spec, controller


def _sb3_run_spec(run_dir: Path, run: dict, which: str) -> tuple[PolicySpec, Any]:
    from train.policies.load import load_run_policy

    controller = load_run_policy(run_dir, which=which)
    names = [MODEL_FILES[check_which(which)], STATS_FILES[which]]
    if controller.vecnormalize is None:
        names = names[:1]
    spec = sb3_spec(controller.model, controller.vecnormalize, env_id=run["env_id"],
                    env_kwargs=_env_kwargs(run), residual=run.get("residual"),
                    provenance=_provenance(run, run_dir, which, _digests(run_dir, names)),
                    fixed_observation=controller.fixed_observation,
                    observation_history=observation_history(run))
    return spec, controller


def run_spec(run_dir: str | Path, which: str = "final") -> tuple[PolicySpec, Any]:
    """``(portable spec, torch controller)`` of the policy ``which`` (final or best) of a
    run folder of any kind this project writes."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise FileNotFoundError(f"run folder not found: {run_dir}")
    run = read_run(run_dir)
    if "env_id" not in run:
        raise ValueError(f"{run_dir / RUN_FILE} names no env_id")
    if run.get("backend") == "rllib":
        return _rllib_run_spec(run_dir, run, which)
    with legacy_module_names():
        if run.get("self_play"):
            return _self_play_run_spec(run_dir, run, which)
        return _sb3_run_spec(run_dir, run, which)


def export_run(run_dir: str | Path, out: str | Path | None = None,
               which: str = "final") -> Path:
    """Write the policy ``which`` (final or best) of a run folder as a portable file:
    ``out``, by default ``RUN/policy.npz`` (``RUN/best_policy.npz`` for the best)."""
    if which not in RUN_POLICY_FILES:
        raise ValueError(f"which must be 'final' or 'best', not {which!r}")
    spec, controller = run_spec(run_dir, which)
    target = Path(out) if out is not None else Path(run_dir) / RUN_POLICY_FILES[which]
    return save_spec(checked(spec, controller), target)


def export_snapshots(run_dir: str | Path) -> list[Path]:
    """Each pool snapshot of a self-play run (``pool/snapshot_<k>.zip``, with
    ``snapshot_<k>.pkl`` when the run normalized) as ``pool/snapshot_<k>.npz``."""
    from train.policies.load import load_snapshot, pool_snapshots

    run_dir = Path(run_dir)
    run = read_run(run_dir)
    written = []
    for path in pool_snapshots(run_dir):
        with legacy_module_names():
            controller = load_snapshot(path)
        sources = _digests(path.parent, [path.name, path.with_suffix(".pkl").name])
        provenance = _provenance(run, run_dir, f"{POOL_DIR}/{path.name}", sources)
        spec = sb3_spec(controller.model, controller.vecnormalize, env_id=run["env_id"],
                        env_kwargs=_env_kwargs(run), provenance=provenance,
                        fixed_observation=controller.fixed_observation)
        written.append(save_spec(checked(spec, controller),
                                 path.with_suffix(".npz")))
    return written


def export_all(run_dir: str | Path) -> list[Path]:
    """Every policy of a run folder: the final one, the best one when the run kept one,
    and a self-play run's pool snapshots. Returns the files written."""
    run_dir = Path(run_dir)
    written = [export_run(run_dir)]
    if (run_dir / BEST_MODEL_FILE).is_file():
        written.append(export_run(run_dir, which="best"))
    if read_run(run_dir).get("self_play"):
        written += export_snapshots(run_dir)
    return written


def export_model(model: Any, out: str | Path, vecnormalize: Any = None, *, env_id: str,
                 env_kwargs: dict | None = None, residual: str | None = None,
                 provenance: dict | None = None,
                 controller: Callable[[np.ndarray], np.ndarray] | Any = None) -> Path:
    """Write an SB3 model (and its ``VecNormalize``) as a portable file ``out``.

    ``controller`` (an object with ``act``), when given, is the torch controller the
    export is checked against (:func:`checked`) before it is written."""
    spec = sb3_spec(model, vecnormalize, env_id=env_id, env_kwargs=env_kwargs,
                    residual=residual, provenance=provenance)
    if controller is not None:
        spec = checked(spec, controller)
    return save_spec(spec, out)


# --------------------------------------------------------------------------- command line


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m train export",
        description="Write a run's policies as portable numpy files (policy.npz, "
                    "best_policy.npz, pool/snapshot_<k>.npz) that drubble_gym runs alone.")
    p.add_argument("runs", nargs="+", metavar="RUN", help="run folders")
    p.add_argument("--which", choices=["all", "final", "best"], default="all",
                   help="all (default): final, best and pool snapshots when there are any")
    p.add_argument("--out", default=None,
                   help="the file to write (one run, --which final or best)")
    return p


def run(args: argparse.Namespace) -> int:
    """Export the runs of parsed arguments (the ``python -m train`` verb protocol:
    ``build_parser`` and ``run``); ``ValueError`` for a run that cannot be exported."""
    if args.out is not None and (len(args.runs) != 1 or args.which == "all"):
        raise ValueError("--out takes one run and --which final or best")
    import torch

    torch.set_num_threads(1)
    for folder in args.runs:
        try:
            if args.which == "all":
                written = export_all(folder)
            else:
                written = [export_run(folder, args.out, which=args.which)]
        except (FileNotFoundError, ValueError) as exc:
            raise ValueError(f"{folder}: {exc}") from None
        for path in written:
            print(f"wrote {path}: {PortablePolicy.load(path).describe()}")
    return 0
