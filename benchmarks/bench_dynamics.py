"""Speed of the dynamics core: one RK4 control step, the batch kernel, start-up cost.

Run: ``python benchmarks/bench_dynamics.py``. Prints, for this machine and this
run, the kernel time of a single-state control step (4 RK4 substeps), the
batched throughput at N = 1024, and the cost of ``import drubble_gym`` plus the
first step in a fresh process (compile cache warm, then cold).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from drubble_gym import Params
from drubble_gym import dynamics as dy

FIRST_STEP = (
    "import time; t = time.perf_counter(); import numpy as np; import drubble_gym; "
    "from drubble_gym import dynamics as dy; s = dy.equilibrium(); "
    "dy.rk4_step(s, np.zeros(4)); print(time.perf_counter() - t)"
)


def best_of(fn, repeats: int = 7) -> float:
    """Best wall time of ``fn()`` over repeats (the least disturbed run)."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def single_step_seconds(loops: int = 200_000) -> float:
    """Kernel time of one control step, measured inside one compiled loop."""
    from numba import njit

    @njit(cache=False)
    def run(state, Q, p, dt, substeps, n):
        for _ in range(n):
            dy.rk4_kernel(state, Q, p, dt, substeps, state)
        return state

    p = Params().vector
    state = dy.equilibrium()
    state[3] = 0.2
    Q = np.array([10.0, 20.0, 5.0, 1.0])
    run(state.copy(), Q, p, 0.02, 4, 1)
    return best_of(lambda: run(state.copy(), Q, p, 0.02, 4, loops)) / loops


def python_call_seconds(loops: int = 100_000) -> float:
    """One control step called from Python (the kernel plus numba's dispatch)."""
    p = Params().vector
    state = dy.equilibrium()
    Q = np.zeros(4)

    def run():
        for _ in range(loops):
            dy.rk4_kernel(state, Q, p, 0.02, 4, state)

    return best_of(run, 3) / loops


def batch_rate(n: int = 1024, steps: int = 200) -> float:
    p = np.broadcast_to(Params().vector, (n, 13))
    rng = np.random.default_rng(0)
    states = np.tile(dy.equilibrium(), (n, 1))
    states[:, 3] = rng.uniform(-0.3, 0.3, n)
    Q = rng.uniform(-50, 50, (n, 4))
    dy.rk4_batch_kernel(states, Q, p, 0.02, 4)

    def run():
        for _ in range(steps):
            dy.rk4_batch_kernel(states, Q, p, 0.02, 4)

    return n * steps / best_of(run, 5)


def first_call_seconds(cold: bool) -> float:
    env = dict(os.environ)
    if cold:
        env["NUMBA_CACHE_DIR"] = tempfile.mkdtemp(prefix="drubble-numba-")
    out = subprocess.run([sys.executable, "-c", FIRST_STEP], capture_output=True, text=True,
                         env=env, check=True)
    if cold:
        shutil.rmtree(env["NUMBA_CACHE_DIR"], ignore_errors=True)
    return float(out.stdout.strip().splitlines()[-1])


def main() -> None:
    single = single_step_seconds()
    called = python_call_seconds()
    rate = batch_rate()
    first_call_seconds(cold=False)  # make sure the cache is warm
    warm = min(first_call_seconds(cold=False) for _ in range(3))
    cold = first_call_seconds(cold=True)
    print(f"machine: {os.cpu_count()} cores, numba threads: "
          f"{__import__('numba').config.NUMBA_NUM_THREADS}, {Path(sys.executable)}")
    print(f"single-state control step (4 RK4 substeps), kernel time : {single * 1e6:8.2f} us"
          "   (target < 5 us)")
    print(f"single-state control step called from Python            : {called * 1e6:8.2f} us")
    print(f"batch N=1024, state-steps per second                    : {rate / 1e6:8.2f} M"
          "    (target >= 3 M)")
    print(f"import drubble_gym + first step, fresh process, warm    : {warm:8.2f} s"
          "    (target < 1.5 s)")
    print(f"import drubble_gym + first step, fresh process, cold    : {cold:8.2f} s")


if __name__ == "__main__":
    main()
