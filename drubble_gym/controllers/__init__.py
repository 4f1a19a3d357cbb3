"""Controllers for the Drubble envs, usable from any script.

Every controller follows one small protocol (:class:`Controller`):
``act(obs) -> action`` maps an env observation (the 8-state, SI units) to a
normalized action in ``[-1, 1]^4``; ``reset()`` is called at each episode start.
A trained policy runs through SB3 (:class:`PolicyController`) or, exported to one
``.npz`` file, with numpy alone (:class:`PortablePolicy`); each env's shipped agent,
its default entry's policy, is ``pretrained(env_id)``.
"""

from .base import BaseController, Controller
from .game_ai import GameAIController
from .lqr import LQRController
from .mpc import MPCController  # needs the mpc extra (casadi) only when constructed
from .pd import PDController
from .policy import PolicyController
from .portable import PortablePolicy
from .pretrained import pretrained
from .random_controller import RandomController
from .zero import ZeroController

__all__ = [
    "BaseController",
    "Controller",
    "GameAIController",
    "LQRController",
    "MPCController",
    "PDController",
    "PolicyController",
    "PortablePolicy",
    "RandomController",
    "ZeroController",
    "pretrained",
]
