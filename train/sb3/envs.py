"""The envs of an SB3 run: training (native vector env or DummyVecEnv/SubprocVecEnv), the
fixed-seed evaluation env and the benchmark-seed env."""

from __future__ import annotations

from functools import partial

from drubble_gym.wrappers import ObservationHistory
from train.profiles.envs import FixedSeedsWrapper, make_env


def history_length(cfg) -> int:
    """The config's ``observation_history`` (0: none)."""
    return int(cfg.get("observation_history") or 0)


def make_history_env(env_id: str, history: int, **kwargs):
    """``make_env``, under :class:`~drubble_gym.wrappers.ObservationHistory` of ``history``
    steps when it is positive (picklable for subprocesses)."""
    env = make_env(env_id, **kwargs)
    return ObservationHistory(env, history) if history else env


def build_train_env(env_id, cfg, n_envs, seed, monitor_dir, subproc, residual=None):
    """The training ``VecEnv`` of a config: ``vec_env`` dummy (``DummyVecEnv``),
    subproc (``SubprocVecEnv``, also with ``subproc=True``) or native (the env's
    own vector env through ``train.sb3.vec_env``); with ``residual="lqr"`` wrapped
    so that LQR's action is added to the policy's (put VecNormalize on top)."""
    venv = build_vec_env(env_id, cfg, n_envs, seed, monitor_dir, subproc)
    if residual == "lqr":
        from train.sb3.residual import make_residual

        venv = make_residual(venv)
    return venv


def build_vec_env(env_id, cfg, n_envs, seed, monitor_dir, subproc):
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    kind = str(cfg.get("vec_env", "dummy")).lower()
    if kind == "native" and not subproc:
        from train.sb3.vec_env import make_native_vec_env

        return make_native_vec_env(env_id, n_envs=n_envs, seed=seed,
                                   env_kwargs=dict(cfg.get("env_kwargs") or {}),
                                   history=history_length(cfg),
                                   monitor_dir=None if monitor_dir is None else str(monitor_dir))
    use_subproc = subproc or kind == "subproc"
    return make_vec_env(
        partial(make_history_env, env_id, history_length(cfg)),
        n_envs=n_envs,
        seed=seed,
        env_kwargs=dict(cfg.get("env_kwargs") or {}),
        monitor_dir=None if monitor_dir is None else str(monitor_dir),
        vec_env_cls=SubprocVecEnv if use_subproc and n_envs > 1 else DummyVecEnv,
    )


def build_eval_env(env_id, cfg, residual=None):
    """The evaluation env on the fixed evaluation seeds (``eval_seeds``), residual
    like the training env when ``residual="lqr"``.

    For ``vec_env: native`` it is the native vector env with one env per
    evaluation episode (``eval_env.seed(eval_seed_start)`` before each
    evaluation starts env ``i`` from seed ``eval_seed_start + i``), otherwise a
    ``DummyVecEnv`` of one env that cycles through the seeds (``restart`` rewinds
    it): the same starts either way, the first stepped in one kernel.
    """
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    seeds = eval_seeds(cfg)
    if str(cfg.get("vec_env", "dummy")).lower() == "native":
        from train.sb3.vec_env import make_native_vec_env

        venv = make_native_vec_env(env_id, n_envs=len(seeds), seed=seeds[0],
                                   env_kwargs=dict(cfg.get("env_kwargs") or {}),
                                   history=history_length(cfg))
        if residual == "lqr":
            from train.sb3.residual import make_residual

            venv = make_residual(venv)
        return venv

    def _make():
        env = make_history_env(env_id, history_length(cfg), **dict(cfg.get("env_kwargs") or {}))
        if residual == "lqr":
            from train.sb3.residual import ResidualLQRWrapper

            env = ResidualLQRWrapper(env)
        return Monitor(FixedSeedsWrapper(env, seeds))

    return DummyVecEnv([_make])


def build_benchmark_env(env_id, cfg, residual=None):
    """A native vector env of one env per benchmark seed ``0 ..
    benchmark_eval_episodes - 1`` (``benchmark_env.seed(0)`` before each
    evaluation), or None when the config asks for none or does not train on the
    native vector env."""
    n = int(cfg.get("benchmark_eval_episodes", 0))
    if n <= 0 or str(cfg.get("vec_env", "dummy")).lower() != "native":
        return None
    from train.sb3.vec_env import make_native_vec_env

    venv = make_native_vec_env(env_id, n_envs=n, seed=0,
                               env_kwargs=dict(cfg.get("env_kwargs") or {}),
                               history=history_length(cfg))
    if residual == "lqr":
        from train.sb3.residual import make_residual

        venv = make_residual(venv)
    return venv


def eval_seeds(cfg) -> list[int]:
    start = int(cfg.get("eval_seed_start", 1000))
    return list(range(start, start + int(cfg.get("n_eval_episodes", 10))))


def close_quietly(venv) -> None:
    """Close the envs; subprocess envs may already be gone after Ctrl-C."""
    try:
        venv.close()
    except (EOFError, BrokenPipeError, ConnectionResetError):  # workers already gone
        pass
