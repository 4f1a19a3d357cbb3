"""One CSV per controller and protocol: what it holds, how it is written and read.

The file has one column layout per protocol (:func:`columns`) and four kinds
of rows, told apart by the ``record`` column:

``meta``
    ``axis`` is a key, ``value`` its text: the protocol's name, version and
    digest, the env id, the controller (and ``controller_description``, the
    controller's ``describe()``, when it has one), the command that ran it, the package
    version, the git commit (``-dirty`` when tracked files had changes), the
    steps run, the controller's compute time per step (``act_us_per_step``,
    µs, and ``act_per_env_step``, its ratio to the env's own step time
    measured in the same episodes), the wall time and the load average.
``level``
    one per level (the nominal level first): ``axis``, ``level``,
    ``setting``, ``episodes``, ``success_rate``, the metric columns, ``score``.
``axis``
    one per axis of the protocol: ``score`` (empty and ``value`` ``not run``
    for an axis that did not run) and ``weight``.
``total``
    ``score`` the weighted mean over the axes that ran, ``weight`` their
    total weight, ``value`` ``complete`` or ``partial``.
"""

from __future__ import annotations

import csv
import math
import shlex
import sys
from pathlib import Path
from typing import Any

from .protocol import Protocol, get_protocol
from .runner import METRICS, ProtocolResult

__all__ = ["columns", "read_csv", "result_rows", "write_csv"]


def columns(protocol: Protocol) -> list[str]:
    """The CSV's columns for ``protocol``."""
    return ["record", "axis", "level", "setting", "episodes", "success_rate",
            *(c for c, _, _ in METRICS[protocol.env_id]), "score", "weight", "value"]


def _text(v: Any) -> str:
    if isinstance(v, float):
        return "" if math.isnan(v) else f"{v:.6g}"
    return "" if v is None else str(v)


def result_rows(result: ProtocolResult, command: str | None = None) -> list[dict[str, str]]:
    """The CSV rows of ``result`` (module docstring), as text."""
    p = result.protocol
    meta = {
        "protocol": p.name, "protocol_version": str(p.version),
        "protocol_digest": p.digest(), "env_id": p.env_id, "controller": result.controller,
        "command": command if command is not None else shlex.join(sys.argv),
        "steps": str(result.steps), "act_us_per_step": f"{result.act_us_per_step:.4g}",
        "act_per_env_step": f"{result.act_per_env_step:.4g}",
        **result.meta, "wall_s": f"{result.wall_seconds:.1f}",
    }
    rows = [{"record": "meta", "axis": k, "value": v} for k, v in meta.items()]
    for level in result.levels:
        rows.append({"record": "level", **{k: _text(v) for k, v in level.items()}})
    for axis in p.axes:
        score = result.axis_scores.get(axis.name)
        rows.append({"record": "axis", "axis": axis.name, "weight": _text(axis.weight),
                     "score": "" if score is None else _text(score),
                     "value": "" if score is not None else "not run"})
    weight = sum(p.axis(a).weight for a in result.axis_scores)
    rows.append({"record": "total", "score": _text(result.total), "weight": _text(weight),
                 "value": "complete" if result.complete else "partial"})
    return rows


def write_csv(result: ProtocolResult, path: str | Path, command: str | None = None) -> Path:
    """Write ``result`` to ``path`` (``command``: the command line to record; default
    this process's ``sys.argv``). Returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns(result.protocol), lineterminator="\n")
        w.writeheader()
        for row in result_rows(result, command):
            w.writerow({k: row.get(k, "") for k in columns(result.protocol)})
    return path


def _number(text: str) -> float:
    return float(text) if text != "" else math.nan


def read_csv(path: str | Path) -> dict[str, Any]:
    """Read a results CSV: ``{"meta": {key: text}, "levels": [row], "axes": {name:
    {"score": float or None, "weight": float}}, "total": float, "complete": bool}``
    with the level rows' numbers as floats. Raises ``ValueError`` for a file that
    is not a results CSV."""
    path = Path(path)
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows or "record" not in rows[0]:
        raise ValueError(f"{path} is not a benchmark results CSV (no 'record' column)")
    meta = {r["axis"]: r["value"] for r in rows if r["record"] == "meta"}
    if "protocol" not in meta:
        raise ValueError(f"{path} names no protocol")
    protocol = get_protocol(meta["protocol"])
    numeric = ["episodes", "success_rate", *(c for c, _, _ in METRICS[protocol.env_id]), "score"]
    levels = []
    for r in rows:
        if r["record"] == "level":
            levels.append({"axis": r["axis"], "level": r["level"], "setting": r["setting"],
                           **{k: _number(r[k]) for k in numeric}})
    axes = {r["axis"]: {"score": None if r["score"] == "" else float(r["score"]),
                        "weight": float(r["weight"])}
            for r in rows if r["record"] == "axis"}
    total = [r for r in rows if r["record"] == "total"]
    if len(total) != 1:
        raise ValueError(f"{path} has {len(total)} total rows, expected 1")
    return {"meta": meta, "levels": levels, "axes": axes, "total": float(total[0]["score"]),
            "complete": total[0]["value"] == "complete", "path": str(path)}
