"""The RLModule of the RLlib entries: SB3's ``MlpPolicy`` on RLlib's new API stack.

RLlib's default PPO module gives the policy and the value function the same
hidden sizes and a state-dependent log standard deviation. The SB3 entries of
``train/hyperparams/ppo.yml`` use separate sizes (``pi: [128, 128]``, ``vf: [256,
256]``), a free log standard deviation started at ``log_std_init`` and SB3's
orthogonal initialization (gain sqrt(2) in the hidden layers, 0.01 on the action
mean, 1 on the value). :class:`SeparateMLPModule` is that network as a
``TorchRLModule`` with RLlib's ``ValueFunctionAPI``, so an RLlib entry can carry
the SB3 entry's choices over; its ``model_config`` keys are
:data:`MODULE_KEYS`.

The action distribution is RLlib's diagonal Gaussian: ``ACTION_DIST_INPUTS`` is
the mean followed by the (state-independent) log standard deviation, which is
what ``TorchDiagGaussian.from_logits`` splits.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from ray.rllib.core.columns import Columns
from ray.rllib.core.rl_module.apis.value_function_api import ValueFunctionAPI
from ray.rllib.core.rl_module.torch import TorchRLModule
from torch import nn

__all__ = ["ACTIVATIONS", "MODULE_KEYS", "SeparateMLPModule", "check_module_config"]

#: activation names a ``module`` entry may give
ACTIVATIONS: dict[str, type[nn.Module]] = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU}
#: the keys of a ``module`` entry, with their defaults (SB3's MlpPolicy's)
MODULE_KEYS: dict[str, Any] = {"pi": [64, 64], "vf": [64, 64], "activation": "tanh",
                               "log_std_init": 0.0}


def check_module_config(config: dict) -> dict:
    """``config`` over :data:`MODULE_KEYS`'s defaults, checked; ``ValueError`` on bad input."""
    if not isinstance(config, dict):
        raise ValueError(f"module must be a mapping of {sorted(MODULE_KEYS)}, not {config!r}")
    unknown = sorted(set(config) - set(MODULE_KEYS))
    if unknown:
        raise ValueError(f"unknown module keys {unknown}; allowed: {sorted(MODULE_KEYS)}")
    out = {**MODULE_KEYS, **config}
    for key in ("pi", "vf"):
        sizes = out[key]
        if (not isinstance(sizes, list) or not sizes
                or not all(isinstance(s, int) and not isinstance(s, bool) and s > 0
                           for s in sizes)):
            raise ValueError(f"module {key} must be a list of positive layer sizes, "
                             f"not {sizes!r}")
    if out["activation"] not in ACTIVATIONS:
        raise ValueError(f"module activation must be one of {sorted(ACTIVATIONS)}, "
                         f"not {out['activation']!r}")
    log_std = out["log_std_init"]
    if isinstance(log_std, bool) or not isinstance(log_std, int | float) \
            or not np.isfinite(log_std):
        raise ValueError(f"module log_std_init must be a finite number, not {log_std!r}")
    out["log_std_init"] = float(log_std)
    return out


def _mlp(sizes: list[int], n_in: int, n_out: int, activation: type[nn.Module],
         out_gain: float) -> nn.Sequential:
    """Linear layers ``n_in -> sizes... -> n_out`` with ``activation`` between, initialized
    as SB3 does (orthogonal, gain sqrt(2) in the hidden layers, ``out_gain`` last, zero bias)."""
    layers: list[nn.Module] = []
    for size in sizes:
        layers += [nn.Linear(n_in, size), activation()]
        n_in = size
    layers.append(nn.Linear(n_in, n_out))
    for layer in layers:
        if isinstance(layer, nn.Linear):
            gain = out_gain if layer is layers[-1] else np.sqrt(2.0)
            nn.init.orthogonal_(layer.weight, gain=gain)
            nn.init.zeros_(layer.bias)
    return nn.Sequential(*layers)


class SeparateMLPModule(TorchRLModule, ValueFunctionAPI):
    """Separate policy and value MLPs and a free log standard deviation (SB3's ``MlpPolicy``).

    ``model_config``: ``pi`` and ``vf`` (hidden sizes), ``activation`` and
    ``log_std_init`` (:data:`MODULE_KEYS`). Needs a flat Box observation and a
    Box action space.
    """

    def setup(self) -> None:
        # RLlib adds its DefaultModelConfig's fields to every module's model_config
        given = dict(self.model_config or {})
        cfg = check_module_config({k: v for k, v in given.items() if k in MODULE_KEYS})
        obs_shape = getattr(self.observation_space, "shape", None)
        act_shape = getattr(self.action_space, "shape", None)
        if not obs_shape or len(obs_shape) != 1 or not act_shape or len(act_shape) != 1:
            raise ValueError("SeparateMLPModule needs flat Box observation and action spaces, "
                             f"not {self.observation_space} and {self.action_space}")
        n_obs, n_act = obs_shape[0], act_shape[0]
        activation = ACTIVATIONS[cfg["activation"]]
        self.pi = _mlp(cfg["pi"], n_obs, n_act, activation, out_gain=0.01)
        self.vf = _mlp(cfg["vf"], n_obs, 1, activation, out_gain=1.0)
        self.log_std = nn.Parameter(torch.full((n_act,), cfg["log_std_init"]))

    def _forward(self, batch: dict[str, Any], **kwargs: Any) -> dict[str, Any]:
        mean = self.pi(batch[Columns.OBS])
        log_std = self.log_std.expand_as(mean)
        return {Columns.ACTION_DIST_INPUTS: torch.cat([mean, log_std], dim=-1)}

    def compute_values(self, batch: dict[str, Any], embeddings: Any = None) -> torch.Tensor:
        return self.vf(batch[Columns.OBS]).squeeze(-1)
