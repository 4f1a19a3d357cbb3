"""Training, evaluation and benchmarking for drubble-gym.

* ``python -m train``            PPO on Drubble-v0 (see ``train/hyperparams/ppo.yml``)
* ``python -m train --resume OUT`` continue a run from its last checkpoint
* ``python -m train.evaluate OUT`` return of a trained run on the benchmark seeds
* ``python -m train.benchmark``  every controller on the same starts
"""
