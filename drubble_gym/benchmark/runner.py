"""Run a controller through a protocol: the episode loop, the levels, the scores.

:func:`run_protocol` builds the controller once from the protocol's nominal
env, checks that the env takes every keyword the protocol's levels need
(:class:`ProtocolUnavailable` otherwise, before any episode runs), then runs
the nominal level and every level of every axis on the protocol's fixed
starts and scores them (:mod:`drubble_gym.benchmark.protocol`).

:func:`run_episode` is the one episode loop: it checks every action the
controller returns (the action space's shape, finite numbers) and raises
:class:`ControllerError` naming the controller, the level, the start and the
step when the controller raises, returns the wrong shape, or a NaN or
infinite action; it also times the controller's ``act`` and the env's
``step`` side by side. :func:`run_vector_episodes` is its batched form on a
Gymnasium ``VectorEnv``: each env's first episode from its own seed, one
batched call of the controller per step.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from ..params import Params
from .controllers import build_controller, controller_name
from .figures import FIGURES
from .protocol import Axis, Level, Protocol, get_protocol
from .provenance import git_commit, package_version

__all__ = ["METRICS", "CheckedController", "ControllerError", "ProtocolResult",
           "ProtocolUnavailable", "level_score", "make_level_env", "run_episode", "run_protocol",
           "run_vector_episodes"]


class ControllerError(ValueError):
    """A controller failed: it raised, or returned an action that is not one."""


class ProtocolUnavailable(ValueError):
    """The env refuses a keyword some level of the protocol needs."""


#: per env id: (column, figure, aggregation) of a level row, after ``success_rate``
METRICS: dict[str, tuple[tuple[str, str, str], ...]] = {
    "Drubble-v0": (
        ("return_mean", "return", "mean"), ("return_std", "return", "std"),
        ("rms_seat_error_m", "rms", "mean"), ("effort_s", "effort", "mean"),
        ("settle_time_s", "settle", "mean"), ("episode_length", "length", "mean"),
    ),
    "DrubbleJuggle-v0": (
        ("return_mean", "return", "mean"), ("return_std", "return", "std"),
        ("bounces_mean", "bounces", "mean"), ("bounces_std", "bounces", "std"),
        ("distance_mean", "distance", "mean"), ("max_height_mean", "max_height", "mean"),
        ("score_mean", "score", "mean"), ("game_s_mean", "game_s", "mean"),
        ("dropped_frac", "dropped", "mean"),
    ),
}


def _check_action(action: Any, space: gym.spaces.Box, where: Callable[[], str]) -> np.ndarray:
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ControllerError(f"{where()}: act() returned {action!r}, not an array of numbers "
                              f"({exc})") from None
    if a.shape != space.shape:
        raise ControllerError(f"{where()}: act() returned an action of shape {a.shape}, "
                              f"the env's action space has shape {space.shape}")
    if not np.all(np.isfinite(a)):
        raise ControllerError(f"{where()}: act() returned a non-finite action {a.tolist()}")
    return np.clip(a, space.low, space.high).astype(space.dtype)


class CheckedController:
    """``controller`` with every ``reset``/``act`` checked: an exception, an action
    that is not of ``space``'s shape, or a non-finite one raises
    :class:`ControllerError` naming ``name``, the episode set by :meth:`begin`
    and the step. ``act`` returns the action clipped to ``space``, as its dtype;
    ``act_seconds`` accumulates the time spent in the controller."""

    def __init__(self, controller: Any, space: gym.spaces.Box, name: str = "controller"):
        if not isinstance(space, gym.spaces.Box):
            raise TypeError(f"the benchmark needs a Box action space, got {space}")
        self.controller, self.space, self.name = controller, space, name
        self.where, self.seed, self.step = "", None, 0
        self.act_seconds = 0.0

    def begin(self, where: str, seed: int | None) -> None:
        """Name the episode about to run (for the error messages)."""
        self.where, self.seed, self.step = where, seed, 0

    def _here(self) -> str:
        at = f"{self.where}, " if self.where else ""
        return (f"controller {self.name!r} failed in episode ({at}seed {self.seed}) "
                f"at step {self.step}")

    def reset(self) -> None:
        self.step = 0
        t0 = time.perf_counter()
        try:
            self.controller.reset()
        except Exception as exc:
            raise ControllerError(f"{self._here()}: reset() raised {type(exc).__name__}: "
                                  f"{exc}") from exc
        self.act_seconds += time.perf_counter() - t0

    def act(self, obs: np.ndarray) -> np.ndarray:
        t0 = time.perf_counter()
        try:
            raw = self.controller.act(obs)
        except Exception as exc:
            raise ControllerError(f"{self._here()}: act() raised {type(exc).__name__}: "
                                  f"{exc}") from exc
        self.act_seconds += time.perf_counter() - t0
        a = _check_action(raw, self.space, self._here)
        self.step += 1
        return a


def run_episode(env: gym.Env, controller: Any, seed: int | None = None,
                name: str = "controller", where: str = "", options: dict | None = None,
                render: bool = False, max_steps: int | None = None, *,
                start: Callable[[np.ndarray, dict], None] | None = None,
                observe: Callable[[np.ndarray, float, bool, bool, dict], None] | None = None,
                stop: Callable[[dict], bool] | None = None) -> dict:
    """One episode of ``controller`` on ``env`` from ``reset(seed=seed)``.

    The controller is checked (:class:`CheckedController`; ``name`` and
    ``where`` go into its messages) and its actions go to the env clipped to
    the action space's bounds. Returns ``rewards``, ``actions`` (as fractions
    of the action space's bound), ``seat_error`` and ``Q`` (when the env
    reports them), ``terminated``, ``truncated``, ``length``, ``return``,
    ``termination``, ``info`` (the last step's), and ``act_seconds`` /
    ``step_seconds``: the time spent in the controller's ``reset``/``act`` and
    in the env's ``step``. ``options`` go to ``reset``; ``render`` renders every
    step (``"human"`` mode draws in ``step`` itself); ``max_steps`` cuts the
    episode short.

    Three optional hooks let a caller count what the figures above do not:
    ``start(obs, info)`` is called once with what ``reset`` returned (before the
    controller's ``reset``); ``observe(obs, reward, terminated, truncated, info)``
    after every step, with what ``step`` returned; ``stop(info)``, after
    ``observe``, ends the episode after that step when it returns true (e.g. at a
    Volley let), ``terminated`` and ``truncated`` then staying as the step
    returned them. The returned figures do not depend on the hooks.
    """
    checked = controller if isinstance(controller, CheckedController) else \
        CheckedController(controller, env.action_space, name)
    checked.begin(where, seed)
    space = env.action_space
    scale = space.high if np.all(np.isfinite(space.high)) and np.all(space.high > 0) else None
    act_before = checked.act_seconds
    obs, info = env.reset(seed=seed, options=options)
    if start is not None:
        start(obs, info)
    checked.reset()
    step_s = 0.0
    rewards, actions, errors, forces = [], [], [], []
    terminated = truncated = stopped = False
    while not (terminated or truncated or stopped) and (max_steps is None
                                                        or len(rewards) < max_steps):
        a = checked.act(obs)
        t0 = time.perf_counter()
        obs, r, terminated, truncated, info = env.step(a)
        step_s += time.perf_counter() - t0
        if render and env.render_mode != "human":
            env.render()
        rewards.append(float(r))
        actions.append(a / scale if scale is not None else a)
        if "seat_error" in info:
            errors.append(float(info["seat_error"]))
        if "Q" in info:
            forces.append(np.asarray(info["Q"], dtype=np.float64))
        if observe is not None:
            observe(obs, r, terminated, truncated, info)
        stopped = stop is not None and bool(stop(info))
    return {
        "rewards": np.asarray(rewards),
        "actions": np.asarray(actions),
        "seat_error": np.asarray(errors),
        "Q": np.asarray(forces) if forces else np.zeros((0, 0)),
        "terminated": bool(terminated),
        "truncated": bool(truncated),
        "length": len(rewards),
        "return": float(np.sum(rewards)),
        "termination": info.get("termination"),
        "info": info,
        "act_seconds": checked.act_seconds - act_before,
        "step_seconds": step_s,
    }


def run_vector_episodes(env: gym.vector.VectorEnv, act_batch: Callable[[np.ndarray], Any],
                        seeds: Sequence[int], name: str = "controller", where: str = "",
                        options: dict | None = None, max_steps: int | None = None) -> dict:
    """The first episode of every env of ``env`` from ``reset(seed=list(seeds))`` (env
    ``i`` from ``seeds[i]``), with the batched controller ``act_batch``.

    ``act_batch`` maps the ``(num_envs, ...)`` observations to ``(num_envs, ...)``
    actions and is called once per step with every env's observation, also of the envs
    whose episode has ended (they keep stepping, with zero actions, until the last episode
    ends; nothing of theirs is counted). The actions of the running envs are checked as
    :func:`run_episode` checks them (:class:`ControllerError` naming ``name``, ``where``,
    the env's seed and the step, for an action batch of the wrong shape or a non-finite
    action) and go to the env clipped to the single action space, as its dtype. Env ``i``'s
    return is the sum of its episode's rewards as :func:`run_episode` sums them, so it
    equals :func:`run_episode`'s on the single env from ``seeds[i]`` with the same
    actions. Returns ``returns`` (float64) and ``lengths`` (int) per env, ``terminated``
    and ``truncated`` (each episode's last flags), and ``act_seconds`` / ``step_seconds``
    (the time in ``act_batch`` and in the env's ``step``). ``options`` go to ``reset``;
    ``max_steps`` cuts the episodes short.
    """
    n = int(env.num_envs)
    seeds = [int(s) for s in seeds]
    if len(seeds) != n:
        raise ValueError(f"{len(seeds)} seeds for a vector env of {n} envs: give one per env")
    space = env.single_action_space
    if not isinstance(space, gym.spaces.Box):
        raise TypeError(f"the benchmark needs a Box action space, got {space}")
    shape = (n, *space.shape)
    obs, _ = env.reset(seed=seeds, options=options)
    rewards: list[np.ndarray] = []
    lengths = np.zeros(n, dtype=np.int64)
    terminated, truncated = np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)
    running = np.ones(n, dtype=bool)
    act_s = step_s = 0.0

    def where_(i: int | None = None) -> str:
        at = f"{where}, " if where else ""
        seed = seeds if i is None else seeds[i]
        return f"controller {name!r} failed in episode ({at}seed {seed}) at step {len(rewards)}"

    while running.any() and (max_steps is None or len(rewards) < max_steps):
        t0 = time.perf_counter()
        try:
            raw = act_batch(obs)
        except Exception as exc:
            raise ControllerError(f"{where_()}: act_batch() raised {type(exc).__name__}: "
                                  f"{exc}") from exc
        act_s += time.perf_counter() - t0
        a = _checked_batch(raw, shape, running, where_)
        a = np.clip(a, space.low, space.high).astype(space.dtype)
        t0 = time.perf_counter()
        obs, r, term, trunc, _ = env.step(a)
        step_s += time.perf_counter() - t0
        rewards.append(np.asarray(r, dtype=np.float64))
        lengths[running] += 1
        terminated[running] = np.asarray(term, dtype=bool)[running]
        truncated[running] = np.asarray(trunc, dtype=bool)[running]
        running &= ~(terminated | truncated)
    table = np.asarray(rewards).reshape(len(rewards), n)
    returns = np.array([float(np.sum(np.ascontiguousarray(table[:lengths[i], i])))
                        for i in range(n)])
    return {"returns": returns, "lengths": lengths, "terminated": terminated,
            "truncated": truncated, "act_seconds": act_s, "step_seconds": step_s}


def _checked_batch(raw: Any, shape: tuple[int, ...], running: np.ndarray,
                   where: Callable[..., str]) -> np.ndarray:
    """``raw`` as a float64 batch of ``shape``, zero for the envs not ``running``;
    :class:`ControllerError` (``where(i)`` naming the failing env's seed) for a batch that
    is not numbers, of another shape, or non-finite for a running env."""
    try:
        a = np.array(raw, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ControllerError(f"{where()}: act_batch() returned {raw!r}, not an array "
                              f"of numbers ({exc})") from None
    if a.shape != shape:
        raise ControllerError(f"{where()}: act_batch() returned actions of shape "
                              f"{a.shape}, the vector env takes {shape}")
    bad = running & ~np.all(np.isfinite(a.reshape(shape[0], -1)), axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ControllerError(f"{where(i)}: act_batch() returned a non-finite action "
                              f"{a[i].tolist()} for env {i}")
    a[~running] = 0.0
    return a


def make_level_env(protocol: Protocol, level: Level | None = None) -> gym.Env:
    """The env of one level (the nominal env for ``level=None``): the protocol's
    keywords, the level's keywords, and the level's scaled plant as ``params``."""
    import drubble_gym  # noqa: F401  (registers the ids)

    kwargs: dict[str, Any] = dict(protocol.env_kwargs)
    if level is not None:
        kwargs.update(level.env_kwargs)
        if level.param_scale:
            kwargs["params"] = Params().scaled(dict(level.param_scale))
    return gym.make(protocol.env_id, **kwargs)


def level_score(protocol: Protocol, success_rate: float, figure_mean: float) -> float:
    """0 unless ``success_rate > pass_fraction``, else ``clip(figure_mean / score_scale, 0, 1)``
    (:meth:`Protocol.level_score`)."""
    return protocol.level_score(success_rate, figure_mean)


@dataclass
class ProtocolResult:
    """One controller's results on one protocol.

    ``levels``: one dict per level, the nominal level first (``axis`` is
    ``"nominal"``): ``axis``, ``level`` (label), ``setting``, ``episodes``,
    ``success_rate``, the env's :data:`METRICS` columns and ``score`` (the
    level score). ``axis_scores``: the score of each axis that ran;
    ``total``: their weighted mean; ``complete``: whether every axis ran.
    """

    protocol: Protocol
    controller: str
    levels: list[dict[str, Any]]
    axis_scores: dict[str, float]
    total: float
    complete: bool
    steps: int
    act_seconds: float
    step_seconds: float
    wall_seconds: float
    meta: dict[str, str] = field(default_factory=dict)

    @property
    def act_us_per_step(self) -> float:
        """Mean time of one ``act`` call (µs)."""
        return 1e6 * self.act_seconds / max(1, self.steps)

    @property
    def act_per_env_step(self) -> float:
        """Time in ``act`` over time in ``env.step``, measured side by side."""
        return self.act_seconds / self.step_seconds if self.step_seconds > 0 else math.nan

    def level(self, axis: str, label: str | None = None) -> dict[str, Any]:
        """The row of one level (the nominal row for ``axis="nominal"``)."""
        for row in self.levels:
            if row["axis"] == axis and (label is None or row["level"] == label):
                return row
        raise KeyError(f"no level {axis}/{label} in the results of {self.controller}")


def _aggregate(env_id: str, figures: list[dict]) -> dict[str, float]:
    row: dict[str, float] = {"success_rate": float(np.mean([f["success"] for f in figures]))}
    for column, figure, agg in METRICS[env_id]:
        values = np.asarray([f[figure] for f in figures], dtype=float)
        row[column] = float(np.std(values) if agg == "std" else np.mean(values))
    return row


def _probe(protocol: Protocol, axes: Sequence) -> None:
    refused: dict[str, str] = {}
    for axis in axes:
        for level in axis.levels:
            try:
                env = make_level_env(protocol, level)
            except (TypeError, ValueError) as exc:
                refused[axis.name] = f"axis {axis.name!r} level {level.label!r} " \
                                     f"({level.setting()}): {exc}"
                break
            env.close()
    if refused:
        runnable = [a.name for a in protocol.axes if a.name not in refused]
        raise ProtocolUnavailable(
            f"protocol {protocol.name}: {protocol.env_id} refuses the keywords of "
            f"{len(refused)} axis(es), so the protocol cannot run in full:\n  "
            + "\n  ".join(refused.values())
            + f"\nRun the other axes explicitly with axes={runnable} "
              f"(--axes {','.join(runnable)}); the results are then marked partial.")


def run_protocol(controller: Any, protocol: str | Protocol = "drubble-v1", *,
                 name: str | None = None, axes: Iterable[str] | None = None,
                 progress: Callable[[str], None] | None = None) -> ProtocolResult:
    """Run ``controller`` through ``protocol`` and score it.

    ``controller`` is anything :func:`~drubble_gym.benchmark.controllers.build_controller`
    accepts (an object with ``act``, a class, a factory ``f(env)``, a callable
    ``obs -> action``, ``"package.module:Name"`` or a built-in name); it is
    built once from the nominal env. ``axes`` runs only the named axes (the
    result is then partial unless they are all of them); by default every axis
    runs, and an axis whose keywords the env refuses raises
    :class:`ProtocolUnavailable` before any episode. A failing controller
    raises :class:`ControllerError`. ``progress`` receives one line per level.
    """
    p = get_protocol(protocol)
    if p.env_id not in FIGURES:
        raise ValueError(f"no episode figures for {p.env_id}")
    chosen = _chosen_axes(p, axes)
    label = name or controller_name(controller)
    t_start = time.perf_counter()
    provenance = {"package_version": package_version(), "git_commit": git_commit()}
    _probe(p, chosen)
    nominal = make_level_env(p)
    try:
        built, ctrl = _checked_controller(controller, nominal, label, p)
        describe = getattr(built, "describe", None)
        if callable(describe):
            provenance["controller_description"] = str(describe())
        totals = {"steps": 0, "act": 0.0, "step": 0.0}
        levels = [_level_row(p, nominal, ctrl, label, "nominal", None, p.nominal_seeds, totals,
                             progress)]
        axis_scores: dict[str, float] = {}
        for axis in chosen:
            scores = []
            for lv in axis.levels:
                env = make_level_env(p, lv)
                try:
                    row = _level_row(p, env, ctrl, label, axis.name, lv, p.level_seeds, totals,
                                     progress)
                finally:
                    env.close()
                levels.append(row)
                scores.append(row["score"])
            axis_scores[axis.name] = p.axis_score(scores)
    finally:
        nominal.close()
    total = p.total_score(axis_scores)
    return ProtocolResult(
        protocol=p, controller=label, levels=levels, axis_scores=axis_scores,
        total=float(total), complete=set(axis_scores) == {a.name for a in p.axes},
        steps=totals["steps"], act_seconds=totals["act"], step_seconds=totals["step"],
        wall_seconds=time.perf_counter() - t_start,
        meta={**provenance, "load_average_1min": f"{os.getloadavg()[0]:.2f}"},
    )


def _chosen_axes(p: Protocol, axes: Iterable[str] | None) -> list[Axis]:
    """The protocol's axes named by ``axes`` (all of them for None); ``ValueError`` for
    none, an unknown one or one named twice."""
    if axes is None:
        return list(p.axes)
    names = list(axes)
    if not names:
        raise ValueError("axes must name at least one axis (None: all of them)")
    chosen = [p.axis(n) for n in names]
    if len(set(names)) != len(names):
        raise ValueError(f"axes listed twice: {names}")
    return chosen


def _checked_controller(controller: Any, nominal: gym.Env, label: str,
                        p: Protocol) -> tuple[Any, CheckedController]:
    """``(built, checked)``: the controller built from the nominal env and its
    :class:`CheckedController`; a failure to build raises :class:`ControllerError`."""
    try:
        built = build_controller(controller, nominal)
        return built, CheckedController(built, nominal.action_space, label)
    except Exception as exc:
        raise ControllerError(f"controller {label!r} could not be built from the nominal "
                              f"{p.env_id}: {type(exc).__name__}: {exc}") from exc


def _level_row(p: Protocol, env: gym.Env, ctrl: CheckedController, label: str, axis: str,
               lv: Level | None, seeds: Sequence[int], totals: dict[str, float],
               progress: Callable[[str], None] | None) -> dict:
    """The row of one level (``lv`` None: the nominal one): the controller's episodes from
    ``seeds`` on ``env``, their figures aggregated and the level's score, each episode's
    steps and act/step seconds added into ``totals``; one line to ``progress``."""
    t0 = time.perf_counter()
    where = f"protocol {p.name}, axis {axis}" + (f", level {lv.label}" if lv else "")
    figures = []
    for s in seeds:
        ep = run_episode(env, ctrl, seed=int(s), name=label, where=where)
        figures.append(FIGURES[p.env_id](ep, env.unwrapped.task))
        totals["steps"] += ep["length"]
        totals["act"] += ep["act_seconds"]
        totals["step"] += ep["step_seconds"]
    row = {"axis": axis, "level": lv.label if lv else "nominal",
           "setting": lv.setting() if lv else "nominal", "episodes": len(figures),
           **_aggregate(p.env_id, figures)}
    row["score"] = level_score(p, row["success_rate"], row[f"{p.score_figure}_mean"])
    if progress:
        progress(f"  {label:16s} {axis:12s} {row['level']:16s} "
                 f"success {100 * row['success_rate']:5.1f} %  "
                 f"{p.score_figure} {row[p.score_figure + '_mean']:8.2f}  "
                 f"score {row['score']:.3f}  ({time.perf_counter() - t0:.1f} s)")
    return row
