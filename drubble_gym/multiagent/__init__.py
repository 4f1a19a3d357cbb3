"""PettingZoo forms of the two-player modes (needs the ``multiagent`` extra: pettingzoo).

- :mod:`.volley_v0`: Volley dRuBbLe (zero-sum points);
- :mod:`.double_v0`: Double dRuBbLe (shared bounces).

Each module has ``parallel_env(**kwargs)`` (a ``ParallelEnv``) and ``env(**kwargs)``
(its AEC form through PettingZoo's ``parallel_to_aec``).
"""

from . import double_v0, volley_v0

__all__ = ["double_v0", "volley_v0"]
