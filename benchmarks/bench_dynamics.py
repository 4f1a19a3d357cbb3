"""Speed of the dynamics core against the arithmetic limit of this machine.

Run: ``python benchmarks/bench_dynamics.py``. Prints, for this machine and this
run:

- the floating-point operations of one control step (4 RK4 substeps), by
  kind, from the counts ``python -m codegen`` writes into the generated module;
- the machine's peak for that instruction mix: a compiled loop doing the same
  operations in the same proportions on independent chains (so it is bound by
  throughput, not latency), on one thread and on all threads;
- the achieved fraction of that peak for the single-state control step and for
  the batch kernel at N = 1024;
- today's kernels (``dynamics``) against the kernels as they were before the
  fused integrator (a copy is kept below as ``reference_*``), measured side by
  side in this process, as ratios;
- the public, checked ``rk4_step_batch`` against the batch kernel it calls;
- ``import drubble_gym`` plus the first step in a fresh process (numba's
  cache warm, then cold).

The machine is shared: every timing is the fastest of many short runs, the
runs of the things compared are interleaved, and the ratios are what counts.
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
import tempfile
import time

import numba
import numpy as np
from numba import njit, prange

from drubble_gym import Params
from drubble_gym import dynamics as dy
from drubble_gym import generated_dynamics as gen

SUBSTEPS = 4
DT = 0.02
BATCH = 1024
FIRST_STEP = (
    "import time; t = time.perf_counter(); import numpy as np; import drubble_gym; "
    "from drubble_gym import dynamics as dy; s = dy.equilibrium(); "
    "dy.rk4_step(s, np.zeros(4)); print(time.perf_counter() - t)"
)


# --------------------------------------------------------------------------
# The reference: the RK4 kernels before the fused integrator (a copy)
# --------------------------------------------------------------------------
@njit(cache=True)
def reference_derivative(s, Q, p):
    x_ddot, y_ddot, l_ddot, theta_ddot = gen.accelerations(s, Q, p)
    return (s[4], s[5], s[6], s[7], x_ddot, y_ddot, l_ddot, theta_ddot)


@njit(cache=True)
def reference_add_scaled(s, k, h):
    return (s[0] + h * k[0], s[1] + h * k[1], s[2] + h * k[2], s[3] + h * k[3],
            s[4] + h * k[4], s[5] + h * k[5], s[6] + h * k[6], s[7] + h * k[7])


@njit(cache=True)
def reference_combine(s, k1, k2, k3, k4, h):
    w = h / 6.0
    return (
        s[0] + w * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
        s[1] + w * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
        s[2] + w * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]),
        s[3] + w * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3]),
        s[4] + w * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4]),
        s[5] + w * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5]),
        s[6] + w * (k1[6] + 2.0 * k2[6] + 2.0 * k3[6] + k4[6]),
        s[7] + w * (k1[7] + 2.0 * k2[7] + 2.0 * k3[7] + k4[7]),
    )


@njit(cache=True)
def reference_tuple_kernel(s, Q, p, dt, substeps):
    h = dt / substeps
    for _ in range(substeps):
        k1 = reference_derivative(s, Q, p)
        k2 = reference_derivative(reference_add_scaled(s, k1, 0.5 * h), Q, p)
        k3 = reference_derivative(reference_add_scaled(s, k2, 0.5 * h), Q, p)
        k4 = reference_derivative(reference_add_scaled(s, k3, h), Q, p)
        s = reference_combine(s, k1, k2, k3, k4, h)
    return s


@njit(cache=True)
def reference_kernel(state, Q, p, dt, substeps, out):
    s = (state[0], state[1], state[2], state[3], state[4], state[5], state[6], state[7])
    s = reference_tuple_kernel(s, Q, p, dt, substeps)
    for i in range(8):
        out[i] = s[i]


@njit(cache=True, parallel=True)
def reference_batch_kernel(states, Q, p, dt, substeps):
    for n in prange(states.shape[0]):
        reference_kernel(states[n], Q[n], p[n], dt, substeps, states[n])


# --------------------------------------------------------------------------
# The peak: the same instruction mix on independent chains
# --------------------------------------------------------------------------
KINDS = ("add_sub", "mul", "div", "sqrt", "sin_cos")
CHAINS = 8  # independent accumulators: enough to keep the adders and multipliers busy


def _interleaved(mix: dict[str, int]) -> list[str]:
    """The operations of ``mix`` spread evenly through one sequence."""
    total = sum(mix.values())
    done = dict.fromkeys(mix, 0)
    order = []
    for i in range(total):
        kind = max((k for k in mix if done[k] < mix[k]),
                   key=lambda k: mix[k] * (i + 1) / total - done[k])
        order.append(kind)
        done[kind] += 1
    return order


def _operation_lines(order: list[str], indent: int, turn: dict[str, int]) -> list[str]:
    """Each operation on the next chain; paired so that every value stays near 1."""
    lines = []
    for i, kind in enumerate(order):
        c = f"c{i % CHAINS}"
        variants = {"add_sub": (f"{c} - a", f"{c} + a"), "mul": (f"{c} * mi", f"{c} * m"),
                    "div": (f"{c} / mi", f"{c} / m"), "sqrt": (f"sqrt({c})", f"sqrt({c})"),
                    "sin_cos": (f"cos({c})", f"sin({c})")}[kind]
        lines.append(" " * indent + f"{c} = {variants[turn[kind]]}")
        turn[kind] ^= 1
    return lines


def peak_source() -> str:
    """A numba loop with one control step's operations per iteration, in its proportions.

    The per-call operations once, then ``substeps`` times the operations of one
    substep (four derivative evaluations and the RK4 glue), as the kernel does.
    """
    per_substep = {k: 4 * gen.OPERATIONS_PER_STAGE[k] + gen.OPERATIONS_PER_SUBSTEP_GLUE[k]
                   for k in KINDS}
    turn = dict.fromkeys(KINDS, 0)
    lines = ["def peak_loop(iterations, substeps, seed):"]
    lines += [f"    c{i} = seed + {i} * 0.01" for i in range(CHAINS)]
    lines += ["    a = 1e-3", "    m = 1.0000001", "    mi = 1.0 / m",
              "    for _ in range(iterations):"]
    lines += _operation_lines(_interleaved(gen.OPERATIONS_PER_CALL), 8, turn)
    lines.append("        for _ in range(substeps):")
    lines += _operation_lines(_interleaved(per_substep), 12, turn)
    lines.append("    return " + " + ".join(f"c{i}" for i in range(CHAINS)))
    return "\n".join(lines)


def build_peak():
    namespace = {"sin": math.sin, "cos": math.cos, "sqrt": math.sqrt}
    exec(peak_source(), namespace)  # noqa: S102  (source built above from counts)
    loop = njit(namespace["peak_loop"])

    @njit(parallel=True)
    def peak_all_threads(iterations, substeps, threads):
        out = np.empty(threads)
        for t in prange(threads):
            out[t] = loop(iterations, substeps, 0.5 + 0.1 * t)
        return out.sum()

    loop(1, SUBSTEPS, 0.5)
    peak_all_threads(1, SUBSTEPS, numba.get_num_threads())
    return loop, peak_all_threads


# --------------------------------------------------------------------------
# Timing
# --------------------------------------------------------------------------
def fastest(fns: dict[str, callable], rounds: int = 60) -> dict[str, float]:
    """Fastest wall time of each ``fn()``, the functions' runs interleaved."""
    best = dict.fromkeys(fns, math.inf)
    for _ in range(rounds):
        for name, fn in fns.items():
            start = time.perf_counter()
            fn()
            best[name] = min(best[name], time.perf_counter() - start)
    return best


@njit(cache=False)
def _repeat_single(kernel, state, Q, p, dt, substeps, n):
    for _ in range(n):
        kernel(state, Q, p, dt, substeps, state)
    return state


def _start_states(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    states = np.tile(dy.equilibrium(), (n, 1))
    states[:, 3] = rng.uniform(-0.3, 0.3, n)
    states[:, 4:] = rng.uniform(-0.5, 0.5, (n, 4))
    Q = rng.uniform(-50, 50, (n, 4))
    p = np.ascontiguousarray(np.tile(Params().vector, (n, 1)))
    return states, Q, p


def main() -> None:
    ops = dy.operations_per_control_step(SUBSTEPS)
    threads = numba.get_num_threads()
    states, Q, p = _start_states(BATCH)

    # Same results first: the benchmark compares equal work.
    a, b = states.copy(), states.copy()
    reference_batch_kernel(a, Q, p, DT, SUBSTEPS)
    dy.rk4_batch_kernel(b, Q, p, DT, SUBSTEPS)
    difference = float(np.abs(a - b).max())

    # Single state, inside one compiled loop.
    loops = 2_000
    single_state = states[0].copy()
    for kernel in (reference_kernel, dy.rk4_kernel):
        _repeat_single(kernel, single_state, Q[0], p[0], DT, SUBSTEPS, 1)
    single = fastest({
        name: (lambda k=kernel: _repeat_single(k, states[0].copy(), Q[0], p[0], DT,
                                                SUBSTEPS, loops))
        for name, kernel in (("reference", reference_kernel), ("new", dy.rk4_kernel))
    })
    single = {k: v / loops for k, v in single.items()}

    # Batch at N = 1024 (in place, a few steps a run), all threads, then one.
    steps = 4
    work = states.copy()
    params = Params()

    def batch_runs():
        return {
            "reference": lambda: [reference_batch_kernel(work, Q, p, DT, SUBSTEPS)
                                  for _ in range(steps)],
            "new": lambda: [dy.rk4_batch_kernel(work, Q, p, DT, SUBSTEPS) for _ in range(steps)],
            "public": lambda: [dy.rk4_step_batch(states, Q, params, DT, SUBSTEPS)
                               for _ in range(steps)],
        }

    batch = {k: BATCH * steps / v for k, v in fastest(batch_runs()).items()}
    numba.set_num_threads(1)
    batch_one = {k: BATCH * steps / v for k, v in fastest(batch_runs(), rounds=30).items()}
    numba.set_num_threads(threads)

    # The peak for this instruction mix.
    loop, peak_all_threads = build_peak()
    iterations = 500
    peak = fastest({
        "one thread": lambda: loop(iterations, SUBSTEPS, 0.5),
        "all threads": lambda: peak_all_threads(iterations, SUBSTEPS, threads),
    }, rounds=100)
    peak_step = peak["one thread"] / iterations  # seconds per control step's mix
    peak_rate_all = threads * iterations / peak["all threads"]  # control steps per second

    called = fastest({"call": lambda: dy.rk4_kernel(single_state, Q[0], p[0], DT, SUBSTEPS,
                                                    single_state)}, rounds=20_000)["call"]
    first_call_seconds(cold=False)  # make sure the cache is warm
    warm = min(first_call_seconds(cold=False) for _ in range(3))
    cold = first_call_seconds(cold=True)

    flops = sum(ops.values())
    print(f"machine: {os.cpu_count()} cores, numba threads: {threads}, "
          f"SVML: {numba.config.USING_SVML}, {sys.executable}")
    print(f"operations per control step ({SUBSTEPS} RK4 substeps, generated counts): "
          + ", ".join(f"{k} {v}" for k, v in ops.items()) + f"; total {flops}")
    print(f"peak for this mix, one thread        : {peak_step * 1e9:8.1f} ns per control step"
          f" ({flops / peak_step / 1e9:.2f} Gop/s)")
    print(f"peak for this mix, {threads} threads        : {peak_rate_all / 1e6:8.2f} M control "
          "steps/s")
    print(f"reference and new kernels agree to     {difference:.1e} after one step")
    print()
    print(f"{'':38}{'reference':>12}{'new':>12}{'new/ref':>9}{'of peak':>9}")
    print(f"{'single state, kernel time (ns)':38}{single['reference'] * 1e9:12.1f}"
          f"{single['new'] * 1e9:12.1f}{single['reference'] / single['new']:9.2f}"
          f"{peak_step / single['new']:9.0%}")
    print(f"{'batch N=1024, 1 thread (M steps/s)':38}{batch_one['reference'] / 1e6:12.2f}"
          f"{batch_one['new'] / 1e6:12.2f}{batch_one['new'] / batch_one['reference']:9.2f}"
          f"{batch_one['new'] * peak_step:9.0%}")
    print(f"{f'batch N=1024, {threads} threads (M steps/s)':38}"
          f"{batch['reference'] / 1e6:12.2f}{batch['new'] / 1e6:12.2f}"
          f"{batch['new'] / batch['reference']:9.2f}{batch['new'] / peak_rate_all:9.0%}")
    print()
    print(f"rk4_step_batch (checked, new array) at N=1024, {threads} threads: "
          f"{batch['public'] / 1e6:.2f} M steps/s = {batch['public'] / batch['new']:.2f} x "
          f"the kernel; 1 thread: {batch_one['public'] / batch_one['new']:.2f} x")
    print(f"single-state control step called from Python: {called * 1e6:.2f} us")
    print(f"import drubble_gym + first step, fresh process: warm {warm:.2f} s, cold {cold:.2f} s")


def first_call_seconds(cold: bool) -> float:
    env = dict(os.environ)
    if cold:
        env["NUMBA_CACHE_DIR"] = tempfile.mkdtemp(prefix="drubble-numba-")
    out = subprocess.run([sys.executable, "-c", FIRST_STEP], capture_output=True, text=True,
                         env=env, check=True)
    if cold:
        shutil.rmtree(env["NUMBA_CACHE_DIR"], ignore_errors=True)
    return float(out.stdout.strip().splitlines()[-1])


if __name__ == "__main__":
    main()
