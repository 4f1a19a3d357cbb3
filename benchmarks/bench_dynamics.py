"""Speed of the dynamics core against the arithmetic limit of this machine.

Run: ``python benchmarks/bench_dynamics.py``. Prints, for this machine and this
run:

- the floating-point operations of one control step (4 RK4 substeps), by
  kind, from the counts ``python -m codegen`` writes into the generated module;
- the machine's peak for that instruction mix: a compiled loop doing exactly
  those operations per control step, shaped as no kernel of this mix can beat
  (see :func:`peak_source`: SIMD across 32 lanes, eight independent chains per
  lane, multiply-adds fused, the sines and cosines taken as the lane kernel
  takes them, in their fast argument range), on one thread and on all threads;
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
# The peak: the same instruction mix, as fast as this machine can run it
# --------------------------------------------------------------------------
KINDS = ("add_sub", "mul", "div", "sqrt", "sin_cos")
CHAINS = 8  # independent chains per lane: enough to cover the FMA units' latency
PEAK_LANES = 32  # control steps a peak loop advances together, as a kernel block does
STAGES = 4
PEAK_FLAGS = {"fastmath": {"contract"}, "error_model": "numpy"}


class _Ops:
    """Emits a budget of operations as statements on the chains ``x0``…``x7`` that keep
    every value near where it started: each operation is followed by its inverse on the
    same chain (``x*m + a`` by ``x*mi - a``, ``x*m`` by ``x*mi``, ``x/m`` by ``x/mi``,
    ``x + a`` by ``x - a``); a lone operation left over goes to a chain other than
    ``x0`` (whose value is the sine's and cosine's argument, kept in their fast range).
    A multiply and an add are emitted as one ``x*m + a`` wherever the budget allows, so
    that the compiler may fuse them (the kernels it bounds do not)."""

    def __init__(self) -> None:
        self.chain = 0
        self.counts = dict.fromkeys(KINDS, 0)

    def _next_chain(self, lone: bool) -> str:
        chain = self.chain % CHAINS
        if lone and chain == 0:
            chain = 1
        self.chain = chain + 1
        return f"x{chain}"

    def lines(self, add: int, mul: int, div: int) -> list[str]:
        fused = min(add, mul)
        work = [("fma", fused), ("mul", mul - fused), ("add", add - fused), ("div", div)]
        pairs = {"fma": ("{x}*m + a", "{x}*mi - a"), "mul": ("{x}*m", "{x}*mi"),
                 "add": ("{x} + a", "{x} - a"), "div": ("{x}/m", "{x}/mi")}
        # Round-robin over the kinds, so that the kinds are spread through the body.
        left = dict(work)
        out = []
        while any(left.values()):
            for kind, _ in work:
                if left[kind] == 0:
                    continue
                lone = left[kind] == 1
                x = self._next_chain(lone)
                forward, backward = pairs[kind]
                out.append(f"{x} = {forward.format(x=x)}")
                if not lone:
                    out.append(f"{x} = {backward.format(x=x)}")
                done = 1 if lone else 2
                left[kind] -= done
                self.counts["add_sub"] += done if kind in ("fma", "add") else 0
                self.counts["mul"] += done if kind in ("fma", "mul") else 0
                self.counts["div"] += done if kind == "div" else 0
        return out


def _split(total: int, parts: int) -> list[int]:
    return [total // parts + (1 if k < total % parts else 0) for k in range(parts)]


def peak_source() -> tuple[str, dict[str, int]]:
    """A numba loop doing one control step's operations per lane and iteration, and
    the operation counts per control step of what it emits (equal to the kernels').

    Shaped as the best a kernel of this mix can be: per iteration the once-per-call
    operations, then ``substeps`` times four stages, each a loop over the lanes taking
    the sine and cosine of one value per lane (as the lane kernel does), then a loop
    over the lanes doing that stage's share of the arithmetic on eight independent
    chains per lane: a loop the compiler turns into SIMD instructions, with multiply-adds
    fused, no dependency between lanes and no memory traffic but each chain's load and
    store. The sine and cosine results are added into two chains: those two adds come
    out of the stage's add budget.
    """
    stage, glue, call = gen.OPERATIONS_PER_STAGE, gen.OPERATIONS_PER_SUBSTEP_GLUE, \
        gen.OPERATIONS_PER_CALL
    if stage["sqrt"] or glue["sqrt"] or call["sqrt"] or call["sin_cos"] or glue["sin_cos"] \
            or stage["sin_cos"] != 2:
        raise ValueError("the peak loop expects one sine and one cosine per stage, no sqrt")
    ops = _Ops()
    loads = [f"x{k} = c[{k}, j]" for k in range(CHAINS)]
    stores = [f"c[{k}, j] = x{k}" for k in range(CHAINS)]
    lines = ["def peak_loop(iterations, substeps, c, m, mi, a):",
             "    lanes = c.shape[1]",
             "    for _ in range(iterations):",
             "        for j in range(lanes):"]
    lines += ["            " + line for line in
              loads + ops.lines(call["add_sub"], call["mul"], call["div"]) + stores]
    per_call = dict(ops.counts)
    lines.append("        for _ in range(substeps):")
    glue_adds, glue_muls = _split(glue["add_sub"], STAGES), _split(glue["mul"], STAGES)
    for k in range(STAGES):
        lines += ["            for j in range(lanes):",
                  "                u = c[0, j]",
                  "                c[1, j] += sin(u)",
                  "                c[2, j] += cos(u)",
                  "            for j in range(lanes):"]
        body = ops.lines(stage["add_sub"] - 2 + glue_adds[k], stage["mul"] + glue_muls[k],
                         stage["div"])
        lines += ["                " + line for line in loads + body + stores]
    per_substep = {kind: ops.counts[kind] - per_call[kind] for kind in KINDS}
    per_substep["add_sub"] += 2 * STAGES  # the adds of the sines and cosines
    per_substep["sin_cos"] = 2 * STAGES
    counts = {kind: per_call[kind] + SUBSTEPS * per_substep[kind] for kind in KINDS}
    return "\n".join(lines), counts


def build_peak():
    """The compiled peak loop (one thread) and its all-threads form, warmed up, and the
    operations per control step it does."""
    source, counts = peak_source()
    namespace = {"sin": math.sin, "cos": math.cos}
    exec(source, namespace)  # noqa: S102  (source built above from the generated counts)
    loop = njit(**PEAK_FLAGS)(namespace["peak_loop"])

    @njit(parallel=True, **PEAK_FLAGS)
    def peak_all_threads(iterations, substeps, chains, m, mi, a):
        for t in prange(chains.shape[0]):
            loop(iterations, substeps, chains[t], m, mi, a)

    return loop, peak_all_threads, counts


def peak_chains(threads: int = 1) -> np.ndarray:
    """Start values of the peak loop's chains: (threads, CHAINS, PEAK_LANES), near 0.2–0.6
    (the sine's and cosine's fast range)."""
    lanes = np.arange(PEAK_LANES) / PEAK_LANES
    chains = 0.2 + 0.05 * np.arange(CHAINS)[:, None] + 0.1 * lanes[None, :]
    return np.ascontiguousarray(np.broadcast_to(chains, (threads, CHAINS, PEAK_LANES)))


def uses_simd(loop) -> bool:
    """Whether the compiled peak loop does its arithmetic in packed (SIMD) fused multiply-adds."""
    assembly = "\n".join(loop.inspect_asm().values())
    return any(f"vfmadd{order}pd" in assembly for order in ("132", "213", "231"))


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


def kernels_difference(states, Q, p) -> float:
    """Largest difference of the reference and the new batch kernel after one step: the
    benchmark compares equal work."""
    a, b = states.copy(), states.copy()
    reference_batch_kernel(a, Q, p, DT, SUBSTEPS)
    dy.rk4_batch_kernel(b, Q, p, DT, SUBSTEPS)
    return float(np.abs(a - b).max())


def single_state_seconds(states, Q, p, loops: int = 2_000) -> dict[str, float]:
    """Seconds per control step of one state, inside one compiled loop, per kernel."""
    for kernel in (reference_kernel, dy.rk4_kernel):
        _repeat_single(kernel, states[0].copy(), Q[0], p[0], DT, SUBSTEPS, 1)
    single = fastest({
        name: (lambda k=kernel: _repeat_single(k, states[0].copy(), Q[0], p[0], DT,
                                                SUBSTEPS, loops))
        for name, kernel in (("reference", reference_kernel), ("new", dy.rk4_kernel))
    })
    return {k: v / loops for k, v in single.items()}


def batch_rates(states, Q, p, threads: int, steps: int = 4) -> tuple[dict, dict]:
    """Control steps per second at N = 1024 (in place, ``steps`` a run) of the reference,
    the new kernel and the public ``rk4_step_batch``: on ``threads`` threads, then one."""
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
    return batch, batch_one


def peak_figures(ops: dict, threads: int, iterations: int = 40) -> tuple[float, float, bool]:
    """The peak for a control step's instruction mix: seconds per control step on one
    thread, control steps per second on ``threads``, and whether the loop is packed FMA."""
    loop, peak_all_threads, peak_ops = build_peak()
    if peak_ops != ops:
        raise RuntimeError(f"the peak loop does {peak_ops}, a control step {ops}")
    m, a = 1.0000001, 1e-3
    mi = 1.0 / m
    one, every = peak_chains()[0].copy(), peak_chains(threads)
    loop(1, SUBSTEPS, one, m, mi, a)
    peak_all_threads(1, SUBSTEPS, every, m, mi, a)
    peak = fastest({
        "one thread": lambda: loop(iterations, SUBSTEPS, one, m, mi, a),
        "all threads": lambda: peak_all_threads(iterations, SUBSTEPS, every, m, mi, a),
    }, rounds=100)
    peak_step = peak["one thread"] / (iterations * PEAK_LANES)
    peak_rate_all = threads * iterations * PEAK_LANES / peak["all threads"]
    return peak_step, peak_rate_all, uses_simd(loop)


def call_and_import_seconds(states, Q, p) -> tuple[float, float, float]:
    """One single-state control step called from Python, and ``import drubble_gym`` plus a
    first step in a fresh process with the cache warm and cold."""
    single_state = states[0].copy()
    called = fastest({"call": lambda: dy.rk4_kernel(single_state, Q[0], p[0], DT, SUBSTEPS,
                                                    single_state)}, rounds=20_000)["call"]
    first_call_seconds(cold=False)  # make sure the cache is warm
    warm = min(first_call_seconds(cold=False) for _ in range(3))
    return called, warm, first_call_seconds(cold=True)


def print_kernel_table(single: dict, batch: dict, batch_one: dict, peak_step: float,
                       peak_rate_all: float, threads: int) -> None:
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


def main() -> None:
    ops = dy.operations_per_control_step(SUBSTEPS)
    threads = numba.get_num_threads()
    states, Q, p = _start_states(BATCH)
    difference = kernels_difference(states, Q, p)
    single = single_state_seconds(states, Q, p)
    batch, batch_one = batch_rates(states, Q, p, threads)
    peak_step, peak_rate_all, simd = peak_figures(ops, threads)
    called, warm, cold = call_and_import_seconds(states, Q, p)

    flops = sum(ops.values())
    print(f"machine: {os.cpu_count()} cores, numba threads: {threads}, "
          f"SVML: {numba.config.USING_SVML}, {sys.executable}")
    print(f"operations per control step ({SUBSTEPS} RK4 substeps, generated counts): "
          + ", ".join(f"{k} {v}" for k, v in ops.items()) + f"; total {flops}")
    print(f"peak for this mix, one thread        : {peak_step * 1e9:8.1f} ns per control step"
          f" ({flops / peak_step / 1e9:.2f} Gop/s; packed FMA: {'yes' if simd else 'NO'})")
    print(f"peak for this mix, {threads} threads        : {peak_rate_all / 1e6:8.2f} M control "
          "steps/s")
    print(f"reference and new kernels agree to     {difference:.1e} after one step")
    print()
    print_kernel_table(single, batch, batch_one, peak_step, peak_rate_all, threads)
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
