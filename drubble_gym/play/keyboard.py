"""The human controls of dRuBbLe: keyboard and gamepad to an env action.

As in the original game's keyboard mode, the action has four command axes and each
axis is driven by a pair of keys; a key held down gives full strength (±1) on its
axis, both keys of a pair together cancel:

| axis (action index) | + key | − key |
|---|---|---|
| 0 run, `Qx` (+: right) | → | ← |
| 1 leg push, `Qy` (+: up) | ↑ | ↓ |
| 2 arm, `Ql` (+: extend) | W | S |
| 3 tilt, `Qθ` (+: tilts the stool left) | A | D |

A gamepad (pygame's joystick module) gives the game's two virtual sticks: the left
stick runs (x) and pushes the legs (y, up = push up); the right stick extends the
arm (y, up = extend) and tilts the stool (x, the stool leans the way the stick is
pushed). Stick and key commands add and are clipped to [−1, 1].

Two people on one keyboard (Volley and Double, ``--two-players``) split the game's
keyboard: the original game has one key set for its one human player, arrows (run,
legs) and W/A/S/D (arm, tilt), so each person gets a block of its own
(:data:`TWO_PLAYER_AXES`), in the world's directions (the run keys run toward the
arrow's side of the screen whichever side the player is on):

| axis | player 0 (left) + / − | player 1 (right) + / − |
|---|---|---|
| run (+: right) | D / A | → / ← |
| leg push | W / S | ↑ / ↓ |
| arm | T extend / G retract | I extend / K retract |
| tilt (+: left) | Z / X | J / L |

Key codes are pygame's (``pygame.K_*``); pygame is imported only when a function
here needs its constants.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "AXES",
    "STICK_DEAD_ZONE",
    "TWO_PLAYER_AXES",
    "Axis",
    "action_from_keys",
    "action_from_sticks",
    "control_keys",
    "controls_legend",
    "keys_to_action",
    "read_joystick",
]

STICK_DEAD_ZONE = 0.12  # stick deflections below this are read as zero


@dataclass(frozen=True)
class Axis:
    """One command axis: the action index and its two keys (names of pygame's ``K_*``)."""

    index: int
    name: str
    plus_key: str
    minus_key: str
    plus_label: str
    minus_label: str


AXES: tuple[Axis, ...] = (
    Axis(0, "run", "K_RIGHT", "K_LEFT", "→ right", "← left"),
    Axis(1, "leg push", "K_UP", "K_DOWN", "↑ up", "↓ down"),
    Axis(2, "arm", "K_w", "K_s", "W extend", "S retract"),
    Axis(3, "tilt", "K_a", "K_d", "A left", "D right"),
)


#: the two key sets of two people on one keyboard (module docstring)
TWO_PLAYER_AXES: tuple[tuple[Axis, ...], tuple[Axis, ...]] = (
    (Axis(0, "run", "K_d", "K_a", "D right", "A left"),
     Axis(1, "leg push", "K_w", "K_s", "W up", "S down"),
     Axis(2, "arm", "K_t", "K_g", "T extend", "G retract"),
     Axis(3, "tilt", "K_z", "K_x", "Z left", "X right")),
    (Axis(0, "run", "K_RIGHT", "K_LEFT", "→ right", "← left"),
     Axis(1, "leg push", "K_UP", "K_DOWN", "↑ up", "↓ down"),
     Axis(2, "arm", "K_i", "K_k", "I extend", "K retract"),
     Axis(3, "tilt", "K_j", "K_l", "J left", "L right")),
)


def _pygame() -> Any:
    import os

    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    try:
        import pygame
    except ImportError as e:  # pragma: no cover - pygame is a test dependency
        from gymnasium.error import DependencyNotInstalled

        raise DependencyNotInstalled(
            'pygame is not installed, run `pip install "drubble-gym[play]"`') from e
    return pygame


def control_keys(axes: tuple[Axis, ...] = AXES) -> dict[int, tuple[int, float]]:
    """``{pygame key code: (action index, +1 or -1)}`` for the eight control keys of
    ``axes`` (the one player's, :data:`AXES`, by default)."""
    pygame = _pygame()
    keys: dict[int, tuple[int, float]] = {}
    for axis in axes:
        keys[getattr(pygame, axis.plus_key)] = (axis.index, 1.0)
        keys[getattr(pygame, axis.minus_key)] = (axis.index, -1.0)
    return keys


def action_from_keys(pressed: Iterable[int], axes: tuple[Axis, ...] = AXES) -> np.ndarray:
    """The ``float32`` action of the control keys of ``axes`` in ``pressed`` (other keys
    are ignored)."""
    mapping = control_keys(axes)
    action = np.zeros(4, dtype=np.float32)
    for key in set(pressed):
        if key in mapping:
            index, sign = mapping[key]
            action[index] += sign
    return action


def keys_to_action() -> dict[tuple[int, ...], np.ndarray]:
    """Every combination of the control keys (sorted key-code tuples) to its action.

    The format of ``gymnasium.utils.play.play``'s ``keys_to_action``: 255
    combinations (the empty one is ``play``'s ``noop``, which must be given as
    ``np.zeros(4, dtype=np.float32)``).
    """
    codes = sorted(control_keys())
    table: dict[tuple[int, ...], np.ndarray] = {}
    for n in range(1, len(codes) + 1):
        for combo in itertools.combinations(codes, n):
            table[combo] = action_from_keys(combo)
    return table


def _dead_zone(value: float) -> float:
    return 0.0 if abs(value) < STICK_DEAD_ZONE else float(value)


def action_from_sticks(left: tuple[float, float], right: tuple[float, float]) -> np.ndarray:
    """The action of two sticks in pygame's axis convention (x right, y down, in [−1, 1]).

    As the game's virtual sticks: ``(run, leg, arm, tilt) = (left_x, −left_y,
    −right_y, −right_x)``, with a dead zone of ``STICK_DEAD_ZONE``.
    """
    values = [float(v) for v in (*left, *right)]
    if len(values) != 4 or not all(np.isfinite(values)):
        raise ValueError(f"sticks must be two finite (x, y) pairs, got {left!r}, {right!r}")
    lx, ly, rx, ry = (_dead_zone(v) for v in values)
    return np.clip(np.array([lx, -ly, -ry, -rx], dtype=np.float32), -1.0, 1.0)


def read_joystick(joystick: Any) -> np.ndarray:
    """The action of a ``pygame.joystick.Joystick``'s two sticks (axes 0, 1 and 2, 3;
    on a pad with 6 axes, the common SDL layout with the triggers on 2 and 5, axes 3, 4)."""
    n = joystick.get_numaxes()
    if n < 2:
        return np.zeros(4, dtype=np.float32)
    left = (joystick.get_axis(0), joystick.get_axis(1))
    if n >= 6:
        right = (joystick.get_axis(3), joystick.get_axis(4))
    elif n >= 4:
        right = (joystick.get_axis(2), joystick.get_axis(3))
    else:
        right = (0.0, 0.0)
    return action_from_sticks(left, right)


def controls_legend(axes: tuple[Axis, ...] = AXES) -> list[str]:
    """The lines of the on-screen controls legend."""
    lines = [f"{axis.name}: {axis.minus_label} / {axis.plus_label}" for axis in axes]
    return lines


def two_player_legend() -> list[str]:
    """The on-screen legend of the two key sets: four lines, player 0's run and legs, player
    1's, player 0's arm and tilt, player 1's (drawn in two columns, one per player)."""
    lines = []
    for first, second in ((0, 1), (2, 3)):
        for player, axes in enumerate(TWO_PLAYER_AXES):
            a, b = axes[first], axes[second]
            keys = [axis.minus_label.split()[0] + " / " + axis.plus_label.split()[0]
                    for axis in (a, b)]
            lines.append(f"player {player}: {a.name} {keys[0]}   {b.name} {keys[1]}")
    return lines
