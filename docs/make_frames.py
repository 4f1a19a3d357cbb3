"""Render the README's two frames: ``python docs/make_frames.py``.

Drubble-v0 under LQR 1.2 s after the start of seed 0, and DrubbleJuggle-v0
(easy) under the game's computer player, the ball falling toward the seat
after the fifth bounce of seed 3.
"""

from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

import gymnasium as gym  # noqa: E402
from PIL import Image  # noqa: E402

import drubble_gym  # noqa: E402,F401
from drubble_gym.controllers import GameAIController, LQRController  # noqa: E402

HERE = Path(__file__).resolve().parent


def main() -> None:
    env = gym.make("Drubble-v0", render_mode="rgb_array")
    obs, _ = env.reset(seed=0)
    lqr = LQRController.from_env(env)
    for _ in range(60):
        obs, *_ = env.step(lqr.act(obs))
    Image.fromarray(env.render()).save(HERE / "drubble_frame.png")

    env = gym.make("DrubbleJuggle-v0", render_mode="rgb_array", difficulty="easy")
    obs, _ = env.reset(seed=3)
    player = GameAIController.from_env(env)
    for _ in range(1500):
        obs, _, terminated, truncated, info = env.step(player.act(obs))
        ball_height, ball_vy = obs[8], obs[10]
        if info["bounces"] >= 5 and 4.2 < ball_height < 4.6 and ball_vy < 0:
            Image.fromarray(env.render()).save(HERE / "juggle_frame.png")
            break
        if terminated or truncated:
            raise RuntimeError("the computer player dropped the ball before the frame")


if __name__ == "__main__":
    main()
