"""Training, evaluation and benchmarking for drubble-gym (repository only).

``python -m train [VERB]``: ``fit`` (the default: the env's entry in
``train/hyperparams/``), ``evaluate``, ``benchmark``, ``selfplay``, ``tune``,
``datasets``, ``offline``, ``ceiling``, ``protocol``, ``leaderboard``
(``train/cli.py``). The subpackages, from the ground up: ``runs`` (the run
folder), ``profiles`` (one profile per env id), ``sb3`` and ``rllib`` (the
trainers), ``policies`` (a policy from any run), ``evaluation``, ``selfplay``,
``leaderboard``, ``offline``.
"""
