"""The disturbance keywords every task takes: fixed levels, or ranges drawn per episode.

Each of :data:`DISTURBANCE_NAMES` is either a number, the level of every
episode, or a range ``(low, high)`` (a 2-tuple or list): each episode's level
is then drawn at reset from the env's own generator, uniform in
``[low, high]`` (``action_delay``: a whole number of steps, each of
``low, ..., high`` equally likely). A degenerate range ``(v, v)`` draws
nothing and runs exactly as the number ``v`` does; it is still reported.

A reset draws, before anything else, one ``rng.random(k)`` for the ``k``
ranges that are not degenerate, in the order of :data:`DISTURBANCE_NAMES`
(then the plant with the episode's ``param_spread``, then the start), so a
vector env whose sub-envs have the seeds ``s_i`` reproduces single envs with
the same seeds draw for draw.

The compiled step reads an episode's levels from its record
(``record.disturbance``, :data:`DISTURBANCE_DTYPE`), in the form the kernels
use: the lag's update factor instead of its time constant, the push
probability per step instead of the rate.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["DISTURBANCE_DTYPE", "DISTURBANCE_NAMES", "MAX_ACTION_DELAY", "Disturbances",
           "checked_level"]

#: Longest actuator delay, in control steps.
MAX_ACTION_DELAY = 10

#: The disturbance keywords, in the order a reset draws their ranges.
DISTURBANCE_NAMES = ("observation_noise_std", "push_rate", "push_impulse", "param_spread",
                     "action_delay", "actuator_time_constant", "torque_noise_mul",
                     "torque_noise_add")

#: One episode's levels as the kernels read them (``record.disturbance``).
DISTURBANCE_DTYPE = np.dtype([
    ("action_delay", np.int64),  # control steps
    ("lag_factor", np.float64),  # 1 - exp(-step / time constant); 1 without lag
    ("torque_noise_mul", np.float64),
    ("torque_noise_add", np.float64),  # as a fraction of Q_max
    ("observation_noise_std", np.float64),
    ("push_probability", np.float64),  # per step
    ("push_impulse", np.float64),  # N s
], align=True)

#: A keyword's value once checked: a number or a ``(low, high)`` range.
Level = float | int | tuple


def _checked_number(name: str, value: Any, where: str) -> float | int:
    """One level of keyword ``name`` (``where`` names it in messages), normalized."""
    if name == "action_delay":
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) \
                or not 0 <= value <= MAX_ACTION_DELAY:
            raise ValueError(f"{where} must be an integer number of control steps in "
                             f"[0, {MAX_ACTION_DELAY}], got {value!r}")
        return int(value)
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{where} must be a number or a range (low, high), got {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"{where} must be finite, got {value}")
    if value < 0:
        raise ValueError(f"{where} must be non-negative, got {value}")
    if name == "param_spread" and value >= 1.0:
        raise ValueError(f"{where} must be below 1 (a relative spread), got {value}")
    return float(value)


def checked_level(name: str, value: Any) -> Level:
    """The disturbance keyword ``name``'s ``value`` checked and normalized: a float (an
    int for ``action_delay``) or a ``(low, high)`` tuple of them. Raises ``TypeError`` or
    ``ValueError`` naming the keyword and the value."""
    if not isinstance(value, (tuple, list)):
        return _checked_number(name, value, name)
    if len(value) != 2:
        raise ValueError(f"{name} must be a number or a range (low, high) of two numbers, "
                         f"got {value!r}")
    low, high = (_checked_number(name, v, f"each end of the range {name}={value!r}")
                 for v in value)
    if low > high:
        raise ValueError(f"{name}={value!r}: a range's low end must not exceed its high end")
    return (low, high)


class Disturbances:
    """A task's disturbance levels (each keyword's checked value) and one episode's draw.

    ``ranged`` names the keywords given as ranges, in draw order: the keys of
    the episode's report (``info["disturbance"]``).
    """

    def __init__(self, levels: Mapping[str, Level], step_time: float) -> None:
        self.levels = {name: levels[name] for name in DISTURBANCE_NAMES}
        self.step_time = step_time
        self.ranged = tuple(name for name, value in self.levels.items()
                            if isinstance(value, tuple))
        #: Every keyword's level in an episode that draws nothing (a range at its low end).
        self.fixed = {name: value[0] if isinstance(value, tuple) else value
                      for name, value in self.levels.items()}
        #: (name, low, high - low, integer) of each range that draws.
        self._drawn = [(name, value[0], value[1] - value[0], name == "action_delay")
                       for name, value in self.levels.items()
                       if isinstance(value, tuple) and value[1] > value[0]]
        #: The kernels' row of an episode that draws nothing.
        self.fixed_row = self.kernel_row(self.fixed)
        #: Whether any keyword can be above zero. Without, the kernels read nothing of
        #: ``record.disturbance`` but the observation noise (zero), so a start may leave the
        #: row zeroed.
        self.active = any(self.upper(name) > 0 for name in DISTURBANCE_NAMES)

    def upper(self, name: str) -> float:
        """The highest level keyword ``name`` can take."""
        value = self.levels[name]
        return value[1] if isinstance(value, tuple) else value

    @property
    def draws(self) -> bool:
        """Whether a reset draws levels (some range is not degenerate)."""
        return bool(self._drawn)

    def draw(self, rng: np.random.Generator) -> dict[str, float | int]:
        """One episode's levels of every keyword: one ``rng.random(k)`` for the ``k`` ranges
        that draw (none, and nothing drawn, without them)."""
        levels = self.fixed.copy()
        if self._drawn:
            for (name, low, span, integer), u in zip(self._drawn,
                                                      rng.random(len(self._drawn)).tolist()):
                # u < 1, but u * (span + 1) may round up to span + 1
                levels[name] = low + min(int(u * (span + 1)), span) if integer \
                    else low + span * u
        return levels

    def kernel_row(self, levels: Mapping[str, float | int]) -> tuple:
        """The ``record.disturbance`` row (:data:`DISTURBANCE_DTYPE`) of an episode's levels."""
        tau = levels["actuator_time_constant"]
        lag_factor = -math.expm1(-self.step_time / tau) if tau > 0.0 else 1.0
        return (levels["action_delay"], lag_factor, levels["torque_noise_mul"],
                levels["torque_noise_add"], levels["observation_noise_std"],
                -math.expm1(-levels["push_rate"] * self.step_time), levels["push_impulse"])
