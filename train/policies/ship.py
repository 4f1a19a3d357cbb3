"""``python -m train ship RUN``: a default entry's policy into the package, as its env's
shipped agent (:mod:`drubble_gym.controllers.pretrained`).

It copies the run's portable policy (the kept one, ``best_policy.npz``, when a
self-play selection kept one, else ``policy.npz``) to
``drubble_gym/agents/<env id>.npz`` and writes its record beside it
(``<env id>.json``): the command that trained it, the commit of the export, the
entry's benchmark figures (``final_eval.json`` of an SB3 run, ``games.json`` of a
self-play run) and the returns the policy gets on the check seeds through the
benchmark's episode loop, which ``tests/test_agents.py`` plays again. A policy file
exported from another model than the run's present one is refused. Both files are
written atomically.

``python -m train ship --recheck`` plays every shipped agent's check seeds again and
rewrites the returns in its record (with ``check_date``), leaving the policy file and
the rest of the record as they are: after a change to how
:class:`~drubble_gym.controllers.PortablePolicy` computes, not after retraining,
which ships a new agent.
"""

from __future__ import annotations

import argparse
import datetime
import json
from pathlib import Path
from typing import Any

from drubble_gym.benchmark.agents import episode_returns
from drubble_gym.controllers.portable import PortablePolicy, save_spec, stale_sources
from drubble_gym.controllers.pretrained import AGENTS_DIR
from train.profiles.registry import profile_for
from train.runs.folder import atomic_write, read_run
from train.runs.layout import BEST_FILE, BEST_POLICY_FILE, GAMES_JSON_FILE, POLICY_FILE

CHECK_SEEDS = (0, 1, 2)


def kept_policy_file(run_dir: Path) -> Path:
    """The run's portable policy that is its result: the selection's when it kept one."""
    name = BEST_POLICY_FILE if (run_dir / BEST_FILE).is_file() else POLICY_FILE
    path = run_dir / name
    if not path.is_file():
        raise ValueError(f"{run_dir} has no {name}: export it first (python -m train export "
                         f"{run_dir})")
    return path


def entry_metrics(run_dir: Path, run: dict) -> dict[str, Any]:
    """The entry's benchmark figures: the self-play report's rows, or the SB3 run's final
    evaluation on the benchmark seeds; ``ValueError`` without either."""
    games = run_dir / GAMES_JSON_FILE
    if games.is_file():
        return json.loads(games.read_text())
    final = run.get("final_eval")
    if not final:
        raise ValueError(f"{run_dir} has no benchmark figures (no {GAMES_JSON_FILE} and no "
                         "final evaluation in run.json): it did not finish its default entry")
    keys = ("mean", "std", "n", "seeds", "baseline", "baseline_mean", "baseline_std")
    return {k: final[k] for k in keys if k in final}


def check_figures(env_id: str, policy: PortablePolicy, env_kwargs: dict,
                  seeds: tuple[int, ...] = CHECK_SEEDS) -> dict[str, Any]:
    """The policy's episode returns from ``reset(seed=s)`` for each check seed."""
    return {"env_kwargs": env_kwargs, "seeds": list(seeds),
            "returns": episode_returns(env_id, policy, env_kwargs, seeds)}


def ship(run_dir: Path, out_dir: Path = AGENTS_DIR, command: str | None = None) -> Path:
    """Copy the run's kept policy into ``out_dir`` as its env's shipped agent, with its
    record; returns the policy file written."""
    run_dir = Path(run_dir)
    run = read_run(run_dir)
    env_id = run["env_id"]
    source = kept_policy_file(run_dir)
    policy = PortablePolicy.load(source)
    stale = stale_sources(policy.spec, run_dir)
    if stale:
        raise ValueError(f"{source} was exported from another {', '.join(stale)} than the "
                         f"run's present one: export it again (python -m train export "
                         f"{run_dir})")
    command = command or f"python -m train --env {env_id}"
    # a two-player agent is checked in whole games with the env's defaults
    env_kwargs = {} if profile_for(env_id).matches else dict(policy.spec.env_kwargs)
    record = {
        "env_id": env_id, "command": command, "run_file": source.name,
        "commit": policy.spec.provenance.get("commit"),
        "timesteps": policy.spec.provenance.get("timesteps"),
        "date": datetime.date.today().isoformat(),
        "metrics": entry_metrics(run_dir, run),
        "check": check_figures(env_id, policy, env_kwargs),
    }
    policy.spec.provenance["run_command"] = command  # not the machine's paths
    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / f"{env_id}.npz"
    save_spec(policy.spec, target)
    text = json.dumps(record, indent=2) + "\n"
    atomic_write(out_dir / f"{env_id}.json", lambda tmp: tmp.write_text(text))
    return target


def recheck(agents_dir: Path = AGENTS_DIR) -> dict[str, list[float]]:
    """Play the check seeds of every agent in ``agents_dir`` (an ``<env id>.npz`` with its
    ``.json``) again and write the returns into its record; returns them by env id."""
    played = {}
    for path in sorted(Path(agents_dir).glob("*.npz")):
        record_path = path.with_suffix(".json")
        if not record_path.is_file():
            continue
        record = json.loads(record_path.read_text())
        check = record["check"]
        returns = episode_returns(record["env_id"], PortablePolicy.load(path),
                                  check.get("env_kwargs", {}), tuple(check["seeds"]))
        record["check"] = {**check, "returns": returns}
        record["check_date"] = datetime.date.today().isoformat()
        text = json.dumps(record, indent=2) + "\n"
        atomic_write(record_path, lambda tmp, text=text: tmp.write_text(text))
        played[record["env_id"]] = returns
    return played


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m train ship",
                                description="a default entry's policy as its env's shipped "
                                            "agent (drubble_gym/agents/)")
    p.add_argument("run", type=Path, nargs="?", help="the entry's run folder (the last "
                                                     "stage's for self-play)")
    p.add_argument("--recheck", action="store_true",
                   help="instead: play every shipped agent's check seeds again and record "
                        "the returns")
    p.add_argument("--out", type=Path, default=AGENTS_DIR, help="default drubble_gym/agents")
    p.add_argument("--command", default=None,
                   help="the command that trained it (default: python -m train --env ID)")
    return p


def run(args: argparse.Namespace) -> int:
    if args.recheck == (args.run is not None):
        raise SystemExit("python -m train ship: give a run folder or --recheck, not both")
    if args.recheck:
        for env_id, returns in recheck(args.out).items():  # --out: the agents' folder
            print(f"{env_id}: check returns {returns}")
        return 0
    target = ship(args.run, args.out, args.command)
    print(f"shipped agent: {target} (record {target.with_suffix('.json')})")
    return 0
