"""The fused RK4 integrator: generated control-step functions and their operation counts.

``generated_dynamics.accelerations`` evaluates one derivative. An integrator
built on it repeats, at every one of its ``4 × substeps`` evaluations, the work
that depends only on the parameters and the inputs (``1/mp``, ``Ky y0 + Qy − g
(mp + ms)``, ...), and passes every stage through tuples. The functions
generated here instead

* split every term of the accelerations into a part *held* over the control
  step (a function of ``p`` and ``Q`` only, computed once per call) and a part
  that varies with the state (computed at every stage);
* write the four RK4 stages out in full, with the accelerations inlined and
  every intermediate named;
* come in two shapes with the same arithmetic in the same order, so that
  they agree to the last bit: :data:`SINGLE` for one state (values in
  registers) and :data:`LANES` for a block of states of a batch, stage by stage
  across the block, so that the independent states overlap in the CPU
  (a single state's stages form one long chain of dependent operations).

The floating-point operations of the emitted expressions are counted here
(``sympy.count_ops``) and written into the generated module as named constants.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import sympy as sm

from .model import INPUT_NAMES, PARAMETER_NAMES, STATE_NAMES

#: No fastmath: with fastmath={"contract"} (FMA fusion only) LLVM fuses different
#: multiply-adds in different calling contexts, and the single-state and batch
#: results then differ in the last bit for some states (measured), while the
#: single env and the vector env must agree step for step.
DECORATOR = "@njit(cache=True)"

SINGLE = "rk4_control_step"
LANES = "rk4_control_step_lanes"
#: Operation kinds, in the order the generated constants list them.
OPERATION_KINDS = ("add_sub", "mul", "div", "sqrt", "sin_cos")

_RATES = STATE_NAMES[4:]
_ACCELERATIONS = ("x_ddot", "y_ddot", "l_ddot", "theta_ddot")
#: Work rows of the lane function: the RK4 slope sums, the next stage point, its sine
#: and cosine, the held terms.
_SLOPE_ROW = 0
_POINT_ROW = 8
_TRIG_ROW = 16  # sin_theta, cos_theta of the stage point
_HELD_ROW = 18


@dataclass(frozen=True)
class Stage:
    """One derivative evaluation, split into held and varying assignments."""

    held: tuple[tuple[sm.Symbol, sm.Expr], ...]  # functions of p and Q only
    varying: tuple[tuple[sm.Symbol, sm.Expr], ...]  # everything else, in order
    outputs: tuple[sm.Symbol, ...]  # x_ddot, y_ddot, l_ddot, theta_ddot


class _Hoister:
    """Replaces the parts of expressions that depend only on fixed symbols by new names."""

    def __init__(self, fixed: set[sm.Symbol]) -> None:
        self.fixed = fixed
        self.terms: dict[sm.Expr, sm.Symbol] = {}
        self._numbered = 0

    def _is_fixed(self, expr: sm.Expr) -> bool:
        return bool(expr.free_symbols) and expr.free_symbols <= self.fixed

    def _name(self, expr: sm.Expr, name: str | None = None) -> sm.Symbol:
        if expr.is_Symbol:
            return expr
        if expr not in self.terms:
            if name is None:
                name = f"held_{self._numbered}"
                self._numbered += 1
            self.terms[expr] = sm.Symbol(name, real=True)
        return self.terms[expr]

    def hoist(self, expr: sm.Expr, name: str | None = None) -> sm.Expr:
        if expr.is_Atom or not expr.free_symbols:
            return expr
        if self._is_fixed(expr):
            coefficient, rest = expr.as_coeff_Mul()
            if coefficient == -1:  # keep the sign in the varying code: a - b, not a + (-b)
                return -self._name(rest, name)
            return self._name(expr, name)
        if expr.is_Add:
            fixed = [a for a in expr.args if self._is_fixed(a)]
            varying = [self.hoist(a) for a in expr.args if not self._is_fixed(a)]
            if len(fixed) > 1:
                fixed = [self._name(sm.Add(*fixed), f"{name}_held" if name else None)]
            else:
                fixed = [self.hoist(a) for a in fixed]
            return sm.Add(*fixed, *varying)
        if expr.is_Mul:
            coefficient, rest = expr.as_coeff_Mul()
            sign = -1 if coefficient < 0 else 1
            factors = sm.Mul.make_args(rest)
            fixed = [f for f in factors if self._is_fixed(f)]
            varying = [self.hoist(f) for f in factors if not self._is_fixed(f)]
            magnitude = abs(coefficient)
            if fixed:
                group = sm.Mul(magnitude, *fixed)
                held = [self._name(group) if not group.is_Symbol else group]
            else:
                held = [magnitude] if magnitude != 1 else []
            return sign * sm.Mul(*held, *varying)
        if expr.is_Pow:
            return sm.Pow(self.hoist(expr.base), expr.exp)
        return expr.func(*(self.hoist(a) for a in expr.args))


def build_stage(named_terms, outputs: sm.Matrix, params: dict[str, sm.Symbol],
                inputs) -> Stage:
    """Split the accelerations (named terms, then outputs) into held and varying parts.

    ``named_terms`` are ``(symbol, expr)`` pairs in order, the first two being
    ``sin_theta``/``cos_theta``; ``outputs`` use them.
    """
    fixed = set(params.values()) | set(inputs)
    hoister = _Hoister(fixed)
    trig, forces = named_terms[:2], named_terms[2:]
    force_exprs = [(symbol, hoister.hoist(sm.expand(expr), str(symbol)))
                   for symbol, expr in forces]
    output_exprs = [hoister.hoist(expr) for expr in outputs]

    # Held terms are computed once per call: no CSE among them (it would only
    # rename them), each a function of p and Q alone.
    held = [(symbol, expr) for expr, symbol in hoister.terms.items()]

    # Varying terms: the trigonometry, CSE inside the forces, then inside the outputs.
    force_subs, force_cse = sm.cse([e for _, e in force_exprs],
                                   symbols=sm.numbered_symbols("shared_"), optimizations=None)
    out_symbols = tuple(sm.Symbol(name, real=True) for name in _ACCELERATIONS)
    out_subs, out_cse = sm.cse(output_exprs, symbols=sm.numbered_symbols("term_"),
                               optimizations=None)
    varying = list(trig) + list(force_subs)
    varying += [(s, e) for (s, _), e in zip(force_exprs, force_cse)]
    varying += list(out_subs) + list(zip(out_symbols, out_cse))
    return Stage(tuple(held), tuple(varying), out_symbols)


# --------------------------------------------------------------------------
# Operation counts
# --------------------------------------------------------------------------
def operation_counts(exprs) -> dict[str, int]:
    """Floating-point operations of evaluating ``exprs`` as printed, by kind.

    From ``sympy.count_ops``: ADD and SUB are one add/sub each, MUL one mul, DIV
    one div; an integer power ``x**2`` or ``x**-2`` is one mul (plus the DIV
    count_ops already gives a negative power), ``sqrt`` is counted as sqrt;
    a bare negation is a sign flip, not counted.
    """
    totals: Counter[str] = Counter()
    for expr in exprs:
        expr = sm.sympify(expr)
        for power in expr.atoms(sm.Pow):
            exponent = power.exp
            if exponent == sm.Rational(1, 2):
                totals["sqrt"] += 1
                totals["div"] -= 1  # count_ops calls sqrt DIV + POW
                totals["mul"] -= 1
            elif not (exponent.is_Integer and abs(exponent) <= 2):
                raise ValueError(f"no operation count for the power {power}")
        counts = sm.count_ops(expr, visual=True)
        terms = sm.Add.make_args(counts) if counts != 0 else ()
        for term in terms:
            number, kind = term.as_coeff_Mul()
            name = str(kind)
            if name in ("ADD", "SUB"):
                totals["add_sub"] += int(number)
            elif name in ("MUL", "POW"):
                totals["mul"] += int(number)
            elif name == "DIV":
                totals["div"] += int(number)
            elif name in ("SIN", "COS"):
                totals["sin_cos"] += int(number)
            elif name == "NEG":
                continue
            else:
                raise ValueError(f"no operation kind for {name} in {expr}")
    return {kind: int(totals[kind]) for kind in OPERATION_KINDS}


def _glue_expressions(points: int) -> tuple[list[sm.Expr], list[sm.Expr]]:
    """The RK4 arithmetic outside the derivatives, as emitted: per substep, per call.

    ``points`` is the number of state components whose stage points are
    computed (those the derivative reads, plus the rates).
    """
    start, rate, slope, half_h, h, sixth_h = sm.symbols(
        "start rate slope half_h h sixth_h", real=True)
    stage_points = [
        start + half_h * rate,  # the stage 2 point
        start + half_h * rate,  # the stage 3 point
        start + h * rate,  # the stage 4 point
    ]
    per_component = [
        slope + 2 * rate,  # stage 2 into the slope sum
        slope + 2 * rate,  # stage 3
        start + sixth_h * (slope + rate),  # stage 4 and the step
    ]
    dt, substeps = sm.symbols("dt substeps", positive=True)
    per_call = [dt / substeps, sm.Float(0.5) * h, h / 6]
    return stage_points * points + per_component * len(STATE_NAMES), per_call


@dataclass(frozen=True)
class Counts:
    stage: dict[str, int]
    substep_glue: dict[str, int]
    per_call: dict[str, int]


def _point_components(stage: Stage) -> list[str]:
    """State components of a stage point that the derivative needs (x is not read)."""
    read = set()
    for _, expr in stage.varying:
        read |= {str(s) for s in sm.sympify(expr).free_symbols}
    return [name for name in STATE_NAMES if name in read or name in _RATES]


def count(stage: Stage) -> Counts:
    per_substep, per_call = _glue_expressions(len(_point_components(stage)))
    held = operation_counts([e for _, e in stage.held])
    call = operation_counts(per_call)
    return Counts(
        stage=operation_counts([e for _, e in stage.varying]),
        substep_glue=operation_counts(per_substep),
        per_call={k: held[k] + call[k] for k in OPERATION_KINDS},
    )


# --------------------------------------------------------------------------
# Emission
# --------------------------------------------------------------------------
def _parameter_reads(params, inputs, where_p: str, where_q: str,
                     among: set[sm.Symbol]) -> list[str]:
    lines = []
    for index, name in enumerate(PARAMETER_NAMES):
        if params[name] in among:
            lines.append(f"{name} = {where_p.format(index)}")
    for index, symbol in enumerate(inputs):
        if symbol in among:
            lines.append(f"{symbol} = {where_q.format(index)}")
    return lines


def _stage_lines(stage: Stage, code) -> list[str]:
    return [f"{symbol} = {code(expr)}" for symbol, expr in stage.varying]


def _point_names(suffix: str) -> list[str]:
    return [f"{name}{suffix}" for name in STATE_NAMES]


def _derivative_names() -> list[str]:
    return list(_RATES) + list(_ACCELERATIONS)


def _indent(lines: list[str], depth: int) -> list[str]:
    return [("    " * depth + line) if line else "" for line in lines]


def _counts_block(counts: Counts) -> list[str]:
    def literal(d: dict[str, int]) -> str:
        return "{" + ", ".join(f"{k!r}: {d[k]}" for k in OPERATION_KINDS) + "}"

    return [
        "",
        "# Floating-point operations of rk4_control_step and rk4_control_step_lanes",
        "# (the same arithmetic), counted by `python -m codegen` with sympy.count_ops on",
        "# the expressions below: per derivative evaluation (4 per substep), per substep",
        "# outside the derivatives (stage points, slope sums, the step), once per call.",
        f"OPERATIONS_PER_STAGE = {literal(counts.stage)}",
        f"OPERATIONS_PER_SUBSTEP_GLUE = {literal(counts.substep_glue)}",
        f"OPERATIONS_PER_CALL = {literal(counts.per_call)}",
    ]


def emit(stage: Stage, params: dict[str, sm.Symbol], inputs, code) -> str:
    """Source of the two control-step functions and the operation-count constants."""
    held_used: set[sm.Symbol] = set()
    for _, expr in stage.held:
        held_used |= expr.free_symbols
    varying_used: set[sm.Symbol] = set()
    for _, expr in stage.varying:
        varying_used |= sm.sympify(expr).free_symbols
    held_outputs = [s for s, _ in stage.held if s in varying_used]
    held_rows = {s: _HELD_ROW + i for i, s in enumerate(held_outputs)}
    body = _stage_lines(stage, code)
    start = _point_names("_start")
    point = list(STATE_NAMES)
    rates = _derivative_names()
    counts = count(stage)
    components = _point_components(stage)
    used_points = [i for i, name in enumerate(STATE_NAMES) if name in components]

    lines = _counts_block(counts)
    lines += [f"LANE_WORK_ROWS = {_HELD_ROW + len(held_outputs)}",
              "\"\"\"Rows of the work array of rk4_control_step_lanes (slope sums, stage point, "
              "held terms).\"\"\""]

    # ------------------------------------------------------------------ single
    stage_titles = (
        "stage 1: the derivative k1 at the start of the substep",
        "stage 2: k2 at start + h/2 k1",
        "stage 3: k3 at start + h/2 k2",
        "stage 4: k4 at start + h k3, then start + h/6 (k1 + 2 k2 + 2 k3 + k4)",
    )
    lines += ["", "", DECORATOR, f"def {SINGLE}(state, Q, p, dt, substeps):",
              '    """`substeps` classical RK4 steps of dt / substeps with Q held, one state.',
              "",
              "    The accelerations are inlined; terms of p and Q alone are computed once.",
              "    `state` is 8 values (array or tuple); returns the new state as an 8-tuple.",
              '    """']
    reads = _parameter_reads(params, inputs, "p[{}]", "Q[{}]",
                             held_used | varying_used)
    lines += _indent(reads, 1)
    lines += _indent([f"{s} = {code(e)}" for s, e in stage.held], 1)
    lines += _indent([f"{name} = state[{i}]" for i, name in enumerate(start)], 1)
    lines += _indent(["h = dt/substeps", "half_h = 0.5*h", "sixth_h = h/6",
                      "for _ in range(substeps):"], 1)
    for k in range(4):
        block = [f"# {stage_titles[k]}"]
        if k == 0:
            block.append(f"{', '.join(point[i] for i in used_points)} = "
                         f"{', '.join(start[i] for i in used_points)}")
        block += body
        if k == 0:
            block.append(f"{', '.join('slope_' + n for n in STATE_NAMES)} = "
                         f"{', '.join(rates)}")
        elif k in (1, 2):
            block += [f"slope_{n} = slope_{n} + 2*{r}" for n, r in zip(STATE_NAMES, rates)]
        if k < 3:
            step = "h" if k == 2 else "half_h"
            block.append(f"{', '.join(point[i] for i in used_points)} = " + ", ".join(
                f"{start[i]} + {step}*{rates[i]}" for i in used_points))
        else:
            block.append(f"{', '.join(start)} = " + ", ".join(
                f"{s} + sixth_h*(slope_{n} + {r})" for s, n, r in zip(start, STATE_NAMES, rates)))
        lines += _indent(block, 2)
    lines.append(f"    return ({', '.join(start)})")

    # ------------------------------------------------------------------- lanes
    lines += ["", "", DECORATOR,
              f"def {LANES}(states, Q, p, first, lanes, dt, substeps, work):",
              f'    """{SINGLE} for states[first:first + lanes] of a batch, in place.',
              "",
              "    states (N, 8), Q (N, 4) and p (N, 13) rows per state; work is float64",
              "    scratch of shape (LANE_WORK_ROWS, >= lanes). Stage by stage across the",
              f"    lanes, with the arithmetic of {SINGLE} in the same order: the results",
              "    are the same to the last bit.",
              '    """',
              "    h = dt/substeps", "    half_h = 0.5*h", "    sixth_h = h/6",
              "    for j in range(lanes):",
              "        n = first + j"]
    lines += _indent(_parameter_reads(params, inputs, "p[n, {}]", "Q[n, {}]",
                                      held_used), 2)
    lines += _indent([f"{s} = {code(e)}" for s, e in stage.held], 2)
    lines += _indent([f"work[{row}, j] = {s}" for s, row in held_rows.items()], 2)
    lines.append("    for _ in range(substeps):")
    for k in range(4):
        theta_source = "states[first + j, 3]" if k == 0 else f"work[{_POINT_ROW + 3}, j]"
        block = [f"# {stage_titles[k]}", "for j in range(lanes):",
                 f"    theta = {theta_source}"]
        block += [f"    work[{_TRIG_ROW + i}, j] = {code(expr)}"
                  for i, (_, expr) in enumerate(stage.varying[:2])]
        block += ["for j in range(lanes):", "    n = first + j"]
        inner = _parameter_reads(params, inputs, "p[n, {}]", "Q[n, {}]",
                                 varying_used - set(held_rows))
        inner += [f"{s} = work[{row}, j]" for s, row in held_rows.items()]
        inner += [f"{name} = states[n, {i}]" for i, name in enumerate(start)]
        if k == 0:
            inner.append(f"{', '.join(point[i] for i in used_points)} = "
                         f"{', '.join(start[i] for i in used_points)}")
        else:
            inner += [f"{point[i]} = work[{_POINT_ROW + i}, j]" for i in used_points]
            inner += [f"slope_{n} = work[{_SLOPE_ROW + i}, j]"
                      for i, n in enumerate(STATE_NAMES)]
        inner += [f"{symbol} = work[{_TRIG_ROW + i}, j]"
                  for i, (symbol, _) in enumerate(stage.varying[:2])]
        inner += body[2:]
        if k == 0:
            inner.append(f"{', '.join('slope_' + n for n in STATE_NAMES)} = "
                         f"{', '.join(rates)}")
        elif k in (1, 2):
            inner += [f"slope_{n} = slope_{n} + 2*{r}" for n, r in zip(STATE_NAMES, rates)]
        if k < 3:
            step = "h" if k == 2 else "half_h"
            inner += [f"work[{_SLOPE_ROW + i}, j] = slope_{n}" for i, n in enumerate(STATE_NAMES)]
            inner += [f"work[{_POINT_ROW + i}, j] = {start[i]} + {step}*{rates[i]}"
                      for i in used_points]
        else:
            inner += [f"states[n, {i}] = {s} + sixth_h*(slope_{n} + {r})"
                      for i, (s, n, r) in enumerate(zip(start, STATE_NAMES, rates))]
        block += _indent(inner, 1)
        lines += _indent(block, 2)
    return "\n".join(lines)


__all__ = ["INPUT_NAMES", "OPERATION_KINDS", "Stage", "build_stage", "count", "emit",
           "operation_counts"]
