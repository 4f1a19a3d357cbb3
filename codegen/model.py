"""The player-and-stool model, built with ``sympy.physics.mechanics``.

Two derivations of the same equations of motion live here:

* :func:`derive_kane` applies every load (gravity, springs, dampers, inputs) as
  a force or torque and uses Kane's method with ``u = q̇``;
* :func:`derive_lagrange` puts gravity and the springs into a potential
  energy ``V`` and uses Lagrange's method on ``L = T − V``, with only the
  dampers and the inputs as external loads.

They share nothing but the kinematics, so their agreement (checked
symbolically in :func:`prove_equal`) is evidence that neither has a sign or a
load wrong.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sm
import sympy.physics.mechanics as me

# Parameter symbols in the order the generated code receives them. The names are
# the field names of ``drubble_gym.Params``.
PARAMETER_NAMES = ("mp", "ms", "d", "g", "y0", "l0", "Ky", "Kl", "Kth", "Cx", "Cy", "Cl", "Cth")
STATE_NAMES = ("x", "y", "l", "theta", "x_dot", "y_dot", "l_dot", "theta_dot")
INPUT_NAMES = ("Qx", "Qy", "Ql", "Qth")


@dataclass(frozen=True)
class Model:
    """Symbols and kinematics shared by both derivations."""

    t: sm.Symbol
    q: sm.Matrix  # generalized coordinates, functions of time
    qd: sm.Matrix  # their time derivatives
    u: sm.Matrix  # generalized speeds for Kane's method (u = q̇)
    params: dict[str, sm.Symbol]
    inputs: sm.Matrix
    inertial: me.ReferenceFrame
    stool_frame: me.ReferenceFrame
    origin: me.Point
    player_point: me.Point
    stool_point: me.Point
    player: me.Particle
    stool: me.Particle


def build_model() -> Model:
    """Frames, points and particles of the 4-DOF player-and-stool system."""
    t = me.dynamicsymbols._t
    x, y, l, theta = me.dynamicsymbols("x y l theta")
    u = sm.Matrix(me.dynamicsymbols("x_dot y_dot l_dot theta_dot"))
    params = {name: sm.Symbol(name, real=True) for name in PARAMETER_NAMES}
    params["mp"] = sm.Symbol("mp", positive=True)
    params["ms"] = sm.Symbol("ms", positive=True)
    inputs = sm.Matrix(sm.symbols(" ".join(INPUT_NAMES), real=True))

    inertial = me.ReferenceFrame("R")
    # θ > 0 tilts the stool toward −x (a right-handed rotation about k̂).
    stool_frame = inertial.orientnew("E", "Axis", [theta, inertial.z])

    origin = me.Point("O")
    origin.set_vel(inertial, 0)
    player_point = origin.locatenew("P", x * inertial.x + y * inertial.y)
    player_point.set_vel(inertial, player_point.pos_from(origin).dt(inertial))
    # The stool mass sits at the seat centre, a distance l from the wrist pivot
    # along the stool axis; the pivot is d above the player's centre of mass.
    stool_point = player_point.locatenew("S", params["d"] * inertial.y + l * stool_frame.y)
    stool_point.set_vel(inertial, stool_point.pos_from(origin).dt(inertial))

    player = me.Particle("player", player_point, params["mp"])
    stool = me.Particle("stool", stool_point, params["ms"])
    q = sm.Matrix([x, y, l, theta])
    return Model(
        t=t,
        q=q,
        qd=q.diff(t),
        u=u,
        params=params,
        inputs=inputs,
        inertial=inertial,
        stool_frame=stool_frame,
        origin=origin,
        player_point=player_point,
        stool_point=stool_point,
        player=player,
        stool=stool,
    )


def _damper_and_input_loads(m: Model) -> list[tuple]:
    """Loads that have no potential: ground/leg/arm/wrist dampers and the inputs."""
    p = m.params
    R, E = m.inertial, m.stool_frame
    x_dot, y_dot, l_dot, theta_dot = m.qd
    Qx, Qy, Ql, Qth = m.inputs
    arm_force = (-p["Cl"] * l_dot + Ql) * E.y  # acts on the stool, reacts on the player
    wrist_torque = (-p["Cth"] * theta_dot + Qth) * R.z  # acts on the stool frame
    return [
        (m.player_point, -p["Cx"] * x_dot * R.x - p["Cy"] * y_dot * R.y + Qx * R.x + Qy * R.y
         - arm_force),
        (m.stool_point, arm_force),
        (E, wrist_torque),
        (R, -wrist_torque),
    ]


def _conservative_loads(m: Model) -> list[tuple]:
    """Gravity (down, −ĵ) and the leg, arm and wrist springs, written as forces."""
    p = m.params
    R, E = m.inertial, m.stool_frame
    x, y, l, theta = m.q
    arm_spring = -p["Kl"] * (l - p["l0"]) * E.y
    wrist_spring = -p["Kth"] * theta * R.z
    return [
        (m.player_point, -p["mp"] * p["g"] * R.y - p["Ky"] * (y - p["y0"]) * R.y - arm_spring),
        (m.stool_point, -p["ms"] * p["g"] * R.y + arm_spring),
        (E, wrist_spring),
        (R, -wrist_spring),
    ]


def potential_energy(m: Model) -> sm.Expr:
    """Gravity (zero at y = 0) plus the three springs."""
    p = m.params
    x, y, l, theta = m.q
    stool_height = y + p["d"] + l * sm.cos(theta)
    return (
        p["mp"] * p["g"] * y
        + p["ms"] * p["g"] * stool_height
        + p["Ky"] * (y - p["y0"]) ** 2 / 2
        + p["Kl"] * (l - p["l0"]) ** 2 / 2
        + p["Kth"] * theta**2 / 2
    )


def kinetic_energy(m: Model) -> sm.Expr:
    return sm.expand(me.kinetic_energy(m.inertial, m.player, m.stool))


@dataclass(frozen=True)
class EquationsOfMotion:
    """``mass_matrix · q̈ = forcing``, in terms of q, q̇ (as plain functions of t)."""

    mass_matrix: sm.Matrix
    forcing: sm.Matrix


def derive_kane(m: Model) -> EquationsOfMotion:
    kinematic = [qd_i - u_i for qd_i, u_i in zip(m.qd, m.u)]
    kane = me.KanesMethod(m.inertial, q_ind=list(m.q), u_ind=list(m.u), kd_eqs=kinematic)
    to_speeds = dict(zip(m.qd, m.u))
    loads = [(where, vec.subs(to_speeds)) for where, vec in
             _conservative_loads(m) + _damper_and_input_loads(m)]
    kane.kanes_equations([m.player, m.stool], loads)
    back_to_rates = dict(zip(m.u, m.qd))
    return EquationsOfMotion(
        mass_matrix=kane.mass_matrix.subs(back_to_rates),
        forcing=kane.forcing.subs(back_to_rates),
    )


def derive_lagrange(m: Model) -> EquationsOfMotion:
    lagrangian = me.Lagrangian(m.inertial, m.player, m.stool) - potential_energy(m)
    lagrange = me.LagrangesMethod(
        lagrangian, list(m.q), forcelist=_damper_and_input_loads(m), frame=m.inertial
    )
    lagrange.form_lagranges_equations()
    return EquationsOfMotion(mass_matrix=lagrange.mass_matrix, forcing=lagrange.forcing)


def prove_equal(a: EquationsOfMotion, b: EquationsOfMotion) -> None:
    """Raise ``AssertionError`` unless the two derivations agree symbolically."""
    for name in ("mass_matrix", "forcing"):
        difference = sm.simplify(getattr(a, name) - getattr(b, name))
        if difference != sm.zeros(*difference.shape):
            raise AssertionError(f"Kane and Lagrange disagree in the {name}: {difference}")
