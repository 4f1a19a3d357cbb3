"""Emit the player-and-stool model for CasADi: ``drubble_gym/generated_casadi.py``.

The equations come from :mod:`codegen.model` (Kane's method). The closed-form
inverse of the mass matrix is derived here with SymPy, checked against the
mass matrix, and the accelerations ``q̈ = M⁻¹ F`` are printed, after common
subexpression elimination, by a subclass of SymPy's ``PythonCodePrinter`` that
spells the elementary functions as ``casadi.sin`` etc. Nothing is produced by
editing ``str(expr)``.

The emitted functions take the state, the inputs ``Q`` and the parameter
vector ``p`` (``PARAMETER_NAMES`` order) as anything indexable whose elements
support CasADi arithmetic: ``casadi.SX``/``casadi.MX`` symbols or plain floats.
Two builders wrap them into ``casadi.Function`` objects: the continuous
dynamics ``f(state, Q, p) -> state_dot`` and the seat position.

``python -m codegen.casadi_model`` writes the module; ``--check`` regenerates
it in memory and exits 1, showing the difference, when the committed file is
out of date. :func:`write` and :func:`check` are the same two actions for a
caller such as ``python -m codegen``.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import sympy as sm
from sympy.printing.pycode import PythonCodePrinter

from .committed import staleness
from .model import (
    INPUT_NAMES,
    PARAMETER_NAMES,
    STATE_NAMES,
    EquationsOfMotion,
    Model,
    build_model,
    derive_kane,
)

ROOT = Path(__file__).resolve().parent.parent
GENERATED_PATH = "drubble_gym/generated_casadi.py"
COMMAND = "python -m codegen.casadi_model"


class CasadiPrinter(PythonCodePrinter):
    """Python source for CasADi: elementary functions from the ``casadi`` module."""

    _casadi_functions = ("sin", "cos", "tan", "exp", "log", "atan2", "tanh")

    def __init__(self) -> None:
        super().__init__({
            "fully_qualified_modules": True,
            "standard": "python3",
            "user_functions": {name: f"casadi.{name}" for name in self._casadi_functions},
        })

    def _print_Pow(self, expr: sm.Pow, rational: bool = False) -> str:
        # x**0.5 and x**-0.5 as casadi.sqrt, not math.sqrt.
        if expr.exp == sm.S.Half:
            return f"casadi.sqrt({self._print(expr.base)})"
        if expr.exp == -sm.S.Half:
            return f"1/casadi.sqrt({self._print(expr.base)})"
        return super()._print_Pow(expr, rational=rational)


_PRINTER = CasadiPrinter()


def _code(expr: sm.Expr) -> str:
    return _PRINTER.doprint(expr)


@dataclass(frozen=True)
class _Symbols:
    state: tuple[sm.Symbol, ...]
    inputs: tuple[sm.Symbol, ...]
    params: tuple[sm.Symbol, ...]
    sin_theta: sm.Symbol
    cos_theta: sm.Symbol


@dataclass(frozen=True)
class _Function:
    """One emitted function: arguments, named intermediate terms and outputs."""

    name: str
    args: tuple[str, ...]  # a subset of ("state", "Q", "p"), in this order
    doc: str
    named_terms: tuple[tuple[sm.Symbol, sm.Expr], ...]
    outputs: tuple[tuple[str, sm.Expr], ...]


def _symbols(m: Model) -> _Symbols:
    return _Symbols(
        state=tuple(sm.Symbol(name, real=True) for name in STATE_NAMES),
        inputs=tuple(m.inputs),
        params=tuple(m.params[name] for name in PARAMETER_NAMES),
        sin_theta=sm.Symbol("sin_theta", real=True),
        cos_theta=sm.Symbol("cos_theta", real=True),
    )


def _functions(m: Model, eom: EquationsOfMotion) -> list[_Function]:
    syms = _symbols(m)
    theta = syms.state[3]
    to_plain = {qd: syms.state[4 + i] for i, qd in enumerate(m.qd)}
    to_plain_q = {q: syms.state[i] for i, q in enumerate(m.q)}
    trig = {sm.sin(theta): syms.sin_theta, sm.cos(theta): syms.cos_theta}

    def plain(expr: sm.Expr) -> sm.Expr:
        """q(t), q̇(t) as the state symbols; sin θ, cos θ as named symbols."""
        return sm.sympify(expr).subs(to_plain).subs(to_plain_q).subs(trig)

    mass = eom.mass_matrix.applyfunc(plain)
    forcing = eom.forcing.applyfunc(plain).applyfunc(sm.expand)

    # Closed-form M⁻¹ with sin² θ = 1 − cos² θ, verified against M.
    pythagoras = {syms.sin_theta**2: 1 - syms.cos_theta**2}
    inverse = mass.inv().applyfunc(lambda e: sm.factor(sm.simplify(e.subs(pythagoras))))
    check = (mass * inverse).applyfunc(
        lambda e: sm.simplify(sm.expand(e).subs(pythagoras).subs(pythagoras)))
    if check != sm.eye(4):
        raise AssertionError(f"closed-form inverse mass matrix is wrong: {check}")

    forces = sm.symbols("force_x force_y force_l torque_theta", real=True)
    accel = (inverse * sm.Matrix(forces)).applyfunc(lambda e: sm.factor(sm.expand(e), *forces))
    trig_terms = ((syms.sin_theta, sm.sin(theta)), (syms.cos_theta, sm.cos(theta)))

    seat = m.stool_point.pos_from(m.origin)
    seat_x, seat_y = plain(seat.dot(m.inertial.x)), plain(seat.dot(m.inertial.y))
    return [
        _Function(
            "accelerations", ("state", "Q", "p"),
            "Generalized accelerations (x'', y'', l'', theta'') = M(q)^-1 F(q, q', Q), a tuple.",
            trig_terms + tuple(zip(forces, forcing)),
            tuple(zip(("x_ddot", "y_ddot", "l_ddot", "theta_ddot"), accel)),
        ),
        _Function(
            "seat_position", ("state", "p"),
            "Position (x, y) of the seat centre (the stool's point mass), a tuple.",
            trig_terms, (("seat_x", seat_x), ("seat_y", seat_y)),
        ),
    ]


def _emit(fn: _Function, syms: _Symbols) -> str:
    # CSE inside the named terms, then inside the outputs (which may use the
    # named terms): every line only uses names defined above it.
    fixed = [(s, e) for s, e in fn.named_terms if s in (syms.sin_theta, syms.cos_theta)]
    terms = [(s, e) for s, e in fn.named_terms if (s, e) not in fixed]
    term_subs, term_exprs = sm.cse([e for _, e in terms], symbols=sm.numbered_symbols("shared_"),
                                   optimizations=None) if terms else ([], [])
    out_subs, out_exprs = sm.cse([e for _, e in fn.outputs],
                                 symbols=sm.numbered_symbols("term_"), optimizations=None)
    body = [e for _, e in term_subs] + list(term_exprs) + [e for _, e in out_subs] + out_exprs
    used = set().union(*(sm.sympify(e).free_symbols for e in body))
    for symbol, expr in fixed:
        if symbol in used:
            used |= expr.free_symbols

    lines = ["", "", f"def {fn.name}({', '.join(fn.args)}):", f'    """{fn.doc}"""']
    for arg, names in (("state", syms.state), ("Q", syms.inputs), ("p", syms.params)):
        if arg in fn.args:
            lines += [f"    {s} = {arg}[{i}]" for i, s in enumerate(names) if s in used]
    lines += [f"    {s} = {_code(e)}" for s, e in fixed if s in used]
    lines += [f"    {s} = {_code(e)}" for s, e in term_subs]
    lines += [f"    {s} = {_code(e)}" for (s, _), e in zip(terms, term_exprs)]
    lines += [f"    {s} = {_code(e)}" for s, e in out_subs]
    lines += [f"    {name} = {_code(e)}" for (name, _), e in zip(fn.outputs, out_exprs)]
    lines.append(f"    return ({', '.join(name for name, _ in fn.outputs)})")
    return "\n".join(lines)


HEADER = '''"""Equations of motion of the dRuBbLe player and stool for CasADi, generated code.

GENERATED by `{command}` from codegen/model.py (SymPy {sympy_version});
do not edit by hand: change the model and regenerate. `{command} --check`
fails when this file is out of date.

`accelerations` and `seat_position` take the state (x, y, l, theta, x_dot,
y_dot, l_dot, theta_dot), the generalized inputs Q = (Qx, Qy, Ql, Qth) where
needed, and the parameter vector p in PARAMETER_NAMES order, all in SI units,
as anything indexable whose elements support CasADi arithmetic (casadi.SX or
casadi.MX vectors, or floats). `dynamics_function()` and `seat_function()` wrap
them into casadi.Function objects.
"""
# ruff: noqa: E501

import casadi

PARAMETER_NAMES = {parameter_names!r}
STATE_NAMES = {state_names!r}
INPUT_NAMES = {input_names!r}'''

BUILDERS = '''


def dynamics_function():
    """casadi.Function f(state[8], Q[4], p[13]) -> state_dot[8] of the continuous dynamics."""
    state = casadi.SX.sym("state", 8)
    Q = casadi.SX.sym("Q", 4)
    p = casadi.SX.sym("p", 13)
    rates = [state[i] for i in range(4, 8)]
    state_dot = casadi.vertcat(*rates, *accelerations(state, Q, p))
    return casadi.Function("drubble_dynamics", [state, Q, p], [state_dot],
                           ["state", "Q", "p"], ["state_dot"])


def seat_function():
    """casadi.Function seat(state[8], p[13]) -> seat[2], the seat centre (x, y) in m."""
    state = casadi.SX.sym("state", 8)
    p = casadi.SX.sym("p", 13)
    seat = casadi.vertcat(*seat_position(state, p))
    return casadi.Function("drubble_seat", [state, p], [seat], ["state", "p"], ["seat"])
'''


def generate_source() -> str:
    """The full text of ``drubble_gym/generated_casadi.py``."""
    model = build_model()
    syms = _symbols(model)
    parts = [HEADER.format(command=COMMAND, sympy_version=sm.__version__,
                           parameter_names=PARAMETER_NAMES, state_names=STATE_NAMES,
                           input_names=INPUT_NAMES)]
    parts += [_emit(fn, syms) for fn in _functions(model, derive_kane(model))]
    return "\n".join(parts) + BUILDERS


def write(target: Path = ROOT / GENERATED_PATH) -> str:
    """Generate and write the module; returns a one-line summary."""
    start = time.perf_counter()
    source = generate_source()
    target.write_text(source)
    return (f"wrote {target} ({len(source.splitlines())} lines; generated in "
            f"{time.perf_counter() - start:.1f} s)")


def check(target: Path = ROOT / GENERATED_PATH) -> tuple[bool, str]:
    """Whether the committed module equals a fresh generation, and a report (a diff if not)."""
    start = time.perf_counter()
    source = generate_source()
    elapsed = time.perf_counter() - start
    stale = staleness(target, source, COMMAND)
    if stale is None:
        return True, f"{target} is up to date ({elapsed:.1f} s)"
    diff, message = stale
    return False, f"{diff}\n{message}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog=COMMAND, description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true",
                        help="compare with the committed module instead of writing it")
    parser.add_argument("--output", type=Path, default=ROOT / GENERATED_PATH,
                        help=f"where the module lives (default: {GENERATED_PATH})")
    args = parser.parse_args(argv)
    if args.check:
        ok, report = check(args.output)
        print(report, file=sys.stdout if ok else sys.stderr)
        return 0 if ok else 1
    print(write(args.output))
    return 0


if __name__ == "__main__":
    sys.exit(main())
