"""``python -m train protocol``: the leaderboard's standard rows, one CSV each.

Runs the repository's reference controllers through a protocol with
:func:`drubble_gym.benchmark.cli.benchmark` (one controller per call, so the
``python -m drubble_gym.benchmark`` command each CSV records reproduces that
CSV alone) and writes ``leaderboard/``:

==============  ============================================================
``drubble-v1``  zero, random, pd, lqr; the default PPO run
                (``runs/Drubble-v0``) when that folder exists; the
                real-time-iteration MPC (``mpc_rti``) when
                ``drubble_gym.controllers.mpc`` exists
``juggle-v1``   zero, random, game_ai, game_ai_game_tilt; the PPO run
                ``runs/DrubbleJuggle-v0`` when that folder exists
==============  ============================================================

Both also take each trained entry's run (``ppo_<entry>``: ``runs/<env id>-<entry>``
of ``python -m train --env ID --entry <entry>``, e.g. ``ppo_robust``) and each RLlib
entry's (``rllib``: ``runs/rllib-<env id>`` of ``python -m train --backend rllib --env
ID``) when its folder exists.

A row that cannot run (no run folder, no MPC module) is named in the output
with the reason. The IPOPT MPC (``mpc``, about 57 ms per step, some 9 hours for
``drubble-v1`` on one core) is not a standard row; ``--rows mpc_ipopt`` runs it.
``--axes available`` runs only the axes whose keywords the env takes, naming
those left out (the CSVs then say ``not run`` and the totals are partial); by
default every axis runs and a refused keyword stops the run. Then
``python -m train leaderboard`` regenerates docs/leaderboard.md.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
from pathlib import Path

from drubble_gym.benchmark import PROTOCOLS, ProtocolUnavailable, make_level_env
from drubble_gym.benchmark.cli import benchmark
from train.rllib.backend import DEFAULT_CONFIG as RLLIB_CONFIG
from train.runs.layout import MODEL_FILE, POLICY_FILE, run_folder_name
from train.sb3.config import entries_of, has_entry

#: protocol -> (built-in controllers, its env id)
STANDARD_ROWS: dict[str, tuple[tuple[str, ...], str]] = {
    "drubble-v1": (("zero", "random", "pd", "lqr"), "Drubble-v0"),
    "juggle-v1": (("zero", "random", "game_ai", "game_ai_game_tilt"), "DrubbleJuggle-v0"),
}


def policy_rows(protocol_name: str) -> dict[str, str]:
    """The protocol's trained rows, one per entry of its env in ``ppo.yml`` (``ppo`` for
    the default entry, ``ppo_<entry>`` for another) and in ``rllib.yml`` (``rllib``,
    ``rllib_<entry>``); row name -> the entry's run folder."""
    env_id = STANDARD_ROWS[protocol_name][1]
    rows = {}
    for backend, prefix, path in (("sb3", "ppo", None), ("rllib", "rllib", RLLIB_CONFIG)):
        entries = entries_of(env_id, path)
        default = [None] if backend == "sb3" or has_entry(env_id, path) else []
        rows.update({prefix if entry is None else f"{prefix}_{entry}":
                     f"runs/{run_folder_name(env_id, entry, backend)}"
                     for entry in (*default, *entries)})
    return rows


def available_axes(protocol_name: str) -> tuple[list[str], list[str]]:
    """``(axes the env takes, axes it refuses)`` of a protocol, by probing each level."""
    protocol = PROTOCOLS[protocol_name]
    ok, refused = [], []
    for axis in protocol.axes:
        try:
            for level in axis.levels:
                make_level_env(protocol, level).close()
        except (TypeError, ValueError):
            refused.append(axis.name)
        else:
            ok.append(axis.name)
    return ok, refused


#: one leaderboard row: ``("controller", spec)`` or ``("policy", "NAME=RUN")``
Row = tuple[str, str]


def row_commands(protocol_name: str, rows: list[str] | None = None) -> tuple[list[Row],
                                                                          list[str]]:
    """``(the rows to run, notes on rows that cannot run)``: each row a
    ``("controller", spec)`` or ``("policy", "ppo=RUN")`` for
    :func:`drubble_gym.benchmark.cli.benchmark`; ``rows`` names a subset."""
    builtins = STANDARD_ROWS[protocol_name][0]
    commands: list[Row] = []
    notes: list[str] = []
    wanted = None if rows is None else set(rows)
    for name in builtins:
        if wanted is None or name in wanted:
            commands.append(("controller", name))
    for row, run_dir in policy_rows(protocol_name).items():
        if wanted is not None and row not in wanted:
            continue
        if Path(run_dir, MODEL_FILE).is_file() or Path(run_dir, POLICY_FILE).is_file():
            commands.append(("policy", f"{row}={run_dir}"))
        elif row == "ppo" or wanted is not None:
            how = "python -m train" + (" --backend rllib" if row.startswith("rllib") else "")
            notes.append(f"{row}: no trained run in {run_dir} (train one with {how})")
    if protocol_name == "drubble-v1":
        mpc_rows = [(row, spec) for row, spec in (("mpc", "mpc_rti"), ("mpc_ipopt", "mpc"))
                    if (wanted is None and row == "mpc") or (wanted is not None and row in wanted)]
        available = importlib.util.find_spec("drubble_gym.controllers.mpc") is not None
        for row, spec in mpc_rows:
            if available:
                commands.append(("controller", spec))
            else:
                notes.append(f"{row}: drubble_gym/controllers/mpc.py is not in this tree")
    return commands, notes


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m train protocol",
                                description="The leaderboard's standard rows, one CSV each.")
    p.add_argument("--protocol", default="all", choices=["all", *PROTOCOLS])
    p.add_argument("--rows", default=None,
                   help="comma-separated subset of the rows (zero,random,pd,lqr,ppo,mpc (the "
                        "real-time-iteration MPC),mpc_ipopt,game_ai,game_ai_game_tilt, and "
                        "ppo_<entry> for another trained entry, e.g. ppo_robust, and rllib "
                        "for the RLlib entry's run)")
    p.add_argument("--axes", default=None,
                   help="'available' (the axes the env takes) or a comma-separated subset")
    p.add_argument("--out", default="leaderboard")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the existing CSVs (by default an existing one is kept)")
    p.add_argument("--quiet", action="store_true")
    return p


def _protocol_axes(name: str, axes: str | None) -> list[str] | None:
    """The axes to run of protocol ``name``: all (None), ``--axes available``'s (naming
    those left out) or the comma-separated ones of ``axes``."""
    if axes == "available":
        ok, refused = available_axes(name)
        if refused:
            print(f"{name}: axes left out, {PROTOCOLS[name].env_id} does not take their "
                  f"keywords: {', '.join(refused)}")
        return ok
    if axes is None:
        return None
    return [a.strip() for a in axes.split(",") if a.strip()]


def run(args: argparse.Namespace) -> int:
    """Each protocol's rows through :func:`drubble_gym.benchmark.cli.benchmark`, one call
    (one CSV) per row; the worst exit status, stopping at the first 2."""
    names = list(PROTOCOLS) if args.protocol == "all" else [args.protocol]
    rows = None if args.rows is None else [r.strip() for r in args.rows.split(",") if r.strip()]
    status = 0
    for name in names:
        commands, notes = row_commands(name, rows)
        for note in notes:
            print(f"{name}: row skipped: {note}")
        axes = _protocol_axes(name, args.axes)
        for kind, spec in commands:
            try:
                code = benchmark(name, controllers=[spec] if kind == "controller" else [],
                                 policies=[spec] if kind == "policy" else [], axes=axes,
                                 out=args.out, overwrite=args.overwrite, quiet=args.quiet)
            except ProtocolUnavailable as exc:  # pragma: no cover - benchmark reports it
                print(f"error: {exc}", file=sys.stderr)
                code = 2
            status = max(status, code)
            if code == 2:
                return code
    return status
