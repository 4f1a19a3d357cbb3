"""The symbolic model and its code generation (``codegen``).

* Kane's and Lagrange's derivations agree exactly, and the comparison is strong
  enough to catch a corrupted derivation (the seed's ``+m g`` gravity pitfall).
* ``python -m codegen --check`` accepts the committed module and rejects an edited
  copy, showing the edited line; generation is deterministic across hash seeds.
* The generated module reads its parameter vector in ``Params.vector`` order.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

sm = pytest.importorskip("sympy")

import codegen.model as model  # noqa: E402
from codegen.generate import COMMAND, GENERATED_PATH  # noqa: E402
from drubble_gym import Params  # noqa: E402
from drubble_gym import generated_dynamics as gen  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
PYTHON = sys.executable
GENERATED = ROOT / GENERATED_PATH


@pytest.fixture(scope="module")
def derivations():
    m = model.build_model()
    return m, model.derive_kane(m), model.derive_lagrange(m)


# --------------------------------------------------------------------------
# Kane = Lagrange
# --------------------------------------------------------------------------
def test_kane_equals_lagrange_symbolically(derivations):
    m, kane, lagrange = derivations
    assert kane.mass_matrix.shape == (4, 4) and kane.forcing.shape == (4, 1)
    # The comparison must not be vacuous: both sides have real content.
    assert all(kane.mass_matrix[i, i] != 0 for i in range(4))
    assert all(sm.simplify(f) != 0 for f in kane.forcing)
    for name in ("mass_matrix", "forcing"):
        difference = sm.simplify(getattr(kane, name) - getattr(lagrange, name))
        assert difference == sm.zeros(*difference.shape), (name, difference)
    model.prove_equal(kane, lagrange)  # and the project's own check agrees


def test_kane_mass_matrix_is_symmetric_and_gravity_points_down(derivations):
    m, kane, _ = derivations
    assert sm.simplify(kane.mass_matrix - kane.mass_matrix.T) == sm.zeros(4, 4)
    # d(forcing_y)/dg = -(mp + ms): the whole weight pulls the player's y down.
    g, mp, ms = m.params["g"], m.params["mp"], m.params["ms"]
    assert sm.simplify(kane.forcing[1].diff(g) + mp + ms) == 0


def _flipped_gravity_loads(original):
    """The seed notebook's TL;DR pitfall: gravity written as +m g ĵ."""

    def loads(m):
        p, R = m.params, m.inertial
        flipped = []
        for where, vec in original(m):
            if where is m.player_point:
                vec = vec + 2 * p["mp"] * p["g"] * R.y
            elif where is m.stool_point:
                vec = vec + 2 * p["ms"] * p["g"] * R.y
            flipped.append((where, vec))
        return flipped

    return loads


def test_prove_equal_catches_flipped_gravity(monkeypatch):
    monkeypatch.setattr(model, "_conservative_loads",
                        _flipped_gravity_loads(model._conservative_loads))
    m = model.build_model()
    wrong_kane = model.derive_kane(m)
    lagrange = model.derive_lagrange(m)  # uses the potential energy: gravity still down
    with pytest.raises(AssertionError, match="forcing"):
        model.prove_equal(wrong_kane, lagrange)


def test_prove_equal_catches_spurious_terms(derivations):
    m, kane, lagrange = derivations
    theta = m.q[3]
    spurious_force = model.EquationsOfMotion(
        mass_matrix=kane.mass_matrix,
        forcing=kane.forcing + sm.Matrix([0, 0, 0, sm.Rational(1, 10**6) * theta]),
    )
    with pytest.raises(AssertionError, match="forcing"):
        model.prove_equal(spurious_force, lagrange)
    wrong_mass = kane.mass_matrix.copy()
    wrong_mass[0, 3] = -wrong_mass[0, 3]  # an asymmetric sign slip
    with pytest.raises(AssertionError, match="mass_matrix"):
        model.prove_equal(model.EquationsOfMotion(wrong_mass, kane.forcing), lagrange)


# --------------------------------------------------------------------------
# python -m codegen
# --------------------------------------------------------------------------
def _env(hash_seed: str) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONHASHSEED"] = hash_seed
    return env


_GENERATE = ("import sys; from codegen.generate import generate_source; "
             "sys.stdout.buffer.write(generate_source().encode())")


@pytest.fixture(scope="module")
def codegen_runs(tmp_path_factory):
    """Every subprocess this module needs, started together (2 cores, ~3 s each)."""
    tmp = tmp_path_factory.mktemp("codegen")
    committed = GENERATED.read_text()
    lines = committed.splitlines(keepends=True)
    index = next(i for i, line in enumerate(lines) if line.startswith("    force_l = "))
    original_line = lines[index].rstrip("\n")
    changed_line = original_line + " + 1.0"
    lines[index] = changed_line + "\n"
    edited = tmp / "generated_dynamics.py"
    edited.write_text("".join(lines))

    commands = {
        "check": [PYTHON, "-m", "codegen", "--check"],
        "check_edited": [PYTHON, "-m", "codegen", "--check", "--output", str(edited)],
        "generate_seed_0": [PYTHON, "-c", _GENERATE],
        "generate_seed_4242": [PYTHON, "-c", _GENERATE],
    }
    seeds = {"generate_seed_0": "0", "generate_seed_4242": "4242"}
    procs = {
        name: subprocess.Popen(cmd, cwd=ROOT, env=_env(seeds.get(name, "random")),
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        for name, cmd in commands.items()
    }
    results = {}
    for name, proc in procs.items():
        out, err = proc.communicate(timeout=120)
        results[name] = (proc.returncode, out, err)
    results["edit"] = (edited, original_line, changed_line)
    return results


def test_check_passes_on_committed_module(codegen_runs):
    rc, out, err = codegen_runs["check"]
    assert rc == 0, (out.decode(), err.decode())
    assert b"up to date" in out


def test_check_fails_on_edited_module_and_shows_the_line(codegen_runs):
    edited, original_line, changed_line = codegen_runs["edit"]
    rc, out, err = codegen_runs["check_edited"]
    assert rc != 0
    diff = out.decode()
    assert f"-{changed_line}\n" in diff  # what the file has
    assert f"+{original_line}\n" in diff  # what it should have
    assert "out of date" in err.decode()
    # --check never writes: the edited copy is left as it was.
    assert changed_line in edited.read_text()


def test_generation_is_deterministic_and_matches_committed(codegen_runs):
    rc0, out0, err0 = codegen_runs["generate_seed_0"]
    rc1, out1, err1 = codegen_runs["generate_seed_4242"]
    assert rc0 == 0 and rc1 == 0, (err0.decode(), err1.decode())
    assert len(out0) > 10_000
    assert out0 == out1
    assert out0 == GENERATED.read_bytes()


def test_header_names_the_command():
    assert COMMAND == "python -m codegen"
    header = GENERATED.read_text().split('"""')[1]
    assert "GENERATED by `python -m codegen`" in header
    assert "python -m codegen --check" in header


# --------------------------------------------------------------------------
# Parameter order
# --------------------------------------------------------------------------
def test_parameter_names_are_params_fields_in_vector_order():
    names = gen.PARAMETER_NAMES
    assert names == model.PARAMETER_NAMES
    assert len(set(names)) == len(names) == 13
    fields = Params.field_names()
    for name in names:
        assert name in fields
    # Give every field a distinct value, so a mis-ordered vector cannot pass.
    params = Params().scaled({name: 1.0 + 0.01 * (i + 1) for i, name in enumerate(fields)})
    vector = params.vector
    assert vector.shape == (13,)
    assert len(set(vector.tolist())) == 13
    for i, name in enumerate(names):
        assert vector[i] == getattr(params, name)


def test_generated_code_reads_p_in_parameter_order():
    reads = re.findall(r"^    (\w+) = p\[(\d+)\]$", GENERATED.read_text(), flags=re.M)
    assert len(reads) > 30
    for name, index in reads:
        assert gen.PARAMETER_NAMES[int(index)] == name
    assert {name for name, _ in reads} == set(gen.PARAMETER_NAMES)
    assert np.all(np.isfinite(Params().vector))
