"""Turn the symbolic model into ``drubble_gym/generated_dynamics.py``.

Every expression is printed by SymPy's ``PythonCodePrinter`` after common
subexpression elimination; nothing is produced by editing ``str(expr)``. All
parameters stay arguments (the vector ``p`` in :data:`PARAMETER_NAMES` order),
so a parameter can change at run time without regenerating.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sm
from sympy.printing.pycode import PythonCodePrinter

from . import integrator
from .model import (
    INPUT_NAMES,
    PARAMETER_NAMES,
    STATE_NAMES,
    EquationsOfMotion,
    Model,
    build_model,
    derive_kane,
    derive_lagrange,
    kinetic_energy,
    potential_energy,
    prove_equal,
)

GENERATED_PATH = "drubble_gym/generated_dynamics.py"
COMMAND = "python -m codegen"


@dataclass(frozen=True)
class Symbols:
    """Plain (time-free) symbols that appear in the generated code."""

    state: tuple[sm.Symbol, ...]
    inputs: tuple[sm.Symbol, ...]
    params: dict[str, sm.Symbol]
    sin_theta: sm.Symbol
    cos_theta: sm.Symbol


@dataclass(frozen=True)
class Function:
    """One generated function: its signature, what it returns and how."""

    name: str
    args: tuple[str, ...]  # a subset of ("state", "Q", "p")
    doc: str
    outputs: sm.Matrix
    kind: str  # "scalar", "tuple" or "array"
    named_terms: tuple[tuple[sm.Symbol, sm.Expr], ...] = ()
    output_names: tuple[str, ...] = ()  # for "scalar" and "tuple" functions


def _plain_symbols(m: Model) -> Symbols:
    return Symbols(
        state=tuple(sm.Symbol(name, real=True) for name in STATE_NAMES),
        inputs=tuple(m.inputs),
        params=m.params,
        sin_theta=sm.Symbol("sin_theta", real=True),
        cos_theta=sm.Symbol("cos_theta", real=True),
    )


def _time_free(m: Model, syms: Symbols):
    """A function that rewrites q(t), q̇(t) as the plain state symbols."""
    rates = {qd: syms.state[4 + i] for i, qd in enumerate(m.qd)}
    coords = {q: syms.state[i] for i, q in enumerate(m.q)}

    def convert(expr):
        return sm.sympify(expr).subs(rates).subs(coords)

    return convert


def _with_named_trig(expr: sm.Expr, syms: Symbols) -> sm.Expr:
    theta = syms.state[3]
    return expr.subs({sm.sin(theta): syms.sin_theta, sm.cos(theta): syms.cos_theta})


def _trig_back(expr: sm.Expr, syms: Symbols) -> sm.Expr:
    theta = syms.state[3]
    return expr.subs({syms.sin_theta: sm.sin(theta), syms.cos_theta: sm.cos(theta)})


def build_functions(m: Model, eom: EquationsOfMotion) -> list[Function]:
    syms = _plain_symbols(m)
    plain = _time_free(m, syms)
    x, y, l, theta = syms.state[:4]
    state = sm.Matrix(syms.state)
    inputs = sm.Matrix(syms.inputs)
    trig_terms = ((syms.sin_theta, sm.sin(theta)), (syms.cos_theta, sm.cos(theta)))

    mass = eom.mass_matrix.applyfunc(plain)
    forcing = eom.forcing.applyfunc(plain).applyfunc(sm.expand)

    # Closed-form inverse of the mass matrix, using sin² + cos² = 1. It is
    # checked against the mass matrix below, so the simplification cannot
    # silently change the physics.
    mass_named = mass.applyfunc(lambda e: _with_named_trig(e, syms))
    inverse_named = mass_named.inv().applyfunc(
        lambda e: sm.factor(sm.simplify(e.subs(syms.sin_theta**2, 1 - syms.cos_theta**2)))
    )
    inverse = inverse_named.applyfunc(lambda e: _trig_back(e, syms))
    identity_check = (mass * inverse).applyfunc(sm.simplify)
    if identity_check != sm.eye(4):
        raise AssertionError(f"closed-form inverse mass matrix is wrong: {identity_check}")

    # Accelerations: name the generalized forces, then apply the inverse.
    force_names = sm.symbols("force_x force_y force_l torque_theta", real=True)
    force_terms = tuple(
        (name, _with_named_trig(expr, syms)) for name, expr in zip(force_names, forcing)
    )
    accel_named = (inverse_named * sm.Matrix(force_names)).applyfunc(
        lambda e: sm.factor(sm.expand(e), *force_names)
    )
    accel = (inverse * forcing).applyfunc(sm.expand)  # fully explicit, for the Jacobians
    residual = (mass * accel - forcing).applyfunc(sm.simplify)
    if residual != sm.zeros(4, 1):
        raise AssertionError(f"closed-form accelerations do not solve M q'' = F: {residual}")

    rhs = sm.Matrix(list(state[4:]) + list(accel))
    state_jac = rhs.jacobian(state)
    input_jac = rhs.jacobian(inputs)

    seat_from_origin = m.stool_point.pos_from(m.origin)
    seat_position = sm.Matrix([plain(seat_from_origin.dot(m.inertial.x)),
                               plain(seat_from_origin.dot(m.inertial.y))])
    coords = state[:4, :]
    rates = state[4:, :]
    seat_velocity = seat_position.jacobian(coords) * rates
    # A point of the seat at a signed distance `offset` along the seat (ê_x of
    # the stool frame) from its centre: where a ball touches it.
    offset = sm.Symbol("offset", real=True)
    point_from_origin = seat_from_origin + offset * m.stool_frame.x
    seat_point = sm.Matrix([plain(point_from_origin.dot(m.inertial.x)),
                            plain(point_from_origin.dot(m.inertial.y))])
    contact_jac = seat_point.jacobian(coords)
    seat_point_velocity = contact_jac * rates

    kinetic = plain(kinetic_energy(m))
    potential = plain(potential_energy(m))

    def named(matrix: sm.Matrix) -> sm.Matrix:
        return matrix.applyfunc(lambda e: _with_named_trig(e, syms))

    return [
        Function(
            "accelerations", ("state", "Q", "p"),
            "Closed-form generalized accelerations (x'', y'', l'', theta'') as a tuple.",
            accel_named, "tuple", trig_terms + force_terms,
            ("x_ddot", "y_ddot", "l_ddot", "theta_ddot"),
        ),
        Function(
            "mass_matrix", ("state", "p"),
            "Mass matrix M(q) of M q'' = F, shape (4, 4).",
            named(mass), "array", trig_terms,
        ),
        Function(
            "inverse_mass_matrix", ("state", "p"),
            "Closed-form inverse of M(q), shape (4, 4); singular at l = 0.",
            inverse_named, "array", trig_terms,
        ),
        Function(
            "forcing", ("state", "Q", "p"),
            "Forcing vector F(q, q', Q) of M q'' = F, shape (4,).",
            named(forcing), "array", trig_terms,
        ),
        Function(
            "seat_position", ("state", "p"),
            "Position (x, y) of the seat centre (the stool's point mass), as a tuple.",
            named(seat_position), "tuple", trig_terms, ("seat_x", "seat_y"),
        ),
        Function(
            "seat_velocity", ("state", "p"),
            "Velocity (x', y') of the seat centre, as a tuple.",
            named(seat_velocity), "tuple", trig_terms, ("seat_x_dot", "seat_y_dot"),
        ),
        Function(
            "seat_point_position", ("state", "p", "offset"),
            "Position (x, y) of the seat point `offset` m along the seat from its centre.",
            named(seat_point), "tuple", trig_terms, ("point_x", "point_y"),
        ),
        Function(
            "seat_point_velocity", ("state", "p", "offset"),
            "Velocity (x', y') of the seat point `offset` m along the seat from its centre.",
            named(seat_point_velocity), "tuple", trig_terms, ("point_x_dot", "point_y_dot"),
        ),
        Function(
            "contact_jacobian", ("state", "p", "offset"),
            "Jacobian (2, 4) of the seat point `offset` m from the centre with respect to q:\n"
            "    its velocity is J q', and a force f on it is the generalized force J^T f.",
            named(contact_jac), "array", trig_terms,
        ),
        Function(
            "kinetic_energy", ("state", "p"),
            "Kinetic energy of player and stool, J.",
            sm.Matrix([_with_named_trig(kinetic, syms)]), "scalar", trig_terms, ("kinetic",),
        ),
        Function(
            "potential_energy", ("state", "p"),
            "Gravity (zero at y = 0) plus spring potential energy, J.",
            sm.Matrix([_with_named_trig(potential, syms)]), "scalar", trig_terms,
            ("potential",),
        ),
        Function(
            "state_jacobian", ("state", "Q", "p"),
            "A = d(state')/d(state) of state' = f(state, Q), shape (8, 8).",
            named(state_jac), "array", trig_terms,
        ),
        Function(
            "input_jacobian", ("state", "p"),
            "B = d(state')/dQ of state' = f(state, Q), shape (8, 4), columns Qx, Qy, Ql, Qth.",
            named(input_jac), "array", trig_terms,
        ),
    ]


class _Printer(PythonCodePrinter):
    """Plain ``sin``/``cos`` (imported from math in the generated module)."""

    def __init__(self) -> None:
        super().__init__({"fully_qualified_modules": False, "standard": "python3"})


_PRINTER = _Printer()


def _code(expr: sm.Expr) -> str:
    return _PRINTER.doprint(expr)


def _emit_function(fn: Function, syms: Symbols) -> str:
    trig_terms = [(s, e) for s, e in fn.named_terms if s in (syms.sin_theta, syms.cos_theta)]
    other_terms = [(s, e) for s, e in fn.named_terms if (s, e) not in trig_terms]

    # Two CSE passes: first inside the named terms, then inside the outputs
    # (which may use the named terms), so every line only uses earlier names.
    term_subs, term_exprs = sm.cse(
        [e for _, e in other_terms], symbols=sm.numbered_symbols("shared_"), optimizations=None
    ) if other_terms else ([], [])
    outputs = list(fn.outputs)
    nonzero = [i for i, e in enumerate(outputs) if e != 0]
    out_subs, out_exprs = sm.cse(
        [outputs[i] for i in nonzero], symbols=sm.numbered_symbols("term_"), optimizations=None
    )

    body_exprs = [e for _, e in term_subs] + list(term_exprs)
    body_exprs += [e for _, e in out_subs] + list(out_exprs)
    used = set().union(*(sm.sympify(e).free_symbols for e in body_exprs)) if body_exprs else set()
    used_trig = [(s, e) for s, e in trig_terms if s in used]
    for _, e in used_trig:
        used |= e.free_symbols

    lines = ["", "", "@njit(cache=True)", f"def {fn.name}({', '.join(fn.args)}):"]
    lines.append(f'    """{fn.doc}"""')
    for arg, names in (("state", syms.state), ("Q", syms.inputs),
                       ("p", [syms.params[n] for n in PARAMETER_NAMES])):
        if arg not in fn.args:
            continue
        for index, symbol in enumerate(names):
            if symbol in used:
                lines.append(f"    {symbol} = {arg}[{index}]")
    for symbol, expr in used_trig:
        lines.append(f"    {symbol} = {_code(expr)}")
    for symbol, expr in term_subs:
        lines.append(f"    {symbol} = {_code(expr)}")
    for (symbol, _), expr in zip(other_terms, term_exprs):
        lines.append(f"    {symbol} = {_code(expr)}")
    for symbol, expr in out_subs:
        lines.append(f"    {symbol} = {_code(expr)}")

    values = [sm.Integer(0)] * len(outputs)
    for i, expr in zip(nonzero, out_exprs):
        values[i] = expr
    if fn.kind in ("scalar", "tuple"):
        for name, value in zip(fn.output_names, values, strict=True):
            lines.append(f"    {name} = {_code(value)}")
        returned = ", ".join(fn.output_names)
        returned = returned if fn.kind == "scalar" else f"({returned})"
        lines.append(f"    return {returned}")
    else:
        rows, cols = fn.outputs.shape
        shape = f"({rows},)" if cols == 1 else f"({rows}, {cols})"
        lines.append(f"    out = np.zeros({shape})")
        for i, expr in zip(nonzero, out_exprs):
            index = str(i) if cols == 1 else f"{i // cols}, {i % cols}"
            lines.append(f"    out[{index}] = {_code(expr)}")
        lines.append("    return out")
    return "\n".join(lines)


HEADER = '''"""Equations of motion of the dRuBbLe player and stool, generated code.

GENERATED by `{command}` from codegen/model.py (SymPy {sympy_version});
do not edit by hand: change the model and regenerate. `{command} --check`
fails when this file is out of date.

Every function takes the state vector (x, y, l, theta, x_dot, y_dot, l_dot,
theta_dot), the generalized inputs Q = (Qx, Qy, Ql, Qth) where needed, and the
parameter vector p in PARAMETER_NAMES order, all in SI units. States and
inputs may be float64 arrays or tuples.
"""

from math import cos, sin

import numpy as np
from numba import njit

PARAMETER_NAMES = {parameter_names!r}
STATE_NAMES = {state_names!r}
INPUT_NAMES = {input_names!r}'''


def derive() -> tuple[Model, EquationsOfMotion]:
    """Build the model, derive it twice and prove the two derivations equal."""
    model = build_model()
    kane = derive_kane(model)
    prove_equal(kane, derive_lagrange(model))
    return model, kane


def generate_source() -> str:
    model, eom = derive()
    syms = _plain_symbols(model)
    parts = [HEADER.format(
        command=COMMAND,
        sympy_version=sm.__version__,
        parameter_names=PARAMETER_NAMES,
        state_names=STATE_NAMES,
        input_names=INPUT_NAMES,
    )]
    functions = build_functions(model, eom)
    parts += [_emit_function(fn, syms) for fn in functions]
    accelerations = next(fn for fn in functions if fn.name == "accelerations")
    stage = integrator.build_stage(accelerations.named_terms, accelerations.outputs,
                                   syms.params, syms.inputs)
    parts.append(integrator.emit(stage, syms.params, syms.inputs, _code))
    return "\n".join(parts) + "\n"
