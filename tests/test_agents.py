"""The shipped agents (``drubble_gym/agents``): one per registered env, each the default
entry's policy with its record, playing its recorded returns with numpy alone."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from blocked_imports import BLOCKED

import drubble_gym
from drubble_gym.benchmark.agents import check_returns
from drubble_gym.benchmark.controllers import build_controller
from drubble_gym.controllers import PortablePolicy, pretrained
from drubble_gym.controllers.pretrained import AGENTS_DIR, agent_record, shipped_env_ids

ENV_IDS = ("Drubble-v0", "DrubbleJuggle-v0", "DrubbleVolley-v0", "DrubbleDouble-v0")
REPO = Path(drubble_gym.__file__).resolve().parents[1]


def test_every_registered_env_has_a_shipped_agent():
    assert shipped_env_ids() == tuple(sorted(ENV_IDS))


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_a_shipped_agent_plays_its_recorded_returns(env_id):
    record = agent_record(env_id)
    assert record["env_id"] == env_id and record["command"] == f"python -m train --env {env_id}"
    assert record["commit"] and record["metrics"]
    assert (AGENTS_DIR / f"{env_id}.npz").stat().st_size < 1_000_000
    np.testing.assert_allclose(check_returns(env_id), record["check"]["returns"], rtol=0,
                               atol=1e-9)
    spec = pretrained(env_id).spec
    assert spec.env_id == env_id and spec.provenance["run_command"] == record["command"]
    assert not any(os.sep in str(v) and os.path.isabs(str(v)) for v in record.values())


def test_agent_is_a_controller_name_for_the_benchmark_the_opponent_and_the_partner():
    assert isinstance(build_controller("agent", gym.make("Drubble-v0")), PortablePolicy)
    for env_id, keyword in (("DrubbleVolley-v0", "opponent"), ("DrubbleDouble-v0", "partner")):
        env = gym.make(env_id, **{keyword: "agent"})
        assert isinstance(env.unwrapped.partner, PortablePolicy)
        obs, _ = env.reset(seed=3)
        for _ in range(200):
            obs, _, terminated, truncated, _ = env.step(np.zeros(4, dtype=np.float32))
            assert np.all(np.isfinite(obs))
            if terminated or truncated:
                break
    with pytest.raises(ValueError, match="no shipped agent for 'Drubble-v9'"):
        pretrained("Drubble-v9")


PLAY = BLOCKED + """
import json
from drubble_gym.benchmark.agents import check_returns
from drubble_gym.controllers.pretrained import shipped_env_ids
print(json.dumps({env_id: check_returns(env_id) for env_id in shipped_env_ids()}))
for name in ("train", "torch", "stable_baselines3"):
    assert name not in sys.modules, name
"""


def test_the_shipped_agents_play_where_train_and_torch_cannot_be_imported(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    done = subprocess.run([sys.executable, "-c", PLAY], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    played = json.loads(done.stdout.strip().splitlines()[-1])
    assert set(played) == set(ENV_IDS)
    for env_id, returns in played.items():
        np.testing.assert_allclose(returns, agent_record(env_id)["check"]["returns"], rtol=0,
                                   atol=1e-9)
