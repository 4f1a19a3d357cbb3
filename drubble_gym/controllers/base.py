"""The controller protocol shared by every controller in this package.

A controller maps one observation of a Drubble env (the 8-state vector
``(x, y, l, theta, x_dot, y_dot, l_dot, theta_dot)`` in SI units, exactly as
``env.step`` returns it) to one normalized action in ``[-1, 1]^4``. ``reset()``
is called at the start of every episode and clears any internal state.

Usage from any script::

    env = gymnasium.make("Drubble-v0")
    ctrl = PDController()
    obs, _ = env.reset(seed=0)
    ctrl.reset()
    while True:
        obs, r, terminated, truncated, info = env.step(ctrl.act(obs))
        if terminated or truncated:
            break
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Controller(Protocol):
    """Anything with ``act(obs) -> action`` and ``reset()``."""

    def act(self, obs: np.ndarray) -> np.ndarray: ...

    def reset(self) -> None: ...


class BaseController:
    """Convenience base class: a no-op ``reset`` and a readable ``repr``."""

    #: short name used in benchmark tables
    name: str = "base"

    def reset(self) -> None:
        """Clear per-episode state (none by default)."""

    def act(self, obs: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return self.act(obs)

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"
