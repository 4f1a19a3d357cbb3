"""Bring your own controller: what the benchmark accepts as one, and how it is built.

:func:`build_controller` turns any of these into an object with ``act(obs)``
and ``reset()``, given the (nominal) env it is built for:

* an object with ``act(obs)`` (``reset()`` optional: none means a no-op);
* a class: ``Cls.from_env(env)`` when it has that classmethod, ``Cls(env)``
  when its constructor takes one required argument, ``Cls()`` otherwise;
* a function whose first parameter is named ``env``: a factory, called as
  ``f(env)``; what it returns is built again by these rules;
* any other callable: a policy ``obs -> action`` (memoryless, no-op reset);
* a string: ``"package.module:Name"`` (imported, then the rules above),
  or the name of a built-in controller (:data:`BUILTIN`): ``zero``,
  ``random``, ``pd``, ``lqr``, ``game_ai``, ``game_ai_game_tilt``, ``mpc`` (the
  IPOPT MPC), ``mpc_rti`` (the real-time-iteration MPC, horizon 10),
  ``mpc_rti_h20`` (the same, horizon 20).

Built-in controllers act in normalized actions (the protocols' envs take
``[-1, 1]`` actions).
"""

from __future__ import annotations

import importlib
import inspect
import re
from collections.abc import Callable
from typing import Any

import numpy as np

from ..controllers.registry import CONTROLLERS

#: the built-in controllers by name: the package's one map of names
#: (:data:`drubble_gym.controllers.registry.CONTROLLERS`)
BUILTIN = CONTROLLERS

__all__ = ["BUILTIN", "build_controller", "controller_name", "import_object", "safe_name"]


class _Callable:
    """A plain ``obs -> action`` callable as a controller."""

    def __init__(self, fn: Callable[[np.ndarray], Any]) -> None:
        self.fn = fn
        self.name = getattr(fn, "__name__", type(fn).__name__)

    def reset(self) -> None:
        """A plain callable keeps no state."""

    def act(self, obs: np.ndarray) -> Any:
        return self.fn(obs)

    def __repr__(self) -> str:
        return f"callable {self.fn!r}"


class _NoReset:
    """An object with ``act`` but no ``reset``."""

    def __init__(self, controller: Any) -> None:
        self.controller = controller
        self.name = getattr(controller, "name", type(controller).__name__)

    def reset(self) -> None:
        """The wrapped controller has no ``reset``."""

    def act(self, obs: np.ndarray) -> Any:
        return self.controller.act(obs)


def import_object(spec: str) -> Any:
    """The object named by ``"package.module:Name"`` (``Name`` may be dotted).

    Raises ``ValueError`` naming the spec when the module or the name is missing.
    """
    if not isinstance(spec, str) or spec.count(":") != 1:
        raise ValueError(f"a controller spec is 'package.module:Name', got {spec!r}")
    module_name, attr = spec.split(":")
    if not module_name or not attr:
        raise ValueError(f"a controller spec is 'package.module:Name', got {spec!r}")
    try:
        obj = importlib.import_module(module_name)
    except ImportError as exc:
        raise ValueError(f"cannot import {module_name!r} for controller {spec!r}: {exc}") from exc
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise ValueError(f"module {module_name!r} has no {attr!r} "
                             f"(controller {spec!r})") from None
    return obj


def _required_positional(fn: Callable) -> int:
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):
        return 0
    return sum(1 for p in sig.parameters.values()
               if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)
               and p.default is p.empty)


def _first_parameter(fn: Callable) -> str | None:
    try:
        params = list(inspect.signature(fn).parameters)
    except (TypeError, ValueError):
        return None
    return params[0] if params else None


def build_controller(obj: Any, env: Any, _depth: int = 0) -> Any:
    """A controller (``act``, ``reset``) from ``obj`` for ``env`` (module docstring).

    Raises ``TypeError`` for an object that is none of the accepted kinds and
    ``ValueError`` for an unknown built-in name or a spec that does not import.
    """
    if _depth > 3:
        raise TypeError(f"a controller factory returned factories {_depth} levels deep: {obj!r}")
    if isinstance(obj, str):
        if ":" not in obj:
            if obj not in BUILTIN:
                raise ValueError(f"unknown built-in controller {obj!r}; built-in: "
                                 f"{', '.join(BUILTIN)}; or give 'package.module:Name'")
            return build_controller(BUILTIN[obj](env), env, _depth + 1)
        return build_controller(import_object(obj), env, _depth + 1)
    if inspect.isclass(obj):
        if callable(getattr(obj, "from_env", None)):
            made = obj.from_env(env)
        elif _required_positional(obj) >= 1:
            made = obj(env)
        else:
            made = obj()
        if not hasattr(made, "act"):
            raise TypeError(f"class {obj.__qualname__} made an object without act(obs): {made!r}")
        return build_controller(made, env, _depth + 1)
    if hasattr(obj, "act"):
        if not callable(obj.act):
            raise TypeError(f"{obj!r}.act is not callable")
        return obj if callable(getattr(obj, "reset", None)) else _NoReset(obj)
    if callable(obj):
        if _first_parameter(obj) == "env":
            return build_controller(obj(env), env, _depth + 1)
        return _Callable(obj)
    raise TypeError(f"not a controller: {obj!r} (give an object with act(obs), a class, "
                    "a factory f(env), a callable obs -> action, or 'package.module:Name')")


def controller_name(obj: Any) -> str:
    """A short row name for ``obj``: a built-in's name, a spec's last part, else a
    ``name`` attribute or the type's name."""
    if isinstance(obj, str):
        return obj.split(":")[-1].split(".")[-1] if ":" in obj else obj
    name = getattr(obj, "name", None)
    if isinstance(name, str) and name:
        return name
    return getattr(obj, "__name__", type(obj).__name__)


def safe_name(name: str) -> str:
    """``name`` reduced to letters, digits, ``.``, ``_`` and ``-`` (a file-name part)."""
    text = re.sub(r"[^A-Za-z0-9._-]+", "_", str(name)).strip("._")
    if not text:
        raise ValueError(f"controller name {name!r} has no usable character")
    return text
