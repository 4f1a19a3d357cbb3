"""A GIF of a trained policy, rendered by the env (``render_mode="rgb_array"``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from train.profiles.envs import make_env
from train.runs.folder import read_run


def record_gif(run_dir, path, steps: int = 500, seed: int = 0, every: int = 2, which="final",
               scale: float = 0.6) -> Path:
    """Roll out the run's policy for up to ``steps`` steps and write a GIF with Pillow.

    Every ``every``-th frame is kept (the GIF plays in real time); frames are
    resized by ``scale`` to keep the file small.
    """
    from PIL import Image

    from train.policies.load import load_run_policy

    run = read_run(run_dir)
    ctrl = load_run_policy(run_dir, which=which)
    kwargs = dict(run["hyperparams"].get("env_kwargs") or {})
    env = make_env(run["env_id"], render_mode="rgb_array", **kwargs)
    frames = []
    obs, _ = env.reset(seed=seed)
    ctrl.reset()
    frames.append(env.render())
    for i in range(steps):
        obs, _, terminated, truncated, _ = env.step(ctrl.act(obs))
        if (i + 1) % every == 0:
            frames.append(env.render())
        if terminated or truncated:
            break
    fps = env.metadata.get("render_fps") or 50
    env.close()
    images = [Image.fromarray(np.asarray(f, dtype=np.uint8)) for f in frames if f is not None]
    if scale != 1.0 and images:
        w, h = images[0].size
        size = (max(1, round(w * scale)), max(1, round(h * scale)))
        images = [im.resize(size, Image.LANCZOS) for im in images]
    if not images:
        raise RuntimeError("the env rendered no frames")
    duration = int(round(1000 * every / fps))
    images[0].save(path, save_all=True, append_images=images[1:], duration=duration, loop=0)
    return Path(path)
