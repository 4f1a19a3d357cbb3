"""Portable policies: a trained policy in one ``.npz`` file, run with numpy alone.

A portable policy file holds everything needed to compute a trained policy's
deterministic action (its mean) from an observation: the weights, the
observation statistics it was trained with and the rules applied around the
network. :class:`PortablePolicy` loads and runs it without torch,
Stable-Baselines3, Ray or the repository's ``train`` package; ``python -m
train.policies.export RUN`` writes it (``policy.npz`` in the run folder).

The action for an observation ``o`` (the env's, ``(obs_dim,)``) is computed as the
torch policy computes it, in the same precision at each step. A policy trained with
an observation history of ``k`` steps (``observation_history``; the network's input
is :class:`~drubble_gym.wrappers.ObservationHistory`'s stacked observation) first
stacks ``o`` with the observations and its own actions since ``reset()``
(:class:`~drubble_gym.wrappers.ControllerHistory`); ``o`` below is then that
stacked observation. Such a policy, and a recurrent one, acts on one env at a time.

1. ``x = float32(o)`` (the torch policies' trainers see float32 observations),
   with the entries of ``fixed_observation`` (index -> value) set to their values
   (a Volley policy trained on one-point games sees the score 0 : 0 always,
   :func:`~drubble_gym.controllers.run_files.fixed_observation`);
2. with normalization, in float64 as the trainer's filter computes it: ``u =
   clip((x - mean) / scale, -clip, clip)``, where ``scale`` is ``sqrt(var +
   epsilon)`` (SB3's ``VecNormalize``) or ``sqrt(var) + epsilon`` (RLlib's
   ``MeanStdFilter``) and no clip when ``clip`` is null; an entry whose variance is
   at most ``epsilon`` never varied in training and is held at its mean (``u = 0``,
   :func:`held_entries`); without normalization ``u = x``; then ``u`` is rounded to
   float32, the network's input;
3. with a mirror, its input ``m = M u + c`` in float32 (``M``, ``c`` act on the
   network's input, after the clip);
   with LSTM layers (a recurrent policy, sb3-contrib's ``RecurrentPPO``), each layer in
   order in float32 as ``torch.nn.LSTM`` computes one step: ``z = W_ih u + b_ih + W_hh
   h + b_hh`` cut into four parts ``i, f, g, o``, ``c <- sigmoid(f) * c + sigmoid(i) *
   tanh(g)``, ``h <- sigmoid(o) * tanh(c)``, ``u <- h`` (the next layer's input); its
   ``(h, c)`` are the policy's state, zeros after ``reset()`` (an episode's start);
4. the network ``f`` in float32: ``h <- activation(W h + b)`` for each layer in
   order; with a mirror ``y = (f(u) + S f(m)) / 2`` (``S`` on its output), else
   ``y = f(u)``;
5. ``squash: tanh``: ``y <- tanh(y)``;
6. ``output``: ``clip`` clips ``y`` to ``[output_low, output_high]``,
   ``rescale`` maps ``[-1, 1]`` linearly onto ``[action_low, action_high]``
   (SB3's ``unscale_action``), ``none`` leaves it;
7. ``residual: lqr``: ``y <- clip(lqr(o) + residual_scale * y, action_low,
   action_high)``, ``lqr`` the :class:`~drubble_gym.controllers.LQRController`
   of ``gymnasium.make(env_id, **env_kwargs)``;
8. the action is ``float32(y)``.

Steps 5 to 7 run in float64 on the float32 ``y`` except for the plain clip, which
runs in float32 as SB3's does. An exported policy so rounds its input where the
torch policy rounds it and computes its network in the same precision; what is
left between the two is the order in which the BLAS libraries (torch's and
numpy's) add up each layer's products and their float32 ``tanh``.

File format (version 1; version 2, :data:`FORMAT_VERSION`, for a policy with LSTM
layers, which a reader of version 1 refuses): a zip of ``.npy`` arrays
(``numpy.savez``, read with ``allow_pickle=False``). ``metadata`` is a 0-d string
array holding JSON:
``format`` (:data:`FORMAT`), ``format_version``, ``env_id``, ``env_kwargs``,
``observation_shape``, ``action_shape``, ``layers`` (one ``{"activation": name}`` per
layer, in order; activations :data:`ACTIVATIONS`), ``normalization`` (null or
``{"epsilon", "clip", "scale"}``, ``scale`` one of :data:`SCALE_RULES`), ``mirror``
(bool), ``squash``, ``output``, ``residual`` (null or :data:`RESIDUAL_BASES`),
``residual_scale``, ``fixed_observation`` (``{"index": value}``, optional),
``observation_history`` (steps, 0 or absent for none), ``lstm`` (version 2: one
``{"hidden_size": n}`` per LSTM layer, in order) and ``provenance`` (free-form:
command, commit, metrics, source files). The other entries are float64 arrays:
``layer_<i>_weight`` ``(out, in)`` and ``layer_<i>_bias`` ``(out,)``;
``observation_low``/``high`` and ``action_low``/``high``; ``output_low``/``high`` (for
``output: clip``); ``obs_mean``/``obs_var`` (with normalization);
``mirror_observation_matrix`` ``(obs_dim, obs_dim)``, ``mirror_observation_offset``
``(obs_dim,)`` and ``mirror_action_matrix`` ``(act_dim, act_dim)`` (with a mirror);
``lstm_<i>_weight_ih`` ``(4 n, in)``, ``lstm_<i>_weight_hh`` ``(4 n, n)``,
``lstm_<i>_bias_ih`` and ``lstm_<i>_bias_hh`` ``(4 n,)`` (torch's gate order ``i, f,
g, o``) for each LSTM layer. A
torch policy's weights are float32 values, held exactly; the network computes with
every array rounded to float32.

One state at a time, :meth:`PortablePolicy.act` runs on float32 buffers and
matrices prepared when the policy is built (each step one numpy call): the bias
rides in each matrix (a constant 1 beside each layer's input); a mirror's two
branches sit in one buffer per hidden layer, their outputs side by side so that
the activation is one call; the first layer acts on both branches' inputs at once
(a block-diagonal matrix), each middle layer on each branch as a matrix-vector
product of its own (a two-row matrix product costs BLAS about twice as much), and
the last on both branches' outputs, the averaging with ``S`` folded in. A batch of
observations ``(n, obs_dim)`` goes through the same matrices as matrix products. An
LSTM layer's step is one float32 product of ``[u, h, 1]`` with ``[W_ih^T; W_hh^T;
b_ih + b_hh]``; its new state is kept only when the action is finite.
"""

from __future__ import annotations

import hashlib
import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..atomic import atomic_write
from ..wrappers import ControllerHistory
from .base import BaseController
from .run_files import POLICY_FILES

__all__ = ["ACTIVATIONS", "FORMAT", "FORMAT_VERSION", "RUN_POLICY_FILES", "LSTMLayer", "Layer",
           "Mirror", "Normalization", "PolicySpec", "PortablePolicy", "file_digest",
           "load_spec", "save_spec", "stale_sources"]

FORMAT = "drubble_gym.portable_policy"
#: the newest format version, written for a policy with LSTM layers (any other is written
#: as version 1, which readers before the LSTM read too)
FORMAT_VERSION = 2
#: the versions this module reads
READ_VERSIONS = (1, 2)
ACTIVATIONS = ("identity", "tanh", "relu", "elu")
SCALE_RULES = ("sqrt(var+epsilon)", "sqrt(var)+epsilon")


def held_entries(var: np.ndarray, epsilon: float) -> np.ndarray:
    """Which observation entries a normalized policy holds at their training mean
    (``u = 0``): those whose training variance is at most ``epsilon``. Such an entry
    was constant in training, so the network learned nothing about its values; divided
    by ``sqrt(var + epsilon)`` any other value would reach the network as ``±clip``
    (Volley's score, always 0 : 0 in one-point games, would read as 10)."""
    return np.asarray(var) <= epsilon
SQUASHES = ("none", "tanh")
OUTPUTS = ("clip", "rescale", "none")
RESIDUAL_BASES = ("lqr",)
#: a run folder's portable policy files, by policy (the final one, the best kept)
#: a run folder's portable files (``drubble_gym.controllers.run_files``)
RUN_POLICY_FILES = POLICY_FILES


def _array(value: Any, name: str, shape: tuple[int, ...] | None = None,
           finite: bool = True) -> np.ndarray:
    """``value`` as a float64 array, checked for its shape and (by default) finiteness."""
    try:
        a = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be numbers, got {type(value).__name__}: {exc}") from None
    if shape is not None and a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    if finite and not np.all(np.isfinite(a)):
        raise ValueError(f"{name} holds non-finite values")
    return a


@dataclass
class Layer:
    """One dense layer ``activation(weight @ h + bias)``; ``weight`` is ``(out, in)``."""

    weight: np.ndarray
    bias: np.ndarray
    activation: str = "identity"

    def __post_init__(self) -> None:
        self.weight = _array(self.weight, "a layer's weight")
        if self.weight.ndim != 2:
            raise ValueError(f"a layer's weight must be (out, in), got shape {self.weight.shape}")
        self.bias = _array(self.bias, "a layer's bias", (self.weight.shape[0],))
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"unknown activation {self.activation!r}; known: {ACTIVATIONS}")


@dataclass
class LSTMLayer:
    """One ``torch.nn.LSTM`` layer: ``weight_ih`` ``(4 n, in)``, ``weight_hh`` ``(4 n, n)``
    and the biases ``(4 n,)``, the gates in torch's order ``i, f, g, o``."""

    weight_ih: np.ndarray
    weight_hh: np.ndarray
    bias_ih: np.ndarray
    bias_hh: np.ndarray

    def __post_init__(self) -> None:
        self.weight_ih = _array(self.weight_ih, "an LSTM layer's weight_ih")
        rows = self.weight_ih.shape[0] if self.weight_ih.ndim == 2 else 0
        if self.weight_ih.ndim != 2 or rows == 0 or rows % 4:
            raise ValueError(f"an LSTM layer's weight_ih must be (4 n, in), got shape "
                             f"{self.weight_ih.shape}")
        n = rows // 4
        self.weight_hh = _array(self.weight_hh, "an LSTM layer's weight_hh", (rows, n))
        self.bias_ih = _array(self.bias_ih, "an LSTM layer's bias_ih", (rows,))
        self.bias_hh = _array(self.bias_hh, "an LSTM layer's bias_hh", (rows,))

    @property
    def hidden_size(self) -> int:
        return int(self.weight_hh.shape[1])

    @property
    def input_size(self) -> int:
        return int(self.weight_ih.shape[1])


@dataclass
class Normalization:
    """Observation statistics: ``u = clip((x - mean) / scale, -clip, clip)``."""

    mean: np.ndarray
    var: np.ndarray
    epsilon: float = 1e-8
    clip: float | None = 10.0
    scale_rule: str = "sqrt(var+epsilon)"

    def __post_init__(self) -> None:
        self.mean = _array(self.mean, "obs_mean")
        self.var = _array(self.var, "obs_var", self.mean.shape)
        if np.any(self.var < 0):
            raise ValueError("obs_var must not be negative")
        if not (np.isfinite(self.epsilon) and self.epsilon >= 0):
            raise ValueError(f"epsilon must be finite and >= 0, got {self.epsilon!r}")
        self.epsilon = float(self.epsilon)
        if self.clip is not None:
            if not (np.isfinite(self.clip) and self.clip > 0):
                raise ValueError(f"clip must be positive and finite (or None), got {self.clip!r}")
            self.clip = float(self.clip)
        if self.scale_rule not in SCALE_RULES:
            raise ValueError(f"unknown scale rule {self.scale_rule!r}; known: {SCALE_RULES}")
        if not np.all(self.scale() > 0):
            raise ValueError("the normalization's scale must be positive")

    def held(self) -> np.ndarray:
        """The entries held at their mean (:func:`held_entries`)."""
        return held_entries(self.var, self.epsilon)

    def scale(self) -> np.ndarray:
        """The divisor of ``x - mean``."""
        if self.scale_rule == "sqrt(var+epsilon)":
            return np.sqrt(self.var + self.epsilon)
        return np.sqrt(self.var) + self.epsilon


@dataclass
class Mirror:
    """A mirror symmetry: the action is ``(f(u) + S f(M u + c)) / 2``."""

    observation_matrix: np.ndarray
    observation_offset: np.ndarray
    action_matrix: np.ndarray

    def __post_init__(self) -> None:
        self.observation_matrix = _array(self.observation_matrix, "mirror_observation_matrix")
        n = self.observation_matrix.shape[0] if self.observation_matrix.ndim == 2 else -1
        if self.observation_matrix.shape != (n, n):
            raise ValueError("mirror_observation_matrix must be square, got shape "
                             f"{self.observation_matrix.shape}")
        self.observation_offset = _array(self.observation_offset, "mirror_observation_offset",
                                         (n,))
        self.action_matrix = _array(self.action_matrix, "mirror_action_matrix")
        m = self.action_matrix.shape[0] if self.action_matrix.ndim == 2 else -1
        if self.action_matrix.shape != (m, m):
            raise ValueError(f"mirror_action_matrix must be square, got shape "
                             f"{self.action_matrix.shape}")


@dataclass
class PolicySpec:
    """Everything a portable policy file holds (see the module docstring)."""

    env_id: str
    observation_low: np.ndarray
    observation_high: np.ndarray
    action_low: np.ndarray
    action_high: np.ndarray
    layers: list[Layer]
    normalization: Normalization | None = None
    mirror: Mirror | None = None
    squash: str = "none"
    output: str = "clip"
    output_low: np.ndarray | None = None
    output_high: np.ndarray | None = None
    residual: str | None = None
    residual_scale: float = 1.0
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    provenance: dict[str, Any] = field(default_factory=dict)
    fixed_observation: dict[int, float] = field(default_factory=dict)
    #: the steps of observations and actions the network sees (0: the observation alone)
    observation_history: int = 0
    #: LSTM layers between the normalized observation and ``layers`` (none: no state)
    lstm: list[LSTMLayer] = field(default_factory=list)

    def __post_init__(self) -> None:
        if not isinstance(self.env_id, str) or not self.env_id:
            raise ValueError(f"env_id must be a non-empty string, got {self.env_id!r}")
        self.observation_low = _array(self.observation_low, "observation_low", finite=False)
        self.observation_high = _array(self.observation_high, "observation_high",
                                       self.observation_low.shape, finite=False)
        self.action_low = _array(self.action_low, "action_low")
        self.action_high = _array(self.action_high, "action_high", self.action_low.shape)
        if self.observation_low.ndim != 1 or self.action_low.ndim != 1:
            raise ValueError("portable policies take flat observations and actions, got shapes "
                             f"{self.observation_low.shape} and {self.action_low.shape}")
        if not np.all(self.action_low <= self.action_high):
            raise ValueError("action_low must not exceed action_high")
        self._check_layers()
        self._check_parts()
        self._check_output()

    @property
    def obs_dim(self) -> int:
        return int(self.observation_low.shape[0])

    @property
    def act_dim(self) -> int:
        return int(self.action_low.shape[0])

    @property
    def network_inputs(self) -> int:
        """The width of the dense layers' input: the last LSTM layer's state, else the
        observation's."""
        return self.lstm[-1].hidden_size if self.lstm else self.obs_dim

    @property
    def env_obs_dim(self) -> int:
        """The env's observation size (``obs_dim`` less the history's other entries)."""
        k = self.observation_history
        return self.obs_dim if not k else self.obs_dim // k - self.act_dim

    def _check_layers(self) -> None:
        if not self.layers or not all(isinstance(layer, Layer) for layer in self.layers):
            raise ValueError("a policy needs at least one Layer")
        if not isinstance(self.lstm, list) or not all(
                isinstance(layer, LSTMLayer) for layer in self.lstm):
            raise ValueError("lstm must be a list of LSTMLayer")
        width = self.obs_dim
        for i, layer in enumerate(self.lstm):
            if layer.input_size != width:
                raise ValueError(f"LSTM layer {i} takes {layer.input_size} inputs, the one "
                                 f"before gives {width}")
            width = layer.hidden_size
        for i, layer in enumerate(self.layers):
            if layer.weight.shape[1] != width:
                raise ValueError(f"layer {i} takes {layer.weight.shape[1]} inputs, "
                                 f"the one before gives {width}")
            width = layer.weight.shape[0]
        if width != self.act_dim:
            raise ValueError(f"the last layer gives {width} outputs, the action has "
                             f"{self.act_dim}")

    def _check_parts(self) -> None:
        fixed = {}
        for index, value in dict(self.fixed_observation).items():
            if not (float(index).is_integer() and 0 <= int(index) < self.obs_dim
                    and np.isfinite(value)):
                raise ValueError(f"fixed_observation must map entries 0..{self.obs_dim - 1} "
                                 f"to finite values, got {index!r}: {value!r}")
            fixed[int(index)] = float(value)
        self.fixed_observation = fixed
        k = self.observation_history
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 0:
            raise ValueError(f"observation_history must be an integer >= 0, got {k!r}")
        self.observation_history = int(k)
        if k and (self.obs_dim % k or self.obs_dim // k <= self.act_dim):
            raise ValueError(f"a history of {k} steps does not fit an input of {self.obs_dim} "
                             f"entries and {self.act_dim} actions")
        if k and self.residual is not None:
            raise ValueError("a residual policy takes the env's own observation, not a history")
        if self.normalization is not None and self.normalization.mean.shape != (self.obs_dim,):
            raise ValueError(f"obs_mean must have shape ({self.obs_dim},), got "
                             f"{self.normalization.mean.shape}")
        if self.mirror is not None and self.lstm:
            raise ValueError("a mirror acts on the network's input: it does not combine with "
                             "LSTM layers")
        if self.mirror is not None:
            if (self.mirror.observation_matrix.shape[0] != self.obs_dim
                    or self.mirror.action_matrix.shape[0] != self.act_dim):
                raise ValueError("the mirror's matrices do not fit the observation and action")
            if self.layers[-1].activation != "identity":
                raise ValueError("a mirror averages the network's outputs: its last layer "
                                 f"must be linear, not {self.layers[-1].activation}")
        if self.residual is not None and self.residual not in RESIDUAL_BASES:
            raise ValueError(f"unknown residual base {self.residual!r}; known: {RESIDUAL_BASES}")
        if not (np.isfinite(self.residual_scale) and self.residual_scale > 0):
            raise ValueError(f"residual_scale must be positive, got {self.residual_scale!r}")
        if not isinstance(self.env_kwargs, dict) or not isinstance(self.provenance, dict):
            raise ValueError("env_kwargs and provenance must be mappings")

    def _check_output(self) -> None:
        if self.squash not in SQUASHES:
            raise ValueError(f"unknown squash {self.squash!r}; known: {SQUASHES}")
        if self.output not in OUTPUTS:
            raise ValueError(f"unknown output rule {self.output!r}; known: {OUTPUTS}")
        if self.output == "clip":
            shape = (self.act_dim,)
            low = self.action_low if self.output_low is None else self.output_low
            high = self.action_high if self.output_high is None else self.output_high
            self.output_low = _array(low, "output_low", shape)
            self.output_high = _array(high, "output_high", shape)
        else:
            self.output_low = self.output_high = None

    def metadata(self) -> dict[str, Any]:
        """The JSON entry of the file."""
        norm = self.normalization
        return {
            "format": FORMAT, "format_version": FORMAT_VERSION if self.lstm else 1,
            "env_id": self.env_id, "env_kwargs": self.env_kwargs,
            "observation_shape": [self.obs_dim], "action_shape": [self.act_dim],
            "layers": [{"activation": layer.activation} for layer in self.layers],
            "normalization": None if norm is None else {
                "epsilon": norm.epsilon, "clip": norm.clip, "scale": norm.scale_rule},
            "mirror": self.mirror is not None, "squash": self.squash, "output": self.output,
            "residual": self.residual, "residual_scale": float(self.residual_scale),
            "fixed_observation": {str(i): v for i, v in sorted(self.fixed_observation.items())},
            "observation_history": self.observation_history,
            **({"lstm": [{"hidden_size": layer.hidden_size} for layer in self.lstm]}
               if self.lstm else {}),
            "provenance": self.provenance,
        }

    def arrays(self) -> dict[str, np.ndarray]:
        """The file's arrays, ``metadata`` included."""
        out = {"metadata": np.array(json.dumps(self.metadata(), sort_keys=True)),
               "observation_low": self.observation_low, "observation_high": self.observation_high,
               "action_low": self.action_low, "action_high": self.action_high}
        for i, layer in enumerate(self.layers):
            out[f"layer_{i}_weight"], out[f"layer_{i}_bias"] = layer.weight, layer.bias
        for i, layer in enumerate(self.lstm):
            for name in ("weight_ih", "weight_hh", "bias_ih", "bias_hh"):
                out[f"lstm_{i}_{name}"] = getattr(layer, name)
        if self.output_low is not None:
            out["output_low"], out["output_high"] = self.output_low, self.output_high
        if self.normalization is not None:
            out["obs_mean"], out["obs_var"] = self.normalization.mean, self.normalization.var
        if self.mirror is not None:
            out["mirror_observation_matrix"] = self.mirror.observation_matrix
            out["mirror_observation_offset"] = self.mirror.observation_offset
            out["mirror_action_matrix"] = self.mirror.action_matrix
        return out


def save_spec(spec: PolicySpec, path: str | Path) -> Path:
    """Write ``spec`` to ``path`` atomically: the file is complete or untouched."""
    path = Path(path)
    if path.suffix != ".npz":
        raise ValueError(f"a portable policy file ends in .npz, got {path.name!r}")
    arrays = spec.arrays()

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)

    return atomic_write(path, write)


def _read_arrays(path: Path) -> dict[str, np.ndarray]:
    if not path.is_file():
        raise FileNotFoundError(f"portable policy file not found: {path}")
    try:
        with np.load(path, allow_pickle=False) as data:
            return {name: data[name] for name in data.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as exc:
        raise ValueError(f"{path} is not a readable portable policy file: {exc}") from None


def _read_metadata(arrays: dict[str, np.ndarray], path: Path) -> dict[str, Any]:
    if "metadata" not in arrays:
        raise ValueError(f"{path} is not a portable policy file (no metadata entry)")
    try:
        meta = json.loads(str(arrays["metadata"][()]))
    except (ValueError, TypeError, IndexError) as exc:
        raise ValueError(f"{path}: its metadata is not JSON: {exc}") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise ValueError(f"{path} is not a portable policy file (format "
                         f"{meta.get('format') if isinstance(meta, dict) else meta!r})")
    if meta.get("format_version") not in READ_VERSIONS:
        raise ValueError(f"{path} has format version {meta.get('format_version')!r}; this "
                         f"drubble_gym reads versions {', '.join(map(str, READ_VERSIONS))}: "
                         f"export the run again")
    if meta.get("lstm") and meta["format_version"] < 2:
        raise ValueError(f"{path}: LSTM layers in a file of format version 1")
    return meta


def _spec_from(meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> PolicySpec:
    norm = meta["normalization"]
    layers = [Layer(arrays[f"layer_{i}_weight"], arrays[f"layer_{i}_bias"], entry["activation"])
              for i, entry in enumerate(meta["layers"])]
    return PolicySpec(
        env_id=meta["env_id"], env_kwargs=dict(meta.get("env_kwargs") or {}),
        observation_low=arrays["observation_low"], observation_high=arrays["observation_high"],
        action_low=arrays["action_low"], action_high=arrays["action_high"], layers=layers,
        normalization=None if norm is None else Normalization(
            arrays["obs_mean"], arrays["obs_var"], norm["epsilon"], norm["clip"], norm["scale"]),
        mirror=None if not meta["mirror"] else Mirror(
            arrays["mirror_observation_matrix"], arrays["mirror_observation_offset"],
            arrays["mirror_action_matrix"]),
        squash=meta["squash"], output=meta["output"],
        output_low=arrays.get("output_low"), output_high=arrays.get("output_high"),
        residual=meta["residual"], residual_scale=meta["residual_scale"],
        fixed_observation={int(i): v for i, v in (meta.get("fixed_observation") or {}).items()},
        observation_history=int(meta.get("observation_history") or 0),
        lstm=[LSTMLayer(*(arrays[f"lstm_{i}_{name}"] for name in
                          ("weight_ih", "weight_hh", "bias_ih", "bias_hh")))
              for i in range(len(meta.get("lstm") or []))],
        provenance=dict(meta.get("provenance") or {}))


def load_spec(path: str | Path) -> PolicySpec:
    """Read a portable policy file. ``FileNotFoundError`` for a missing file,
    ``ValueError`` naming the file for a corrupt one, another format or version,
    or arrays that do not fit together."""
    path = Path(path)
    arrays = _read_arrays(path)
    meta = _read_metadata(arrays, path)
    try:
        return _spec_from(meta, arrays)
    except (KeyError, TypeError) as exc:
        raise ValueError(f"{path}: an entry is missing or malformed: {exc!r}") from None
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


def file_digest(path: str | Path) -> str:
    """The SHA-256 of a file's bytes, as hex."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def stale_sources(spec: PolicySpec, folder: str | Path) -> list[str]:
    """The files of ``spec.provenance["source_files"]`` (paths relative to ``folder``,
    each with the SHA-256 it had when exported) that are in ``folder`` now with other
    bytes: the policy was exported from an older model. A missing file is not stale."""
    sources = spec.provenance.get("source_files") or {}
    stale = []
    for name, digest in sorted(sources.items()):
        path = Path(folder) / name
        if path.is_file() and file_digest(path) != digest:
            stale.append(name)
    return stale


def _activate(name: str, h: np.ndarray) -> None:
    """Apply an activation in place."""
    if name == "tanh":
        np.tanh(h, out=h)
    elif name == "relu":
        np.maximum(h, 0.0, out=h)
    elif name == "elu":
        h[...] = np.where(h > 0.0, h, np.expm1(np.minimum(h, 0.0)))


def _augmented(weight: np.ndarray, bias: np.ndarray) -> np.ndarray:
    """``[[W^T], [b]]`` (in + 1, out): ``[h, 1] @ A = W h + b``."""
    return np.ascontiguousarray(np.vstack([weight.T, bias[None, :]]))


@dataclass(frozen=True)
class InputStage:
    """Steps 1 to 3 of the module docstring as arrays: ``u = float32(clip((x - mean) /
    scale + constant))``, then the mirror's ``m = float32(u * mirror_diagonal (or u @
    mirror_matrix) + mirror_offset)``. A held or fixed entry has ``scale`` inf (its
    quotient is 0) and a fixed one its normalized value in ``constant`` (None when no
    entry is fixed); ``clip`` is None without a clip. Everything but ``u`` is float64,
    the mirror's arrays float32 (None without a mirror)."""

    mean: np.ndarray
    scale: np.ndarray
    constant: np.ndarray | None
    clip: float | None
    mirror_diagonal: np.ndarray | None
    mirror_matrix: np.ndarray | None
    mirror_offset: np.ndarray | None


def _input_stage(spec: PolicySpec) -> InputStage:
    """The input stage of ``spec`` (see :class:`InputStage`)."""
    n, norm = spec.obs_dim, spec.normalization
    if norm is None:
        mean, scale, held, clip = np.zeros(n), np.ones(n), np.zeros(n, dtype=bool), None
    else:
        mean, scale, held, clip = norm.mean, norm.scale(), norm.held(), norm.clip
    constant = np.zeros(n)
    for index, value in spec.fixed_observation.items():
        u = 0.0 if held[index] else (value - mean[index]) / scale[index]
        constant[index] = u if clip is None else min(max(u, -clip), clip)
    frozen = held.copy()
    frozen[list(spec.fixed_observation)] = True
    diagonal = matrix = offset = None
    if spec.mirror is not None:
        m = spec.mirror.observation_matrix
        offset = spec.mirror.observation_offset.astype(np.float32)
        if np.array_equal(m, np.diag(np.diag(m))):
            diagonal = np.diag(m).astype(np.float32)
        else:
            matrix = np.ascontiguousarray(m.T, dtype=np.float32)
    return InputStage(mean=mean.copy(), scale=np.where(frozen, np.inf, scale),
                      constant=constant if spec.fixed_observation else None, clip=clip,
                      mirror_diagonal=diagonal, mirror_matrix=matrix, mirror_offset=offset)


def _hidden_slices(width: int, branches: int) -> tuple[slice, list[slice], list[slice]]:
    """A hidden layer's float32 buffer: ``[h, 1]`` for one branch, ``[1, h, h', 1]`` for
    a mirror's two (the branches' outputs side by side, so that the activation acts on
    one contiguous block). Returns the slices of its outputs (all branches), of each
    branch's input to the next layer (its outputs and a 1) and of each branch's outputs."""
    if branches == 1:
        return slice(0, width), [slice(0, width + 1)], [slice(0, width)]
    return (slice(1, 2 * width + 1), [slice(0, width + 1), slice(width + 1, 2 * width + 2)],
            [slice(1, width + 1), slice(width + 1, 2 * width + 1)])


def _branch_matrices(layer: Layer, branches: int) -> list[np.ndarray]:
    """A middle layer's float32 matrix for each branch's input of :func:`_hidden_slices`:
    the bias row first for the first of two branches (``[1, h]``), last otherwise."""
    weight, bias = layer.weight.T, layer.bias[None, :]
    last = np.vstack([weight, bias]).astype(np.float32)
    if branches == 1:
        return [last]
    return [np.ascontiguousarray(np.vstack([bias, weight]), dtype=np.float32), last]


def _first_matrix(layer: Layer, branches: int) -> np.ndarray:
    """The first hidden layer on the whole input buffer ``(branches, obs_dim + 1)`` (each
    row ``[u, 1]``), giving the whole next buffer (:func:`_hidden_slices`), its 1s
    included (columns of zero weights whose bias is 1)."""
    n, width = layer.weight.shape[1], layer.weight.shape[0]
    augmented = _augmented(layer.weight, layer.bias)
    _, _, outputs = _hidden_slices(width, branches)
    ones = [width] if branches == 1 else [0, 2 * width + 1]  # the 1s of the next buffer
    matrix = np.zeros((branches * (n + 1), branches * (width + 1)))
    for i in range(branches):
        bias_row = (i + 1) * (n + 1) - 1
        matrix[bias_row - n:bias_row + 1, outputs[i]] = augmented
        matrix[bias_row, ones[i]] = 1.0
    return np.ascontiguousarray(matrix, dtype=np.float32)


def _last_matrix(layer: Layer, mirror: Mirror | None, branches: int,
                 on_input: bool) -> np.ndarray:
    """The last layer on the whole buffer before it: the input buffer (``on_input``,
    rows ``[u, 1]``) or a hidden one (:func:`_hidden_slices`); with a mirror the
    branches' outputs averaged, ``(y + S y') / 2``."""
    plain = _augmented(layer.weight, layer.bias)
    if branches == 1:
        return plain.astype(np.float32)
    s = mirror.action_matrix
    mirrored = _augmented(s @ layer.weight, s @ layer.bias)
    if not on_input:  # [1, h, h', 1]: the first branch's bias row first
        plain = np.vstack([plain[-1:], plain[:-1]])
    return np.ascontiguousarray(0.5 * np.vstack([plain, mirrored]), dtype=np.float32)


def _network_matrices(spec: PolicySpec, branches: int) -> list[Any]:
    """The float32 matrices of the network's layers, in order (module docstring): the
    first and last a matrix each, a middle one a list of one per branch."""
    layers = spec.layers
    last = _last_matrix(layers[-1], spec.mirror, branches, on_input=len(layers) == 1)
    if len(layers) == 1:
        return [last]
    middle = [_branch_matrices(layer, branches) for layer in layers[1:-1]]
    return [_first_matrix(layers[0], branches), *middle, last]


@dataclass
class _LSTMStep:
    """One LSTM layer's float32 arrays in :class:`PortablePolicy`: its matrix, its input
    buffer ``[u, h, 1]`` (``size`` entries of ``u``), its state ``(h, c)``, the scratch of
    the next state and of the gates ``z``."""

    matrix: np.ndarray
    input: np.ndarray
    size: int
    hidden: int
    h: np.ndarray
    c: np.ndarray
    h_next: np.ndarray
    c_next: np.ndarray
    z: np.ndarray


def _sigmoid(x: np.ndarray) -> None:
    """``1 / (1 + exp(-x))`` in place, in ``x``'s precision (0 where ``exp`` overflows)."""
    np.negative(x, out=x)
    with np.errstate(over="ignore"):
        np.exp(x, out=x)
    np.add(x, 1.0, out=x)
    np.reciprocal(x, out=x)


def _residual_base(spec: PolicySpec) -> Any:
    """The controller a residual policy's action is added to, for its env."""
    import gymnasium as gym

    from .lqr import LQRController

    env = gym.make(spec.env_id, **spec.env_kwargs)
    try:
        return LQRController.from_env(env)
    finally:
        env.close()


class PortablePolicy(BaseController):
    """A portable policy file's deterministic policy (module docstring) as a controller.

    ``act(obs)`` takes one observation ``(obs_dim,)`` and returns a float32
    ``(act_dim,)`` action, or a batch ``(n, obs_dim)`` and returns ``(n, act_dim)``.
    An observation of another shape, or one that gives a non-finite action, raises
    ``ValueError`` and leaves the policy as it was. A policy with an observation
    history or LSTM layers keeps a state from one ``act`` to the next, acts on one
    observation at a time and starts anew on ``reset()``; any other keeps none.

    Args:
        spec: the policy (:func:`load_spec` reads one from a file).
        base: for a residual policy, the controller its actions are added to;
            default: the LQR controller of ``spec.env_id`` with ``spec.env_kwargs``.
    """

    name = "portable"
    #: the native vector envs may ask for all envs' actions in one call
    acts_on_batches = True

    def __init__(self, spec: PolicySpec, base: Any = None) -> None:
        if not isinstance(spec, PolicySpec):
            raise TypeError(f"spec must be a PolicySpec, got {type(spec).__name__}")
        self.spec = spec
        self.path: Path | None = None
        self._base = None
        if spec.residual is not None:
            self._base = base if base is not None else _residual_base(spec)
        self._prepare_constants()
        self._prepare_buffers()
        self._prepare_lstm()
        self.history = None
        if spec.lstm:
            self.acts_on_batches = False  # one env's state at a time
        if spec.observation_history:
            self.acts_on_batches = False  # one env's history at a time
            self.history = ControllerHistory(spec.observation_history, spec.env_obs_dim,
                                             self.action_space)

    @classmethod
    def load(cls, path: str | Path, base: Any = None) -> PortablePolicy:
        """The policy of a portable policy file (errors as :func:`load_spec`)."""
        policy = cls(load_spec(path), base=base)
        policy.path = Path(path)
        return policy

    # ------------------------------------------------------------------ set-up

    def _prepare_constants(self) -> None:
        spec = self.spec
        self._branches = 2 if spec.mirror is not None else 1
        self._input = _input_stage(spec)
        self._matrices = _network_matrices(spec, self._branches)
        self._hidden = [layer.weight.shape[0] for layer in spec.layers[:-1]]
        self._activations = [layer.activation for layer in spec.layers[:-1]]
        self._last_activation = spec.layers[-1].activation if spec.mirror is None else "identity"
        self._half_range = 0.5 * (spec.action_high - spec.action_low)
        self._mid = spec.action_low + self._half_range
        self._obs_shape = (spec.obs_dim,)
        self._plain_clip = (spec.squash == "none" and spec.output == "clip"
                            and spec.residual is None)
        if spec.output == "clip":
            self._low32 = spec.output_low.astype(np.float32)
            self._high32 = spec.output_high.astype(np.float32)

    def _prepare_buffers(self) -> None:
        """The one-state path's buffers and its steps ``(input, matrix, output,
        activated, activation)``: ``output = input @ matrix``, then the activation in
        place on ``activated``. The input buffer holds a row ``[u, 1]`` per branch, a
        hidden layer's buffer is laid out as :func:`_hidden_slices` says; the 1s make
        each matrix add its bias row. The first layer acts on the whole input buffer,
        a middle one on each branch's part, the last on the whole buffer before it."""
        n, b = self.spec.network_inputs, self._branches
        self._x32 = np.zeros(self.spec.obs_dim, dtype=np.float32)
        self._u64 = np.zeros(self.spec.obs_dim)
        buffer = np.ones((b, n + 1), dtype=np.float32)
        self._u32, self._m32 = buffer[0, :n], (buffer[1, :n] if b > 1 else None)
        buffer = buffer.reshape(-1)
        self._y = np.zeros(self.spec.act_dim, dtype=np.float32)
        steps, inputs = [], []
        for k, width in enumerate(self._hidden):
            following = np.ones(b * (width + 1), dtype=np.float32)
            activated, next_inputs, outputs = _hidden_slices(width, b)
            if k == 0:
                steps.append((buffer, self._matrices[0], following, following[activated],
                              self._activations[0]))
            else:
                steps += [(buffer[inputs[i]], self._matrices[k][i], following[outputs[i]],
                           None, "identity") for i in range(b)]
                steps[-1] = (*steps[-1][:3], following[activated], self._activations[k])
            buffer, inputs = following, next_inputs
        steps.append((buffer, self._matrices[-1], self._y, self._y, self._last_activation))
        self._steps = steps

    def _prepare_lstm(self) -> None:
        """The LSTM layers' float32 matrices ``[W_ih^T; W_hh^T; b_ih + b_hh]`` with their
        gate columns reordered to ``i, f, o, g`` (the three sigmoids side by side), their
        input buffers ``[u, h, 1]`` (the first layer's ``u`` is the normalized observation),
        the state ``(h, c)`` of each layer and the scratch of its next state."""
        self._lstm = []
        for layer in self.spec.lstm:
            n, m = layer.input_size, layer.hidden_size
            matrix = np.vstack([layer.weight_ih.T, layer.weight_hh.T,
                                (layer.bias_ih + layer.bias_hh)[None, :]])
            i, f, g, o = np.split(matrix, 4, axis=1)
            matrix = np.hstack([i, f, o, g])
            self._lstm.append(_LSTMStep(
                matrix=np.ascontiguousarray(matrix, dtype=np.float32),
                input=np.ones(n + m + 1, dtype=np.float32), size=n, hidden=m,
                h=np.zeros(m, dtype=np.float32), c=np.zeros(m, dtype=np.float32),
                h_next=np.zeros(m, dtype=np.float32), c_next=np.zeros(m, dtype=np.float32),
                z=np.zeros(4 * m, dtype=np.float32)))

    # ------------------------------------------------------------------ acting

    def reset(self) -> None:
        """A new episode: a policy with an observation history starts it anew, one with
        LSTM layers starts from the zero state (any other keeps no state between steps)."""
        if self.history is not None:
            self.history.restart()
        for step in self._lstm:
            step.h[:] = 0.0
            step.c[:] = 0.0

    @property
    def state(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Copies of each LSTM layer's state ``(h, c)`` (empty without LSTM layers)."""
        return [(step.h.copy(), step.c.copy()) for step in self._lstm]

    def act(self, obs: np.ndarray) -> np.ndarray:
        if type(obs) is not np.ndarray or obs.dtype.kind not in "fiu":
            obs = self._as_array(obs)
        if self._lstm:
            seen = obs if self.history is None else self.history.stacked(obs)
            if seen.shape != self._obs_shape:
                raise ValueError(f"a recurrent policy acts on one observation of shape "
                                 f"{self._obs_shape} at a time, got {seen.shape}")
            action = self._act_one(seen)  # raises before the state is changed
            for step in self._lstm:
                step.h, step.h_next = step.h_next, step.h
                step.c, step.c_next = step.c_next, step.c
            if self.history is not None:
                self.history.record(action)
            return action
        if self.history is not None:
            action = self._act_one(self.history.stacked(obs))
            self.history.record(action)
            return action
        if obs.shape != self._obs_shape:
            if obs.ndim == 2 and obs.shape[1:] == self._obs_shape:
                return self.act_batch(obs)
            raise ValueError(f"observation must have shape {self._obs_shape} or "
                             f"(n, {self._obs_shape[0]}), got {obs.shape}")
        return self._act_one(obs)

    @staticmethod
    def _as_array(obs: Any) -> np.ndarray:
        try:
            return np.asarray(obs, dtype=np.float32)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"observation must be an array of numbers: {exc}") from None

    def _act_one(self, obs: np.ndarray) -> np.ndarray:
        x = obs
        if obs.dtype != np.float32:  # the torch policies see float32 observations
            np.copyto(self._x32, obs, casting="unsafe")
            x = self._x32
        if self._lstm:
            first = self._lstm[0]
            self._normalize(x, self._u64, first.input[:first.size], None)
            self._lstm_step()
        else:
            self._normalize(x, self._u64, self._u32, self._m32)
        for inp, matrix, out, activated, activation in self._steps:
            np.dot(inp, matrix, out=out)
            if activation == "tanh":
                np.tanh(activated, out=activated)
            elif activation != "identity":
                _activate(activation, activated)
        if self._plain_clip:  # the common case, in two calls
            y = self._y
            np.maximum(y, self._low32, out=y)
            action = np.minimum(y, self._high32)
            # a NaN anywhere in the observation reaches every output through the dense
            # layers, and the clip leaves no infinity: the first entry tells
            if action[0] != action[0]:
                raise ValueError(f"the policy's action is not finite for the observation "
                                 f"{obs!r}")
            return action
        return self._finish(self._y.astype(np.float64), obs)

    def _lstm_step(self) -> None:
        """Step 3's LSTM layers on the first one's input (the normalized observation in
        place): each layer's next state into its ``h_next``/``c_next``, the last one's
        ``h`` into the dense layers' input. The state itself is left as it was."""
        steps = self._lstm
        for k, step in enumerate(steps):
            m = step.hidden
            step.input[step.size:step.size + m] = step.h
            z = step.z
            np.dot(step.input, step.matrix, out=z)
            _sigmoid(z[:3 * m])
            i, f, o, g = z.reshape(4, m)  # the columns as _prepare_lstm ordered them
            np.tanh(g, out=g)
            np.multiply(f, step.c, out=step.c_next)
            np.multiply(i, g, out=i)
            np.add(step.c_next, i, out=step.c_next)
            np.tanh(step.c_next, out=step.h_next)
            np.multiply(o, step.h_next, out=step.h_next)
            following = steps[k + 1].input[:steps[k + 1].size] if k + 1 < len(steps) \
                else self._u32
            following[:] = step.h_next

    def _normalize(self, x: np.ndarray, u64: np.ndarray, u32: np.ndarray,
                   m32: np.ndarray | None) -> None:
        """Steps 1 to 3 of the module docstring, into ``u32`` and ``m32`` (a mirror's
        input), one state ``(obs_dim,)`` or a batch ``(n, obs_dim)``; ``u64`` is scratch."""
        stage = self._input
        np.subtract(x, stage.mean, out=u64)
        if stage.constant is None and stage.clip is None:  # the float64 quotient, rounded
            np.divide(u64, stage.scale, out=u32, casting="same_kind")
        else:
            np.divide(u64, stage.scale, out=u64)
            if stage.constant is not None:
                np.add(u64, stage.constant, out=u64)
            if stage.clip is None:
                np.copyto(u32, u64, casting="same_kind")
            else:
                np.maximum(u64, -stage.clip, out=u64)
                np.minimum(u64, stage.clip, out=u32, casting="same_kind")
        if m32 is None:
            return
        if stage.mirror_diagonal is not None:
            np.multiply(u32, stage.mirror_diagonal, out=m32)
        else:
            np.matmul(u32, stage.mirror_matrix, out=m32)
        np.add(m32, stage.mirror_offset, out=m32)

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """Actions ``(n, act_dim)`` for observations ``(n, obs_dim)``, as ``act`` one by one
        (the same matrices, as matrix products)."""
        if self.history is not None or self._lstm:
            what = "an observation history" if self.history is not None else "LSTM layers"
            raise ValueError(f"a policy with {what} acts on one env's observation at a time, "
                             "not on a batch")
        x = self._as_array(obs)
        if x.ndim != 2 or x.shape[1:] != self._obs_shape:
            raise ValueError(f"observations must have shape (n, {self._obs_shape[0]}), "
                             f"got {x.shape}")
        n, dim, b = x.shape[0], self._obs_shape[0], self._branches
        h = np.ones((n, b, dim + 1), dtype=np.float32)
        self._normalize(x, np.empty((n, dim)), h[:, 0, :dim], h[:, 1, :dim] if b > 1 else None)
        h, inputs = h.reshape(n, -1), []
        for k, width in enumerate(self._hidden):
            activated, next_inputs, outputs = _hidden_slices(width, b)
            if k == 0:
                h = h @ self._matrices[0]
            else:
                following = np.ones((n, b * (width + 1)), dtype=np.float32)
                for i in range(b):
                    following[:, outputs[i]] = h[:, inputs[i]] @ self._matrices[k][i]
                h = following
            _activate(self._activations[k], h[:, activated])
            inputs = next_inputs
        y = h @ self._matrices[-1]
        _activate(self._last_activation, y)
        if self._plain_clip:
            np.clip(y, self._low32, self._high32, out=y)
            if not np.all(np.isfinite(y)):
                raise ValueError(f"the policy's action is not finite for the observation "
                                 f"{obs!r}")
            return y
        return self._finish(y.astype(np.float64), obs)

    def _finish(self, y: np.ndarray, obs: np.ndarray) -> np.ndarray:
        """Steps 5 to 8 of the module docstring, in place on ``y``; the float32 action."""
        spec = self.spec
        if spec.squash == "tanh":
            np.tanh(y, out=y)
        if spec.output == "clip":
            np.maximum(y, spec.output_low, out=y)
            np.minimum(y, spec.output_high, out=y)
        elif spec.output == "rescale":
            np.multiply(y, self._half_range, out=y)
            np.add(y, self._mid, out=y)
        if self._base is not None:
            y = self._add_base(y, obs)
        if not np.all(np.isfinite(y)):
            raise ValueError(f"the policy's action is not finite for the observation {obs!r}")
        return y.astype(np.float32)

    def _add_base(self, y: np.ndarray, obs: np.ndarray) -> np.ndarray:
        base = (self._base.act(obs) if y.ndim == 1
                else np.stack([self._base.act(o) for o in obs]))
        out = np.asarray(base, dtype=np.float64) + self.spec.residual_scale * y
        return np.clip(out, self.spec.action_low, self.spec.action_high, out=out)

    # ------------------------------------------------------------------ checks

    @property
    def observation_space(self) -> Any:
        """The observation space the policy was trained on (a gymnasium ``Box``)."""
        import gymnasium as gym

        n = self.spec.env_obs_dim  # the env's own entries lead a stacked observation
        return gym.spaces.Box(self.spec.observation_low[:n].astype(np.float32),
                              self.spec.observation_high[:n].astype(np.float32), dtype=np.float32)

    @property
    def action_space(self) -> Any:
        """The action space the policy was trained on (a gymnasium ``Box``)."""
        import gymnasium as gym

        return gym.spaces.Box(self.spec.action_low.astype(np.float32),
                              self.spec.action_high.astype(np.float32), dtype=np.float32)

    def check_fits(self, env: Any) -> None:
        """Raise ``ValueError`` when ``env``'s observation or action shape, or its action
        bounds, differ from the policy's."""
        where = f"the portable policy {self.path or ''} (trained on {self.spec.env_id})".replace(
            "  ", " ")
        for what, got, want in (("observation", env.observation_space, self.observation_space),
                                ("action", env.action_space, self.action_space)):
            if got.shape != want.shape:
                raise ValueError(f"{where} takes {what}s of shape {want.shape}, the env "
                                 f"{got.shape}")
        if not (np.allclose(env.action_space.low, self.spec.action_low)
                and np.allclose(env.action_space.high, self.spec.action_high)):
            raise ValueError(f"{where} acts in [{self.spec.action_low}, {self.spec.action_high}]"
                             f", the env takes [{env.action_space.low}, {env.action_space.high}]")

    def describe(self) -> str:
        """One line: what the policy is and where it came from."""
        spec = self.spec
        kind = "mirror-symmetric " if spec.mirror is not None else ""
        widths = [layer.weight.shape[0] for layer in spec.layers[:-1]]
        acts = sorted({layer.activation for layer in spec.layers[:-1]}) or ["linear"]
        text = f"portable {kind}MLP {widths} {'/'.join(acts)}"
        if spec.lstm:
            text = (f"portable LSTM {[layer.hidden_size for layer in spec.lstm]} + MLP "
                    f"{widths} {'/'.join(acts)}")
        if spec.residual:
            text += f" + {spec.residual} residual"
        if spec.observation_history:
            text += f", {spec.observation_history} steps of history"
        source = spec.provenance.get("source")
        return f"{text} (numpy; from {source})" if source else f"{text} (numpy)"

    def __repr__(self) -> str:
        return f"PortablePolicy({self.describe()})"
