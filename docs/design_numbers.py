"""Print every derived number that ``docs/design.md`` quotes: ``python docs/design_numbers.py``.

The parameter defaults and what they imply (frequencies, damping ratios,
strengths), the static equilibrium and the crouched one, the symbolic facts of
the model (the determinant of the mass matrix, which accelerations gravity
reaches) and the sizes of DrubbleJuggle-v0's throws and episodes. Everything is
computed from the package and ``codegen.model``, nothing is typed in.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from drubble_gym import Params  # noqa: E402
from drubble_gym import dynamics as dy  # noqa: E402
from drubble_gym.envs import juggle  # noqa: E402


def parameters(p: Params) -> None:
    print("Parameters (defaults):")
    for field in dataclasses.fields(p):
        print(f"  {field.name:8s} {getattr(p, field.name):10.4f}")
    m = p.total_mass
    print(f"  leg mode {math.sqrt(p.Ky / m) / (2 * math.pi):.3f} Hz (total mass), "
          f"arm {math.sqrt(p.Kl / p.ms) / (2 * math.pi):.3f} Hz (stool mass), "
          f"wrist {math.sqrt(p.Kth / (p.ms * p.l0**2)) / (2 * math.pi):.3f} Hz (ms l0^2)")
    print(f"  damping ratios with the total mass: leg {p.Cy / (2 * math.sqrt(p.Ky * m)):.3f}, "
          f"arm {p.Cl / (2 * math.sqrt(p.Kl * m)):.3f}, "
          f"wrist {p.Cth / (2 * math.sqrt(p.Kth * m)):.3f}")
    print(f"  the same against the stool's own inertia: arm "
          f"{p.Cl / (2 * math.sqrt(p.Kl * p.ms)):.3f}, wrist "
          f"{p.Cth / (2 * math.sqrt(p.Kth * p.ms * p.l0**2)):.3f}")
    print(f"  wrist damping with the game code's ratio 0.08: {2 * 0.08 * math.sqrt(p.Kth * m):.2f}")
    print(f"  top running speed Qx_max / Cx = {p.Qx_max / p.Cx:.2f} m/s, "
          f"time constant m / Cx = {m / p.Cx:.3f} s")
    print(f"  Qy_max / (m g) = {p.Qy_max / (m * p.g):.3f}, "
          f"Ql_max / (ms g) = {p.Ql_max / (p.ms * p.g):.2f}")


def equilibria(p: Params) -> None:
    rest = dy.equilibrium(p)
    seat = dy.seat_position(rest, p)
    print("Static equilibrium, Q = 0:")
    print(f"  y = {rest[1]:.4f} m, l = {rest[2]:.4f} m, theta = {rest[3]:.1f}, "
          f"seat height {seat[1]:.4f} m")
    print(f"  wrist stiffness / toppling stiffness ms g l = "
          f"{p.Kth / (p.ms * p.g * rest[2]):.2f}")
    crouch = dy.equilibrium(p, Q=(0.0, -p.Qy_max, -p.Ql_max, 0.0))
    print(f"  full crouch (Qy = -Qy_max, Ql = -Ql_max): y = {crouch[1]:.4f} m, "
          f"l = {crouch[2]:.4f} m, seat height {dy.seat_position(crouch, p)[1]:.4f} m")
    tilted = dy.equilibrium(p, Q=(0.0, 0.0, 0.0, p.Qth_max))
    print(f"  full wrist moment Qth_max held: theta = {tilted[3]:.3f} rad")


def symbolic() -> None:
    import sympy as sm

    from codegen.model import build_model, derive_kane

    model = build_model()
    eom = derive_kane(model)
    print("Symbolic (codegen.model, Kane's method):")
    print(f"  det M = {sm.factor(sm.simplify(eom.mass_matrix.det()))}")
    accelerations = eom.mass_matrix.LUsolve(eom.forcing)
    g = model.params["g"]
    names = ("x''", "y''", "l''", "theta''")
    for name, acc in zip(names, accelerations):
        print(f"  d({name})/dg = {sm.simplify(sm.diff(acc, g))}")


def throws(p: Params) -> None:
    rest = dy.equilibrium(p, x=juggle.PLAYER_X)
    touching = dy.seat_position(rest, p)[1] + juggle.bl.BALL_RADIUS
    angles = np.radians(np.linspace(*juggle.THROW_ANGLES, 301))
    speeds = np.linspace(*juggle.THROW_SPEEDS, 301)
    a, v = np.meshgrid(angles, speeds)
    vx, vy = v * np.cos(a), v * np.sin(a)
    y0 = juggle.bl.BALL_RADIUS
    peak = y0 + vy**2 / (2 * p.g)
    t_down = (vy + np.sqrt(vy**2 - 2 * p.g * (touching - y0))) / p.g
    print("DrubbleJuggle-v0 throws (angle U(55, 70) deg, speed U(11, 13) m/s):")
    print(f"  ball centre peaks {peak.min():.2f} .. {peak.max():.2f} m")
    print(f"  comes down to touching height over a resting seat at x = "
          f"{(vx * t_down).min():.2f} .. {(vx * t_down).max():.2f} m, after "
          f"{t_down.min():.2f} .. {t_down.max():.2f} s")
    for name in juggle.DIFFICULTIES:
        cfg = juggle.JuggleTask(params=p, difficulty=name)
        print(f"  {name}: game time per step {cfg.game_dt:.3f} s, "
              f"truncated after {cfg.episode_steps} steps")


def main() -> None:
    p = Params()
    parameters(p)
    equilibria(p)
    symbolic()
    throws(p)


if __name__ == "__main__":
    main()
