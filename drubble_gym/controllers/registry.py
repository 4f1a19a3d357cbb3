"""The one map of controller names.

Every place that takes a controller by name looks it up here: the benchmark
(``--controller NAME``, ``drubble_gym.benchmark.build_controller``), the
two-player envs' ``opponent=`` and ``partner=`` keywords (the names of
:data:`PARTNER_NAMES`), and the training profiles' baselines. Each name maps to a
factory ``f(env) -> controller`` that builds the controller for the env it acts in
(its plant, target, difficulty, or the two-player env's computer player); the
built-in controllers act in normalized actions.

* ``zero``, ``random`` (seeded, 0): any env;
* ``pd``, ``lqr``: ``Drubble-v0``'s hand-tuned PD and LQR;
* ``game_ai``, ``game_ai_game_tilt``: the game's computer player (its own tilt rule or
  the original game's); on a two-player env, ``game_ai`` is that env's computer player;
* ``mpc`` (IPOPT), ``mpc_rti``, ``mpc_rti_h20`` (real-time iteration, horizon 10, 20):
  the model-predictive controller, which needs the ``mpc`` extra;
* ``agent``: the env's shipped agent, its default entry's trained policy
  (:func:`~drubble_gym.controllers.pretrained.pretrained`; numpy only).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

__all__ = ["CONTROLLERS", "PARTNER_NAMES"]


def _action_dim(env: Any) -> int:
    """The length of one player's action (a vector env's ``single_action_space``)."""
    return int(getattr(env, "single_action_space", env.action_space).shape[0])


def _zero(env):
    from . import ZeroController

    return ZeroController(_action_dim(env))


def _random(env):
    from . import RandomController

    return RandomController(seed=0, action_dim=_action_dim(env))


def _pd(env):
    from . import PDController

    task = env.unwrapped.task
    return PDController(params=task.params, target_x=task.target_x, target_y=task.target_y)


def _lqr(env):
    from . import LQRController

    return LQRController.from_env(env)


def _game_ai(env):
    """The env's own computer player: the game's for the one-player envs, the two-player
    env's (``computer_player`` of its class: Volley's at the ``"normal"`` level, Double's)
    for the other player's side of a two-player env."""
    computer = getattr(env.unwrapped, "computer_player", None)
    if computer is not None:
        return computer(env)
    from . import GameAIController

    return GameAIController.from_env(env)


def _game_ai_game_tilt(env):
    from . import GameAIController

    return GameAIController.from_env(env, tilt="game")


def _mpc(env, **kwargs):
    try:
        module = importlib.import_module("drubble_gym.controllers.mpc")
    except ModuleNotFoundError as exc:
        raise ValueError(f"the MPC controller is not available here ({exc}); it needs "
                         "drubble_gym/controllers/mpc.py and its solver") from exc
    cls = getattr(module, "MPCController", None)
    if cls is None or not hasattr(cls, "from_env"):
        raise ValueError("drubble_gym.controllers.mpc has no MPCController.from_env")
    return cls.from_env(env, **kwargs)


def _mpc_rti(env):
    return _mpc(env, solver="rti", horizon=10)


def _mpc_rti_h20(env):
    return _mpc(env, solver="rti", horizon=20)


def _agent(env):
    from .pretrained import pretrained

    return pretrained(env.unwrapped.task.env_id)


#: built-in controllers by name: ``f(env) -> controller``
CONTROLLERS: dict[str, Callable[[Any], Any]] = {
    "zero": _zero, "random": _random, "pd": _pd, "lqr": _lqr,
    "game_ai": _game_ai, "game_ai_game_tilt": _game_ai_game_tilt, "mpc": _mpc,
    "mpc_rti": _mpc_rti, "mpc_rti_h20": _mpc_rti_h20, "agent": _agent,
}

#: the names a two-player env's ``opponent=`` / ``partner=`` takes
PARTNER_NAMES: tuple[str, ...] = ("game_ai", "zero", "random", "agent")
