"""Bring your own controller: a module outside the package, run end to end.

The plug-in module is written to ``tmp_path`` and put on ``sys.path`` (in
process) or ``PYTHONPATH`` (in a subprocess started outside the repository,
so only the installed ``drubble_gym`` is importable, not ``train``).
"""

from __future__ import annotations

import csv
import dataclasses
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import drubble_gym
from drubble_gym.benchmark import (
    PROTOCOLS,
    build_controller,
    make_level_env,
    read_csv,
    run_protocol,
)
from drubble_gym.benchmark import cli as bench_cli

PLUGIN = textwrap.dedent('''
    """A user's controllers, outside drubble_gym."""
    import numpy as np


    class Still:
        """Zero action, with its own episode counter."""

        def __init__(self):
            self.episodes = 0

        def reset(self):
            self.episodes += 1

        def act(self, obs):
            return np.zeros(4, dtype=np.float32)


    class Tracker:
        """Built from the env: a PD on the seat height only."""

        def __init__(self, env):
            self.q_max = env.unwrapped.task.params.q_max

        def reset(self):
            pass

        def act(self, obs):
            return np.zeros(4)


    def make(env):
        return Still()


    def policy(obs):
        return [0.0, 0.0, 0.0, 0.0]


    class Raising(Still):
        def act(self, obs):
            if self.steps_seen() > 3:
                raise RuntimeError("sensor lost")
            return super().act(obs)

        def steps_seen(self):
            self.n = getattr(self, "n", 0) + 1
            return self.n


    class WrongShape(Still):
        def act(self, obs):
            return np.zeros(3)


    class NaNs(Still):
        def act(self, obs):
            return np.array([0.0, np.nan, 0.0, 0.0])
''')


@pytest.fixture
def plugin(tmp_path, monkeypatch):
    (tmp_path / "my_drubble_plugin.py").write_text(PLUGIN)
    monkeypatch.syspath_prepend(str(tmp_path))
    sys.modules.pop("my_drubble_plugin", None)
    yield tmp_path
    sys.modules.pop("my_drubble_plugin", None)


def mini_protocol():
    p = PROTOCOLS["drubble-v1"]
    damping = dataclasses.replace(p.axis("damping"), levels=p.axis("damping").levels[:1])
    return dataclasses.replace(p, name="drubble-v1-mini", nominal_seeds=(0, 1),
                               level_seeds=(0,), axes=(damping,))


def test_every_kind_of_plug_in_is_built(plugin):
    env = make_level_env(PROTOCOLS["drubble-v1"])
    obs, _ = env.reset(seed=0)
    import my_drubble_plugin as mod

    for spec in ("my_drubble_plugin:Still", "my_drubble_plugin:Tracker",
                 "my_drubble_plugin:make", "my_drubble_plugin:policy", mod.Still(), mod.policy):
        ctrl = build_controller(spec, env)
        ctrl.reset()
        assert np.asarray(ctrl.act(obs), dtype=float).shape == (4,), spec
    assert isinstance(build_controller("my_drubble_plugin:make", env), mod.Still)
    with pytest.raises(ValueError, match="has no 'Nope'"):
        build_controller("my_drubble_plugin:Nope", env)
    with pytest.raises(ValueError, match="cannot import 'no_such_module_xyz'"):
        build_controller("no_such_module_xyz:Thing", env)
    with pytest.raises(ValueError, match="unknown built-in controller 'lqrr'"):
        build_controller("lqrr", env)
    with pytest.raises(TypeError, match="not a controller"):
        build_controller(42, env)
    env.close()


def test_a_plug_in_scores_like_the_built_in_it_copies(plugin):
    p = mini_protocol()
    mine = run_protocol("my_drubble_plugin:policy", p)
    zero = run_protocol("zero", p)
    assert mine.controller == "policy"
    assert mine.levels == zero.levels and mine.total == zero.total
    still = run_protocol("my_drubble_plugin:make", p, name="still")
    assert still.level("nominal")["return_mean"] == zero.level("nominal")["return_mean"]


def test_the_command_runs_a_plug_in_from_outside_the_repository(plugin):
    """python -m drubble_gym.benchmark in a folder outside the repository, the plug-in
    on PYTHONPATH: the full protocol's nominal level and one axis."""
    env = dict(os.environ, PYTHONPATH=str(plugin))
    out = plugin / "board"
    proc = subprocess.run(
        [sys.executable, "-m", "drubble_gym.benchmark", "--controller",
         "mine=my_drubble_plugin:Still", "--axes", "damping", "--out", str(out), "--quiet"],
        cwd=plugin, env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr
    res = read_csv(out / "drubble-v1_mine_partial.csv")  # one axis: beside the complete one
    assert res["meta"]["controller"] == "mine"
    assert "--controller mine=my_drubble_plugin:Still" in res["meta"]["command"]
    assert res["levels"][0]["episodes"] == 100 and len(res["levels"]) == 1 + 6
    assert res["levels"][0]["return_mean"] == pytest.approx(9.26, abs=0.01)  # = zero action
    assert not res["complete"] and res["axes"]["damping"]["score"] == 0.0
    assert res["axes"]["delay"]["score"] is None


def test_failing_controllers_are_named_and_the_others_still_written(plugin, tmp_path, capsys):
    out = tmp_path / "board"
    code = bench_cli.main([
        "--controller", "my_drubble_plugin:Raising", "--controller",
        "my_drubble_plugin:WrongShape", "--controller", "zero", "--controller",
        "my_drubble_plugin:NaNs", "--axes", "damping", "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert code == 1
    assert ("controller 'Raising' failed in episode (protocol drubble-v1, axis nominal, seed 0)"
            " at step 3: act() raised RuntimeError: sensor lost") in err
    assert "controller 'WrongShape' failed" in err and "shape (3,)" in err
    assert "controller 'NaNs' failed" in err and "non-finite action [0.0, nan, 0.0, 0.0]" in err
    assert sorted(p.name for p in out.iterdir()) == ["drubble-v1_zero_partial.csv"]
    rows = list(csv.DictReader(open(out / "drubble-v1_zero_partial.csv")))
    assert [r["value"] for r in rows if r["record"] == "total"] == ["partial"]


def test_the_command_refuses_unknown_specs_before_running(tmp_path):
    with pytest.raises(SystemExit, match="at least one"):
        bench_cli.main(["--out", str(tmp_path)])
    with pytest.raises(SystemExit, match="--axes.*no axis 'wind'"):
        bench_cli.main(["--controller", "zero", "--axes", "wind", "--out", str(tmp_path)])
    with pytest.raises(SystemExit, match="share a name"):
        bench_cli.main(["--controller", "zero", "--controller", "zero", "--out", str(tmp_path)])
    with pytest.raises(SystemExit, match="run folder not found"):
        bench_cli.main(["--policy", str(tmp_path / "nothing"), "--out", str(tmp_path)])


def test_the_installed_package_imports_nothing_from_train():
    """drubble_gym is installed without the repository's train/: no module of it may
    import train (an RLlib run comes in exported, or as a plug-in string)."""
    import ast

    offenders = []
    for path in Path(drubble_gym.__file__).parent.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level
                     else [])
            offenders += [f"{path.name}: {n}" for n in names if n.split(".")[0] == "train"]
    assert offenders == []


def test_the_benchmark_takes_no_rllib_flag(tmp_path, capsys):
    with pytest.raises(SystemExit):
        bench_cli.main(["--rllib", str(tmp_path), "--out", str(tmp_path)])
    assert "unrecognized arguments: --rllib" in capsys.readouterr().err
