"""Loading a policy whose saved objects need a module that is not importable (issue 23,
item 5): the error names the module and does not call the file corrupt."""

from __future__ import annotations

import sys

import gymnasium as gym
import pytest

import drubble_gym  # noqa: F401  (registers the ids)
from drubble_gym.controllers import PolicyController

MODULE = "_issue23_schedules"


def test_a_model_whose_module_is_missing_says_what_is_missing(tmp_path, monkeypatch):
    sb3 = pytest.importorskip("stable_baselines3")
    (tmp_path / f"{MODULE}.py").write_text("def constant(progress):\n    return 3e-4\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    module = __import__(MODULE)
    run = tmp_path / "run"
    sb3.PPO("MlpPolicy", gym.make("Drubble-v0"), n_steps=64, device="cpu",
            learning_rate=module.constant).save(run / "model.zip")
    PolicyController.from_run(run)  # loads while the module is importable
    monkeypatch.delitem(sys.modules, MODULE)
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p != str(tmp_path)])
    with pytest.raises(ValueError, match=rf"needs the Python module '{MODULE}', which is not "
                                         r"importable here \(the file is not corrupt") as info:
        PolicyController.from_run(run)
    assert "corrupt or unreadable" not in str(info.value)
