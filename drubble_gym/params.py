"""Physical parameters of the player-and-stool model.

The defaults are the original game's values, derived from the frequencies,
damping ratios and strengths it states rather than typed in as rounded
numbers; docs/design.md, section 4 ("Parameters"), has the table with units,
the derivation of each default and the note on the wrist's damping ratio.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from enum import IntEnum
from functools import cached_property
from numbers import Real

import numpy as np

from .generated_dynamics import PARAMETER_NAMES, STATE_NAMES

#: Positions of the model parameters in ``Params.vector`` (the generated code's
#: order), by name: compiled kernels read ``p[ParamIndex.g]``, never ``p[3]``.
ParamIndex = IntEnum("ParamIndex", {name: i for i, name in enumerate(PARAMETER_NAMES)})
#: Positions in the 8-state vector ``(x, y, l, theta, x_dot, y_dot, l_dot, theta_dot)``.
StateIndex = IntEnum("StateIndex", {name: i for i, name in enumerate(STATE_NAMES)})

_PLAYER_MASS = 50.0
_STOOL_MASS = 2.0
_TOTAL_MASS = _PLAYER_MASS + _STOOL_MASS
_ARM_REST = 1.5
_GRAVITY = 9.81


def _hz(frequency: float) -> float:
    return (2.0 * math.pi * frequency) ** 2


_KY = _TOTAL_MASS * _hz(0.8)  # leg bounce at 0.8 Hz
_KL = _STOOL_MASS * _hz(2.2)  # arm extension at 2.2 Hz
_KTH = _STOOL_MASS * _ARM_REST**2 * _hz(1.25)  # stool rocking at 1.25 Hz
_QX_MAX = 1.5 * _TOTAL_MASS * _GRAVITY  # runs at 1.5 g


def _critical(ratio: float, stiffness: float) -> float:
    """Damping coefficient for a damping ratio, using the total mass."""
    return 2.0 * ratio * math.sqrt(stiffness * _TOTAL_MASS)


_MASSES = ("mp", "ms")
_NON_NEGATIVE = ("g", "Ky", "Kl", "Kth", "Cx", "Cy", "Cl", "Cth")
_POSITIVE = ("y0", "l0", "Qx_max", "Qy_max", "Ql_max", "Qth_max")


@dataclass(frozen=True)
class Params:
    """Parameters of the dRuBbLe plant, SI units.

    ``dataclasses.replace(params, mp=60.0)`` gives a variant; note that the
    stiffnesses and strengths are not rescaled with the masses.
    """

    mp: float = _PLAYER_MASS  # kg, player
    ms: float = _STOOL_MASS  # kg, stool
    d: float = 0.3  # m, player centre of mass to the wrist pivot
    g: float = _GRAVITY  # m/s^2, gravity (acts along -y)
    y0: float = 1.5  # m, leg spring rest height
    l0: float = _ARM_REST  # m, arm spring rest length
    Ky: float = _KY  # N/m, leg stiffness
    Kl: float = _KL  # N/m, arm stiffness
    Kth: float = _KTH  # N m/rad, wrist stiffness
    Cx: float = _QX_MAX / 10.0  # N s/m, ground damping: top running speed 10 m/s
    Cy: float = _critical(0.10, _KY)  # N s/m, leg damping
    Cl: float = _critical(0.08, _KL)  # N s/m, arm damping
    Cth: float = _critical(0.09, _KTH)  # N m s/rad, wrist damping
    Qx_max: float = _QX_MAX  # N, run strength
    Qy_max: float = 0.3 * _KY  # N, leg strength
    Ql_max: float = 0.3 * _KL  # N, arm strength
    Qth_max: float = 0.8 * _KTH  # N m, wrist strength

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, Real):
                raise TypeError(f"Params.{f.name} must be a real number, got {value!r}")
            value = float(value)
            if not math.isfinite(value):
                raise ValueError(f"Params.{f.name} must be finite, got {value}")
            if f.name in _MASSES and value <= 0.0:
                raise ValueError(f"Params.{f.name} is a mass and must be positive, got {value}")
            if f.name in _POSITIVE and value <= 0.0:
                raise ValueError(f"Params.{f.name} must be positive, got {value}")
            if f.name in _NON_NEGATIVE and value < 0.0:
                raise ValueError(f"Params.{f.name} must be non-negative, got {value}")
            object.__setattr__(self, f.name, value)

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    @cached_property
    def vector(self) -> np.ndarray:
        """The model parameters in the generated code's order (read-only float64)."""
        values = np.array([getattr(self, name) for name in PARAMETER_NAMES], dtype=np.float64)
        values.flags.writeable = False
        return values

    @cached_property
    def q_max(self) -> np.ndarray:
        """Input strengths (Qx_max, Qy_max, Ql_max, Qth_max), read-only float64."""
        values = np.array([self.Qx_max, self.Qy_max, self.Ql_max, self.Qth_max])
        values.flags.writeable = False
        return values

    @property
    def total_mass(self) -> float:
        return self.mp + self.ms

    def scaled(self, factors: dict[str, float]) -> Params:
        """A copy with some fields multiplied by the given factors."""
        unknown = set(factors) - set(self.field_names())
        if unknown:
            raise ValueError(f"unknown parameter(s) {sorted(unknown)}; "
                             f"known: {', '.join(self.field_names())}")
        return dataclasses.replace(
            self, **{name: getattr(self, name) * factor for name, factor in factors.items()}
        )
