"""The generated RK4 control-step kernels (``rk4_control_step``, ``rk4_control_step_lanes``).

* They integrate the same equations as classical RK4 on the closed-form
  ``accelerations`` (a plain implementation here), to rounding.
* The batch kernel (lanes) equals the single-state kernel to the last bit, for
  per-state parameters, any batch size (full and partial blocks), any number of
  substeps, and when called from compiled code with tuples as the envs do.
* The operation counts written into the generated module are those of the
  generated source (counted here independently, from its syntax tree).
"""

from __future__ import annotations

import ast
import copy
import inspect

import numpy as np
import pytest
from numba import njit

from drubble_gym import Params
from drubble_gym import dynamics as dyn
from drubble_gym import generated_dynamics as gen

DEFAULT = Params()


def random_params(rng: np.random.Generator) -> Params:
    return DEFAULT.scaled({name: rng.uniform(0.5, 2.0) for name in Params.field_names()})


def random_states(rng: np.random.Generator, n: int) -> np.ndarray:
    s = np.empty((n, 8))
    s[:, 0] = rng.uniform(-10.0, 10.0, n)
    s[:, 1] = rng.uniform(0.2, 4.0, n)
    s[:, 2] = rng.uniform(0.3, 3.0, n)
    s[:, 3] = rng.uniform(-1.5, 1.5, n)
    s[:, 4:] = rng.uniform(-3.0, 3.0, (n, 4))
    return s


def plain_rk4(s: np.ndarray, Q: np.ndarray, p: np.ndarray, dt: float, substeps: int):
    """Textbook RK4 on gen.accelerations, in numpy: the reference."""

    def f(state):
        return np.concatenate([state[4:], np.array(gen.accelerations(state, Q, p))])

    h = dt / substeps
    for _ in range(substeps):
        k1 = f(s)
        k2 = f(s + 0.5 * h * k1)
        k3 = f(s + 0.5 * h * k2)
        k4 = f(s + h * k3)
        s = s + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return s


def test_control_step_equals_plain_rk4_on_the_accelerations():
    rng = np.random.default_rng(1)
    worst = 0.0
    for _ in range(40):
        params = random_params(rng)
        s = random_states(rng, 1)[0]
        Q = rng.uniform(-1.5, 1.5, 4) * params.q_max
        substeps = int(rng.integers(1, 5))
        expected = plain_rk4(s, Q, params.vector, 0.02, substeps)
        got = np.array(gen.rk4_control_step(s, Q, params.vector, 0.02, substeps))
        assert np.abs(got - s).max() > 1e-6  # the step moved the state
        # Relative to the size of each component's change and of the state.
        scale = np.abs(expected - s) + 1e-3 * np.abs(s) + 1e-12
        worst = max(worst, float(np.max(np.abs(got - expected) / scale)))
    assert worst < 1e-9, worst


def test_control_step_accepts_a_tuple_and_the_dynamics_kernels_use_it():
    rng = np.random.default_rng(2)
    s = random_states(rng, 1)[0]
    Q = rng.uniform(-50.0, 50.0, 4)
    p = DEFAULT.vector
    from_array = gen.rk4_control_step(s, Q, p, 0.02, 4)
    from_tuple = gen.rk4_control_step(tuple(s), tuple(Q), p, 0.02, 4)
    assert from_array == from_tuple
    assert dyn.rk4_tuple_kernel(tuple(s), tuple(Q), p, 0.02, 4) == from_array
    np.testing.assert_array_equal(dyn.rk4_step(s, Q, DEFAULT), np.array(from_array))


@njit
def _env_style_steps(states, Q, p, dt, substeps):
    """What an env step does: tuples in registers, one state at a time."""
    out = np.empty_like(states)
    for n in range(states.shape[0]):
        s = (states[n, 0], states[n, 1], states[n, 2], states[n, 3],
             states[n, 4], states[n, 5], states[n, 6], states[n, 7])
        q = (Q[n, 0], Q[n, 1], Q[n, 2], Q[n, 3])
        s = dyn.rk4_tuple_kernel(s, q, p[n], dt, substeps)
        for i in range(8):
            out[n, i] = s[i]
    return out


@pytest.mark.parametrize("n, substeps, dt", [(1, 4, 0.02), (31, 1, 0.005), (32, 4, 0.02),
                                             (100, 3, 0.013)])
def test_batch_kernel_equals_single_state_kernel_to_the_last_bit(n, substeps, dt):
    rng = np.random.default_rng(n)
    states = random_states(rng, n)
    Q = rng.uniform(-1.5, 1.5, (n, 4)) * DEFAULT.q_max
    p = np.array([random_params(rng).vector for _ in range(n)])
    single = _env_style_steps(states, Q, p, dt, substeps)
    batch = states.copy()
    for _ in range(3):  # several control steps: no drift between the two either
        dyn.rk4_batch_kernel(batch, Q, p, dt, substeps)
        if _ == 0:
            np.testing.assert_array_equal(batch, single)
            assert np.all(np.abs(batch - states).max(axis=1) > 1e-6)
        else:
            single = _env_style_steps(single, Q, p, dt, substeps)
            np.testing.assert_array_equal(batch, single)


def test_batch_kernel_uses_each_states_own_parameters():
    rng = np.random.default_rng(5)
    start = np.tile(random_states(rng, 1), (2, 1))
    Q = np.zeros((2, 4))
    p = np.array([DEFAULT.vector, DEFAULT.scaled({"g": 1.5}).vector])
    states = start.copy()
    dyn.rk4_batch_kernel(states, Q, p, 0.02, 4)
    assert not np.array_equal(states[0], states[1])  # stronger gravity, another step
    for n in range(2):
        np.testing.assert_array_equal(states[n], gen.rk4_control_step(start[n], Q[n], p[n],
                                                                      0.02, 4))


# --------------------------------------------------------------------------
# Operation counts
# --------------------------------------------------------------------------
class _NoIndexArithmetic(ast.NodeTransformer):
    """Drops integer index arithmetic: subscripts and ``n = first + j``."""

    def visit_Subscript(self, node):
        return ast.Name(id="element", ctx=ast.Load())

    def visit_Assign(self, node):
        if ast.unparse(node) == "n = first + j":
            return None
        return self.generic_visit(node)


def _count_syntax(nodes) -> dict[str, int]:
    """Floating-point operations in the source of ``nodes``, by kind."""
    counts = dict.fromkeys(("add_sub", "mul", "div", "sqrt", "sin_cos"), 0)
    for node in nodes:
        node = _NoIndexArithmetic().visit(copy.deepcopy(node))
        for sub in ast.walk(node):
            if isinstance(sub, ast.BinOp):
                if isinstance(sub.op, (ast.Add, ast.Sub)):
                    counts["add_sub"] += 1
                elif isinstance(sub.op, ast.Mult):
                    counts["mul"] += 1
                elif isinstance(sub.op, ast.Div):
                    counts["div"] += 1
                elif isinstance(sub.op, ast.Pow):
                    exponent = ast.literal_eval(sub.right)
                    assert abs(exponent) == 2, ast.unparse(sub)
                    counts["mul"] += 1
                    counts["div"] += exponent < 0
            elif isinstance(sub, ast.Call) and isinstance(sub.func, ast.Name):
                if sub.func.id in ("sin", "cos"):
                    counts["sin_cos"] += 1
                elif sub.func.id == "sqrt":
                    counts["sqrt"] += 1
    return counts


def _single_function_tree() -> ast.FunctionDef:
    return ast.parse(inspect.getsource(gen.rk4_control_step.py_func)).body[0]


def test_operation_counts_are_those_of_the_generated_source():
    fn = _single_function_tree()
    loop = next(node for node in fn.body if isinstance(node, ast.For))
    before_loop = fn.body[:fn.body.index(loop)]
    stage_titles = [i for i, node in enumerate(loop.body)
                    if isinstance(node, ast.Assign) and ast.unparse(node.targets[0]) == "sin_theta"]
    assert len(stage_titles) == 4
    # One stage: from sin_theta to theta_ddot.
    first = loop.body[stage_titles[0]:]
    end = next(i for i, node in enumerate(first)
               if isinstance(node, ast.Assign) and ast.unparse(node.targets[0]) == "theta_ddot")
    stage = first[:end + 1]
    stage_ops = _count_syntax(stage)
    assert stage_ops == gen.OPERATIONS_PER_STAGE
    whole_loop = _count_syntax(loop.body)
    glue = {k: whole_loop[k] - 4 * stage_ops[k] for k in stage_ops}
    assert glue == gen.OPERATIONS_PER_SUBSTEP_GLUE
    assert _count_syntax(before_loop) == gen.OPERATIONS_PER_CALL
    # The lane function has the same arithmetic.
    lanes = ast.parse(inspect.getsource(gen.rk4_control_step_lanes.py_func)).body[0]
    lane_counts = _count_syntax([lanes])
    expected = dyn.operations_per_control_step(1)
    assert lane_counts == expected


def test_operations_per_control_step_scales_with_substeps():
    one, four = dyn.operations_per_control_step(1), dyn.operations_per_control_step(4)
    assert four["sin_cos"] == 16 * 2  # a sine and a cosine per derivative evaluation
    for kind in one:
        per_substep = 4 * gen.OPERATIONS_PER_STAGE[kind] + gen.OPERATIONS_PER_SUBSTEP_GLUE[kind]
        assert four[kind] - one[kind] == 3 * per_substep
    assert four["div"] > 0 and four["mul"] > four["div"]
    with pytest.raises(ValueError, match="substeps"):
        dyn.operations_per_control_step(0)
