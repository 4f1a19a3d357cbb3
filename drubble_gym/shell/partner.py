"""Tasks with a second player: the env acts for one player, a controller for the other.

A two-player task keeps both players in its record. Its kernel reads the
second player's action from the record (``record.partner_action``, 4 numbers
in the same scaling as the env's action) and writes that player's observation
into it (``record.partner_obs``) at every start and step; the task's record
layout declares both with :func:`partner_record_fields`. The env's action
space is the first player's. The second player, the *partner*, is played by
a controller given when the env is built (``make(id, <partner_keyword>=...)``):
a controller name (``game_ai``, the env's own computer player
(:attr:`PartnerEnv.computer_player`), ``zero`` or ``random``: the names of
:data:`drubble_gym.controllers.registry.PARTNER_NAMES`), any object with
``act(obs)`` and ``reset()``, a trained run's folder, a model ``.zip`` or a
portable policy ``.npz`` (:mod:`drubble_gym.controllers.portable`), or
None. With None the env has no partner of its own and is stepped with
:meth:`PartnerEnv.step_both` (both players' actions from outside, e.g. a
multi-agent wrapper).

The vector form asks the partner for all envs' actions at once when the
controller says it acts on batches (``acts_on_batches = True`` or a
``PolicyController``), else env by env.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from gymnasium.error import ResetNeeded
from numba import njit

from . import kernels
from .env import TaskEnv
from .task import SHELL_STATE_DTYPE
from .vector_env import TaskVectorEnv, checked_actions

__all__ = ["PartnerEnv", "PartnerVectorEnv", "begin_partner_step", "make_partner",
           "partner_record_fields"]

#: a factory of the other player's controller: ``f(env) -> controller``
PartnerFactory = Callable[[Any], Any]


def partner_record_fields(obs_dim: int) -> list[tuple]:
    """The record fields a two-player task declares: the partner's action, its observation
    and its own actuator state (``partner_shell``, the delay queue and lag of its inputs)."""
    return [("partner_action", np.float64, (4,)), ("partner_obs", np.float32, (obs_dim,)),
            ("partner_shell", SHELL_STATE_DTYPE)]


@njit(cache=True)
def begin_partner_step(partner, partner_shell, shell, levels, cfg, action, p, Q_out):
    """:func:`~drubble_gym.shell.kernels.begin_step` for the partner: its own actuator
    state (``partner_shell``), the env's one random stream (``shell.rng``, drawn on after
    the first player's step began), so that an env's disturbances stay one seeded stream,
    and the episode's disturbance levels (``levels``, the record's, the same for both
    players)."""
    partner_shell.rng[0] = shell.rng[0]
    result = kernels.begin_step(partner, partner_shell, levels, cfg, action, p, Q_out)
    shell.rng[0] = partner_shell.rng[0]
    return result


def make_partner(spec: Any, env: Any, keyword: str) -> Any:
    """The partner controller ``spec`` names (see the module docstring); None stays None.

    Raises ``ValueError`` for an empty or unknown name, a path that is neither a run folder
    nor a model ``.zip``, and a policy whose observation or action space is not the env's
    (naming both); ``TypeError`` for a class instead of an instance and for any other
    object that is not a controller.
    """
    if spec is None:
        return None
    from ..controllers.registry import CONTROLLERS, PARTNER_NAMES

    if isinstance(spec, str) and spec in PARTNER_NAMES:
        return CONTROLLERS[spec](env)
    if isinstance(spec, (str, Path)):
        return _checked_policy(_policy_at(spec, keyword), env, spec, keyword)
    if isinstance(spec, type):
        raise TypeError(f"{keyword} must be a controller instance, got the class "
                        f"{spec.__name__}: pass {spec.__name__}(...) (or a name, a path, None)")
    if callable(getattr(spec, "act", None)) and callable(getattr(spec, "reset", None)):
        return _checked_policy(spec, env, spec, keyword)
    raise TypeError(f"{keyword} must be a name, a controller (act and reset), a path or None, "
                    f"got {type(spec).__name__}")


def _policy_at(spec: str | Path, keyword: str) -> Any:
    """The policy of the run folder, model ``.zip`` or portable ``.npz`` at ``spec``."""
    from ..controllers.registry import PARTNER_NAMES

    known = (f"{keyword} must be one of {sorted(PARTNER_NAMES)}, a controller, a run folder, "
             f"a model .zip or a portable .npz")
    if str(spec).strip() == "":
        raise ValueError(f"{known}, got an empty name {spec!r} (for the current folder give "
                         f"'.')")
    path = Path(spec)
    if path.is_file() and path.suffix == ".npz":
        from ..controllers.portable import PortablePolicy

        return PortablePolicy.load(path)
    if not (path.is_dir() or (path.is_file() and path.suffix == ".zip")):
        raise ValueError(f"{known}, got {spec!r} (no such name or path)")
    from ..controllers.policy import PolicyController

    return PolicyController.from_run(path) if path.is_dir() else PolicyController(path)


def _checked_policy(controller: Any, env: Any, spec: Any, keyword: str) -> Any:
    """``controller``, refused (``ValueError`` naming both spaces) when it holds a model whose
    observation or action space has another shape than the env's player's."""
    from ..controllers.portable import PortablePolicy

    model = controller if isinstance(controller, PortablePolicy) else getattr(controller, "model",
                                                                               None)
    task = env.task
    for what, ours in (("observation", task.observation_space()),
                       ("action", task.action_space())):
        theirs = getattr(model, f"{what}_space", None)
        shape = getattr(theirs, "shape", None)
        if shape is not None and tuple(shape) != ours.shape:
            raise ValueError(f"{keyword} {spec!r} was trained on another env: its {what} "
                             f"space is a {type(theirs).__name__} of shape {tuple(shape)}, "
                             f"{task.env_id}'s a Box of shape {ours.shape}")
    return controller


def checked_player_actions(actions: Any, n: int | None, what: str = "partner action"
                           ) -> np.ndarray:
    """One player's action(s) as float64 ``(4,)`` (``n`` None) or ``(n, 4)``, all finite;
    else ``ValueError`` naming ``what``."""
    try:
        a = np.asarray(actions, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{what} must be 4 numbers, got {actions!r}") from error
    shape = (4,) if n is None else (n, 4)
    if a.shape != shape:
        raise ValueError(f"{what} must have shape {shape}, got {a.shape}")
    # Four numbers are checked fastest as Python floats (np.isfinite costs microseconds).
    if not (all(map(math.isfinite, a.tolist())) if n is None else np.isfinite(a).all()):
        raise ValueError(f"{what} must be finite, got {actions!r}")
    return a


def _step_with_partner_actions(records: np.ndarray, step: Callable[[Any], Any], actions: Any,
                               partner_actions: np.ndarray) -> Any:
    """``step(actions)`` with the partner's (checked) actions in the records; when the step
    refuses ``actions`` the records' partner actions are put back as they were."""
    saved = records["partner_action"].copy()
    records["partner_action"] = partner_actions
    try:
        return step(actions)
    except Exception:
        records["partner_action"] = saved
        raise


def _acts_on_batches(controller: Any) -> bool:
    from ..controllers.policy import PolicyController

    return bool(getattr(controller, "acts_on_batches", False)) or isinstance(controller,
                                                                            PolicyController)


class PartnerEnv(TaskEnv):
    """A two-player task's single env: the action is the first player's (module docstring)."""

    #: the ``make`` keyword naming the partner
    partner_keyword: ClassVar[str] = "partner"
    #: the env's computer player for the partner's side, ``f(env) -> controller``
    #: (``partner="game_ai"``)
    computer_player: ClassVar[PartnerFactory | None] = None
    default_partner: ClassVar[str | None] = None

    def __init__(self, render_mode: str | None = None, params: Any = None,
                 **kwargs: Any) -> None:
        spec = kwargs.pop(self.partner_keyword, self.default_partner)
        super().__init__(render_mode=render_mode, params=params, **kwargs)
        self.partner = make_partner(spec, self, self.partner_keyword)

    @property
    def partner_observation(self) -> np.ndarray | None:
        """A copy of the partner's current observation, or None before reset."""
        return self._batch.records["partner_obs"][0].copy() if self._started else None

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        result = super().reset(seed=seed, options=options)
        if self.partner is not None:
            self.partner.reset()
        return result

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self.partner is None:
            raise ValueError(f"this env has no {self.partner_keyword} (built with "
                             f"{self.partner_keyword}=None): use step_both(action, "
                             f"partner_action)")
        if not self._started:
            raise ResetNeeded("call reset() before step()")
        a = checked_player_actions(action, None, "action")  # refused before the partner acts
        partner_action = self.partner.act(self._batch.records["partner_obs"][0])
        return _step_with_partner_actions(self._batch.records, super().step, a,
                                          checked_player_actions(partner_action, None))

    def step_both(self, action: Any, partner_action: Any
                  ) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One step with both players' actions given (the partner is not asked). A refused
        action of either player raises ``ValueError`` and leaves the env as it was."""
        if not self._started:
            raise ResetNeeded("call reset() before step()")
        a = checked_player_actions(action, None, "action")
        return _step_with_partner_actions(self._batch.records, super().step, a,
                                          checked_player_actions(partner_action, None))


class PartnerVectorEnv(TaskVectorEnv):
    """A two-player task's native vector env (one partner controller for every env)."""

    partner_keyword: ClassVar[str] = "partner"
    computer_player: ClassVar[PartnerFactory | None] = None
    default_partner: ClassVar[str | None] = None

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = None,
                 render_mode: str | None = None, params: Any = None, **kwargs: Any) -> None:
        spec = kwargs.pop(self.partner_keyword, self.default_partner)
        super().__init__(num_envs=num_envs, max_episode_steps=max_episode_steps,
                         render_mode=render_mode, params=params, **kwargs)
        self.partner = make_partner(spec, self, self.partner_keyword)
        self._batched = self.partner is not None and _acts_on_batches(self.partner)

    @property
    def partner_observations(self) -> np.ndarray:
        """A copy of the partners' current observations ``(N, obs_dim)``."""
        return self._batch.records["partner_obs"].copy()

    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        result = super().reset(seed=seed, options=options)
        if self.partner is not None:
            self.partner.reset()
        return result

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                          dict[str, Any]]:
        if self.partner is None:
            raise ValueError(f"this env has no {self.partner_keyword}: use step_both")
        if not self._reset_called:
            raise ResetNeeded("call reset() before step()")
        actions = checked_actions(actions, self.num_envs)  # refused before the partner acts
        obs = self._batch.records["partner_obs"]
        if self._batched:
            partner_actions = self.partner.act(obs.copy())
        else:
            partner_actions = np.stack([np.asarray(self.partner.act(o), dtype=np.float64)
                                        for o in obs])
        return self.step_both(actions, partner_actions)

    def step_both(self, actions: Any, partner_actions: Any
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One step of every env with both players' actions given."""
        if not self._reset_called:
            raise ResetNeeded("call reset() before step()")
        return _step_with_partner_actions(self._batch.records, super().step, actions,
                                          checked_player_actions(partner_actions,
                                                                 self.num_envs))
