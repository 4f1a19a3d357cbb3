"""The robustness protocols: fixed definitions, the run, the scores, refused keywords."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from drubble_gym.benchmark import (
    PROTOCOLS,
    RECORDED_DIGESTS,
    ControllerError,
    Level,
    ProtocolUnavailable,
    make_level_env,
    run_protocol,
)
from drubble_gym.benchmark.runner import level_score


def task_fields(env_id: str) -> set[str]:
    env = gym.make(env_id)
    try:
        return {f.name for f in dataclasses.fields(env.unwrapped.task)}
    finally:
        env.close()


DRUBBLE_FIELDS = task_fields("Drubble-v0")
JUGGLE_FIELDS = task_fields("DrubbleJuggle-v0")
DELAY_MISSING = "action_delay" not in DRUBBLE_FIELDS
NEW_KEYWORDS = ("action_delay", "actuator_time_constant", "torque_noise_mul", "torque_noise_add")


def mini(name: str, axes: tuple[str, ...], levels: int | None = None, **changes):
    """A cut-down copy of a protocol: one start per level, some axes, their first levels."""
    p = PROTOCOLS[name]
    chosen = tuple(dataclasses.replace(a, levels=a.levels[:levels] if levels else a.levels)
                   for a in p.axes if a.name in axes)
    return dataclasses.replace(p, name=f"{name}-mini", nominal_seeds=(0,), level_seeds=(0,),
                               axes=chosen, **changes)


@pytest.mark.parametrize("name", sorted(PROTOCOLS))
def test_definition_matches_the_digest_recorded_with_its_version(name):
    p = PROTOCOLS[name]
    assert name.endswith(f"-v{p.version}")
    assert p.digest() == RECORDED_DIGESTS[name], (
        f"the definition of {name} changed: bump its version and record the new digest")


def test_the_digest_covers_levels_seeds_weights_and_scoring():
    p = PROTOCOLS["drubble-v1"]
    axis = p.axes[0]
    moved = dataclasses.replace(axis, levels=(Level("x0.71", param_scale={"mp": 0.71}),
                                              *axis.levels[1:]))
    changes = [
        dataclasses.replace(p, axes=(moved, *p.axes[1:])),
        dataclasses.replace(p, level_seeds=tuple(range(101, 121))),
        dataclasses.replace(p, nominal_seeds=tuple(range(99))),
        dataclasses.replace(p, axes=(dataclasses.replace(axis, weight=1.0), *p.axes[1:])),
        dataclasses.replace(p, pass_fraction=0.6),
        dataclasses.replace(p, score_scale=400.0),
    ]
    digests = {c.digest() for c in changes}
    assert len(digests) == len(changes) and p.digest() not in digests


def test_drubble_v1_levels_and_seeds():
    p = PROTOCOLS["drubble-v1"]
    assert p.env_id == "Drubble-v0" and not p.env_kwargs
    assert p.nominal_seeds == tuple(range(100)) and p.level_seeds == tuple(range(100, 120))
    assert [a.name for a in p.axes] == ["mass", "stiffness", "damping", "strength", "obs_noise",
                                        "delay", "actuator_lag", "torque_noise", "pushes"]
    assert all(len(a.levels) == 6 for a in p.axes)
    families = {"mass": {"mp", "ms"}, "stiffness": {"Ky", "Kl", "Kth"},
                "damping": {"Cx", "Cy", "Cl", "Cth"},
                "strength": {"Qx_max", "Qy_max", "Ql_max", "Qth_max"}}
    for name, fields in families.items():
        factors = [set(lv.param_scale.values()) for lv in p.axis(name).levels]
        assert all(set(lv.param_scale) == fields for lv in p.axis(name).levels)
        assert [f.pop() for f in factors] == [0.7, 0.8, 0.9, 1.1, 1.2, 1.3]
    assert [lv.env_kwargs["action_delay"] for lv in p.axis("delay").levels] == [0, 1, 2, 3, 4, 5]
    assert max(lv.env_kwargs["actuator_time_constant"]
               for lv in p.axis("actuator_lag").levels) == pytest.approx(0.1)
    assert p.episodes == 100 + 9 * 6 * 20
    assert p.total_weight == pytest.approx(7.0)


def test_juggle_v1_has_delay_and_observation_noise():
    p = PROTOCOLS["juggle-v1"]
    assert p.env_id == "DrubbleJuggle-v0" and dict(p.env_kwargs) == {"difficulty": "hard"}
    assert [a.name for a in p.axes] == ["obs_noise", "delay"]
    assert p.score_figure == "bounces"


def test_level_score_needs_most_starts_and_is_weighted_by_the_figure():
    p = PROTOCOLS["drubble-v1"]
    assert level_score(p, 0.5, 450.0) == 0.0  # half the starts is not most of them
    assert level_score(p, 0.55, 450.0) == pytest.approx(0.9)
    assert level_score(p, 1.0, 600.0) == 1.0 and level_score(p, 1.0, -20.0) == 0.0


def test_mismatch_levels_scale_the_plant_not_the_controller():
    p = PROTOCOLS["drubble-v1"]
    env = make_level_env(p, p.axis("mass").levels[0])
    assert env.unwrapped.task.params.mp == pytest.approx(0.7 * 50.0)
    env.close()
    seen = []

    def factory(env):
        seen.append(env.unwrapped.task.params.mp)
        from drubble_gym.controllers import LQRController

        return LQRController.from_env(env)

    result = run_protocol(factory, mini("drubble-v1", ("mass", "strength"), levels=2))
    assert seen == [50.0]  # built once, from the nominal env
    assert set(result.axis_scores) == {"mass", "strength"} and result.complete
    assert result.level("mass", "x0.7")["episodes"] == 1


def test_lqr_outscores_zero_on_a_cut_down_protocol():
    p = mini("drubble-v1", ("obs_noise", "pushes"), levels=2)
    lqr, zero = run_protocol("lqr", p), run_protocol("zero", p)
    assert zero.total == 0.0 and zero.level("nominal")["success_rate"] == 0.0
    assert lqr.total > 0.8 and lqr.level("nominal")["success_rate"] == 1.0
    assert lqr.steps == (1 + 2 * 2) * 500 and lqr.act_us_per_step > 0 and lqr.act_per_env_step > 0
    # the total is the weighted mean of the axes
    assert lqr.total == pytest.approx(np.mean(list(lqr.axis_scores.values())))


def test_a_partial_run_is_marked_partial():
    p = mini("drubble-v1", ("damping", "pushes"), levels=1)
    result = run_protocol("pd", p, axes=["damping"])
    assert not result.complete and set(result.axis_scores) == {"damping"}
    with pytest.raises(ValueError, match="no axis 'nope'"):
        run_protocol("pd", p, axes=["nope"])


MISSING = [k for k in NEW_KEYWORDS if k not in DRUBBLE_FIELDS]


@pytest.mark.skipif(not MISSING, reason="Drubble-v0 takes every keyword of the protocol "
                    "(none missing from dataclasses.fields(env.unwrapped.task))")
def test_a_refused_keyword_fails_the_run_before_any_episode():
    calls = []

    def policy(obs):
        calls.append(1)
        return np.zeros(4)

    with pytest.raises(ProtocolUnavailable, match=MISSING[0]) as info:
        run_protocol(policy, "drubble-v1")
    assert "cannot run in full" in str(info.value) and "--axes" in str(info.value)
    assert calls == []


@pytest.mark.skipif(DELAY_MISSING, reason="Drubble-v0 has no action_delay keyword yet "
                    "(checked: 'action_delay' in dataclasses.fields(env.unwrapped.task))")
def test_delay_levels_run_and_hurt_lqr():
    result = run_protocol("lqr", mini("drubble-v1", ("delay",)))
    returns = [lv["return_mean"] for lv in result.levels if lv["axis"] == "delay"]
    assert returns[-1] < returns[0]


@pytest.mark.skipif("actuator_time_constant" not in DRUBBLE_FIELDS,
                    reason="Drubble-v0 has no actuator_time_constant keyword yet (checked: "
                           "'actuator_time_constant' in dataclasses.fields(env.unwrapped.task))")
def test_actuator_lag_levels_run():
    result = run_protocol("lqr", mini("drubble-v1", ("actuator_lag",), levels=2))
    assert result.complete


@pytest.mark.skipif("torque_noise_mul" not in DRUBBLE_FIELDS
                    or "torque_noise_add" not in DRUBBLE_FIELDS,
                    reason="Drubble-v0 has no torque_noise_mul / torque_noise_add keywords yet "
                           "(checked in dataclasses.fields(env.unwrapped.task))")
def test_torque_noise_levels_run():
    result = run_protocol("lqr", mini("drubble-v1", ("torque_noise",), levels=2))
    assert result.complete


@pytest.mark.skipif("action_delay" not in JUGGLE_FIELDS,
                    reason="DrubbleJuggle-v0 has no action_delay keyword yet (checked: "
                           "'action_delay' in dataclasses.fields(env.unwrapped.task))")
def test_juggle_delay_levels_run():
    result = run_protocol("game_ai", mini("juggle-v1", ("delay",), levels=2))
    assert result.complete


def test_juggle_protocol_scores_bounces():
    p = mini("juggle-v1", ("obs_noise",), levels=2)
    ai = run_protocol("game_ai", p)
    nominal = ai.level("nominal")
    assert nominal["success_rate"] == 1.0 and nominal["bounces_mean"] > 10
    assert nominal["score"] == pytest.approx(nominal["bounces_mean"] / 100)
    assert run_protocol("zero", p).total == 0.0


@pytest.mark.parametrize("bad, match", [
    (lambda obs: np.zeros(3), r"shape \(3,\)"),
    (lambda obs: np.full(4, np.nan), "non-finite"),
    (lambda obs: 1 / 0, "ZeroDivisionError"),
    (lambda obs: "left", "not an array of numbers"),
])
def test_a_bad_action_names_the_controller_and_the_episode(bad, match):
    with pytest.raises(ControllerError, match=match) as info:
        run_protocol(bad, mini("drubble-v1", ("damping",), levels=1), name="bad one")
    text = str(info.value)
    assert "controller 'bad one'" in text and "axis nominal" in text and "seed 0" in text
    assert "step 0" in text


def test_a_controller_that_cannot_be_built_is_named():
    def factory(env):
        raise RuntimeError("no model here")

    with pytest.raises(ControllerError, match="'broken' could not be built.*no model here"):
        run_protocol(factory, mini("drubble-v1", ("damping",), levels=1), name="broken")


def test_the_standard_mpc_row_is_the_real_time_iteration():
    from train.evaluation.protocol import row_commands

    commands, _ = row_commands("drubble-v1")
    assert ("controller", "mpc_rti") in commands
    assert ("controller", "mpc") not in commands  # the IPOPT MPC only when asked for
    commands, _ = row_commands("drubble-v1", ["mpc_ipopt"])
    assert commands == [("controller", "mpc")]
    commands, _ = row_commands("juggle-v1", ["mpc"])
    assert commands == []


def test_another_entrys_run_is_a_row_of_its_own_when_its_folder_exists(tmp_path, monkeypatch):
    from train.evaluation.protocol import row_commands

    monkeypatch.chdir(tmp_path)
    commands, notes = row_commands("juggle-v1", ["ppo", "ppo_robust"])
    assert commands == [] and len(notes) == 2 and "runs/DrubbleJuggle-v0-robust" in notes[1]
    commands, notes = row_commands("juggle-v1")  # not asked for: no note for a missing entry
    assert not any("ppo_robust" in n for n in notes)
    (tmp_path / "runs" / "DrubbleJuggle-v0-robust").mkdir(parents=True)
    (tmp_path / "runs" / "DrubbleJuggle-v0-robust" / "policy.npz").write_bytes(b"")
    commands, _ = row_commands("juggle-v1", ["ppo_robust"])
    assert commands == [("policy", "ppo_robust=runs/DrubbleJuggle-v0-robust")]


class _Described:
    """A controller that describes itself."""

    def reset(self) -> None:
        pass

    def act(self, obs):
        return np.zeros(4, dtype=np.float32)

    def describe(self) -> str:
        return "all zeros, version 7"


def test_a_controllers_description_is_recorded_in_its_csv():
    from drubble_gym.benchmark.results import result_rows

    p = mini("drubble-v1", ("pushes",), levels=1)
    described = run_protocol(_Described(), p, name="described")
    assert described.meta["controller_description"] == "all zeros, version 7"
    assert "controller_description" not in run_protocol("zero", p).meta
    meta = {r["axis"]: r["value"] for r in result_rows(described, "cmd") if r["record"] == "meta"}
    assert meta["controller_description"] == "all zeros, version 7"


def test_the_protocol_rows_record_the_committed_commands(monkeypatch):
    """``python -m train protocol`` calls the benchmark with typed arguments; the command
    each CSV then records is the one the committed leaderboard CSVs hold."""
    import argparse

    from drubble_gym.benchmark import read_csv
    from drubble_gym.benchmark.cli import PROG, command_line
    from drubble_gym.benchmark.provenance import portable_command
    from train.evaluation import protocol as train_protocol

    calls = []

    def fake_benchmark(name, **kwargs):
        calls.append(portable_command(PROG, command_line(name, **kwargs)))
        return 0

    monkeypatch.setattr(train_protocol, "benchmark", fake_benchmark)
    args = argparse.Namespace(protocol="drubble-v1", rows="zero,random,pd,lqr", axes=None,
                              out="leaderboard", overwrite=False, quiet=False)
    assert train_protocol.run(args) == 0
    root = Path(__file__).resolve().parents[1] / "leaderboard"
    assert calls == [read_csv(root / f"drubble-v1_{row}.csv")["meta"]["command"]
                     for row in ("zero", "random", "pd", "lqr")]
    calls.clear()
    args.axes, args.quiet, args.overwrite = "damping, mass", True, True
    assert train_protocol.run(args) == 0
    assert calls[0] == ("python -m drubble_gym.benchmark --controller zero --protocol "
                        "drubble-v1 --out leaderboard --quiet --overwrite --axes damping,mass")


def test_the_rllib_entrys_run_is_a_row_when_its_folder_exists(tmp_path, monkeypatch):
    from train.evaluation.protocol import policy_rows, row_commands

    assert policy_rows("drubble-v1")["rllib"] == "runs/rllib-Drubble-v0"
    monkeypatch.chdir(tmp_path)
    commands, notes = row_commands("drubble-v1", ["rllib"])
    assert commands == [] and "runs/rllib-Drubble-v0" in notes[0]
    run = tmp_path / "runs" / "rllib-Drubble-v0"
    run.mkdir(parents=True)
    (run / "policy.npz").write_bytes(b"")
    commands, _ = row_commands("drubble-v1", ["rllib"])
    assert commands == [("policy", "rllib=runs/rllib-Drubble-v0")]
