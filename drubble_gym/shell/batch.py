"""The arrays of N envs of one task, and what the single and the vector env do with them.

Both env forms hold an :class:`EnvBatch` (the single env one of size 1), so
option checking, starting episodes (with their disturbance levels), info
assembly and termination reasons are one piece of code. Nothing here draws a
random number except through the generators it is handed.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..params import Params
from .task import Task

__all__ = ["EnvBatch", "UniformBox", "parse_reset_options"]

#: Output fields every task has that are not info keys (they come first in the layout).
_NOT_INFO = ("reward",)


class UniformBox:
    """Uniform draws in a box: ``box.draw(rng)`` is ``rng.uniform(low, high)`` to the last
    bit, drawing the same from ``rng`` (numpy computes ``low + (high - low) · U`` with
    ``U`` its standard uniform draw, as here), without the argument checks that make
    numpy's array-bounds path cost tens of microseconds a call."""

    def __init__(self, low: Sequence[float] | np.ndarray, high: Sequence[float] | np.ndarray
                 ) -> None:
        self.low = np.array(low, dtype=np.float64)
        top = np.array(high, dtype=np.float64)
        self.span = top - self.low if top.shape == self.low.shape else None
        if self.span is None or not np.all(np.isfinite(self.span)) or np.any(self.span < 0.0):
            raise ValueError(f"a uniform box needs finite bounds of one shape with low <= high, "
                             f"got {low!r} and {high!r}")

    def draw(self, rng: np.random.Generator) -> np.ndarray:
        return self.low + self.span * rng.random(self.low.shape)


def parse_reset_options(task: Task, options: dict[str, Any] | None, n: int,
                        extra: Sequence[str] = ()) -> tuple[list[dict[str, np.ndarray]],
                                                            dict[str, Any]]:
    """Check ``reset(options=...)`` completely, touching nothing.

    Returns one dict of option rows per env (only the options given, each a
    float64 array of its declared size; an entry that is None counts as not
    given) and the ``extra`` entries (e.g. ``reset_mask``) as they were. A
    vector env (``n > 1``) takes each option as one row for every env or one
    row per env. Raises ``ValueError`` naming what is wrong.
    """
    options = dict(options or {})
    known = [*task.reset_options, *extra]
    unknown = set(options) - set(known)
    if unknown:
        raise ValueError(f"unknown reset option(s) {sorted(unknown)}; known: {sorted(known)}")
    extras = {key: options.pop(key) for key in extra if key in options}
    rows: list[dict[str, np.ndarray]] = [{} for _ in range(n)]
    for key, size in task.reset_options.items():
        if options.get(key) is None:
            continue
        try:
            given = np.array(options[key], dtype=np.float64)
        except (TypeError, ValueError) as error:
            raise ValueError(f'options["{key}"] must be {size} numbers, '
                             f"got {options[key]!r}") from error
        shapes = [(size,)] + ([(n, size)] if n > 1 else [])
        if given.shape not in shapes:
            want = " or ".join(str(s) for s in shapes)
            raise ValueError(f'options["{key}"] must have shape {want}, got {given.shape}')
        if not np.all(np.isfinite(given)):
            raise ValueError(f'options["{key}"] must be finite, got {options[key]!r}')
        given = np.broadcast_to(given, (n, size))
        for i in range(n):
            rows[i][key] = given[i]
    for i, row in enumerate(rows):
        try:
            task.check_reset_options(row)
        except ValueError as error:
            if n == 1:
                raise
            raise ValueError(f"env {i}: {error}") from error
    return rows, extras


class EnvBatch:
    """Records, plants, observations and outputs of ``n`` envs of ``task``."""

    def __init__(self, task: Task, n: int) -> None:
        self.task = task
        self.n = n
        self.records = np.zeros(n, task.record_dtype)
        self.plants: list[Params] = [task.params] * n
        self.p = np.ascontiguousarray(np.tile(task.params.vector, (n, 1)))
        self.cfg = task.kernel_config()
        self.obs = np.zeros((n, task.obs_dim), dtype=np.float32)
        self.out = np.zeros(n, task.output_dtype)
        self.codes = np.zeros(n, dtype=np.int64)
        self.steps = np.zeros(n, dtype=np.int64)
        self.returns = np.zeros(n)
        dtype = task.output_dtype
        assert dtype.names[:len(_NOT_INFO)] == _NOT_INFO, dtype.names
        #: The info keys: every output field but the reward, in the layout's order.
        self.info_names = dtype.names[len(_NOT_INFO):]
        self._array_fields = [name for name in self.info_names if dtype.fields[name][0].shape]
        #: Starts without options in one compiled call (see ``Task.starts_in_batches``).
        self._start_constants = task.start_constants() if task.starts_in_batches else None
        #: Each env's episode's level of each keyword given as a range (its report).
        self.levels = {name: np.zeros(n, np.int64 if name == "action_delay" else np.float64)
                       for name in task.disturbances.ranged}
        self._reports: list[dict[str, float | int]] = [{} for _ in range(n)]
        self._views()

    def step_result(self, i: int) -> tuple[float, dict[str, Any]]:
        """Env ``i``'s reward and info (Python scalars, copied arrays) from its output row."""
        if self._flat is not None:  # every field float64: read the row as plain numbers
            flat = self._flat_first if i == 0 else self._flat[i]
            values = flat.tolist()
            info = {name: values[k] for name, k in self._scalar_slots}
            for name, start, stop in self._array_slots:
                info[name] = flat[start:stop].copy()
            return values[0], info
        values = self.out[i:i + 1].tolist()[0]  # Python floats, ints, bools; views of arrays
        info = dict(zip(self.info_names, values[len(_NOT_INFO):]))
        for name in self._array_fields:
            info[name] = info[name].copy()
        return values[0], info

    def _flat_layout(self) -> None:
        """A float64 view of the output rows and each info field's place in it, when
        every output field is float64 (reading plain numbers is the cheaper path)."""
        dtype = self.out.dtype
        self._flat = None
        if any(dtype.fields[name][0].base != np.float64 for name in dtype.names) \
                or dtype.itemsize % 8:
            return
        self._flat = self.out.view(np.float64).reshape(self.n, dtype.itemsize // 8)
        self._flat_first = self._flat[0]
        self._scalar_slots, self._array_slots = [], []
        for name in self.info_names:
            field, offset = dtype.fields[name][:2]
            start = offset // 8
            if field.shape:
                self._array_slots.append((name, start, start + field.shape[0]))
            else:
                self._scalar_slots.append((name, start))

    def _views(self) -> None:
        """Views of the arrays (rebuilt on unpickling, so that they stay views)."""
        self.first_obs = self.obs[0]
        self._record_bytes = self.records.view(np.uint8).reshape(self.n, -1)
        #: The output rows as bytes, one row per env.
        self.out_bytes = self.out.view(np.uint8).reshape(self.n, -1)
        self._flat_layout()

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        for name in ("_flat", "_flat_first", "first_obs", "_record_bytes", "out_bytes"):
            state.pop(name, None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._views()

    def start(self, indices: Sequence[int], rngs: Sequence[np.random.Generator],
              options: Sequence[dict[str, np.ndarray]]) -> None:
        """Start new episodes in the envs ``indices``, each drawing from its generator
        (its disturbance levels of the keywords given as ranges, then its plant at the
        episode's ``param_spread``, then its start; :mod:`.disturbances`).

        Every start is built and observed aside first; a start that is already
        terminal raises ``ValueError`` and leaves every env as it was (the
        generators have drawn: a caller that must keep them restores them).
        """
        if self._start_constants is not None and not any(options):
            self._start_batch(indices, rngs)
            return
        task, k = self.task, len(indices)
        records = np.zeros(k, task.record_dtype)
        p = np.empty((k, self.p.shape[1]))
        obs = np.empty((k, task.obs_dim), dtype=np.float32)
        plants, episodes = [], []
        draws_per_step, start_one = task.draws_per_step, task.kernels.start_one
        disturbances = task.disturbances
        if disturbances.active:
            records["disturbance"] = disturbances.fixed_row
        for j, (rng, opts) in enumerate(zip(rngs, options)):
            # the levels first, then the plant at the episode's spread, then the start
            levels = disturbances.draw(rng) if disturbances.draws else disturbances.fixed
            if disturbances.draws:
                records["disturbance"][j] = disturbances.kernel_row(levels)
            episodes.append(levels)
            plant = task.sample_plant(rng, levels["param_spread"])
            plants.append(plant)
            p[j] = plant.vector
            record = records[j]
            task.start(rng, opts, plant, record)
            if draws_per_step:
                record["shell"]["rng"] = rng.integers(0, 2**64, size=1, dtype=np.uint64)
            code = start_one(records, j, p, self.cfg, obs)
            if code:
                env = f"env {indices[j]}: " if self.n > 1 else ""
                raise ValueError(
                    f"{env}the start {records[j]['player']} is already terminal "
                    f"({task.termination_reasons[code]}); options {dict(opts)}")
        index = np.asarray(indices)
        # Whole rows as bytes: the same as self.records[index] = records, several times faster.
        self._record_bytes[index] = records.view(np.uint8).reshape(k, -1)
        self.p[index] = p
        self.obs[index] = obs
        self.steps[index] = 0
        self.returns[index] = 0.0
        for i, plant in zip(indices, plants):
            self.plants[i] = plant
        if self.levels:
            self._report(indices, episodes)

    def _start_batch(self, indices: Sequence[int], rngs: Sequence[np.random.Generator]) -> None:
        """:meth:`start` without options, where the task starts in batches: each generator
        draws its disturbance levels and its ``start_draws`` numbers (as :meth:`start` and
        the task's start would), then one compiled call builds and observes every start
        aside."""
        task, k = self.task, len(indices)
        disturbances = task.disturbances
        draws = np.empty((k, task.start_draws))
        episodes = []
        for j, rng in enumerate(rngs):
            if disturbances.draws:  # the levels first, as in a start of its own
                episodes.append(disturbances.draw(rng))
            rng.random(out=draws[j])
        index = np.asarray(indices, dtype=np.intp)
        records = np.zeros(k, task.record_dtype)
        if episodes:
            records["disturbance"] = [disturbances.kernel_row(levels) for levels in episodes]
        elif disturbances.active:
            records["disturbance"] = disturbances.fixed_row
        obs = np.empty((k, task.obs_dim), dtype=np.float32)
        p = self.p[index]  # every row is the nominal plant's: the plant is not sampled
        bad = task.kernels.start_many(records, draws, self._start_constants, p, self.cfg, obs)
        if bad >= 0:
            code = task.kernels.start_one(records, bad, p, self.cfg, obs)
            env = f"env {indices[bad]}: " if self.n > 1 else ""
            raise ValueError(f"{env}the start {records[bad]['player']} is already terminal "
                             f"({task.termination_reasons[code]}); options {{}}")
        self._record_bytes[index] = records.view(np.uint8).reshape(k, -1)
        self.obs[index] = obs
        self.steps[index] = 0
        self.returns[index] = 0.0
        plant, plants = task.params, self.plants
        for i in indices:
            plants[i] = plant
        if self.levels:
            self._report(indices, episodes or [disturbances.fixed] * k)

    def _report(self, indices: Sequence[int], episodes: Sequence[dict[str, float | int]]
                ) -> None:
        """Keep the new episodes' levels of the keywords given as ranges, for the infos."""
        ranged = self.task.disturbances.ranged
        for i, levels in zip(indices, episodes):
            report = {name: levels[name] for name in ranged}
            self._reports[i] = report
            for name, value in report.items():
                self.levels[name][i] = value

    def report(self, i: int) -> dict[str, float | int]:
        """Env ``i``'s episode's levels of the keywords given as ranges (a new dict; empty
        when no keyword is a range): a single env's ``info["disturbance"]``."""
        return self._reports[i].copy()

    def vector_report(self, mask: np.ndarray | None = None) -> dict[str, Any]:
        """``info["disturbance"]`` of a vector env, as ``SyncVectorEnv`` nests a dict of its
        envs' infos: each keyword's levels over the envs (a new array) with its ``_key``
        mask; the envs outside ``mask`` (all in by default) report nothing (0, False)."""
        present = np.ones(self.n, dtype=bool) if mask is None else mask.copy()
        report: dict[str, Any] = {}
        for name, values in self.levels.items():
            report[name] = values.copy() if mask is None else np.where(present, values, 0)
            report[f"_{name}"] = present
        return report

    def reasons(self, mask: np.ndarray) -> np.ndarray:
        """Termination reasons of the envs in ``mask`` (an object array, None elsewhere)."""
        reasons = np.empty(self.n, dtype=object)  # numpy fills an object array with None
        names, codes = self.task.termination_reasons, self.codes
        for i in np.flatnonzero(mask).tolist():
            reasons[i] = names[codes[i]]
        return reasons
