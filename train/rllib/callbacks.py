"""RLlib callbacks of the training package (each a top-level class)."""

from __future__ import annotations

from typing import Any

from ray.rllib.callbacks.callbacks import RLlibCallback

from train.rllib.backend import live_controller, seed_returns

__all__ = ["EVAL_SEEDS", "METRIC", "SeedReturn"]

#: the seeds a policy is scored on: the SB3 entries' evaluation seeds 1000..1019, which
#: the benchmark (seeds 0..99) never plays
EVAL_SEEDS = range(1000, 1020)
#: the result key :class:`SeedReturn` adds
METRIC = "eval_return"


class SeedReturn(RLlibCallback):
    """After every training iteration: the policy (deterministic, with the local EnvRunner's
    observation statistics) from :data:`EVAL_SEEDS`, its mean return added to the result
    as :data:`METRIC`. RLlib's own mean training-episode return is no score for a sweep of
    the drubble envs: their episodes all end together, so most iterations report none."""

    def on_train_result(self, *, algorithm: Any, result: dict, **kwargs: Any) -> None:
        env_config = algorithm.config.env_config
        returns = seed_returns(env_config["env_id"], live_controller(algorithm), EVAL_SEEDS,
                               env_config.get("env_kwargs"))
        result[METRIC] = float(returns.mean())
