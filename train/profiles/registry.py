"""Task profiles: what training, evaluation and the benchmark do per env id.

One :class:`TaskProfile` per registered drubble env id says which controller is
the baseline (LQR on ``Drubble-v0``, the game's computer player on
``DrubbleJuggle-v0``), which controllers the benchmark offers, which figures an
episode yields and how they are aggregated into table columns, and which
disturbance conditions the benchmark's robustness block runs. The profile is
found by the env id (``profile_for``), never guessed from the id's spelling.

Any other Gymnasium id (``Pendulum-v1``, ...) gets :data:`GENERIC`: it trains
and evaluates on the return alone, with no baseline, and the benchmark refuses
it (``benchmark=False``).

Controller factories take the env the controller will act in and return a
controller matched to it: its nominal plant, its target or difficulty, and its
action scaling (``physical_actions=True`` envs get actions in N, N, N, N·m).
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

# Drubble-v0's episode figures and success rule are the installed package's, shared
# with the robustness protocol (drubble_gym.benchmark).
from drubble_gym.benchmark.figures import (  # noqa: F401  (re-exported)
    SUCCESS_RADIUS,
    SUCCESS_WINDOW,
    seat_figures,
)
from train.profiles.envs import episode_length, import_envs

ControllerFactory = Callable[[gym.Env], Any]


@dataclass(frozen=True)
class Column:
    """One aggregate column: ``agg`` (mean, std, max or count) of the per-episode
    figure ``source`` over a controller's episodes."""

    key: str
    source: str
    agg: str = "mean"

    def __post_init__(self) -> None:
        if self.agg not in ("mean", "std", "max", "count"):
            raise ValueError(f"unknown aggregation {self.agg!r} for column {self.key!r}")


@dataclass(frozen=True)
class Cell:
    """One Markdown table cell: a header and a function of an aggregate row."""

    header: str
    text: Callable[[dict], str]


@dataclass(frozen=True)
class TaskProfile:
    """Everything task-specific the training tools need for one env id."""

    env_id: str
    #: ``f(ep, env) -> {figure: value}`` for one ``run_episode`` result
    episode_figures: Callable[[dict, gym.Env], dict]
    columns: tuple[Column, ...]
    cells: tuple[Cell, ...]
    #: the cells of the robustness table (after a condition cell)
    robust_cells: tuple[Cell, ...] = ()
    #: controller name -> factory; the benchmark's choice
    controllers: Mapping[str, ControllerFactory] = field(default_factory=dict)
    default_controllers: tuple[str, ...] = ()
    #: the controller the trained policy is compared with (None: no baseline)
    baseline: str | None = None
    baseline_label: str | None = None
    #: per-episode figures whose means the evaluation reports beside the return
    eval_figures: tuple[str, ...] = ()
    #: condition name -> extra env keywords; "nominal" first and always {}
    conditions: Mapping[str, Mapping[str, Any]] = field(
        default_factory=lambda: {"nominal": {}})
    #: env keywords the benchmark command line may set (e.g. "difficulty")
    benchmark_options: tuple[str, ...] = ()
    #: whether ``python -m train benchmark`` runs this env at all
    benchmark: bool = True
    #: base name of the benchmark's CSV and Markdown files
    benchmark_file: str = "benchmark"
    #: per-step array of ``run_episode`` plotted against time (None: no plot)
    trace: str | None = None
    #: what one start is called in titles ("starts", "throws")
    start_word: str = "starts"
    #: how a policy is trained: "sb3" (``python -m train fit``) or "selfplay" (against a
    #: pool of its own snapshots and the computer player, ``python -m train selfplay``)
    trainer: str = "sb3"
    #: the two-player envs' measure instead of the return: "volley" (points against the
    #: computer player, random and zero, and the pool's Elo) or "double" (games of a pair)
    matches: str | None = None

    def make_baseline(self, env: gym.Env):
        """The baseline controller for ``env``, or None when the task has none."""
        if self.baseline is None:
            return None
        return self.controllers[self.baseline](env)

    def title(self, n_seeds: int, env_kwargs: Mapping[str, Any]) -> str:
        seeds = f"{n_seeds} {self.start_word} (seeds 0..{n_seeds - 1})"
        shown = {k: env_kwargs[k] for k in self.benchmark_options if k in env_kwargs}
        extra = ", ".join(f"{k}={v}" for k, v in shown.items())
        return f"{self.env_id}{f' ({extra})' if extra else ''}, {seeds}"


# --------------------------------------------------------------------------- controllers


class ScaledActions:
    """A controller of normalized actions, scaled to a physical-action env.

    ``act`` returns the wrapped controller's action times ``scale`` (the env's
    ``Q_max``), so a controller written for ``[-1, 1]`` drives an env made with
    ``physical_actions=True`` with the same forces.
    """

    def __init__(self, controller: Any, scale: np.ndarray) -> None:
        self.controller = controller
        self.scale = np.asarray(scale, dtype=np.float32)
        self.name = getattr(controller, "name", type(controller).__name__)

    def reset(self) -> None:
        self.controller.reset()

    def act(self, obs: np.ndarray) -> np.ndarray:
        return np.asarray(self.controller.act(obs), dtype=np.float32) * self.scale

    def __repr__(self) -> str:
        return f"ScaledActions({self.controller!r})"


def physical_actions(env: gym.Env) -> bool:
    """Whether ``env`` takes its actions in physical units (N, N, N, N·m)."""
    task = getattr(env.unwrapped, "task", None)
    return bool(getattr(task, "physical_actions", False))


def for_action_scaling(controller: Any, env: gym.Env):
    """``controller`` (normalized actions) made to act in ``env``'s action units."""
    if physical_actions(env):
        return ScaledActions(controller, env.unwrapped.task.params.q_max)
    return controller


def _builtin(name: str, scaled: bool = True) -> Callable[[gym.Env], Any]:
    """The benchmark's built-in controller ``name`` (``drubble_gym.benchmark.controllers``),
    made to act in the env's action units unless ``scaled`` is False (zero actions
    are zero in any units; LQR is built for the env's scaling)."""

    def make(env: gym.Env) -> Any:
        from drubble_gym.benchmark.controllers import BUILTIN

        controller = BUILTIN[name](env)
        return for_action_scaling(controller, env) if scaled else controller

    make.__name__ = f"_{name}"
    return make


_zero = _builtin("zero", scaled=False)
_random = _builtin("random")
_pd = _builtin("pd")
_lqr = _builtin("lqr", scaled=False)
_game_ai = _builtin("game_ai")
_game_ai_game_tilt = _builtin("game_ai_game_tilt")


def _computer_player(env: gym.Env) -> Any:
    """The two-player env's computer player for player 0's side."""
    from train.profiles.players import computer_for

    return computer_for(env.unwrapped.spec.id if env.unwrapped.spec else env.spec.id)


# --------------------------------------------------------------------------- figures


def _seat_episode(ep: dict, env: gym.Env) -> dict:
    figures = seat_figures(ep, float(env.unwrapped.task.dt), episode_length(env))
    for i, name in enumerate(("Qx", "Qy", "Ql", "Qth")):
        figures[f"max_{name}"] = float(figures["maxQ"][i])
    return figures


def _juggle_episode(ep: dict, env: gym.Env) -> dict:
    info = ep["info"]
    return {
        "bounces": int(info["bounces"]),
        "distance": float(info["distance"]),
        "max_height": float(info["max_height"]),
        "score": int(info["score"]),
        "length": ep["length"],
        "game_s": ep["length"] * float(env.unwrapped.task.game_dt),
        "return": ep["return"],
        "dropped": info.get("termination") == "ball_dropped",
    }


def _generic_episode(ep: dict, env: gym.Env) -> dict:
    return {"return": ep["return"], "length": ep["length"]}


def aggregate(columns: tuple[Column, ...], figures: list[dict]) -> dict:
    """One row: every column's aggregate over the episodes' ``figures``."""
    row: dict[str, Any] = {}
    for c in columns:
        if c.agg == "count":
            row[c.key] = len(figures)
            continue
        values = np.asarray([f[c.source] for f in figures], dtype=float)
        if c.agg == "max":
            row[c.key] = float(np.max(values))
        elif c.agg == "std":
            row[c.key] = float(np.std(values))
        else:
            row[c.key] = float(np.mean(values))
    return row


def _fmt(v: Any, digits: int = 3) -> str:
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        return f"{v:.{digits}g}" if abs(v) < 1000 else f"{v:.0f}"
    return str(v)


# --------------------------------------------------------------------------- profiles

#: robustness conditions: extra env keywords, all off in "nominal"
DISTURBANCES = {
    "nominal": {},
    "mismatch": {"param_spread": 0.2},
    "obs_noise": {"observation_noise_std": 0.01},
    "pushes": {"push_rate": 0.5, "push_impulse": 25.0},
}

_controller_cell = Cell("controller", lambda r: r["controller"])

SEAT = TaskProfile(
    env_id="Drubble-v0",
    episode_figures=_seat_episode,
    columns=(
        Column("n", "return", "count"),
        Column("return_mean", "return"),
        Column("return_std", "return", "std"),
        Column("success_rate", "success"),
        Column("rms_seat_error_m", "rms"),
        Column("effort_s", "effort"),
        Column("max_abs_Qx_N", "max_Qx", "max"),
        Column("max_abs_Qy_N", "max_Qy", "max"),
        Column("max_abs_Ql_N", "max_Ql", "max"),
        Column("max_abs_Qth_Nm", "max_Qth", "max"),
        Column("settle_time_s", "settle"),
        Column("episode_length", "length"),
    ),
    cells=(
        _controller_cell,
        Cell("return", lambda r: f"{r['return_mean']:.1f} ± {r['return_std']:.1f}"),
        Cell("success", lambda r: f"{100 * r['success_rate']:.0f} %"),
        Cell("RMS err (m)", lambda r: f"{r['rms_seat_error_m']:.3f}"),
        Cell("effort ∫‖a‖²dt (s)", lambda r: f"{r['effort_s']:.2f}"),
        Cell("max \\|Qx\\| (N)", lambda r: f"{r['max_abs_Qx_N']:.0f}"),
        Cell("max \\|Qy\\| (N)", lambda r: f"{r['max_abs_Qy_N']:.0f}"),
        Cell("max \\|Ql\\| (N)", lambda r: f"{r['max_abs_Ql_N']:.0f}"),
        Cell("max \\|Qθ\\| (N·m)", lambda r: f"{r['max_abs_Qth_Nm']:.0f}"),
        Cell("settle (s)", lambda r: f"{r['settle_time_s']:.2f}"),
        Cell("length", lambda r: f"{r['episode_length']:.0f}"),
    ),
    robust_cells=(
        _controller_cell,
        Cell("return", lambda r: f"{r['return_mean']:.1f} ± {r['return_std']:.1f}"),
        Cell("success", lambda r: f"{100 * r['success_rate']:.0f} %"),
        Cell("RMS err (m)", lambda r: f"{r['rms_seat_error_m']:.3f}"),
        Cell("effort (s)", lambda r: f"{r['effort_s']:.2f}"),
        Cell("settle (s)", lambda r: f"{r['settle_time_s']:.2f}"),
        Cell("length", lambda r: f"{r['episode_length']:.0f}"),
    ),
    controllers={"zero": _zero, "random": _random, "pd": _pd, "lqr": _lqr},
    default_controllers=("zero", "random", "pd", "lqr"),
    baseline="lqr",
    baseline_label="LQR",
    eval_figures=("success", "rms", "settle"),
    conditions=DISTURBANCES,
    trace="seat_error",
)

_JUGGLE_CELLS = (
    _controller_cell,
    Cell("bounces", lambda r: f"{r['bounces_mean']:.2f} ± {r['bounces_std']:.2f}"),
    Cell("distance (m)", lambda r: _fmt(r["distance_mean"])),
    Cell("max height (m)", lambda r: _fmt(r["max_height_mean"])),
    Cell("score", lambda r: _fmt(r["score_mean"])),
    Cell("length (steps)", lambda r: _fmt(r["length_steps_mean"], 4)),
    Cell("length (game s)", lambda r: _fmt(r["length_game_s_mean"])),
    Cell("return", lambda r: _fmt(r["return_mean"])),
    Cell("dropped", lambda r: _fmt(r["dropped_frac"], 2)),
)

JUGGLE = TaskProfile(
    env_id="DrubbleJuggle-v0",
    episode_figures=_juggle_episode,
    columns=(
        Column("bounces_mean", "bounces"),
        Column("bounces_std", "bounces", "std"),
        Column("distance_mean", "distance"),
        Column("max_height_mean", "max_height"),
        Column("score_mean", "score"),
        Column("length_steps_mean", "length"),
        Column("length_game_s_mean", "game_s"),
        Column("return_mean", "return"),
        Column("dropped_frac", "dropped"),
        Column("episodes", "return", "count"),
    ),
    cells=_JUGGLE_CELLS,
    robust_cells=_JUGGLE_CELLS,
    controllers={"zero": _zero, "random": _random, "game_ai": _game_ai,
                 "game_ai_game_tilt": _game_ai_game_tilt},
    default_controllers=("zero", "random", "game_ai", "game_ai_game_tilt"),
    baseline="game_ai",
    baseline_label="the game's computer player",
    eval_figures=("bounces", "distance", "max_height", "score"),
    conditions=DISTURBANCES,
    benchmark_options=("difficulty",),
    benchmark_file="juggle_benchmark",
    start_word="throws",
)

#: profile of an env id without one of its own: the return, no baseline, no benchmark
GENERIC = TaskProfile(
    env_id="*",
    episode_figures=_generic_episode,
    columns=(Column("n", "return", "count"), Column("return_mean", "return"),
             Column("return_std", "return", "std"), Column("episode_length", "length")),
    cells=(_controller_cell,
           Cell("return", lambda r: f"{r['return_mean']:.1f} ± {r['return_std']:.1f}"),
           Cell("length", lambda r: f"{r['episode_length']:.0f}")),
    benchmark=False,
)

def _two_player(env_id: str, matches: str) -> TaskProfile:
    """A two-player env's profile: the return as its episode figure, the computer player
    as its baseline, self-play as its trainer and its matches as its benchmark."""
    return TaskProfile(
        env_id=env_id, episode_figures=_generic_episode, columns=GENERIC.columns,
        cells=GENERIC.cells, baseline="game_ai", baseline_label="the computer player",
        controllers={"game_ai": _computer_player}, benchmark_file="matches",
        trainer="selfplay", matches=matches)


#: the registry: env id -> profile
PROFILES: dict[str, TaskProfile] = {p.env_id: p for p in (
    SEAT, JUGGLE, _two_player("DrubbleVolley-v0", "volley"),
    _two_player("DrubbleDouble-v0", "double"))}


def profile_for(env_id: str) -> TaskProfile:
    """The profile registered for ``env_id``, or :data:`GENERIC` for any other id."""
    return PROFILES.get(env_id, GENERIC)


def check_env_id(env_id: str) -> str:
    """``env_id`` when Gymnasium knows it (after ``import drubble_gym``); ``ValueError``
    naming the closest ids and the drubble ids otherwise."""
    import_envs()
    if not isinstance(env_id, str):
        raise ValueError(f"env id must be a string, not {type(env_id).__name__}")
    if env_id in gym.registry:
        return env_id
    close = difflib.get_close_matches(env_id, sorted(gym.registry.keys()), n=3)
    hint = f" Did you mean: {', '.join(close)}?" if close else ""
    drubble = sorted(k for k in gym.registry if k.startswith("Drubble"))
    raise ValueError(f"unknown env id {env_id!r}.{hint} Drubble ids: {', '.join(drubble)}")
