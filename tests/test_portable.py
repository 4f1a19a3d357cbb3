"""Portable policies: every kind of trained policy exported to one .npz, run by numpy alone.

Each kind's exported actions are compared with its torch controller's on 10,000
recorded observations (to 1e-6); the networks get random weights large enough
that some actions are clipped and others are not, and observation statistics
under which some observations are clipped.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import torch  # noqa: E402
from blocked_imports import BLOCKED  # noqa: E402
from stable_baselines3 import A2C, PPO, SAC, TD3  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize  # noqa: E402

import drubble_gym  # noqa: E402
from drubble_gym.benchmark.cli import policy_factory  # noqa: E402
from drubble_gym.controllers import LQRController, PolicyController, PortablePolicy  # noqa: E402
from drubble_gym.controllers.portable import (  # noqa: E402
    FORMAT_VERSION,
    Layer,
    PolicySpec,
    load_spec,
    save_spec,
)
from train import cli  # noqa: E402
from train.policies import export  # noqa: E402
from train.policies.load import RunPolicy  # noqa: E402
from train.sb3.symmetry import MirrorSymmetricPolicy, mirror_policy_kwargs  # noqa: E402

N_OBS = 10_000
ATOL = 1e-6
REPO = Path(drubble_gym.__file__).resolve().parents[1]


def _recorded(env_id: str, n: int, act, seed: int = 0) -> np.ndarray:
    """``n`` observations of ``act(obs)`` plus noise in the env, reset when episodes end."""
    env = gym.make(env_id)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    seen = []
    while len(seen) < n:
        seen.append(obs)
        action = np.clip(act(obs) + rng.normal(0.0, 0.3, 4), -1.0, 1.0)
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            obs, _ = env.reset(seed=seed + len(seen))
    env.close()
    return np.asarray(seen, dtype=np.float32)


@pytest.fixture(scope="module")
def drubble_obs() -> np.ndarray:
    lqr = LQRController.from_env(gym.make("Drubble-v0"))
    return _recorded("Drubble-v0", N_OBS, lqr.act)


@pytest.fixture(scope="module")
def volley_obs() -> np.ndarray:
    return _recorded("DrubbleVolley-v0", N_OBS, lambda obs: np.zeros(4))


def _vecnormalize(env_id: str, obs: np.ndarray, shrink: float = 5.0) -> VecNormalize:
    """Statistics of ``obs``, with the first entry's spread shrunk ``shrink`` times so
    that the clip at ±10 acts on some observations."""
    vn = VecNormalize(DummyVecEnv([lambda: gym.make(env_id)]), norm_reward=False,
                      training=False)
    vn.obs_rms.mean = obs.mean(axis=0).astype(np.float64)
    vn.obs_rms.var = obs.var(axis=0).astype(np.float64) + 1e-6
    vn.obs_rms.var[0] /= shrink**2
    return vn


def _randomize(model, seed: int = 0, gain: float = 1.0) -> None:
    """Weights as a trained policy's might be (``gain / sqrt(fan_in)``), so that its
    actions fill the action range. (Torch computes in float32: weights much larger
    than a trained policy's give rounding errors above 1e-6 in the actions.)"""
    torch.manual_seed(seed)
    module = getattr(model, "policy", model)
    with torch.no_grad():
        for layer in module.modules():
            if isinstance(layer, torch.nn.Linear):
                layer.weight.normal_(0.0, gain / np.sqrt(layer.in_features))
                layer.bias.normal_(0.0, 0.1)


def _assert_same_actions(portable: PortablePolicy, expected: np.ndarray, obs: np.ndarray,
                         bound: float = 1.0, clipped: bool = True) -> None:
    one = np.array([portable.act(o) for o in obs])
    batch = portable.act(obs)
    assert one.dtype == np.float32 and batch.dtype == np.float32
    np.testing.assert_allclose(one, expected, rtol=0, atol=ATOL * bound)
    np.testing.assert_allclose(batch, expected, rtol=0, atol=ATOL * bound)
    # not trivially equal: the actions vary, some at the clip and some inside it
    assert np.std(expected) > 0.05 * bound
    inside = np.abs(expected) < 0.999 * bound
    assert inside.mean() > 0.05 and (not clipped or (~inside).mean() > 0.002)


def _export(tmp_path, model, vn=None, env_id="Drubble-v0", **kwargs) -> PortablePolicy:
    path = export.export_model(model, tmp_path / "policy.npz", vn, env_id=env_id, **kwargs)
    return PortablePolicy.load(path)


def test_ppo_mlp_policy_matches_predict(tmp_path, drubble_obs):
    env = gym.make("Drubble-v0")
    model = PPO("MlpPolicy", env, policy_kwargs={"net_arch": [32, 32]}, device="cpu")
    _randomize(model)
    vn = _vecnormalize("Drubble-v0", drubble_obs)
    torch_policy = PolicyController(model, vn)
    portable = _export(tmp_path, model, vn)
    normalized = vn.normalize_obs(drubble_obs)
    assert np.any(np.abs(normalized) >= 10.0, axis=1).mean() > 0.02  # the clip acts
    _assert_same_actions(portable, torch_policy.act(drubble_obs), drubble_obs)


def test_a2c_relu_policy_without_normalization_matches_predict(tmp_path, drubble_obs):
    env = gym.make("Drubble-v0")
    model = A2C("MlpPolicy", env, device="cpu",
                policy_kwargs={"net_arch": [16, 24], "activation_fn": torch.nn.ReLU})
    _randomize(model, seed=1, gain=0.5)  # on raw observations of up to ~10
    with torch.no_grad():
        model.policy.action_net.weight.mul_(4.0)
    portable = _export(tmp_path, model)
    assert portable.spec.normalization is None
    assert [layer.activation for layer in portable.spec.layers] == ["relu", "relu", "identity"]
    _assert_same_actions(portable, PolicyController(model).act(drubble_obs), drubble_obs)


def _mirror_model(env, vn: VecNormalize, seed: int = 2) -> PPO:
    kwargs = {"net_arch": {"pi": [32, 32], "vf": [16]}, **mirror_policy_kwargs(env)}
    model = PPO(MirrorSymmetricPolicy, env, policy_kwargs=kwargs, device="cpu")
    _randomize(model, seed=seed)
    with torch.no_grad():  # the mean of two halves: wider, so that some actions clip
        model.policy.action_net.weight.mul_(2.0)
    model.policy.set_normalization(vn.obs_rms.mean, np.sqrt(vn.obs_rms.var + vn.epsilon))
    return model


def test_mirror_symmetric_policy_matches_predict_and_stays_symmetric(tmp_path, drubble_obs):
    env = gym.make("Drubble-v0", target_x=0.5)
    vn = _vecnormalize("Drubble-v0", drubble_obs)
    model = _mirror_model(env, vn)
    portable = _export(tmp_path, model, vn, env_kwargs={"target_x": 0.5})
    assert portable.spec.mirror is not None
    _assert_same_actions(portable, PolicyController(model, vn).act(drubble_obs), drubble_obs)
    # the mirrored observation gets the mirrored action (statistics under which no clip
    # breaks the mirror)
    vn = _vecnormalize("Drubble-v0", drubble_obs, shrink=1.0)
    portable = _export(tmp_path, _mirror_model(env, vn), vn, env_kwargs={"target_x": 0.5})
    m = env.unwrapped.task.mirror_symmetry()
    mirrored = m.observation_signs * drubble_obs + (1 - m.observation_signs) * m.observation_centre
    flipped = m.observation_signs < 0  # the clip of the entries the mirror keeps is mirrored
    for o in (drubble_obs, mirrored.astype(np.float32)):
        assert np.abs(vn.normalize_obs(o)[:, flipped]).max() < 10.0
    np.testing.assert_allclose(portable.act(mirrored.astype(np.float32)),
                               m.action_signs * portable.act(drubble_obs), rtol=0, atol=1e-5)


def test_a_linear_mirror_policy_and_a_gsde_policy_match_predict(tmp_path, drubble_obs):
    env = gym.make("Drubble-v0", target_x=0.5)
    vn = _vecnormalize("Drubble-v0", drubble_obs, shrink=1.0)
    kwargs = {"net_arch": {"pi": [], "vf": [8]}, **mirror_policy_kwargs(env)}
    linear = PPO(MirrorSymmetricPolicy, env, policy_kwargs=kwargs, device="cpu")
    _randomize(linear, seed=12, gain=1.0)
    linear.policy.set_normalization(vn.obs_rms.mean, np.sqrt(vn.obs_rms.var + vn.epsilon))
    portable = _export(tmp_path, linear, vn, env_kwargs={"target_x": 0.5})
    assert len(portable.spec.layers) == 1
    _assert_same_actions(portable, PolicyController(linear, vn).act(drubble_obs), drubble_obs)
    gsde = PPO("MlpPolicy", env, use_sde=True, policy_kwargs={"net_arch": [16]}, device="cpu")
    _randomize(gsde, seed=13)
    portable = _export(tmp_path, gsde, vn)
    _assert_same_actions(portable, PolicyController(gsde, vn).act(drubble_obs), drubble_obs)


def test_residual_policy_adds_lqr_and_clips_like_the_run_policy(tmp_path, drubble_obs):
    env = gym.make("Drubble-v0")
    model = PPO("MlpPolicy", env, policy_kwargs={"net_arch": [32]}, device="cpu")
    _randomize(model, seed=3, gain=0.5)
    vn = _vecnormalize("Drubble-v0", drubble_obs)
    run_policy = RunPolicy(model, vn, residual_env=env)
    portable = _export(tmp_path, model, vn, residual="lqr")
    lqr = LQRController.from_env(env)
    raw = PolicyController(model, vn).act(drubble_obs)
    expected = np.clip(np.stack([lqr.act(o) for o in drubble_obs]) + raw, -1.0, 1.0)
    _assert_same_actions(portable, expected, drubble_obs)
    for o in drubble_obs[::50]:  # the run policy itself, one state at a time
        np.testing.assert_allclose(portable.act(o), run_policy.act(o), rtol=0, atol=ATOL)


@pytest.mark.parametrize("algo", [SAC, TD3])
def test_off_policy_actors_match_predict(tmp_path, drubble_obs, algo):
    env = gym.make("Drubble-v0")
    model = algo("MlpPolicy", env, policy_kwargs={"net_arch": [24, 24]}, device="cpu",
                 buffer_size=10)
    _randomize(model, seed=4)
    portable = _export(tmp_path, model)
    assert portable.spec.output == "rescale"
    expected, _ = model.predict(drubble_obs, deterministic=True)
    _assert_same_actions(portable, expected, drubble_obs, clipped=False)  # tanh: never at ±1


def test_physical_action_bounds_are_kept(tmp_path, drubble_obs):
    env = gym.make("Drubble-v0", physical_actions=True)
    model = PPO("MlpPolicy", env, policy_kwargs={"net_arch": [16]}, device="cpu")
    _randomize(model, seed=5)
    bound = np.abs(env.action_space.high)
    with torch.no_grad():  # means of the order of the bounds
        model.policy.action_net.weight.mul_(torch.as_tensor(bound[:, None]))
        model.policy.action_net.bias.mul_(torch.as_tensor(bound))
    portable = _export(tmp_path, model, env_kwargs={"physical_actions": True})
    expected = PolicyController(model).act(drubble_obs)
    np.testing.assert_allclose((portable.act(drubble_obs) - expected) / bound, 0.0, atol=ATOL)
    assert np.any(np.isclose(np.abs(expected), bound)) and np.any(np.abs(expected) < 0.9 * bound)


# ----------------------------------------------------------------------------- RLlib


@pytest.fixture(scope="module")
def rllib_module():
    pytest.importorskip("ray.rllib")
    from ray.rllib.algorithms.ppo.torch.default_ppo_torch_rl_module import (
        DefaultPPOTorchRLModule,
    )
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    env = gym.make("Drubble-v0")
    spec = RLModuleSpec(module_class=DefaultPPOTorchRLModule,
                        observation_space=env.observation_space, action_space=env.action_space,
                        model_config=DefaultModelConfig(fcnet_hiddens=[32, 32],
                                                        fcnet_activation="tanh"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        module = spec.build()
    module.eval()
    _randomize(module, seed=6)
    return module


def _rllib_actions(controller, obs: np.ndarray) -> np.ndarray:
    """``RLlibController.act`` for every row at once (the same steps, batched)."""
    from ray.rllib.core import Columns

    x = np.stack([controller.normalize(o) for o in obs])
    with torch.no_grad():
        out = controller.module.forward_inference({Columns.OBS: torch.from_numpy(x)})
        dist = controller._dist_cls.from_logits(out[Columns.ACTION_DIST_INPUTS])
        actions = dist.to_deterministic().sample().numpy()
    return np.clip(actions.astype(np.float32), -1.0, 1.0)


def test_rllib_policy_matches_the_rllib_controller(tmp_path, drubble_obs, rllib_module):
    from train.rllib.backend import RLlibController

    std = drubble_obs.std(axis=0).astype(np.float64) + 1e-3
    std[0] /= 20.0
    controller = RLlibController(rllib_module, drubble_obs.mean(axis=0), std, clip=10.0)
    spec = export.rllib_spec(controller, env_id="Drubble-v0")
    portable = PortablePolicy.load(save_spec(spec, tmp_path / "policy.npz"))
    _assert_same_actions(portable, _rllib_actions(controller, drubble_obs), drubble_obs)
    for o in drubble_obs[::100]:
        np.testing.assert_allclose(portable.act(o), controller.act(o), rtol=0, atol=ATOL)


def test_an_rllib_run_folder_is_exported(tmp_path, drubble_obs, rllib_module):
    from train.rllib.backend import RLlibController

    run = tmp_path / "rllib"
    module_dir = run / "checkpoints" / "iter_000001" / "learner_group" / "learner" / "rl_module"
    rllib_module.save_to_path(str(module_dir / "default_policy"))
    (run / "checkpoints" / "latest").write_text("iter_000001")
    (run / "run.json").write_text(json.dumps({"backend": "rllib", "env_id": "Drubble-v0",
                                              "hyperparams": {"env_kwargs": {}}}))
    path = export.export_run(run)
    assert path == run / "policy.npz"
    controller = RLlibController.from_checkpoint(run)
    policy = PolicyController.from_run(run)
    assert isinstance(policy, PortablePolicy)
    obs = drubble_obs[:2000]
    np.testing.assert_allclose(policy.act(obs), _rllib_actions(controller, obs), atol=ATOL)
    # the benchmark's --policy takes the RLlib run's export, without ray
    assert isinstance(policy_factory(str(run))(gym.make("Drubble-v0")), PortablePolicy)


# ----------------------------------------------------------------------------- run folders


def _sb3_run(folder: Path, model, vn, run: dict) -> Path:
    folder.mkdir(parents=True)
    model.save(folder / "model.zip")
    if vn is not None:
        vn.save(str(folder / "vecnormalize.pkl"))
    (folder / "run.json").write_text(json.dumps({"env_id": "Drubble-v0", "algo": "ppo", **run}))
    return folder


@pytest.fixture()
def mirror_run(tmp_path, drubble_obs) -> Path:
    """A run folder as ``python -m train`` leaves it with the default entry's policy."""
    env = gym.make("Drubble-v0")
    vn = _vecnormalize("Drubble-v0", drubble_obs)
    model = _mirror_model(env, vn)
    return _sb3_run(tmp_path / "run", model, vn, {
        "residual": None, "command": "python -m train",
        "hyperparams": {"normalize": {"norm_obs": True, "norm_reward": False},
                        "policy": "MirrorSymmetricPolicy", "env_kwargs": {}}})


def test_a_run_folder_loads_its_export_and_matches_its_torch_policy(mirror_run, drubble_obs):
    path = export.export_run(mirror_run)
    assert path == mirror_run / "policy.npz"
    policy = PolicyController.from_run(mirror_run)
    assert isinstance(policy, PortablePolicy)
    spec = load_spec(path)
    assert spec.provenance["source_files"].keys() == {"model.zip", "vecnormalize.pkl"}
    assert spec.provenance["check"]["largest_difference"] <= ATOL
    from train.policies.load import load_run_policy

    torch_policy = load_run_policy(mirror_run)
    _assert_same_actions(policy, torch_policy.act(drubble_obs), drubble_obs)
    assert PolicyController.from_run(mirror_run, deterministic=False).deterministic is False


def test_a_run_saved_before_train_became_subpackages_is_exported(tmp_path, drubble_obs,
                                                                 monkeypatch):
    """Its model.zip names ``train.symmetry.MirrorSymmetricPolicy`` (now in train.sb3)."""
    import train.sb3.symmetry as symmetry

    env = gym.make("Drubble-v0")
    vn = _vecnormalize("Drubble-v0", drubble_obs)
    model = _mirror_model(env, vn)
    with monkeypatch.context() as patch:  # save it as the old layout did
        patch.setitem(sys.modules, "train.symmetry", symmetry)
        patch.setattr(MirrorSymmetricPolicy, "__module__", "train.symmetry")
        run = _sb3_run(tmp_path / "old", model, vn, {
            "residual": None, "hyperparams": {"normalize": True, "env_kwargs": {}}})
    assert "train.symmetry" not in sys.modules
    with pytest.raises(ValueError, match="train.symmetry"):
        PolicyController(run / "model.zip")
    policy = PortablePolicy.load(export.export_run(run))
    assert "train.symmetry" not in sys.modules
    _assert_same_actions(policy, PolicyController(model, vn).act(drubble_obs), drubble_obs)


def test_a_residual_run_folder_exports_its_base(tmp_path, drubble_obs):
    env = gym.make("Drubble-v0")
    model = PPO("MlpPolicy", env, policy_kwargs={"net_arch": [16]}, device="cpu")
    _randomize(model, seed=7, gain=0.5)
    run = _sb3_run(tmp_path / "run", model, None, {"residual": "lqr", "hyperparams": {}})
    policy = PortablePolicy.load(export.export_run(run))
    assert policy.spec.residual == "lqr"
    from train.policies.load import load_run_policy

    torch_policy = load_run_policy(run)
    for o in drubble_obs[::40]:
        np.testing.assert_allclose(policy.act(o), torch_policy.act(o), rtol=0, atol=ATOL)


def test_a_stale_export_is_not_used(mirror_run, drubble_obs):
    export.export_run(mirror_run)
    model = PPO.load(mirror_run / "model.zip", device="cpu")
    _randomize(model, seed=8)
    model.save(mirror_run / "model.zip")  # trained on: the export is now older
    with pytest.warns(UserWarning, match="exported from another model.zip"):
        policy = PolicyController.from_run(mirror_run)
    assert isinstance(policy, PolicyController)


def test_a_self_play_run_exports_final_best_and_pool(tmp_path, volley_obs):
    run = tmp_path / "selfplay"
    (run / "pool").mkdir(parents=True)
    env = gym.make("DrubbleVolley-v0")
    vn = _vecnormalize("DrubbleVolley-v0", volley_obs)
    model = PPO("MlpPolicy", env, policy_kwargs={"net_arch": [16, 16]}, device="cpu")
    _randomize(model, seed=10)
    for name in ("pool/snapshot_0", "model", "best_model"):
        model.save(run / f"{name}.zip")
    vn.save(str(run / "pool" / "snapshot_0.pkl"))
    vn.save(str(run / "vecnormalize.pkl"))
    vn.save(str(run / "best_vecnormalize.pkl"))
    (run / "run.json").write_text(json.dumps({
        "env_id": "DrubbleVolley-v0", "algo": "PPO", "self_play": True,
        "env_kwargs": {"shaping": 1.0, "points_to_win": 1}, "hyperparams": {"normalize": True}}))
    written = export.export_all(run)
    assert sorted(p.relative_to(run).as_posix() for p in written) == [
        "best_policy.npz", "policy.npz", "pool/snapshot_0.npz"]
    from train.policies.load import load_snapshot

    snapshot = PortablePolicy.load(run / "pool" / "snapshot_0.npz")
    _assert_same_actions(snapshot, load_snapshot(run / "pool" / "snapshot_0.zip").act(volley_obs),
                         volley_obs)
    best = PolicyController.from_run(run, which="best")
    assert isinstance(best, PortablePolicy)
    # a one-point run: both show the score at 0 : 0 (run_files.fixed_observation)
    assert best.spec.fixed_observation == {22: 0.0, 23: 0.0}
    np.testing.assert_allclose(best.act(volley_obs), PolicyController(
        run / "best_model.zip", run / "best_vecnormalize.pkl",
        fixed_observation={22: 0.0, 23: 0.0}).act(volley_obs), atol=ATOL)


PLAY = BLOCKED + """
import json, gymnasium as gym, numpy as np
from drubble_gym.controllers import PolicyController
policy = PolicyController.from_run(sys.argv[1])
env = gym.make("Drubble-v0")
obs, _ = env.reset(seed=0)
policy.reset()
actions, total = [], 0.0
while True:
    action = policy.act(obs)
    actions.append(action.tolist())
    obs, reward, terminated, truncated, _ = env.step(action)
    total += reward
    if terminated or truncated:
        break
for name in ("train", "torch", "stable_baselines3"):
    assert name not in sys.modules, name
print(json.dumps({"kind": type(policy).__name__, "return": total, "actions": actions}))
"""


def test_an_exported_run_plays_where_train_and_torch_cannot_be_imported(mirror_run, tmp_path):
    export.export_run(mirror_run)
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    blocked = subprocess.run([sys.executable, "-c", BLOCKED + "import torch"], cwd=tmp_path,
                             env=env, capture_output=True, text=True)
    assert blocked.returncode != 0 and "blocked" in blocked.stderr
    done = subprocess.run([sys.executable, "-c", PLAY, str(mirror_run)], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    played = json.loads(done.stdout.strip().splitlines()[-1])
    assert played["kind"] == "PortablePolicy" and len(played["actions"]) > 10
    from train.policies.load import load_run_policy

    torch_policy = load_run_policy(mirror_run)
    game = gym.make("Drubble-v0")
    obs, _ = game.reset(seed=0)
    for action in played["actions"][:50]:  # the same episode, step by step
        np.testing.assert_allclose(action, torch_policy.act(obs), rtol=0, atol=ATOL)
        obs = game.step(np.asarray(action, dtype=np.float32))[0]


def test_the_benchmark_takes_a_run_folder_or_an_npz(mirror_run):
    path = export.export_run(mirror_run)
    for source in (str(mirror_run), str(path)):
        policy = policy_factory(source)(gym.make("Drubble-v0"))
        assert isinstance(policy, PortablePolicy)
    with pytest.raises(ValueError, match="observations of shape"):
        policy_factory(str(path))(gym.make("DrubbleVolley-v0"))
    with pytest.raises(ValueError, match="not found"):
        policy_factory(str(path.with_name("missing.npz")))


# ----------------------------------------------------------------------------- bad input


def _tiny_spec(**kwargs) -> PolicySpec:
    rng = np.random.default_rng(0)
    base = {"env_id": "Drubble-v0", "observation_low": -np.ones(3),
            "observation_high": np.ones(3), "action_low": -np.ones(2),
            "action_high": np.ones(2),
            "layers": [Layer(rng.normal(size=(4, 3)), rng.normal(size=4), "tanh"),
                       Layer(rng.normal(size=(2, 4)), rng.normal(size=2))]}
    return PolicySpec(**{**base, **kwargs})


def test_a_corrupt_or_truncated_file_is_refused(tmp_path):
    path = save_spec(_tiny_spec(), tmp_path / "p.npz")
    data = path.read_bytes()
    bad = tmp_path / "bad.npz"
    for content in (b"not a zip file", data[: len(data) // 2]):
        bad.write_bytes(content)
        with pytest.raises(ValueError, match="bad.npz"):
            PortablePolicy.load(bad)
    with pytest.raises(FileNotFoundError):
        PortablePolicy.load(tmp_path / "missing.npz")
    np.savez(bad, x=np.zeros(3))
    with pytest.raises(ValueError, match="no metadata"):
        PortablePolicy.load(bad)


def test_another_format_version_or_a_missing_array_is_refused(tmp_path):
    arrays = _tiny_spec().arrays()
    meta = json.loads(str(arrays["metadata"][()]))
    path = tmp_path / "p.npz"
    np.savez(path, **{**arrays, "metadata": np.array(json.dumps(
        {**meta, "format_version": FORMAT_VERSION + 1}))})
    with pytest.raises(ValueError, match=f"format version {FORMAT_VERSION + 1}"):
        PortablePolicy.load(path)
    del arrays["layer_1_bias"]
    np.savez(path, **arrays)
    with pytest.raises(ValueError, match="layer_1_bias"):
        PortablePolicy.load(path)


@pytest.mark.parametrize("change, match", [
    ({"layers": [Layer(np.ones((4, 5)), np.ones(4)), Layer(np.ones((2, 4)), np.ones(2))]},
     "layer 0 takes 5 inputs"),
    ({"layers": [Layer(np.ones((3, 3)), np.ones(3))]}, "gives 3 outputs"),
    ({"output": "wrap"}, "unknown output rule"),
    ({"residual": "pd"}, "unknown residual base"),
    ({"action_low": np.ones(2), "action_high": -np.ones(2)}, "must not exceed"),
])
def test_a_spec_that_does_not_fit_together_is_refused(change, match):
    with pytest.raises(ValueError, match=match):
        _tiny_spec(**change)


def test_unknown_activation_or_non_finite_weights_are_refused():
    with pytest.raises(ValueError, match="unknown activation"):
        Layer(np.ones((2, 2)), np.ones(2), "softplus")
    with pytest.raises(ValueError, match="non-finite"):
        Layer(np.full((2, 2), np.nan), np.ones(2))


def test_a_bad_observation_is_refused_and_changes_nothing():
    policy = PortablePolicy(_tiny_spec())
    obs = np.array([0.1, -0.2, 0.3], dtype=np.float32)
    before = policy.act(obs)
    for bad in (np.zeros(4), np.zeros((2, 4)), np.zeros((2, 3, 1))):
        with pytest.raises(ValueError, match="shape"):
            policy.act(bad)
    with pytest.raises(ValueError, match="numbers"):
        policy.act(["a", "b", "c"])
    with pytest.raises(ValueError, match="not finite"):
        policy.act(np.array([np.nan, 0.0, 0.0]))
    with pytest.raises(ValueError, match="not finite"):
        policy.act(np.array([[0.0, 0.0, 0.0], [0.0, np.nan, 0.0]]))
    np.testing.assert_array_equal(policy.act(obs), before)
    np.testing.assert_array_equal(policy.act(obs.astype(np.float64)), before)


def test_an_export_that_disagrees_with_its_controller_is_refused(tmp_path, drubble_obs):
    env = gym.make("Drubble-v0")
    model = PPO("MlpPolicy", env, policy_kwargs={"net_arch": [8]}, device="cpu")
    _randomize(model, seed=9)

    class Off:
        def act(self, obs):
            return PolicyController(model).act(obs) * 0.5

    with pytest.raises(ValueError, match="differ from the torch policy"):
        export.export_model(model, tmp_path / "p.npz", env_id="Drubble-v0", controller=Off())
    assert not (tmp_path / "p.npz").exists()


def test_the_export_command_writes_the_run_policy(mirror_run, capsys):
    assert cli.main(["export", str(mirror_run)]) == 0
    assert "mirror-symmetric MLP [32, 32]" in capsys.readouterr().out
    assert (mirror_run / "policy.npz").is_file()
    with pytest.raises(SystemExit, match="no best model|not found"):
        cli.main(["export", str(mirror_run), "--which", "best"])


def test_an_entry_constant_in_training_is_held_at_its_mean(tmp_path, volley_obs):
    """Volley's score (entries 22 and 23) is always 0 : 0 in one-point games: its training
    variance is 0, so ``VecNormalize`` would read a score of 1 as +10. Both the torch
    policy and its export hold such an entry at its mean, and agree."""
    env = gym.make("DrubbleVolley-v0")
    obs = volley_obs.copy()
    obs[:, 22:24] = 0.0
    vn = _vecnormalize("DrubbleVolley-v0", obs)
    vn.obs_rms.var[22:24] = 0.0
    model = PPO("MlpPolicy", env, policy_kwargs={"net_arch": [32, 32]}, device="cpu")
    _randomize(model, seed=11)
    torch_policy = PolicyController(model, vn)
    portable = _export(tmp_path, model, vn, env_id="DrubbleVolley-v0")
    scored = obs.copy()
    scored[:, 22], scored[:, 23] = 3.0, 1.0
    assert np.all(np.abs(vn.normalize_obs(scored)[:, 22:24]) == 10.0)  # what SB3 would see
    expected = torch_policy.act(obs)
    np.testing.assert_array_equal(torch_policy.act(scored), expected)
    _assert_same_actions(portable, expected, scored)
    raw = model.predict(vn.normalize_obs(scored), deterministic=True)[0]
    assert np.abs(raw - expected).max() > 0.05  # without the hold the actions differ
    # statistics updated in place of the old (live ones): the hold follows the new variance
    vn.obs_rms.var = vn.obs_rms.var.copy()
    vn.obs_rms.var[22:24] = 1.0
    assert np.abs(torch_policy.act(scored) - expected).max() > 0.05


def test_a_run_is_shipped_with_its_record_and_a_stale_or_unfinished_one_is_refused(
        mirror_run, tmp_path):
    from drubble_gym.controllers import pretrained
    from train.policies.ship import ship

    export.export_run(mirror_run)
    with pytest.raises(ValueError, match="no benchmark figures"):
        ship(mirror_run, tmp_path / "agents")
    assert not (tmp_path / "agents" / "Drubble-v0.npz").exists()
    run = json.loads((mirror_run / "run.json").read_text())
    run["final_eval"] = {"mean": 123.0, "std": 4.0, "n": 100, "baseline": "lqr"}
    (mirror_run / "run.json").write_text(json.dumps(run))
    target = ship(mirror_run, tmp_path / "agents")
    record = json.loads(target.with_suffix(".json").read_text())
    assert record["command"] == "python -m train --env Drubble-v0"
    assert record["metrics"] == {"mean": 123.0, "std": 4.0, "n": 100, "baseline": "lqr"}
    assert record["run_file"] == "policy.npz" and len(record["check"]["returns"]) == 3
    shipped = PortablePolicy.load(target)
    assert shipped.spec.provenance["run_command"] == record["command"]
    # the check's returns are the policy's own, through the benchmark's episode loop
    from drubble_gym.benchmark.runner import run_episode

    env = gym.make("Drubble-v0")
    assert [run_episode(env, shipped, seed=s)["return"] for s in (0, 1, 2)] == \
        record["check"]["returns"]
    with pytest.raises(ValueError, match="no shipped agent for 'Drubble-v9'"):
        pretrained("Drubble-v9")
    # --recheck plays the check seeds again and rewrites only the returns (and their date)
    from train.policies.ship import recheck

    before = dict(record)
    record_path = target.with_suffix(".json")
    wrong = {**record, "check": {**record["check"], "returns": [0.0, 0.0, 0.0]}}
    record_path.write_text(json.dumps(wrong))
    assert recheck(tmp_path / "agents") == {"Drubble-v0": before["check"]["returns"]}
    rechecked = json.loads(record_path.read_text())
    assert rechecked.pop("check_date") and rechecked == before
    with pytest.raises(SystemExit, match="not both"):
        cli.main(["ship", str(mirror_run), "--recheck"])
    # the model trained on after the export: the export is stale and not shipped
    model = PPO.load(mirror_run / "model.zip")
    with torch.no_grad():
        next(model.policy.parameters()).add_(0.01)
    model.save(mirror_run / "model.zip")
    with pytest.raises(ValueError, match="exported from another"):
        ship(mirror_run, tmp_path / "agents2")
    assert not (tmp_path / "agents2").exists()


def test_a_one_point_volley_run_plays_whole_games_with_the_score_fixed_at_zero(tmp_path,
                                                                               volley_obs):
    """A Volley run on one-point games only saw 0 : 0: its torch policy and its export show
    the score entries at 0 whatever the score, and agree; other runs see the score."""
    from drubble_gym.controllers.run_files import fixed_observation

    assert fixed_observation({"env_id": "DrubbleVolley-v0",
                              "env_kwargs": {"points_to_win": 1}}) == {22: 0.0, 23: 0.0}
    assert fixed_observation({"env_id": "DrubbleVolley-v0", "env_kwargs": {}}) == {}
    assert fixed_observation({"env_id": "DrubbleVolley-v0",
                              "hyperparams": {"env_kwargs": {"points_to_win": 5}}}) == {}
    assert fixed_observation({"env_id": "Drubble-v0", "env_kwargs": {"points_to_win": 1}}) == {}
    run = tmp_path / "selfplay"
    (run / "pool").mkdir(parents=True)
    env = gym.make("DrubbleVolley-v0")
    obs = volley_obs.copy()
    obs[:, 22:24] = 0.0
    vn = _vecnormalize("DrubbleVolley-v0", obs)
    vn.obs_rms.mean[22:24], vn.obs_rms.var[22:24] = 1e-3, 1e-3  # a rare score in the clone
    model = PPO("MlpPolicy", env, policy_kwargs={"net_arch": [32, 32]}, device="cpu")
    _randomize(model, seed=12)
    model.save(run / "model.zip")
    vn.save(str(run / "vecnormalize.pkl"))
    (run / "run.json").write_text(json.dumps({
        "env_id": "DrubbleVolley-v0", "algo": "PPO", "self_play": True,
        "env_kwargs": {"shaping": 0.0, "points_to_win": 1}, "hyperparams": {"normalize": True}}))
    torch_policy = PolicyController(run / "model.zip", run / "vecnormalize.pkl",
                                    fixed_observation={22: 0.0, 23: 0.0})
    portable = PortablePolicy.load(export.export_run(run))
    assert portable.spec.fixed_observation == {22: 0.0, 23: 0.0}
    assert PolicyController.from_run(run, deterministic=False).fixed_observation == \
        {22: 0.0, 23: 0.0}
    scored = obs.copy()
    scored[:, 22], scored[:, 23] = 2.0, 4.0
    expected = torch_policy.act(obs)
    np.testing.assert_array_equal(torch_policy.act(scored), expected)
    _assert_same_actions(portable, expected, scored)
    seen = PolicyController(run / "model.zip", run / "vecnormalize.pkl").act(scored)
    assert np.abs(seen - expected).max() > 0.05  # a policy shown the score acts otherwise
    # an export made before the rule (without the fixed entries) is not used
    old = load_spec(run / "policy.npz")
    old.fixed_observation = {}
    save_spec(old, run / "policy.npz")
    with pytest.warns(UserWarning, match="fixed observation entries"):
        loaded = PolicyController.from_run(run)
    assert not isinstance(loaded, PortablePolicy)
    np.testing.assert_array_equal(loaded.act(scored), expected)
    with pytest.raises(ValueError, match="fixed_observation must map entries 0..23"):
        export.sb3_spec(model, vn, env_id="DrubbleVolley-v0", fixed_observation={24: 0.0})
