"""Play dRuBbLe yourself: ``python -m drubble_gym.play`` (``--help`` lists the options).

- :mod:`drubble_gym.play.keyboard`: the controls (four key pairs, two gamepad sticks) and
  ``keys_to_action()`` for ``gymnasium.utils.play.play``;
- :mod:`drubble_gym.play.scores`: the high-score file in the user data directory;
- :mod:`drubble_gym.play.game`: the play loop (:class:`PlayGame`).

Needs the ``play`` extra (``pip install "drubble-gym[play]"``: pygame, platformdirs;
``--record`` also needs minari, the ``datasets`` extra).
"""

from .game import NoDisplayError, PlayGame, check_display
from .keyboard import action_from_keys, action_from_sticks, keys_to_action
from .scores import HighScores, default_scores_path

__all__ = [
    "HighScores",
    "NoDisplayError",
    "PlayGame",
    "action_from_keys",
    "action_from_sticks",
    "check_display",
    "default_scores_path",
    "keys_to_action",
]
