"""What a task is: its config, its data layouts, its start, its kernels, its info.

A task is a frozen dataclass deriving from :class:`Task`. Its fields are the
task's keywords (``gymnasium.make(id, **kwargs)`` reaches every one of them);
the fields every task shares are declared here: the plant (``params`` and any
of its fields by name), the control period and substeps, the action scaling,
the episode's length and the disturbances (each a number or a per-episode
range, :mod:`drubble_gym.shell.disturbances`). Its class attributes declare, once
and by name, everything the compiled kernels exchange with Python:

``record_fields``
    The per-env state the kernels keep between steps (after the shared
    ``player`` 8-state, the shell's own ``shell`` part and the episode's
    disturbance levels ``disturbance``): a numpy
    structured dtype, read by name in the kernels (``record.ball[0]``,
    ``record.bounces``) and in Python (``records["bounces"]``).
``config_fields``
    The task's constants handed to the kernels (after the shell's own
    ``shell`` part and the observation box ``obs_low``, ``obs_high``).
``output_fields``
    What one step reports; every field is an ``info`` key (after the shared
    ``Q``). A scalar float field becomes a Python ``float``, an integer field an
    ``int``, a boolean field a ``bool`` and an array field a numpy array.
``termination_reasons``
    :data:`~drubble_gym.shell.kernels.PLAYER_TERMINATIONS` and the task's own;
    a kernel's return code is a position in this tuple.
``reset_options``
    The per-env ``reset(options=...)`` entries and their sizes; a vector env
    takes each as one row for all envs or one row per env.
``kernels``
    The task's compiled entry points (:class:`TaskKernels`).

The shell (:mod:`drubble_gym.shell.env`, :mod:`drubble_gym.shell.vector_env`)
does everything else: seeding, option checking, autoreset, truncation, info,
rendering, pickling.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, ClassVar, NamedTuple

import numpy as np
from gymnasium import spaces

from .. import generated_dynamics as gen
from ..params import Params
from .disturbances import (
    DISTURBANCE_DTYPE,
    DISTURBANCE_NAMES,
    MAX_ACTION_DELAY,
    Disturbances,
    checked_level,
)
from .kernels import PLAYER_TERMINATIONS

__all__ = ["MAX_ACTION_DELAY", "MAX_SUBSTEPS", "MirrorSymmetry", "Task", "TaskKernels",
           "check_fields"]

#: Upper bound on ``substeps``: 100 RK4 steps per 20 ms period is already a
#: 0.2 ms step, far below anything the dynamics need; huge values only freeze a step.
MAX_SUBSTEPS = 100
#: Upper bound on ``dt`` (s): RK4 on the stiffest mode (the 2.2 Hz arm, damped)
#: stays accurate well past this with the default substeps.
MAX_DT = 0.1

#: The shell's part of every env's record (``record.shell``): the disturbance
#: stream, the delayed commands and the lagged inputs.
SHELL_STATE_DTYPE = np.dtype([
    ("rng", np.uint64, (1,)),  # SplitMix64 state
    ("queue", np.float64, (MAX_ACTION_DELAY, 4)),  # commands waiting to be applied
    ("queue_head", np.int64),
    ("applied", np.float64, (4,)),  # the inputs applied last step (the lag's state)
], align=True)
#: The shell's constants in every task's config (``cfg.shell``). The disturbances'
#: levels are each episode's own, in its record (``record.disturbance``); the config
#: only says which of them can be on in any episode.
SHELL_CONFIG_DTYPE = np.dtype([
    ("dt", np.float64),  # time one env step integrates (s)
    ("substeps", np.int64),
    ("action_scale", np.float64, (4,)),  # what an action is divided by to normalize it
    ("q_max", np.float64, (4,)),
    ("actuators_ideal", np.bool_),  # no delay, lag or torque noise: the command is applied
    ("pushes", np.bool_),  # the push rate can be above zero
    ("observation_noise", np.bool_),  # the observation noise can be above zero
], align=True)

_SHARED_RECORD = [("player", np.float64, (8,)), ("shell", SHELL_STATE_DTYPE),
                  ("disturbance", DISTURBANCE_DTYPE)]
_SHARED_OUTPUT = [("reward", np.float64), ("Q", np.float64, (4,))]


class MirrorSymmetry(NamedTuple):
    """A mirror that maps the task's trajectories to trajectories with the same rewards:
    observation entry ``i`` goes to ``2 c_i - o_i`` where ``observation_signs[i]`` is -1
    (``c`` the ``observation_centre``) and stays where it is 1; action entry ``j`` changes
    sign where ``action_signs[j]`` is -1."""

    observation_signs: np.ndarray
    observation_centre: np.ndarray
    action_signs: np.ndarray


class TaskKernels(NamedTuple):
    """A task's compiled entry points, each a numba function defined in the task's module.

    ``step_one(records, action, p, cfg, obs, out) -> code`` steps ``records[0]``;
    ``step_many(records, actions, p, cfg, skip, obs, out, codes)`` steps every
    env not in ``skip`` in parallel; ``start_one(records, i, p, cfg, obs) -> code``
    observes env ``i`` after a reset and returns its termination code. Each is
    a few lines around the task's own ``step(record, action, p, cfg, obs, out)``
    and ``start(record, p, cfg, obs)``: numba caches a compiled function only
    when the functions it calls are module globals (a function passed as an
    argument would be compiled anew in every process), so the task module, not
    the shell, names them.

    ``start_many(records, draws, constants, p, cfg, obs) -> int`` (optional)
    starts the zeroed ``records[j]`` from the uniform draws ``draws[j]`` (a row
    of ``Task.start_draws`` numbers from ``rng.random``) as ``Task.start`` does
    without options on the nominal plant, with ``Task.start_constants()``, and
    observes each; it returns the first ``j`` whose start is terminal, or -1.
    The shell uses it for every start without options when the plant is not
    sampled and a step draws nothing, so that many starts are one call.
    """

    step_one: Callable[..., int]
    step_many: Callable[..., None]
    start_one: Callable[..., int]
    start_many: Callable[..., int] | None = None


def check_fields(config: Any, *, reals: tuple[str, ...] = (), positive: tuple[str, ...] = (),
                 non_negative: tuple[str, ...] = (), integers: tuple[str, ...] = (),
                 flags: tuple[str, ...] = ()) -> None:
    """Validate and normalize fields of a frozen config dataclass in place: finite
    numbers (optionally positive / non-negative) become floats, positive integers
    ints, flags bools; a wrong value raises TypeError or ValueError naming it."""
    for name in reals + positive + non_negative:
        value = getattr(config, name)
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise TypeError(f"{name} must be a number, got {value!r}")
        if not math.isfinite(value):
            raise ValueError(f"{name} must be finite, got {value}")
        if name in positive and value <= 0:
            raise ValueError(f"{name} must be positive, got {value}")
        if name in non_negative and value < 0:
            raise ValueError(f"{name} must be non-negative, got {value}")
        object.__setattr__(config, name, float(value))
    for name in integers:
        value = getattr(config, name)
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ValueError(f"{name} must be a positive integer, got {value!r}")
        object.__setattr__(config, name, int(value))
    for name in flags:
        value = getattr(config, name)
        if not isinstance(value, (bool, np.bool_)):
            raise TypeError(f"{name} must be a bool, got {value!r}")
        object.__setattr__(config, name, bool(value))


@dataclass(frozen=True)
class Task:
    """The keywords every task takes (see the module docstring for what a task declares)."""

    params: Params = field(default_factory=Params)
    dt: float = 0.02
    substeps: int = 4
    physical_actions: bool = False
    time_limit: float = 10.0
    # The disturbances: each a number or a range (low, high) drawn per episode.
    observation_noise_std: float | tuple[float, float] = 0.0
    push_rate: float | tuple[float, float] = 0.0
    push_impulse: float | tuple[float, float] = 0.0
    param_spread: float | tuple[float, float] = 0.0
    action_delay: int | tuple[int, int] = 0
    actuator_time_constant: float | tuple[float, float] = 0.0
    torque_noise_mul: float | tuple[float, float] = 0.0
    torque_noise_add: float | tuple[float, float] = 0.0

    env_id: ClassVar[str] = ""
    obs_dim: ClassVar[int] = 8
    record_fields: ClassVar[list[tuple]] = []
    config_fields: ClassVar[list[tuple]] = []
    output_fields: ClassVar[list[tuple]] = []
    termination_reasons: ClassVar[tuple[str | None, ...]] = PLAYER_TERMINATIONS
    reset_options: ClassVar[dict[str, int]] = {"state": 8}
    kernels: ClassVar[TaskKernels]
    #: Numbers a start without options draws, all at once with ``rng.random``
    #: (the columns of ``TaskKernels.start_many``'s draws; used only with it).
    start_draws: ClassVar[int] = 0
    # Built from the field lists when a task class is defined.
    record_dtype: ClassVar[np.dtype]
    config_dtype: ClassVar[np.dtype]
    output_dtype: ClassVar[np.dtype]

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        cls.record_dtype = np.dtype(_SHARED_RECORD + cls.record_fields, align=True)
        cls.output_dtype = np.dtype(_SHARED_OUTPUT + cls.output_fields, align=True)
        cls.config_dtype = np.dtype([
            ("shell", SHELL_CONFIG_DTYPE),
            ("obs_low", np.float64, (cls.obs_dim,)),
            ("obs_high", np.float64, (cls.obs_dim,)),
            *cls.config_fields,
        ], align=True)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_kwargs(cls, params: Params | None = None, **kwargs: Any) -> Task:
        """The task from ``gymnasium.make`` keywords: task options and parameter overrides
        (``mp=60.0``) by name; an unknown name raises ``ValueError`` listing the known ones."""
        task_names = {f.name for f in dataclasses.fields(cls)} - {"params"}
        param_names = set(Params.field_names())
        unknown = set(kwargs) - task_names - param_names
        if unknown:
            hint = (" (the episode length is the task's time_limit, in seconds)"
                    if "max_episode_steps" in unknown else "")
            raise ValueError(
                f"unknown keyword argument(s) {sorted(unknown)} for {cls.env_id}{hint}; "
                f"task options: {sorted(task_names)}; parameter overrides: {sorted(param_names)}"
            )
        if params is None:
            params = Params()
        elif not isinstance(params, Params):
            raise TypeError(f"params must be a drubble_gym.Params, got {type(params).__name__}")
        overrides = {k: v for k, v in kwargs.items() if k in param_names}
        if overrides:
            params = dataclasses.replace(params, **overrides)
        return cls(params=params, **{k: v for k, v in kwargs.items() if k in task_names})

    def __post_init__(self) -> None:
        if not isinstance(self.params, Params):
            raise TypeError(f"params must be a drubble_gym.Params, got {self.params!r}")
        check_fields(self, positive=("dt", "time_limit"), integers=("substeps",),
                     flags=("physical_actions",))
        for name in DISTURBANCE_NAMES:
            object.__setattr__(self, name, checked_level(name, getattr(self, name)))
        if self.dt > MAX_DT:
            raise ValueError(f"dt must be at most {MAX_DT} s, got {self.dt}")
        if self.substeps > MAX_SUBSTEPS:
            raise ValueError(f"substeps must be at most {MAX_SUBSTEPS}, got {self.substeps}")
        self._validate()

    def _validate(self) -> None:
        """Task-specific checks of the fields (raise ``ValueError``/``TypeError``)."""

    # ------------------------------------------------------------------ derived values
    @property
    def step_time(self) -> float:
        """Time one env step integrates (s); the juggling game runs at a pace."""
        return self.dt

    @property
    def episode_steps(self) -> int:
        """Steps after which an episode is truncated: ``time_limit`` s of task time."""
        return max(1, math.ceil(self.time_limit / self.step_time - 1e-9))

    @cached_property
    def disturbances(self) -> Disturbances:
        """The disturbance keywords' levels and ranges, and an episode's draw."""
        return Disturbances({name: getattr(self, name) for name in DISTURBANCE_NAMES},
                            self.step_time)

    @property
    def randomized(self) -> bool:
        """Whether some disturbance keyword is a range (each episode reports its draw)."""
        return bool(self.disturbances.ranged)

    @property
    def draws_per_step(self) -> bool:
        """Whether a step can draw random numbers (pushes, observation or torque noise)."""
        upper = self.disturbances.upper
        return (upper("push_rate") > 0.0 or upper("observation_noise_std") > 0.0
                or upper("torque_noise_mul") > 0.0 or upper("torque_noise_add") > 0.0)

    @property
    def actuators_ideal(self) -> bool:
        """No actuator delay, lag or torque noise in any episode: the commanded inputs are
        applied."""
        upper = self.disturbances.upper
        return (upper("action_delay") == 0 and upper("actuator_time_constant") == 0.0
                and upper("torque_noise_mul") == 0.0 and upper("torque_noise_add") == 0.0)

    def observation_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The observation box (float64 ``low``, ``high``)."""
        raise NotImplementedError

    def observation_space(self) -> spaces.Box:
        low, high = self.observation_bounds()
        return spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)

    def action_space(self) -> spaces.Box:
        high = (self.params.q_max if self.physical_actions else np.ones(4)).astype(np.float32)
        return spaces.Box(-high, high, dtype=np.float32)

    def kernel_config(self) -> np.ndarray:
        """The kernels' constants: a structured array of one ``config_dtype`` row."""
        cfg = np.zeros(1, self.config_dtype)
        row = cfg[0]
        row["obs_low"], row["obs_high"] = self.observation_bounds()
        shell = row["shell"]
        shell["dt"] = self.step_time
        shell["substeps"] = self.substeps
        shell["action_scale"] = self.params.q_max if self.physical_actions else 1.0
        shell["q_max"] = self.params.q_max
        shell["actuators_ideal"] = self.actuators_ideal
        upper = self.disturbances.upper
        shell["pushes"] = -math.expm1(-upper("push_rate") * self.step_time) > 0.0
        shell["observation_noise"] = upper("observation_noise_std") > 0.0
        self._fill_config(row)
        return cfg

    def _fill_config(self, row: np.void) -> None:
        """Write the task's own ``config_fields`` into the config row."""

    # ------------------------------------------------------------------ episodes
    # Each draws from the generator in a fixed order, so that a vector env
    # reproduces N single envs draw for draw.
    def sample_plant(self, rng: np.random.Generator, spread: float | None = None) -> Params:
        """The plant for one episode: nominal, or with each model parameter scaled
        by ``U(1 − spread, 1 + spread)`` (not the input strengths). ``spread`` is the
        episode's ``param_spread`` level (by default the keyword's, which must then be a
        number, not a range)."""
        if spread is None:
            if isinstance(self.param_spread, tuple):
                raise ValueError(f"param_spread is a range {self.param_spread}: pass the "
                                 f"episode's spread")
            spread = self.param_spread
        if spread == 0.0:
            return self.params
        factors = rng.uniform(1.0 - spread, 1.0 + spread, len(gen.PARAMETER_NAMES))
        return self.params.scaled(dict(zip(gen.PARAMETER_NAMES, factors.tolist())))

    def check_reset_options(self, options: dict[str, Any]) -> None:
        """Task rules for one env's options beyond their shape (raise ``ValueError``).
        ``options`` holds only the entries given, each a float64 array of its size."""

    def start(self, rng: np.random.Generator, options: dict[str, np.ndarray], plant: Params,
              record: np.void) -> None:
        """Write a new episode's start into ``record`` (zeroed), drawing from ``rng``."""
        raise NotImplementedError

    def start_constants(self) -> np.ndarray:
        """The float64 constants ``TaskKernels.start_many`` takes (for the nominal plant)."""
        raise NotImplementedError

    @property
    def starts_in_batches(self) -> bool:
        """Whether a start without options can go through ``TaskKernels.start_many``: the
        kernel exists, the plant is not sampled and no step draws (so a start draws only
        its disturbance levels and its ``start_draws`` uniform numbers)."""
        return (self.kernels.start_many is not None and self.start_draws > 0
                and self.disturbances.upper("param_spread") == 0.0 and not self.draws_per_step)

    def mirror_symmetry(self) -> MirrorSymmetry | None:
        """The task's mirror symmetry, or None when it declares none."""
        return None

    # ------------------------------------------------------------------ rendering
    def renderer_options(self) -> dict[str, Any]:
        """Keyword arguments of :class:`~drubble_gym.rendering.DrubbleRenderer` for this task."""
        return {"wrist_offset": self.params.d}

    def scene(self, record: np.void, plant: Params, hud: HudValues) -> dict[str, Any]:
        """Keyword arguments of ``DrubbleRenderer.draw`` for one env's frame."""
        raise NotImplementedError


class HudValues(NamedTuple):
    """What the shell knows of an episode in progress, for a task's HUD."""

    steps: int
    last_reward: float
    episode_return: float
    last_output: np.void | None
