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

A result is ``<protocol>_<controller>.csv``, a run of some axes only
``<protocol>_<controller>_partial.csv`` (:func:`result_file_name`), so that a
partial run never takes the place of a complete one. :func:`write_csv` writes
atomically and keeps an existing file unless told to overwrite it;
:func:`read_csv` refuses a file that is not a results CSV; :func:`check_result`
recomputes its scores from its level rows by the protocol's rules.
"""

from __future__ import annotations

import csv
import math
import os
import shlex
import sys
from pathlib import Path
from typing import Any

from .protocol import Protocol, get_protocol
from .runner import METRICS, ProtocolResult

__all__ = ["PARTIAL_SUFFIX", "check_result", "columns", "read_csv", "result_file_name",
           "result_rows", "write_csv"]

#: the file-name suffix of a run of some axes only (:func:`result_file_name`)
PARTIAL_SUFFIX = "_partial"
#: the columns every results CSV has, whatever its protocol
_LAYOUT = ("record", "axis", "level", "setting", "score", "weight", "value")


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


def result_file_name(protocol: Protocol, name: str, complete: bool = True) -> str:
    """``<protocol>_<name>.csv``, or ``<protocol>_<name>_partial.csv`` for a run of some
    axes only (so that it never takes the place of a complete result)."""
    return f"{protocol.name}_{name}{'' if complete else PARTIAL_SUFFIX}.csv"


def write_csv(result: ProtocolResult, path: str | Path, command: str | None = None, *,
              overwrite: bool = False) -> Path:
    """Write ``result`` to ``path`` (``command``: the command line to record; default this
    process's ``sys.argv``). Returns the path.

    The file is written atomically (a temporary file beside it, flushed to disk, then
    renamed): ``path`` is the old file or the new one, never a truncated one. An existing
    ``path`` is kept (``FileExistsError``) unless ``overwrite``.
    """
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(_exists_message(path))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=columns(result.protocol), lineterminator="\n")
            w.writeheader()
            for row in result_rows(result, command):
                w.writerow({k: row.get(k, "") for k in columns(result.protocol)})
            f.flush()
            os.fsync(f.fileno())
        _publish(tmp, path, overwrite)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def _exists_message(path: Path) -> str:
    return (f"{path} exists (a result of the same controller and protocol): it is kept; "
            "give overwrite=True (--overwrite) to replace it, or write elsewhere")


def _publish(tmp: Path, path: Path, overwrite: bool) -> None:
    """Rename ``tmp`` onto ``path``; without ``overwrite`` only if ``path`` does not exist
    (a hard link fails on an existing name, atomically)."""
    if overwrite:
        os.replace(tmp, path)
        return
    try:
        os.link(tmp, path)
    except FileExistsError:
        raise FileExistsError(_exists_message(path)) from None
    except OSError:  # a file system without hard links: the check above stands
        os.replace(tmp, path)


def _number(text: str | None, path: Path, row: dict[str, str], column: str) -> float:
    if text == "":
        return math.nan
    try:
        return float(text)  # None: a row cut short, refused as not a number
    except (TypeError, ValueError):
        raise ValueError(f"{path}: not a results CSV: {column} {text!r} of the "
                         f"{row['record']} row {row['axis']}/{row['level']} is not a "
                         "number") from None


def _read_rows(path: Path, columns: tuple[str, ...] | list[str] = _LAYOUT
               ) -> tuple[list[str], list[dict[str, str]]]:
    """The header and the rows of ``path``, refusing a header without one of ``columns``."""
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        header = list(reader.fieldnames or [])
        _check_columns(path, header, columns)
        return header, list(reader)


def _check_columns(path: Path, header: list[str], columns: tuple[str, ...] | list[str]
                   ) -> None:
    for column in columns:
        if column not in header:
            raise ValueError(f"{path}: not a results CSV: column {column!r} missing")


def read_csv(path: str | Path) -> dict[str, Any]:
    """Read a results CSV: ``{"meta": {key: text}, "levels": [row], "axes": {name:
    {"score": float or None, "weight": float}}, "total": float, "complete": bool}``
    with the level rows' numbers as floats. Raises ``ValueError`` for a file that
    is not a results CSV (``"not a results CSV: column X missing"``, a cell that is not a
    number, an axis row or the total row twice); :func:`check_result` checks its scores."""
    path = Path(path)
    header, rows = _read_rows(path)
    meta = {r["axis"]: r["value"] for r in rows if r["record"] == "meta"}
    if "protocol" not in meta:
        raise ValueError(f"{path} names no protocol")
    protocol = get_protocol(meta["protocol"])
    _check_columns(path, header, columns(protocol))
    numeric = ["episodes", "success_rate", *(c for c, _, _ in METRICS[protocol.env_id]), "score"]
    levels = [{"axis": r["axis"], "level": r["level"], "setting": r["setting"],
               **{k: _number(r[k], path, r, k) for k in numeric}}
              for r in rows if r["record"] == "level"]
    axes: dict[str, dict[str, float | None]] = {}
    for r in rows:
        if r["record"] != "axis":
            continue
        if r["axis"] in axes:
            raise ValueError(f"{path}: the axis row {r['axis']!r} appears twice")
        score = _number(r["score"], path, r, "score")
        axes[r["axis"]] = {"score": None if math.isnan(score) else score,
                           "weight": _number(r["weight"], path, r, "weight")}
    total = [r for r in rows if r["record"] == "total"]
    if len(total) != 1:
        raise ValueError(f"{path} has {len(total)} total rows, expected 1")
    return {"meta": meta, "levels": levels, "axes": axes,
            "total": _number(total[0]["score"], path, total[0], "score"),
            "total_weight": _number(total[0]["weight"], path, total[0], "weight"),
            "complete": total[0]["value"] == "complete", "path": str(path)}


#: how far a recorded score may be from its recomputation (scores are in [0, 1]; the CSV
#: keeps 6 significant digits of every number)
SCORE_TOLERANCE = 1e-5


def check_result(res: dict[str, Any]) -> None:
    """Check a result read by :func:`read_csv` against its protocol: every level row once
    (the nominal one and all the levels of each axis that ran, none of another axis or
    level), each with the protocol's number of episodes; then recompute the level scores
    from their success rates and means, the axis scores from the level scores and the total
    from the axis scores and the protocol's weights, and compare them with the recorded
    ones. Raises ``ValueError`` naming the file and the first rule broken."""
    protocol = get_protocol(res["meta"]["protocol"])
    where = res.get("path", f"a result of {protocol.name}")
    by_axis = _levels_by_axis(res["levels"], protocol, where)
    axis_scores = {name: protocol.axis_score(_checked_level_scores(levels, protocol, where))
                   for name, levels in by_axis.items() if name != "nominal"}
    _checked_level_scores(by_axis["nominal"], protocol, where)
    _check_axis_rows(res["axes"], axis_scores, protocol, where)
    _check_total(res, axis_scores, protocol, where)


def _levels_by_axis(levels: list[dict[str, Any]], protocol: Protocol, where: str
                    ) -> dict[str, dict[str, dict[str, Any]]]:
    """The level rows by axis and label, refusing duplicates, unknown and missing levels."""
    labels = {"nominal": ["nominal"], **{a.name: [lv.label for lv in a.levels]
                                         for a in protocol.axes}}
    by_axis: dict[str, dict[str, dict[str, Any]]] = {}
    for row in levels:
        axis, label = row["axis"], row["level"]
        if label not in labels.get(axis, ()):
            known = "an axis" if axis in labels else "not an axis"
            raise ValueError(f"{where}: level row {axis}/{label}: unknown level ({axis!r} is "
                             f"{known} of {protocol.name}; its levels: "
                             f"{', '.join(labels.get(axis, [])) or '-'})")
        if label in by_axis.setdefault(axis, {}):
            raise ValueError(f"{where}: level row {axis}/{label} appears twice")
        by_axis[axis][label] = row
    if "nominal" not in by_axis:
        raise ValueError(f"{where}: the nominal level row is missing")
    for axis, rows in by_axis.items():
        missing = [label for label in labels[axis] if label not in rows]
        if missing:
            raise ValueError(f"{where}: axis {axis} ran but its level rows "
                             f"{', '.join(missing)} are missing")
    return by_axis


def _checked_level_scores(levels: dict[str, dict[str, Any]], protocol: Protocol, where: str
                          ) -> list[float]:
    """The recomputed scores of one axis's level rows, each checked against its row."""
    scores = []
    for row in levels.values():
        seeds = protocol.nominal_seeds if row["axis"] == "nominal" else protocol.level_seeds
        name = f"{row['axis']}/{row['level']}"
        if row["episodes"] != len(seeds):
            raise ValueError(f"{where}: level {name} has {row['episodes']:g} episodes, "
                             f"{protocol.name} runs {len(seeds)}")
        score = protocol.level_score(row["success_rate"], row[f"{protocol.score_figure}_mean"])
        _check_close(where, f"level {name}", row["score"], score)
        scores.append(score)
    return scores


def _check_axis_rows(axes: dict[str, dict[str, Any]], scores: dict[str, float],
                     protocol: Protocol, where: str) -> None:
    names = [a.name for a in protocol.axes]
    if sorted(axes) != sorted(names):
        raise ValueError(f"{where}: the axis rows are {sorted(axes)}, {protocol.name}'s axes "
                         f"{sorted(names)}")
    for axis in protocol.axes:
        row = axes[axis.name]
        if row["weight"] != axis.weight:
            raise ValueError(f"{where}: axis {axis.name} has weight {row['weight']:g}, "
                             f"{protocol.name} gives it {axis.weight:g}")
        if (row["score"] is None) != (axis.name not in scores):
            state = "has no score" if row["score"] is None else "has a score"
            raise ValueError(f"{where}: axis {axis.name} {state} but "
                             f"{'has' if axis.name in scores else 'no'} level rows")
        if row["score"] is not None:
            _check_close(where, f"axis {axis.name}", row["score"], scores[axis.name])


def _check_total(res: dict[str, Any], scores: dict[str, float], protocol: Protocol,
                 where: str) -> None:
    if not scores:
        raise ValueError(f"{where}: no axis ran")
    _check_close(where, "the total", res["total"], protocol.total_score(scores))
    complete = len(scores) == len(protocol.axes)
    if res["complete"] != complete:
        raise ValueError(f"{where}: the total says {'complete' if res['complete'] else 'partial'}"
                         f" but {len(scores)} of {len(protocol.axes)} axes ran")
    weight = sum(protocol.axis(a).weight for a in scores)
    if "total_weight" in res and not abs(res["total_weight"] - weight) <= SCORE_TOLERANCE:
        raise ValueError(f"{where}: the total's weight is {res['total_weight']:g}, the axes "
                         f"that ran weigh {weight:g}")


def _check_close(where: str, what: str, recorded: float, recomputed: float) -> None:
    if not abs(recorded - recomputed) <= SCORE_TOLERANCE:
        raise ValueError(f"{where}: {what} records score {recorded:.6g}, its rows and the "
                         f"protocol's rules give {recomputed:.6g}")
