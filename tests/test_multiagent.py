"""PettingZoo forms: the API tests, zero-sum and shared rewards, bad input."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pettingzoo")
from pettingzoo.test import (  # noqa: E402
    api_test,
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    render_test,
)

from drubble_gym.multiagent import double_v0, volley_v0  # noqa: E402

MODULES = [volley_v0, double_v0]


@pytest.mark.parametrize("module", MODULES)
def test_parallel_api(module):
    parallel_api_test(module.parallel_env(), num_cycles=300)


@pytest.mark.parametrize("module", MODULES)
def test_parallel_seed(module):
    parallel_seed_test(module.parallel_env, num_cycles=200)


@pytest.mark.parametrize("module", MODULES)
def test_aec_api(module):
    api_test(module.env(), num_cycles=200)


@pytest.mark.parametrize("module", MODULES)
def test_max_cycles(module):
    max_cycles_test(module)


@pytest.mark.parametrize("module", MODULES)
def test_render(module, monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    render_test(module.env)


def test_volley_rewards_are_zero_sum_and_double_rewards_shared():
    from drubble_gym.controllers import ZeroController
    from drubble_gym.controllers.volley_ai import DoubleAIController, VolleyAIController

    for module, relation, ai in ((volley_v0, -1.0, VolleyAIController),
                                 (double_v0, 1.0, DoubleAIController)):
        env = module.parallel_env()
        obs, _ = env.reset(seed=0)
        players = {a: ai.from_env(env.env) for a in env.possible_agents}
        if module is volley_v0:  # against itself most rallies are lets: points come slowly
            players["player_1"] = ZeroController()
        nonzero = 0
        for _ in range(1500):
            acts = {a: players[a].act(obs[a]) for a in env.agents}
            obs, rewards, terms, truncs, _ = env.step(acts)
            assert rewards["player_1"] == relation * rewards["player_0"]
            nonzero += rewards["player_0"] != 0.0
            if not env.agents:
                obs, _ = env.reset()
        assert nonzero > 0


def test_bad_input():
    env = volley_v0.parallel_env()
    env.reset(seed=0)
    zero = np.zeros(4, np.float32)
    with pytest.raises(ValueError, match="unknown agent"):
        env.step({"player_0": zero, "player_1": zero, "player_2": zero})
    with pytest.raises(ValueError, match="missing action"):
        env.step({"player_0": zero})
    with pytest.raises(ValueError, match="finite"):
        env.step({"player_0": zero, "player_1": np.full(4, np.nan)})
    with pytest.raises(ValueError, match="unknown agent"):
        env.observation_space("player_9")
    with pytest.raises(ValueError, match="opponent"):
        volley_v0.parallel_env(opponent="game_ai")


def test_player_1_view_is_mirrored():
    env = volley_v0.parallel_env()
    obs, _ = env.reset(seed=0, options={"server": [0]})
    assert obs["player_0"][0] < 0 and obs["player_1"][0] < 0  # each sees its half on the left
    assert obs["player_0"][8] == pytest.approx(-24.0) and obs["player_1"][8] == pytest.approx(24.0)
