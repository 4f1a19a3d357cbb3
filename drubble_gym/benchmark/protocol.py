"""The scored robustness protocols: fixed axes, levels, seeds and scoring rules.

A :class:`Protocol` is a versioned, frozen definition. Every controller is
built once from the *nominal* env and then run, unchanged, on every level of
every axis; each level perturbs the plant the controller acts on (its
``Params``) or adds a disturbance through the env's own keywords. Its
:meth:`Protocol.digest` (SHA-256 of the definition's canonical JSON) is
recorded in :data:`RECORDED_DIGESTS` beside the name and version: changing a
level, a seed, a weight or a scoring constant changes the digest, and the
tests refuse the change until the version is bumped and the new digest
recorded.

Scoring (the same rule for every axis of every protocol):

* a *level* runs the controller from each of the protocol's ``level_seeds``
  (``reset(seed=s)``) and reports the success rate and the means of the
  episode figures;
* its *level score* is ``0`` unless the success rate exceeds
  ``pass_fraction`` (the controller succeeds on most starts), else
  ``clip(mean(score_figure) / score_scale, 0, 1)``: weighted by the return
  (``Drubble-v0``: the return over its maximum, 500) or by the bounces
  (``DrubbleJuggle-v0``: bounces over 100);
* an *axis score* is the mean of its level scores, in ``[0, 1]``;
* the *total score* is the mean of the axis scores weighted by each axis's
  ``weight``.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

__all__ = ["PROTOCOLS", "RECORDED_DIGESTS", "Axis", "Level", "Protocol", "get_protocol"]


@dataclass(frozen=True)
class Level:
    """One setting of an axis: extra ``gymnasium.make`` keywords and/or factors
    applied to fields of the nominal ``Params`` (the plant, not the controller)."""

    label: str
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    param_scale: Mapping[str, float] = field(default_factory=dict)

    def setting(self) -> str:
        """The level as text: ``"mp*0.7, ms*0.7"`` or ``"action_delay=2"``."""
        parts = [f"{k}*{v:g}" for k, v in self.param_scale.items()]
        parts += [f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}"
                  for k, v in self.env_kwargs.items()]
        return ", ".join(parts) or "nominal"

    def definition(self) -> dict[str, Any]:
        return {"label": self.label, "env_kwargs": dict(self.env_kwargs),
                "param_scale": dict(self.param_scale)}


@dataclass(frozen=True)
class Axis:
    """One robustness axis: a named sweep of levels and its weight in the total."""

    name: str
    description: str
    weight: float
    levels: tuple[Level, ...]

    @property
    def keywords(self) -> tuple[str, ...]:
        """The env keywords the axis's levels need (beyond the nominal ones)."""
        return tuple(sorted({k for lv in self.levels for k in lv.env_kwargs}))

    def definition(self) -> dict[str, Any]:
        return {"name": self.name, "description": self.description, "weight": self.weight,
                "levels": [lv.definition() for lv in self.levels]}


@dataclass(frozen=True)
class Protocol:
    """A fixed, versioned robustness protocol for one env id (module docstring)."""

    name: str
    env_id: str
    version: int
    description: str
    #: keywords of every env of the protocol, nominal included
    env_kwargs: Mapping[str, Any]
    #: starts of the nominal level (the nominal table)
    nominal_seeds: tuple[int, ...]
    #: starts of every other level
    level_seeds: tuple[int, ...]
    axes: tuple[Axis, ...]
    #: a level scores only when its success rate is above this fraction
    pass_fraction: float
    #: per-episode figure whose mean weights a passing level (``"return"``, ``"bounces"``)
    score_figure: str
    #: the mean of ``score_figure`` that scores 1
    score_scale: float

    def axis(self, name: str) -> Axis:
        for a in self.axes:
            if a.name == name:
                return a
        raise ValueError(f"protocol {self.name} has no axis {name!r}; "
                         f"its axes: {', '.join(a.name for a in self.axes)}")

    @property
    def total_weight(self) -> float:
        return float(sum(a.weight for a in self.axes))

    # The scoring rules (module docstring), the one definition the runner and the checks of
    # a results file use.
    def level_score(self, success_rate: float, figure_mean: float) -> float:
        """0 unless ``success_rate > pass_fraction``, else
        ``clip(figure_mean / score_scale, 0, 1)``."""
        if not success_rate > self.pass_fraction or not math.isfinite(figure_mean):
            return 0.0
        return float(min(1.0, max(0.0, figure_mean / self.score_scale)))

    @staticmethod
    def axis_score(level_scores: Sequence[float]) -> float:
        """The mean of an axis's level scores."""
        return float(sum(level_scores) / len(level_scores))

    def total_score(self, axis_scores: Mapping[str, float]) -> float:
        """The mean of the scores of the axes that ran, weighted by each axis's weight."""
        weight = sum(self.axis(a).weight for a in axis_scores)
        return float(sum(self.axis(a).weight * s for a, s in axis_scores.items()) / weight)

    @property
    def episodes(self) -> int:
        """Episodes of one full run of one controller."""
        return len(self.nominal_seeds) + len(self.level_seeds) * sum(
            len(a.levels) for a in self.axes)

    def definition(self) -> dict[str, Any]:
        """Everything that fixes the protocol's results, as JSON-ready data."""
        return {
            "name": self.name, "env_id": self.env_id, "version": self.version,
            "env_kwargs": dict(self.env_kwargs),
            "nominal_seeds": list(self.nominal_seeds), "level_seeds": list(self.level_seeds),
            "axes": [a.definition() for a in self.axes],
            "pass_fraction": self.pass_fraction, "score_figure": self.score_figure,
            "score_scale": self.score_scale,
        }

    def digest(self) -> str:
        """SHA-256 (hex) of the definition's canonical JSON."""
        text = json.dumps(self.definition(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()


def _scale_axis(name: str, fields: tuple[str, ...], what: str) -> Axis:
    factors = (0.7, 0.8, 0.9, 1.1, 1.2, 1.3)
    return Axis(
        name=name,
        description=f"plant mismatch: the {what} ({', '.join(fields)}) scaled by "
                    f"{', '.join(f'{f:g}' for f in factors)}; the controller keeps the nominal "
                    "model",
        weight=0.5,
        levels=tuple(Level(f"x{f:g}", param_scale={p: f for p in fields}) for f in factors),
    )


def _keyword_axis(name: str, description: str, keyword: str, values: tuple,
                  unit: str = "") -> Axis:
    return Axis(name=name, description=description, weight=1.0,
                levels=tuple(Level(f"{v:g}{unit}", env_kwargs={keyword: v}) for v in values))


_OBS_NOISE = _keyword_axis(
    "obs_noise", "Gaussian noise of this standard deviation (SI units) on every observation "
    "component (observation_noise_std)", "observation_noise_std",
    (0.01, 0.02, 0.03, 0.05, 0.075, 0.1))
_DELAY = _keyword_axis(
    "delay", "the commands applied this many control steps late (action_delay)",
    "action_delay", (0, 1, 2, 3, 4, 5), " steps")
_LAG = _keyword_axis(
    "actuator_lag", "a first-order lag of this time constant (s) on the applied forces Q "
    "(actuator_time_constant)", "actuator_time_constant",
    (0.01, 0.02, 0.04, 0.06, 0.08, 0.1), " s")
_TORQUE_NOISE = Axis(
    name="torque_noise",
    description="noise on the applied forces Q: multiplicative of this relative standard "
                "deviation (torque_noise_mul) and additive of half of it as a fraction of "
                "Q_max (torque_noise_add)",
    weight=1.0,
    levels=tuple(Level(f"{m:g}", env_kwargs={"torque_noise_mul": m, "torque_noise_add": m / 2})
                 for m in (0.05, 0.1, 0.2, 0.3, 0.4, 0.5)),
)
_PUSHES = Axis(
    name="pushes",
    description="random horizontal pushes on the player: a Poisson process of this rate "
                "(1/s), each of this impulse (N s) with a random sign (push_rate, push_impulse)",
    weight=1.0,
    levels=tuple(Level(f"{r:g}/s x {i:g} N s", env_kwargs={"push_rate": r, "push_impulse": i})
                 for r, i in ((1.0, 25.0), (1.0, 50.0), (2.0, 75.0), (2.0, 100.0),
                              (4.0, 150.0), (4.0, 200.0))),
)

DRUBBLE_V1 = Protocol(
    name="drubble-v1",
    env_id="Drubble-v0",
    version=1,
    description="Drubble-v0 robustness protocol v1: plant mismatch per parameter family, "
                "observation noise, actuator delay, actuator lag, force noise, pushes",
    env_kwargs={},
    nominal_seeds=tuple(range(100)),
    level_seeds=tuple(range(100, 120)),
    axes=(
        _scale_axis("mass", ("mp", "ms"), "masses"),
        _scale_axis("stiffness", ("Ky", "Kl", "Kth"), "spring stiffnesses"),
        _scale_axis("damping", ("Cx", "Cy", "Cl", "Cth"), "dampers"),
        _scale_axis("strength", ("Qx_max", "Qy_max", "Ql_max", "Qth_max"), "input strengths"),
        _OBS_NOISE, _DELAY, _LAG, _TORQUE_NOISE, _PUSHES,
    ),
    pass_fraction=0.5,
    score_figure="return",
    score_scale=500.0,
)

JUGGLE_V1 = Protocol(
    name="juggle-v1",
    env_id="DrubbleJuggle-v0",
    version=1,
    description="DrubbleJuggle-v0 (hard) robustness protocol v1: observation noise and "
                "actuator delay",
    env_kwargs={"difficulty": "hard"},
    nominal_seeds=tuple(range(100)),
    level_seeds=tuple(range(100, 120)),
    axes=(_OBS_NOISE, _DELAY),
    pass_fraction=0.5,
    score_figure="bounces",
    score_scale=100.0,
)

#: the protocols by name
PROTOCOLS: dict[str, Protocol] = {p.name: p for p in (DRUBBLE_V1, JUGGLE_V1)}

#: the digest of each protocol's definition, recorded when its version was fixed
RECORDED_DIGESTS: dict[str, str] = {
    "drubble-v1": "14414c08288922c00a6cadb466d0ea7a67aa12a3cd9fa00f343d5fe5d5b8b701",
    "juggle-v1": "504bba3a68f339f22952b98b9ea4291f6cbf3d697b3f94f4970c9ef071a7a839",
}


def get_protocol(name: str) -> Protocol:
    """The protocol called ``name`` (``ValueError`` listing the known ones otherwise)."""
    if isinstance(name, Protocol):
        return name
    try:
        return PROTOCOLS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown protocol {name!r}; known: {', '.join(PROTOCOLS)}") from None
