"""The environment shell: what every task's single and vector env share.

- :mod:`.task`: :class:`Task`, the base of every task's config, and its declarations;
- :mod:`.kernels`: the compiled step around every task's own (actions, pushes, noise, limits);
- :mod:`.disturbances`: the disturbance keywords, numbers or per-episode ranges, and a draw;
- :mod:`.batch`: the arrays of N envs and the option checks both env forms use;
- :mod:`.env` / :mod:`.vector_env`: the Gymnasium ``Env`` and native ``VectorEnv``.
"""

from . import kernels
from .env import TaskEnv
from .task import Task, TaskKernels
from .vector_env import TaskVectorEnv

__all__ = ["Task", "TaskEnv", "TaskKernels", "TaskVectorEnv", "kernels"]
