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


# ------------------------------------------- run.json's normalize: one reader (issue 19)

@pytest.mark.parametrize("normalize, expected", [
    (None, False),  # no normalize at all
    (True, True),
    ({"norm_obs": False, "norm_reward": True}, False),  # reward-only VecNormalize
    ({"norm_obs": True}, True),
    ({"norm_reward": True}, True),  # VecNormalize's norm_obs defaults to True
    ({}, True),
    (False, False),
])
def test_which_runs_normalized_their_observations(normalize, expected):
    from drubble_gym.controllers.run_files import normalizes_observations

    run = {"env_id": "Drubble-v0", "hyperparams": {}}
    if normalize is not None:
        run["hyperparams"]["normalize"] = normalize
    assert normalizes_observations(run) is expected
    assert normalizes_observations({"env_id": "Drubble-v0"}) is False  # no hyperparams


def _fake_run(path, normalize):
    """A run folder with a tiny untrained PPO model and no ``vecnormalize.pkl``."""
    import json

    sb3 = pytest.importorskip("stable_baselines3")
    sb3.PPO("MlpPolicy", gym.make("Drubble-v0"), n_steps=64, device="cpu",
            policy_kwargs={"net_arch": [8]}).save(path / "model.zip")
    (path / "run.json").write_text(json.dumps(
        {"env_id": "Drubble-v0", "algo": "ppo", "hyperparams": {"normalize": normalize}}))
    return path


def test_a_reward_only_normalized_run_loads_without_statistics(tmp_path):
    from train.policies.load import load_run_policy

    run = _fake_run(tmp_path, {"norm_obs": False, "norm_reward": True})
    for policy in (PolicyController.from_run(run), load_run_policy(run)):
        assert policy.vecnormalize is None
        assert policy.act(gym.make("Drubble-v0").reset(seed=0)[0]).shape == (4,)


@pytest.mark.parametrize("normalize", [True, {"norm_obs": True}])
def test_an_observation_normalized_run_without_statistics_is_refused(tmp_path, normalize):
    from train.policies.load import load_run_policy

    run = _fake_run(tmp_path, normalize)
    for load in (PolicyController.from_run, load_run_policy):
        with pytest.raises(ValueError, match="vecnormalize.pkl are missing"):
            load(run)
