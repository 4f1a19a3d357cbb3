"""The dynamics core (``drubble_gym.dynamics``) against independent references.

The generated closed-form accelerations are checked against a numerical solve
of ``M q̈ = F`` built straight from the SymPy model; the physics against
gravity, energy conservation and the damping power; the tooling (equilibrium,
linearization, batch integrator, seat kinematics, input checking) against
finite differences and the single-state path.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import simpson

from drubble_gym import Params
from drubble_gym import dynamics as dyn

DEFAULT = Params()
NO_DAMPING = dataclasses.replace(DEFAULT, Cx=0.0, Cy=0.0, Cl=0.0, Cth=0.0)
ZERO_Q = np.zeros(4)
FIELDS = Params.field_names()


def random_params(rng: np.random.Generator) -> Params:
    """Every field scaled by a random factor in [0.5, 2]."""
    return DEFAULT.scaled({name: rng.uniform(0.5, 2.0) for name in FIELDS})


def random_states(rng: np.random.Generator, n: int) -> np.ndarray:
    s = np.empty((n, 8))
    s[:, 0] = rng.uniform(-10.0, 10.0, n)
    s[:, 1] = rng.uniform(0.2, 4.0, n)
    s[:, 2] = rng.uniform(0.3, 3.0, n)
    s[:, 3] = rng.uniform(-1.5, 1.5, n)
    s[:, 4:] = rng.uniform(-3.0, 3.0, (n, 4))
    return s


def random_inputs(rng: np.random.Generator, n: int, params: Params = DEFAULT) -> np.ndarray:
    return rng.uniform(-1.5, 1.5, (n, 4)) * params.q_max


def perturbed_start(rng: np.random.Generator, params: Params = DEFAULT) -> np.ndarray:
    """Like the environment's start: near equilibrium, a tilt and some rates."""
    s = dyn.equilibrium(params)
    s[0] = rng.uniform(-8.0, 8.0)
    s[1:3] += rng.uniform(-0.1, 0.1, 2)
    s[3] = rng.uniform(-0.3, 0.3)
    s[4:] = rng.uniform(-0.5, 0.5, 4)
    return s


# --------------------------------------------------------------------------
# An independent reference: lambdified SymPy M(q) and F(q, q̇, Q)
# --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def reference():
    sm = pytest.importorskip("sympy")
    from sympy.core.function import AppliedUndef

    from codegen.model import INPUT_NAMES, PARAMETER_NAMES, STATE_NAMES, build_model, derive_kane

    m = build_model()
    eom = derive_kane(m)
    state = sm.symbols(" ".join(STATE_NAMES), real=True)
    # Rates first: q̇(t) contains q(t), so the other order would leave Derivative(symbol).
    rates = dict(zip(m.qd, state[4:]))
    coords = dict(zip(m.q, state[:4]))

    def plain(matrix):
        out = matrix.subs(rates).subs(coords)
        assert not out.atoms(AppliedUndef, sm.Derivative)  # no x(t), no d/dt left
        assert m.t not in out.free_symbols
        return out

    params = [m.params[name] for name in PARAMETER_NAMES]
    inputs = list(m.inputs)
    assert [str(s) for s in inputs] == list(INPUT_NAMES)
    mass = sm.lambdify([state, params], plain(eom.mass_matrix), "numpy")
    force = sm.lambdify([state, inputs, params], plain(eom.forcing), "numpy")

    def accelerations(s, Q, p: Params):
        M = np.array(mass(s, p.vector), dtype=float)
        F = np.array(force(s, Q, p.vector), dtype=float).reshape(4)
        return np.linalg.solve(M, F), M, F

    return accelerations


def test_accelerations_match_numerical_solve_of_sympy_model(reference):
    rng = np.random.default_rng(20240601)
    worst = 0.0
    count = 0
    for _ in range(20):
        params = random_params(rng)
        states = random_states(rng, 16)
        inputs = random_inputs(rng, 16, params)
        generated = dyn.accelerations(states, inputs, params)  # batch form
        assert generated.shape == (16, 4)
        for s, Q, a in zip(states, inputs, generated):
            expected, M, F = reference(s, Q, params)
            error = np.linalg.norm(a - expected) / np.linalg.norm(expected)
            worst = max(worst, error)
            count += 1
            # Also the generated M and F themselves equal the SymPy ones.
            np.testing.assert_allclose(dyn.mass_matrix(s, params), M, rtol=1e-13, atol=1e-13)
            np.testing.assert_allclose(dyn.forcing(s, Q, params), F, rtol=1e-12,
                                       atol=1e-12 * np.abs(F).max())
    assert count == 320
    assert worst < 1e-9, worst


# --------------------------------------------------------------------------
# Gravity
# --------------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(3))
def test_gravity_points_down_without_springs(seed):
    rng = np.random.default_rng(seed)
    params = dataclasses.replace(random_params(rng), Ky=0.0, Kl=0.0, Kth=0.0)
    states = random_states(rng, 50)
    states[:, 4:] = 0.0
    a = dyn.accelerations(states, ZERO_Q, params)
    # Free fall of the whole system: y'' = -g, nothing else moves relative.
    np.testing.assert_allclose(a[:, 1], -params.g, rtol=1e-12)
    np.testing.assert_allclose(a[:, [0, 2, 3]], 0.0, atol=1e-12 * params.g)


def test_gravity_sign_at_default_parameters():
    state = dyn.equilibrium()
    no_springs = dataclasses.replace(DEFAULT, Ky=0.0, Kl=0.0, Kth=0.0)
    a = dyn.accelerations(state, ZERO_Q, no_springs)
    assert a[1] == pytest.approx(-9.81, rel=1e-12)
    # With the springs back on, the equilibrium holds the weight.
    np.testing.assert_allclose(dyn.accelerations(state, ZERO_Q), 0.0, atol=1e-12)


# --------------------------------------------------------------------------
# Energy
# --------------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(4))
def test_energy_is_conserved_without_dampers(seed):
    rng = np.random.default_rng(100 + seed)
    start = perturbed_start(rng, NO_DAMPING)
    trajectory = dyn.simulate(start, ZERO_Q, NO_DAMPING, duration=10.0)  # dt 0.02, 4 substeps
    assert trajectory.shape == (501, 8)
    energy = dyn.total_energy(trajectory, NO_DAMPING)
    drift = np.abs(energy - energy[0]).max()
    assert drift < 1e-6 * abs(energy[0])
    # The total depends on the gravity datum; the energy above equilibrium does
    # not. Measured drift is ~1e-6 of it, so this is a meaningful bound.
    excess = energy[0] - dyn.total_energy(dyn.equilibrium(NO_DAMPING), NO_DAMPING)
    assert excess > 1.0
    assert drift < 1e-5 * excess
    # The motion is not trivial: energy sloshes between kinetic and potential.
    kinetic = dyn.kinetic_energy(trajectory, NO_DAMPING)
    assert kinetic.max() - kinetic.min() > 0.5 * excess


@pytest.mark.parametrize("seed", range(3))
def test_energy_never_rises_with_dampers(seed):
    rng = np.random.default_rng(200 + seed)
    trajectory = dyn.simulate(perturbed_start(rng), ZERO_Q, DEFAULT, duration=10.0)
    energy = dyn.total_energy(trajectory)
    assert np.all(np.diff(energy) <= 0.0)
    assert energy[0] - energy[-1] > 1.0


@pytest.mark.parametrize("seed", range(3))
def test_energy_loss_equals_integrated_damping_power(seed):
    rng = np.random.default_rng(300 + seed)
    dt = 0.005
    trajectory = dyn.simulate(perturbed_start(rng), ZERO_Q, DEFAULT, duration=10.0,
                              dt=dt, substeps=1)
    energy = dyn.total_energy(trajectory)
    power = dyn.damping_power(trajectory)
    assert np.all(power >= 0.0)
    dissipated = simpson(power, dx=dt)
    loss = energy[0] - energy[-1]
    # Measured agreement with Simpson at this step: ~3e-7 relative.
    assert abs(loss - dissipated) < 1e-5 * loss
    # Each damper takes a share far above the tolerance, so a missing or
    # mis-scaled damper term could not pass.
    rates = trajectory[:, 4:]
    coefficients = np.array([DEFAULT.Cx, DEFAULT.Cy, DEFAULT.Cl, DEFAULT.Cth])
    shares = simpson(coefficients * rates**2, dx=dt, axis=0) / dissipated
    assert np.all(shares > 1e-3), shares


def test_energy_balance_with_constant_inputs():
    """dE/dt = Q·q̇ − P, and ∫ Q·q̇ dt = Q·(q(T) − q(0)) for constant Q."""
    rng = np.random.default_rng(400)
    Q = np.array([0.05, 0.3, -0.2, 0.1]) * DEFAULT.q_max
    dt = 0.005
    trajectory = dyn.simulate(perturbed_start(rng), Q, DEFAULT, duration=5.0, dt=dt, substeps=1)
    energy = dyn.total_energy(trajectory)
    work = Q @ (trajectory[-1, :4] - trajectory[0, :4])
    dissipated = simpson(dyn.damping_power(trajectory), dx=dt)
    change = energy[-1] - energy[0]
    assert abs(change - (work - dissipated)) < 1e-5 * (abs(work) + dissipated)


# --------------------------------------------------------------------------
# Equilibrium
# --------------------------------------------------------------------------
def test_default_equilibrium_values():
    s = dyn.equilibrium()
    assert s.shape == (8,)
    assert s[1] == pytest.approx(1.112, abs=5e-4)
    assert s[2] == pytest.approx(1.449, abs=5e-4)
    assert s[3] == 0.0 and np.all(s[4:] == 0.0)
    m = DEFAULT.total_mass
    assert s[1] == pytest.approx(DEFAULT.y0 - m * DEFAULT.g / DEFAULT.Ky, rel=1e-14)
    assert s[2] == pytest.approx(DEFAULT.l0 - DEFAULT.ms * DEFAULT.g / DEFAULT.Kl, rel=1e-14)
    assert dyn.seat_position(s)[1] == pytest.approx(2.860, abs=5e-4)
    assert dyn.equilibrium(x=3.0)[0] == 3.0


@pytest.mark.parametrize(
    "Q",
    [np.zeros(4), np.array([0.0, 200.0, -50.0, 80.0]), np.array([0.0, -300.0, 100.0, -150.0])],
    ids=["zero", "push", "pull"],
)
def test_equilibrium_stays_put(Q):
    s = dyn.equilibrium(Q=Q, x=-2.0)
    if np.any(Q != 0.0):
        assert s[3] != 0.0  # a wrist torque tilts the stool: a real test of the solver
    np.testing.assert_allclose(dyn.accelerations(s, Q), 0.0, atol=1e-12)
    trajectory = dyn.simulate(s, Q, DEFAULT, duration=10.0)
    assert np.abs(trajectory - s).max() < 1e-9


def test_equilibrium_for_random_parameters_is_static():
    rng = np.random.default_rng(500)
    for _ in range(30):
        params = random_params(rng)
        Q = np.array([0.0, *rng.uniform(-0.5, 0.5, 3)]) * params.q_max
        s = dyn.equilibrium(params, Q)
        scale = params.total_mass * params.g
        forcing = dyn.forcing(s, Q, params)
        assert np.abs(forcing).max() < 1e-12 * scale


@pytest.mark.parametrize("Qx", [1.0, -1e-3, 765.18])
def test_equilibrium_with_run_force_raises(Qx):
    with pytest.raises(ValueError, match="Qx"):
        dyn.equilibrium(Q=(Qx, 0.0, 0.0, 0.0))


def test_equilibrium_without_leg_spring_raises():
    with pytest.raises(ValueError, match="Ky"):
        dyn.equilibrium(dataclasses.replace(DEFAULT, Ky=0.0))


# --------------------------------------------------------------------------
# Linearization
# --------------------------------------------------------------------------
def _central_difference(f, x, steps):
    columns = []
    for i, h in enumerate(steps):
        e = np.zeros_like(x)
        e[i] = h
        columns.append((f(x + e) - f(x - e)) / (2.0 * h))
    return np.stack(columns, axis=1)


def _assert_close_on_meaningful_entries(actual, expected, rtol=1e-5):
    scale = np.abs(expected).max()
    meaningful = np.abs(expected) > 1e-6 * scale
    assert meaningful.sum() >= 10
    np.testing.assert_allclose(actual[meaningful], expected[meaningful], rtol=rtol)
    # The small ones are small in the analytic Jacobian too.
    assert np.abs(actual[~meaningful]).max(initial=0.0) < 1e-5 * scale


@pytest.mark.parametrize("seed", range(6))
def test_linearize_matches_finite_differences(seed):
    rng = np.random.default_rng(600 + seed)
    params = DEFAULT if seed == 0 else random_params(rng)
    state = random_states(rng, 1)[0]
    Q = random_inputs(rng, 1, params)[0]
    A, B = dyn.linearize(state, Q, params)
    assert A.shape == (8, 8) and B.shape == (8, 4)
    A_fd = _central_difference(lambda s: dyn.state_derivative(s, Q, params), state,
                               1e-5 * np.maximum(1.0, np.abs(state)))
    B_fd = _central_difference(lambda q: dyn.state_derivative(state, q, params), Q,
                               1e-3 * np.maximum(1.0, np.abs(Q)))
    _assert_close_on_meaningful_entries(A, A_fd)
    _assert_close_on_meaningful_entries(B, B_fd)
    np.testing.assert_array_equal(A[:4], np.hstack([np.zeros((4, 4)), np.eye(4)]))


# --------------------------------------------------------------------------
# Batch integrator
# --------------------------------------------------------------------------
def test_rk4_batch_equals_single_state_steps():
    rng = np.random.default_rng(700)
    n = 257
    params = random_params(rng)
    states = random_states(rng, n)
    inputs = random_inputs(rng, n, params)
    before = states.copy()
    batch = dyn.rk4_step_batch(states, inputs, params)
    np.testing.assert_array_equal(states, before)  # the input is not modified
    single = np.array([dyn.rk4_step(s, q, params) for s, q in zip(states, inputs)])
    assert np.all(np.abs(single - states).max(axis=1) > 1e-6)  # every element moved
    np.testing.assert_allclose(batch, single, rtol=1e-13, atol=1e-13)
    # Measured: bit-identical (same numba kernel, no fastmath, same operation order).
    np.testing.assert_array_equal(batch, single)


def test_rk4_batch_broadcasts_one_input_and_honours_dt_and_substeps():
    rng = np.random.default_rng(701)
    states = random_states(rng, 5)
    Q = random_inputs(rng, 1)[0]
    batch = dyn.rk4_step_batch(states, Q, DEFAULT, dt=0.01, substeps=3)
    for s, b in zip(states, batch):
        np.testing.assert_array_equal(b, dyn.rk4_step(s, Q, DEFAULT, dt=0.01, substeps=3))
    assert not np.array_equal(batch, dyn.rk4_step_batch(states, Q, DEFAULT, dt=0.01, substeps=1))


# --------------------------------------------------------------------------
# Bad input
# --------------------------------------------------------------------------
GOOD_STATE = dyn.equilibrium()
GOOD_BATCH = np.tile(GOOD_STATE, (3, 1))


def _with(array, index, value):
    out = np.array(array, dtype=float)
    out[index] = value
    return out


BAD_CALLS = {
    # accelerations
    "acc-state-shape": (lambda: dyn.accelerations(np.zeros(7), ZERO_Q), r"state.*shape"),
    "acc-Q-shape": (lambda: dyn.accelerations(GOOD_STATE, np.zeros(3)), r"Q.*shape"),
    "acc-scalar": (lambda: dyn.accelerations(1.0, ZERO_Q), r"state.*shape"),
    "acc-state-nan": (lambda: dyn.accelerations(_with(GOOD_STATE, 3, np.nan), ZERO_Q),
                      r"state.*NaN or infinite"),
    "acc-state-inf": (lambda: dyn.accelerations(_with(GOOD_STATE, 5, np.inf), ZERO_Q),
                      r"state.*NaN or infinite"),
    "acc-Q-nan": (lambda: dyn.accelerations(GOOD_STATE, _with(ZERO_Q, 0, np.nan)),
                  r"Q.*NaN or infinite"),
    "acc-Q-inf": (lambda: dyn.accelerations(GOOD_STATE, _with(ZERO_Q, 2, -np.inf)),
                  r"Q.*NaN or infinite"),
    "acc-text": (lambda: dyn.accelerations(["a"] * 8, ZERO_Q), r"state must be numeric"),
    "acc-no-broadcast": (lambda: dyn.accelerations(GOOD_BATCH, np.zeros((2, 4))),
                         r"do not broadcast"),
    "acc-l-zero": (lambda: dyn.accelerations(_with(GOOD_STATE, 2, 0.0), ZERO_Q), r"\bl\b"),
    # linearize
    "lin-batch": (lambda: dyn.linearize(GOOD_BATCH, ZERO_Q), r"one state"),
    "lin-state-shape": (lambda: dyn.linearize(np.zeros(9), ZERO_Q), r"state.*shape"),
    "lin-Q-shape": (lambda: dyn.linearize(GOOD_STATE, np.zeros(5)), r"Q.*shape"),
    "lin-state-nan": (lambda: dyn.linearize(_with(GOOD_STATE, 0, np.nan), ZERO_Q),
                      r"state.*NaN or infinite"),
    "lin-Q-inf": (lambda: dyn.linearize(GOOD_STATE, _with(ZERO_Q, 3, np.inf)),
                  r"Q.*NaN or infinite"),
    "lin-l-negative": (lambda: dyn.linearize(_with(GOOD_STATE, 2, -1.0), ZERO_Q), r"\bl\b"),
    # rk4_step
    "rk4-batch": (lambda: dyn.rk4_step(GOOD_BATCH, ZERO_Q), r"rk4_step_batch"),
    "rk4-state-shape": (lambda: dyn.rk4_step(np.zeros(4), ZERO_Q), r"state.*shape"),
    "rk4-Q-shape": (lambda: dyn.rk4_step(GOOD_STATE, np.zeros((2, 4))), r"Q"),
    "rk4-state-nan": (lambda: dyn.rk4_step(_with(GOOD_STATE, 7, np.nan), ZERO_Q),
                      r"state.*NaN or infinite"),
    "rk4-Q-nan": (lambda: dyn.rk4_step(GOOD_STATE, _with(ZERO_Q, 1, np.nan)),
                  r"Q.*NaN or infinite"),
    "rk4-dt-negative": (lambda: dyn.rk4_step(GOOD_STATE, ZERO_Q, dt=-0.02), r"dt"),
    "rk4-dt-inf": (lambda: dyn.rk4_step(GOOD_STATE, ZERO_Q, dt=math.inf), r"dt"),
    "rk4-substeps": (lambda: dyn.rk4_step(GOOD_STATE, ZERO_Q, substeps=0), r"substeps"),
    "rk4-l-zero": (lambda: dyn.rk4_step(_with(GOOD_STATE, 2, 0.0), ZERO_Q), r"\bl\b"),
    # rk4_step_batch
    "batch-single": (lambda: dyn.rk4_step_batch(GOOD_STATE, ZERO_Q), r"\(N, 8\)"),
    "batch-3d": (lambda: dyn.rk4_step_batch(GOOD_BATCH[None], ZERO_Q), r"\(N, 8\)"),
    "batch-state-width": (lambda: dyn.rk4_step_batch(np.zeros((3, 6)), ZERO_Q),
                          r"states.*shape"),
    "batch-state-nan": (lambda: dyn.rk4_step_batch(_with(GOOD_BATCH, (1, 3), np.nan), ZERO_Q),
                        r"states.*NaN or infinite"),
    "batch-state-inf": (lambda: dyn.rk4_step_batch(_with(GOOD_BATCH, (2, 6), np.inf), ZERO_Q),
                        r"states.*NaN or infinite"),
    "batch-Q-inf": (lambda: dyn.rk4_step_batch(GOOD_BATCH, _with(np.zeros((3, 4)), (0, 0),
                                                                np.inf)),
                    r"Q.*NaN or infinite"),
    "batch-Q-width": (lambda: dyn.rk4_step_batch(GOOD_BATCH, np.zeros(3)), r"Q.*shape"),
    "batch-l-zero": (lambda: dyn.rk4_step_batch(_with(GOOD_BATCH, (0, 2), 0.0), ZERO_Q),
                     r"\bl\b"),
    "batch-substeps": (lambda: dyn.rk4_step_batch(GOOD_BATCH, ZERO_Q, substeps=1.5),
                       r"substeps"),
}


@pytest.mark.parametrize("name", list(BAD_CALLS))
def test_bad_input_raises_value_error_saying_what(name):
    call, message = BAD_CALLS[name]
    with pytest.raises(ValueError, match=message):
        call()


def test_rk4_batch_mismatched_input_count_names_q():
    """A batch of 3 states with 2 inputs: the message should say Q is the problem.

    Fails at the time of writing: ``rk4_step_batch`` passes Q to
    ``np.broadcast_to`` unchecked, so the error is numpy's "operands could not
    be broadcast together with remapped shapes ..." and names neither Q nor the
    batch size.
    """
    with pytest.raises(ValueError, match=r"Q"):
        dyn.rk4_step_batch(GOOD_BATCH, np.zeros((2, 4)))


def test_params_passed_positionally_must_be_params():
    with pytest.raises(TypeError, match="Params"):
        dyn.accelerations(GOOD_STATE, ZERO_Q, {"mp": 50.0})


@pytest.mark.parametrize("name", ["mp", "ms"])
@pytest.mark.parametrize("value", [0.0, -1.0])
def test_params_non_positive_mass_raises(name, value):
    with pytest.raises(ValueError, match=rf"Params\.{name}\b.*mass.*positive"):
        Params(**{name: value})


@pytest.mark.parametrize("name", ["Ky", "Kl", "Kth", "Cx", "Cy", "Cl", "Cth", "g"])
def test_params_negative_stiffness_or_damping_raises(name):
    with pytest.raises(ValueError, match=rf"Params\.{name}\b.*non-negative"):
        Params(**{name: -1.0})
    Params(**{name: 0.0})  # zero is allowed (springs or dampers removed)


@pytest.mark.parametrize("name", ["y0", "l0", "Qx_max", "Qy_max", "Ql_max", "Qth_max"])
def test_params_non_positive_length_or_strength_raises(name):
    with pytest.raises(ValueError, match=rf"Params\.{name}\b.*positive"):
        Params(**{name: 0.0})


@pytest.mark.parametrize("name", FIELDS)
@pytest.mark.parametrize("value", [math.nan, math.inf], ids=["nan", "inf"])
def test_params_non_finite_raises_naming_the_field(name, value):
    with pytest.raises(ValueError, match=rf"Params\.{name}\b.*finite"):
        Params(**{name: value})


@pytest.mark.parametrize("value", ["50", None, True, [50.0], 1 + 2j], ids=repr)
def test_params_non_number_raises_type_error(value):
    with pytest.raises(TypeError, match=r"Params\.mp.*real number"):
        Params(mp=value)


def test_params_accept_numpy_and_int_and_store_floats():
    p = Params(mp=np.float32(60.0), Ky=1300)
    assert type(p.mp) is float and type(p.Ky) is float
    assert p.mp == 60.0 and p.Ky == 1300.0


def test_params_defaults_match_design_table():
    p = Params()
    table = {
        "mp": 50.0, "ms": 2.0, "d": 0.3, "g": 9.81, "y0": 1.5, "l0": 1.5,
        "Ky": 1313.84, "Kl": 382.15, "Kth": 277.58, "Qx_max": 765.18,
        "Cx": 76.52, "Cy": 52.28, "Cl": 22.55, "Cth": 21.63,
        "Qy_max": 394.15, "Ql_max": 114.65, "Qth_max": 222.07,
    }
    assert set(table) == set(FIELDS)
    for name, value in table.items():
        assert round(getattr(p, name), 2) == value, name
    assert p.total_mass == 52.0
    np.testing.assert_array_equal(p.q_max, [p.Qx_max, p.Qy_max, p.Ql_max, p.Qth_max])


# --------------------------------------------------------------------------
# Seat kinematics
# --------------------------------------------------------------------------
def test_seat_velocity_equals_contact_jacobian_times_rates():
    rng = np.random.default_rng(800)
    params = random_params(rng)
    states = random_states(rng, 40)
    velocities = dyn.seat_velocity(states, params)
    assert velocities.shape == (40, 2)
    for s, v in zip(states, velocities):
        J = dyn.contact_jacobian(s, params)
        assert J.shape == (2, 4)
        np.testing.assert_allclose(v, J @ s[4:], rtol=1e-13, atol=1e-13)
    # Position from the design's formula (x − l sin θ, y + d + l cos θ).
    x, y, l, th = states[:, :4].T
    np.testing.assert_allclose(dyn.seat_position(states, params),
                               np.stack([x - l * np.sin(th), y + params.d + l * np.cos(th)], 1),
                               rtol=1e-14, atol=1e-14)


def test_seat_velocity_is_time_derivative_of_seat_position():
    rng = np.random.default_rng(801)
    start = perturbed_start(rng)
    start[4:] = rng.uniform(-2.0, 2.0, 4)
    dt = 1e-3
    trajectory = dyn.simulate(start, random_inputs(rng, 1)[0], DEFAULT, duration=0.5, dt=dt,
                              substeps=1)
    position = dyn.seat_position(trajectory)
    velocity = dyn.seat_velocity(trajectory)
    central = (position[2:] - position[:-2]) / (2.0 * dt)
    speed = np.abs(velocity).max()
    assert speed > 0.5
    # Central difference error ~ dt² |d³p/dt³| / 6: ~1e-6 m/s here.
    np.testing.assert_allclose(central, velocity[1:-1], atol=1e-5 * speed)
