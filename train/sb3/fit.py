"""Stable-Baselines3 training on a Drubble env: ``python -m train [--env ID] [...]``.

``--algo ppo|a2c|sac|td3|ppo_lstm`` (default ppo) picks the algorithm and its default
hyperparameter file ``train/hyperparams/<algo>.yml``; ``ppo_lstm`` is sb3-contrib's
``RecurrentPPO`` (``MlpLstmPolicy``), whose LSTM state starts from zeros at each
episode start (the vector env's ``done`` flags) in training and in the evaluations.
``--residual lqr`` trains a residual policy (``train/sb3/residual.py``): the env
receives LQR's action plus the policy's, in training, in the evaluations and wherever
the run's policy is loaded later (``train/policies/load.py``). A config entry with
``vec_env: native`` trains on the env's own vector env (``train/sb3/vec_env.py``), all
envs stepped in one compiled kernel; its numba threads are set by ``--numba-threads``
(default 1, the fastest on a busy machine) and torch's by ``--threads``.

Run folder (``--out``, default ``runs/<env id>``)::

    run.json                 env id, algo, seed, hyperparameters, progress, status
    model.zip                final model
    vecnormalize.pkl         its VecNormalize statistics (when the config normalizes)
    best_model.zip           best on the evaluation seeds (+ best_vecnormalize.pkl)
    checkpoints/             <algo>_<n>_steps.zip + <algo>_vecnormalize_<n>_steps.pkl
    monitor/seg<k>/*.monitor.csv   training episodes (one segment per (re)start)
    eval/evaluations.npz     EvalCallback results on the fixed evaluation seeds, and
                             wall_s: the run's wall-clock seconds at each evaluation
    tb/                      TensorBoard logs (when tensorboard is installed)
    learning_curve.png       episode return against timesteps and wall-clock, the
                             baseline's line and the evaluation that first reached it
    policy.gif               the trained policy on one evaluation start
    final_eval.json          the final model and the baseline on the benchmark seeds,
                             and the time to the baseline (below)

The run's wall-clock counts from the moment ``python -m train`` has parsed its
arguments (before torch is imported and the envs are built), summed over
resumed segments. The time to the baseline
(``time_to_baseline_s`` in ``final_eval.json``; the baseline is LQR on
``Drubble-v0``) is the wall-clock at the end of the first evaluation whose mean
return on the fixed evaluation seeds is at least the baseline's mean on the
same seeds; ``timesteps_to_baseline`` is the timestep count then. Both are null
when no evaluation reached it (or the task has no baseline).

Checkpoints, the final model and its statistics are written atomically (a
temporary file renamed into place, the statistics before the model), so a
checkpoint whose model file exists is complete. ``--resume OUT`` continues
from the newest valid checkpoint and names each one it skips (a damaged zip, a
model without its statistics).

While a run uses its folder, the folder is locked (``.train.lock``, see
``train/runs/lock.py``): a second ``--resume`` of it, or an ``--overwrite`` of
it, is refused. Ctrl-C and SIGTERM save a checkpoint, set the status to
``interrupted`` and exit with 130 (Ctrl-C) or 143 (SIGTERM). A run whose
configuration is rejected at start-up (a hyperparameter of the wrong kind, an
unknown PPO argument, env keywords the env refuses) stops with one line and
writes nothing.

What the run is compared with comes from the env id's task profile
(``train/profiles/registry.py``): LQR on ``Drubble-v0``, the game's computer player on
``DrubbleJuggle-v0``, nothing on other Gymnasium ids (they train and evaluate
on the return alone).
"""

from __future__ import annotations

import argparse
import importlib.util
import re
import signal
import sys
import threading
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from train.profiles.envs import BENCHMARK_SEEDS
from train.profiles.registry import check_env_id
from train.runs.folder import (
    machine_record,
    one_line,
    prepare_out,
    read_run,
    undo_new_run,
    write_run,
)
from train.runs.layout import ARTEFACTS, MODEL_FILE, STATS_FILE, run_folder_name
from train.runs.lock import RunInUseError, RunLock
from train.sb3.callbacks import PhaseTimer, make_callbacks
from train.sb3.checkpoints import (
    algo_class,
    newest_valid_checkpoint,
    run_algo,
    save_checkpoint,
    save_model,
)
from train.sb3.config import (
    ALGOS,
    OFF_POLICY,
    RECURRENT,
    action_noise,
    algo_kwargs,
    check_config,
    default_config,
    entries_of,
    entry_key,
    load_hyperparams,
    normalize_kwargs,
    parse_overrides,
)
from train.sb3.envs import (
    build_benchmark_env,
    build_eval_env,
    build_train_env,
    build_vec_env,
    close_quietly,
    history_length,
    make_history_env,
)

#: checkpoint file prefix of a run whose run.json names no algorithm (runs before --algo)
#: what reports on a run that trained to its end: ``finish(out, run, args)``
Finish = Callable[[Path, dict, argparse.Namespace], None]
#: files and folders a run writes (the only things --overwrite removes)
RUN_ARTEFACTS = ARTEFACTS["sb3"]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m train",
        description="Train a Stable-Baselines3 algorithm on a Drubble env (CPU).",
    )
    p.add_argument("--algo", choices=ALGOS, default=None,
                   help="ppo (default), a2c, sac, td3 or ppo_lstm (sb3-contrib's RecurrentPPO, "
                        "an LSTM policy); config default train/hyperparams/<algo>.yml")
    p.add_argument("--residual", choices=["lqr"], default=None,
                   help="lqr: train a residual policy whose action is added to LQR's "
                        "(Drubble-v0 only; see train/sb3/residual.py)")
    p.add_argument("--zero-action-head", action="store_true",
                   help="zero the policy's last layer at the start, so that a --residual "
                        "policy starts as LQR itself")
    p.add_argument("--backend", choices=["sb3", "rllib"], default="sb3",
                   help="sb3 (default) or rllib: Ray RLlib PPO, see "
                        "python -m train --backend rllib --help")
    p.add_argument("--self-play", action="store_true",
                   help="train against a pool of the policy's own snapshots (DrubbleVolley-v0, "
                        "or DrubbleDouble-v0 with --env; python -m train selfplay train "
                        "--help)")
    p.add_argument("--env", default="Drubble-v0",
                   help="env id (default: Drubble-v0; any Gymnasium id trains, without a "
                        "baseline unless train/profiles/registry.py has a profile for it)")
    p.add_argument("--timesteps", type=int, default=None,
                   help="total timesteps (config: n_timesteps)")
    p.add_argument("--entry", default=None, metavar="NAME",
                   help="another entry of the env in the hyperparameter file: its "
                        "'<env id>/NAME' entry (e.g. robust), its run in runs/<env id>-NAME")
    p.add_argument("--seed", type=int, default=None,
                   help="random seed (default: the entry's seed, else 0)")
    p.add_argument("--n-envs", type=int, default=None, help="parallel envs (config: n_envs)")
    p.add_argument("--out", default=None,
                   help="output folder (default: runs/<env id>, runs/<env id>-NAME for --entry)")
    p.add_argument("--config", default=None,
                   help="hyperparameter file (default: train/hyperparams/<algo>.yml)")
    p.add_argument(
        "--hyperparams",
        nargs="+",
        metavar="KEY=VALUE",
        default=None,
        help="override config entries, values parsed as YAML, e.g. n_steps=128",
    )
    p.add_argument("--subproc", action="store_true",
                   help="use SubprocVecEnv instead of DummyVecEnv")
    p.add_argument("--resume", metavar="OUT", default=None, help="continue the run in OUT")
    p.add_argument("--overwrite", action="store_true", help="replace a run already in --out")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-tensorboard", action="store_true", help="no TensorBoard logs")
    p.add_argument("--video-steps", type=int, default=500, help="steps in policy.gif (0: none)")
    p.add_argument(
        "--final-eval-seeds",
        type=int,
        default=BENCHMARK_SEEDS,
        help="benchmark seeds 0..N-1 for the final evaluation (0: skip)",
    )
    p.add_argument("--threads", type=int, default=1, help="torch threads (default: 1)")
    p.add_argument("--numba-threads", type=int, default=1,
                   help="numba threads of the native vector env's kernel (default: 1; "
                        "0: numba's own default)")
    p.add_argument("--verbose", type=int, default=0, help="SB3 verbosity")
    return p


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where Ctrl-C would raise ``KeyboardInterrupt``."""


def _raise_terminated(signum, frame) -> None:
    raise Terminated()


def _out_path(value: str, flag: str) -> Path:
    if not value.strip():
        raise SystemExit(f"error: {flag} must name a folder, not an empty string")
    return Path(value)


def model_kwargs(cfg: dict, algo: str, n_actions: int) -> dict:
    """The constructor arguments of ``algo`` for a config, with ``action_noise``
    from ``noise_type``/``noise_std`` for SAC and TD3 (``ValueError`` when a
    config gives action noise to PPO or A2C)."""
    kwargs = algo_kwargs(cfg)
    if cfg.get("log_std_cap") is not None and (
            algo in OFF_POLICY or kwargs.get("use_sde", False)):
        raise ValueError(f"log_std_cap caps the Gaussian policy's log_std of PPO and A2C "
                         f"without use_sde; {algo}"
                         f"{' with use_sde' if algo not in OFF_POLICY else ''} has none")
    noise = action_noise(cfg, n_actions)
    if noise is not None:
        if algo not in OFF_POLICY:
            raise ValueError(f"noise_type is action noise for {' and '.join(OFF_POLICY)}; "
                             f"{algo} explores with its own policy noise")
        kwargs["action_noise"] = noise
    return kwargs


def policy_for(cfg: dict, algo: str, env, kwargs: dict):
    """The policy argument of ``algo`` for a config: the config's policy name, or for
    ``policy: MirrorSymmetricPolicy`` (PPO and A2C) the class, with the env's mirror
    added to ``kwargs["policy_kwargs"]`` (``ValueError`` for an env without one)."""
    from train.sb3.symmetry import POLICY_NAME, MirrorSymmetricPolicy, mirror_policy_kwargs

    name = cfg.get("policy", "MlpPolicy")
    if name != POLICY_NAME:
        return name
    if algo in OFF_POLICY or algo in RECURRENT:
        raise ValueError(f"{POLICY_NAME} is an actor-critic policy for PPO and A2C, not {algo}")
    kwargs["policy_kwargs"] = {**(kwargs.get("policy_kwargs") or {}),
                               **mirror_policy_kwargs(env)}
    return MirrorSymmetricPolicy


def check_start(env_id: str, cfg: dict, algo: str = "ppo", residual: str | None = None) -> None:
    """Refuse, with one line, a configuration that would fail at start-up.

    Checks the config's entries, makes the env with its ``env_kwargs`` (and
    the residual wrapper) and builds the algorithm with its arguments on a
    throw-away vector env of the config's kind; nothing is written.
    """
    from stable_baselines3.common.vec_env import DummyVecEnv

    env_kwargs = dict(cfg.get("env_kwargs") or {})
    try:
        check_config(cfg)
        normalize_kwargs(cfg)
    except ValueError as exc:
        raise SystemExit(f"error: bad hyperparameters: {one_line(exc)}") from None
    if residual is not None and history_length(cfg):
        raise SystemExit("error: a residual policy takes the env's own observation: "
                         "observation_history does not combine with --residual")
    try:
        env = make_history_env(env_id, history_length(cfg), **env_kwargs)
    except Exception as exc:  # noqa: BLE001 - any refusal by the env is the user's input
        raise SystemExit(f"error: {env_id} refuses env_kwargs {env_kwargs}: "
                         f"{one_line(exc)}") from None
    try:
        kwargs = model_kwargs(cfg, algo, int(np.prod(env.action_space.shape or (1,))))
        policy = policy_for(cfg, algo, env, kwargs)
        if residual == "lqr":
            from train.sb3.residual import lqr_for

            lqr_for(env)
    except (TypeError, ValueError) as exc:
        raise SystemExit(f"error: bad hyperparameters: {one_line(exc)}") from None
    finally:
        env.close()
    n_envs = int(cfg["n_envs"])
    if str(cfg.get("vec_env", "dummy")).lower() == "native":
        venv = build_vec_env(env_id, cfg, n_envs, None, None, False)
    else:
        venv = DummyVecEnv([partial(make_history_env, env_id, history_length(cfg),
                                    **env_kwargs)] * n_envs)
    try:
        algo_class(algo)(policy, venv, device="cpu", verbose=0, **kwargs)
    except Exception as exc:  # noqa: BLE001 - the algorithm's refusal of the user's arguments
        m = re.search(r"unexpected keyword argument '(\w+)'", str(exc))
        why = f"unknown {algo.upper()} argument {m.group(1)!r}" if m else one_line(exc)
        raise SystemExit(f"error: bad hyperparameters: {why}") from None
    finally:
        venv.close()


def _setup_new(args) -> tuple[Path, dict, RunLock, bool]:
    env_id = check_env_id(args.env)
    out = (_out_path(args.out, "--out") if args.out is not None
           else Path("runs") / run_folder_name(env_id, args.entry))
    algo = args.algo or "ppo"
    if args.zero_action_head and args.residual is None:
        print("note: --zero-action-head without --residual: the untrained policy acts 0")
    try:
        config = args.config if args.config is not None else default_config(algo)
        cfg, found = load_hyperparams(entry_key(env_id, args.entry), config)
        if args.entry is not None and not found:
            others = ", ".join(entries_of(env_id, config)) or "none"
            raise ValueError(f"{config} has no entry {entry_key(env_id, args.entry)!r} "
                             f"(the other entries of {env_id}: {others})")
        cfg.update(parse_overrides(args.hyperparams))
    except (FileNotFoundError, ValueError) as exc:
        raise SystemExit(f"error: {one_line(exc)}") from None
    if not found:
        print(f"note: no entry for {env_id} in the hyperparameter file; using defaults")
    if args.timesteps is not None:
        cfg["n_timesteps"] = args.timesteps
    if args.n_envs is not None:
        cfg["n_envs"] = args.n_envs
    check_start(env_id, cfg, algo, args.residual)
    try:
        lock, created = prepare_out(out, "sb3", args.overwrite)
    except (ValueError, RunInUseError) as exc:
        raise SystemExit(f"error: {exc}") from None
    run = {
        "env_id": env_id,
        "algo": algo,
        "residual": args.residual,
        "zero_action_head": bool(args.zero_action_head),
        "entry": args.entry,
        "seed": args.seed if args.seed is not None else int(cfg.get("seed", 0)),
        "hyperparams": cfg,
        "total_timesteps": int(cfg["n_timesteps"]),
        "timesteps_done": 0,
        "segments": 0,
        "wall_time_s": 0.0,
        "elapsed_s": 0.0,
        "status": "created",
        "command": " ".join(sys.argv),
        "machine": machine_record(),
    }
    write_run(out, run)
    return out, run, lock, created


def _setup_resume(args) -> tuple[Path, dict, RunLock]:
    out = _out_path(args.resume, "--resume")
    try:
        run = read_run(out)
    except (FileNotFoundError, ValueError) as exc:
        raise SystemExit(f"error: cannot resume: {exc}") from None
    check_env_id(run["env_id"])
    try:
        algo = run_algo(run)
    except ValueError as exc:
        raise SystemExit(f"error: cannot resume {out}: {exc}") from None
    for flag, given, recorded in (("--algo", args.algo, algo),
                                  ("--residual", args.residual, run.get("residual"))):
        if given is not None and given != recorded:
            raise SystemExit(f"error: cannot resume {out} with {flag} {given}: the run was "
                             f"trained with {flag} {recorded}")
    lock = RunLock(out)
    try:
        lock.acquire()
    except RunInUseError as exc:
        raise SystemExit(f"error: cannot resume: {exc}") from None
    if args.timesteps is not None:
        run["total_timesteps"] = int(args.timesteps)
        run["hyperparams"]["n_timesteps"] = int(args.timesteps)
    return out, run, lock


def train(args, finish: Finish | None = None) -> int:
    """Run ``python -m train`` with parsed ``args``; SIGTERM acts as Ctrl-C meanwhile.
    ``finish(out, run, args)`` reports on a run that has trained to its end."""
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _raise_terminated) if main_thread else None
    try:
        return _train(args, finish)
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, previous)


def set_threads(torch_threads: int, numba_threads: int) -> None:
    """Set torch's intra-op threads and numba's (the native vector env's kernel;
    0 leaves numba's default, more than it has is capped)."""
    import numba
    import torch

    torch.set_num_threads(max(1, int(torch_threads)))
    if numba_threads > 0:
        numba.set_num_threads(min(int(numba_threads), numba.config.NUMBA_NUM_THREADS))


def _train(args, finish: Finish | None = None) -> int:
    started = time.time()
    set_threads(args.threads, args.numba_threads)
    resuming = args.resume is not None
    if resuming:
        out, run, lock = _setup_resume(args)
        created = False
    else:
        out, run, lock, created = _setup_new(args)
    try:
        return _run(args, out, run, resuming, created, lock, started, finish)
    finally:
        lock.release()


class Experiment:
    """One segment of an SB3 run in its folder, a stage a method (as the Zoo's
    ``ExperimentManager``): :meth:`setup` builds the envs and the model (or loads the
    newest valid checkpoint), :meth:`learn` trains, :meth:`save` writes the checkpoint,
    the model and ``run.json``. A failed set-up of a new run removes what it wrote."""

    def __init__(self, args, out: Path, run: dict, resuming: bool, created: bool,
                 lock: RunLock, started: float) -> None:
        self.args, self.out, self.run, self.lock = args, out, run, lock
        self.resuming, self.created, self.started = resuming, created, started
        cfg = run["hyperparams"]
        self.env_id, self.cfg, self.seed = run["env_id"], cfg, int(run["seed"])
        self.algo, self.residual = run_algo(run), run.get("residual")
        self.n_envs = int(cfg["n_envs"])
        self.total = int(run["total_timesteps"])
        self.segment = int(run.get("segments", 0))
        self.norm = normalize_kwargs(cfg)
        self.elapsed_before = float(run.get("elapsed_s", 0.0))
        self.tb = None
        if not args.no_tensorboard and importlib.util.find_spec("tensorboard") is not None:
            self.tb = str(out / "tb")
        self.progress = not args.no_progress and all(
            importlib.util.find_spec(m) is not None for m in ("tqdm", "rich"))
        self.ckpt = self.model = self.venv = self.callbacks = None
        self.timer = PhaseTimer()
        self.wall = 0.0

    def clock(self) -> float:
        """The run's wall-clock seconds, summed over its segments."""
        return self.elapsed_before + time.time() - self.started

    def already_done(self) -> bool:
        """Load the newest valid checkpoint of a resumed run; True when it has already
        trained for its timesteps."""
        if not self.resuming:
            return False
        self.ckpt, self.model = newest_valid_checkpoint(self.out, self.norm is not None, self.tb)
        if self.ckpt[0] < self.total:
            return False
        print(f"{self.out}: already trained for {self.ckpt[0]} >= {self.total} timesteps; "
              "pass --timesteps to train for longer")
        return True

    def setup(self) -> None:
        try:
            eval_env, benchmark_env = self._envs()
            self._model()
            self.callbacks = make_callbacks(self.out, self.cfg, self.n_envs, eval_env,
                                            self.algo, self.clock,
                                            benchmark_env=benchmark_env, timer=self.timer)
        except BaseException:
            if self.venv is not None:
                close_quietly(self.venv)
            if not self.resuming:
                undo_new_run(self.out, self.lock, self.created, RUN_ARTEFACTS)
            raise

    def _envs(self) -> tuple[Any, Any]:
        """The training env (``self.venv``), the evaluation env and the benchmark-seed
        env, under VecNormalize when the config normalizes."""
        from stable_baselines3.common.vec_env import VecNormalize

        env_id, cfg, norm = self.env_id, self.cfg, self.norm
        # different env seeds for each segment so a resumed run does not replay starts
        self.venv = build_train_env(
            env_id, cfg, self.n_envs, self.seed + 10_000 * self.segment,
            self.out / "monitor" / f"seg{self.segment}", self.args.subproc, self.residual)
        eval_env = build_eval_env(env_id, cfg, self.residual)
        benchmark_env = build_benchmark_env(env_id, cfg, self.residual)
        if norm is None:
            return eval_env, benchmark_env
        if self.ckpt is not None:
            self.venv = VecNormalize.load(str(self.ckpt[2]), self.venv)
            self.venv.training = True
        else:
            self.venv = VecNormalize(self.venv, **norm)
        frozen = {"training": False, "norm_obs": norm.get("norm_obs", True),
                  "norm_reward": False, "gamma": norm.get("gamma", 0.99)}
        eval_env = VecNormalize(eval_env, **frozen)
        if benchmark_env is not None:
            benchmark_env = VecNormalize(benchmark_env, **frozen)
        return eval_env, benchmark_env

    def _model(self) -> None:
        """The checkpoint's model on the new envs, or a new model of the config."""
        if self.model is not None:
            self.model.set_env(self.venv)
            print(f"resuming {self.out} from {self.ckpt[1].name} "
                  f"({self.model.num_timesteps} of {self.total} timesteps)")
        else:
            cfg = self.cfg
            kwargs = model_kwargs(cfg, self.algo, int(np.prod(self.venv.action_space.shape)))
            probe = make_history_env(self.env_id, history_length(cfg),
                                     **dict(cfg.get("env_kwargs") or {}))
            try:
                policy = policy_for(cfg, self.algo, probe, kwargs)
            finally:
                probe.close()
            self.model = algo_class(self.algo)(
                policy, self.venv, seed=self.seed, device="cpu",
                tensorboard_log=self.tb, verbose=self.args.verbose, **kwargs)
            if self.run.get("zero_action_head"):
                from train.sb3.residual import zero_action_head

                zero_action_head(self.model)
        if self.tb is None:
            # SB3's own default logger makes an empty /tmp/SB3-<date> folder per run
            from stable_baselines3.common.logger import HumanOutputFormat, Logger

            self.model.set_logger(Logger(None, [HumanOutputFormat(sys.stdout)]
                                         if self.args.verbose else []))

    def learn(self) -> KeyboardInterrupt | None:
        """Train to the run's timesteps; the Ctrl-C (or SIGTERM) that stopped it, if any."""
        self.run.update(status="running", segments=self.segment + 1)
        write_run(self.out, self.run)
        t0 = time.time()
        interrupted: KeyboardInterrupt | None = None
        try:
            self.model.learn(total_timesteps=self.total - self.model.num_timesteps,
                             callback=self.callbacks, progress_bar=self.progress,
                             reset_num_timesteps=not self.resuming,
                             tb_log_name=self.algo.upper())
        except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM (Terminated)
            interrupted = exc
        self.wall = time.time() - t0
        self.timer.finish()
        return interrupted

    def save(self, interrupted: KeyboardInterrupt | None) -> int:
        """A checkpoint, then (unless interrupted) the final model; the exit status."""
        run, model, out = self.run, self.model, self.out
        run["wall_time_s"] = float(run.get("wall_time_s", 0.0)) + self.wall
        earlier = run.get("profile") or {}
        run["profile"] = {k: round(float(earlier.get(k, 0.0)) + v, 3)
                          for k, v in self.timer.as_dict().items()}
        run["elapsed_s"] = self.clock()
        run["timesteps_done"] = int(model.num_timesteps)
        path = save_checkpoint(model, out, self.algo)
        if interrupted is not None:
            run["status"] = "interrupted"
            write_run(out, run)
            close_quietly(self.venv)
            what = "terminated (SIGTERM)" if isinstance(interrupted, Terminated) else "interrupted"
            print(f"\n{what} at {model.num_timesteps} timesteps; checkpoint saved to {path}\n"
                  f"continue with: python -m train --resume {out}")
            return 143 if isinstance(interrupted, Terminated) else 130
        save_model(model, out / MODEL_FILE, out / STATS_FILE)
        run["status"] = "done"
        run["elapsed_s"] = self.clock()
        write_run(out, run)
        close_quietly(self.venv)
        print(f"trained {model.num_timesteps} timesteps in {self.wall:.0f} s "
              f"({out / 'model.zip'})")
        return 0


def _run(args, out: Path, run: dict, resuming: bool, created: bool, lock: RunLock,
         started: float, finish: Finish | None = None) -> int:
    """The run's :class:`Experiment`: set up, learn, save; then ``finish`` reports on it."""
    experiment = Experiment(args, out, run, resuming, created, lock, started)
    if not experiment.already_done():
        experiment.setup()
        status = experiment.save(experiment.learn())
        if status:
            return status
    if finish is not None:
        finish(out, run, args)
    return 0

def run(args: argparse.Namespace, finish: Finish | None = None) -> int:
    try:
        return train(args, finish)
    except KeyboardInterrupt as exc:  # outside model.learn: what was saved is kept
        print("\ninterrupted outside training; the saved model and checkpoints, if any, are "
              "kept (python -m train --resume OUT redoes the plots, GIF and final evaluation)")
        return 143 if isinstance(exc, Terminated) else 130
