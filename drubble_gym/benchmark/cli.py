"""``python -m drubble_gym.benchmark``: run controllers through a protocol, one CSV each.

Examples::

    python -m drubble_gym.benchmark --list
    python -m drubble_gym.benchmark --controller lqr --controller pd
    python -m drubble_gym.benchmark --controller mine=mypackage.control:MyController
    python -m drubble_gym.benchmark --policy runs/Drubble-v0
    python -m drubble_gym.benchmark --policy ppo=runs/Drubble-v0/policy.npz
    python -m drubble_gym.benchmark --protocol juggle-v1 --controller game_ai

Each controller is written to ``OUT/<protocol>_<name>.csv`` (default ``OUT``:
``leaderboard``) as soon as its run ends; a run of some axes only (``--axes``)
to ``OUT/<protocol>_<name>_partial.csv`` beside it, never over a complete
result. Every file is written atomically (a temporary file renamed onto it).
An existing file is kept: the run refuses to start, before any episode,
unless ``--overwrite`` is given. A controller that fails (raises,
returns the wrong shape or a non-finite action) is reported with the
episode it failed in, and the other controllers still run and are written;
the exit status is then 1. An axis whose env keywords the env refuses stops
the run before any episode (exit status 2) unless ``--axes`` leaves it out.
From Python, :func:`benchmark` does the same with typed arguments.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from .controllers import controller_name, safe_name
from .protocol import PROTOCOLS, Protocol, get_protocol
from .provenance import portable_command
from .results import result_file_name, write_csv
from .runner import ControllerError, ProtocolResult, ProtocolUnavailable, run_protocol

#: the command line of this module, as a CSV records it
PROG = "python -m drubble_gym.benchmark"


def split_name(text: str) -> tuple[str | None, str]:
    """``"name=value"`` -> ``("name", "value")``; ``"value"`` -> ``(None, "value")``."""
    head, sep, tail = text.partition("=")
    if sep and head and ":" not in head and "/" not in head:
        return head, tail
    return None, text


def _load_policy(run_dir: str, which: str) -> Any:
    """The policy of a run folder or of a portable policy file (``.npz``)."""
    from ..controllers import PolicyController, PortablePolicy
    from ..controllers.portable import RUN_POLICY_FILES

    path = Path(run_dir)
    if path.suffix == ".npz":
        if not path.is_file():
            raise ValueError(f"portable policy file not found: {run_dir}")
        return PortablePolicy.load(path)
    if not path.is_dir():
        raise ValueError(f"run folder not found: {run_dir}")
    if not (path / RUN_POLICY_FILES.get(which, "")).is_file():
        try:
            import torch  # noqa: F401
        except ImportError as exc:
            raise ValueError(f"--policy needs torch and stable-baselines3 for a run without "
                             f"a portable export (python -m train export "
                             f"{run_dir}): {exc}") from exc
    try:
        policy = PolicyController.from_run(path, which=which)
    except (FileNotFoundError, ImportError) as exc:
        raise ValueError(f"{run_dir}: {exc}") from exc
    if not isinstance(policy, PortablePolicy):  # the torch policy, timed on one thread
        import torch

        torch.set_num_threads(1)
    return policy


def policy_factory(run_dir: str, which: str = "final") -> Callable[[Any], Any]:
    """A factory ``f(env)`` of the policy in the training run ``run_dir`` (its portable
    export when it has one, else its SB3 model) or in a portable policy file (``.npz``),
    refusing an env whose observation or action shape differs from the policy's
    (``ValueError``)."""
    policy = _load_policy(run_dir, which)

    def factory(env):
        if hasattr(policy, "check_fits"):
            policy.check_fits(env)
            return policy
        for what, got, want in (("observation", env.observation_space,
                                 policy.model.observation_space),
                                ("action", env.action_space, policy.model.action_space)):
            if got.shape != want.shape:
                raise ValueError(f"the policy of {run_dir} has {what} shape {want.shape}, "
                                 f"the env {got.shape}")
        return policy

    return factory


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG,
        description="Run controllers through a scored robustness protocol; one CSV each.")
    p.add_argument("--protocol", default="drubble-v1", choices=sorted(PROTOCOLS))
    p.add_argument("--controller", action="append", default=[], metavar="[NAME=]SPEC",
                   help="a built-in name (zero, random, pd, lqr, game_ai, game_ai_game_tilt, "
                        "mpc, mpc_rti, mpc_rti_h20) or package.module:Name (a class, a "
                        "factory f(env) or a callable obs -> action); repeatable")
    p.add_argument("--policy", action="append", default=[], metavar="[NAME=]RUN",
                   help="a training run folder (python -m train; its portable policy.npz "
                        "when it has one) or a portable policy file (.npz); repeatable")
    p.add_argument("--policy-best", action="store_true",
                   help="use the runs' best policy (best_policy.npz or best_model.zip)")
    p.add_argument("--axes", default=None,
                   help="comma-separated subset of the protocol's axes (results marked "
                        "partial, written to <protocol>_<name>_partial.csv beside the "
                        "complete result)")
    p.add_argument("--out", default="leaderboard", help="folder of the CSVs")
    p.add_argument("--overwrite", action="store_true",
                   help="replace existing CSVs of the same controller and protocol (by "
                        "default an existing CSV is kept and the run refuses to start)")
    p.add_argument("--list", action="store_true", help="print the protocols and exit")
    p.add_argument("--quiet", action="store_true")
    return p


def describe_protocols() -> str:
    """Every protocol's axes, levels, seeds and episode count, as text."""
    lines = []
    for proto in PROTOCOLS.values():
        lines.append(f"{proto.name} (version {proto.version}, digest {proto.digest()[:12]}): "
                     f"{proto.description}")
        lines.append(f"  env {proto.env_id} {dict(proto.env_kwargs) or ''}; nominal starts "
                     f"seeds {proto.nominal_seeds[0]}..{proto.nominal_seeds[-1]}, each level "
                     f"seeds {proto.level_seeds[0]}..{proto.level_seeds[-1]}; "
                     f"{proto.episodes} episodes per controller")
        for axis in proto.axes:
            levels = "; ".join(lv.label for lv in axis.levels)
            lines.append(f"  {axis.name} (weight {axis.weight:g}): {levels}")
    return "\n".join(lines)


def summary(result: ProtocolResult) -> str:
    """One line per axis and the total."""
    nominal = result.level("nominal")
    fig = result.protocol.score_figure
    lines = [f"{result.controller}: nominal success {100 * nominal['success_rate']:.0f} %, "
             f"{fig} {nominal[fig + '_mean']:.2f}; act {result.act_us_per_step:.1f} µs/step "
             f"({result.act_per_env_step:.2f}x the env step); {result.wall_seconds:.0f} s"]
    for axis in result.protocol.axes:
        s = result.axis_scores.get(axis.name)
        lines.append(f"  {axis.name:14s} {'not run' if s is None else f'{s:.3f}'}")
    lines.append(f"  {'total':14s} {result.total:.3f}"
                 + ("" if result.complete else " (partial: axes not run are left out)"))
    return "\n".join(lines)


def _axes_text(text: str) -> list[str]:
    """The axes ``--axes`` names, comma-separated (``SystemExit`` for none at all)."""
    axes = [a.strip() for a in text.split(",") if a.strip()]
    if not axes:
        raise SystemExit(f"error: --axes names no axis, got {text!r}")
    return axes


def _checked_axes(protocol: Protocol, axes: Sequence[str]) -> list[str]:
    """``axes`` as a list, refusing (``SystemExit``) none at all and an axis ``protocol``
    does not have."""
    if not axes:
        raise SystemExit("error: --axes names no axis")
    try:
        for a in axes:
            protocol.axis(a)
    except ValueError as exc:
        raise SystemExit(f"error: --axes: {exc}") from exc
    return list(axes)


def _targets(out: Path, protocol: Protocol, axes: list[str] | None, names: list[str],
             overwrite: bool) -> list[Path]:
    """Each controller's CSV (a partial run's beside the complete one), refusing to start
    (``SystemExit``) when one exists and ``overwrite`` is not given."""
    complete = axes is None or {a.name for a in protocol.axes} <= set(axes)
    targets = [out / result_file_name(protocol, n, complete) for n in names]
    kept = [str(t) for t in targets if t.exists()]
    if kept and not overwrite:
        raise SystemExit(f"error: {', '.join(kept)} already exist(s) (results of the same "
                         "controller and protocol): they are kept; give --overwrite to "
                         "replace them, or another --out")
    return targets


def _spec(option: str, text: str) -> tuple[str | None, str]:
    """``split_name(text)``, refusing an empty spec (``ValueError`` naming the option)."""
    name, spec = split_name(text)
    if not spec.strip():
        raise ValueError(f"{option} needs a value ({'NAME=' if name else ''}SPEC with SPEC "
                         f"not empty), got {text!r}")
    return name, spec


def _entries(controllers: Sequence[str], policies: Sequence[str],
             policy_best: bool) -> list[tuple[str, Any, str]]:
    """``(row name, controller spec or factory, file-name part)`` of every controller asked
    for; ``ValueError`` for an empty spec or a name with no usable character."""
    entries: list[tuple[str, Any]] = []
    for text in controllers:
        name, spec = _spec("--controller", text)
        entries.append((name or controller_name(spec), spec))
    for text in policies:
        name, run = _spec("--policy", text)
        entries.append((name or f"ppo-{Path(run).name}",
                        policy_factory(run, "best" if policy_best else "final")))
    return [(name, obj, safe_name(name)) for name, obj in entries]


def command_line(protocol: str = "drubble-v1", *, controllers: Sequence[str] = (),
                 policies: Sequence[str] = (), policy_best: bool = False,
                 axes: Sequence[str] | None = None, out: str | Path = "leaderboard",
                 overwrite: bool = False, quiet: bool = False) -> list[str]:
    """The arguments of ``python -m drubble_gym.benchmark`` that run :func:`benchmark`
    with these arguments: each ``--controller``, each ``--policy``, ``--policy-best``,
    ``--protocol``, ``--out``, ``--quiet``, ``--overwrite``, ``--axes`` (comma-joined),
    in that order, a flag only when set. What a CSV written by :func:`benchmark` records
    when it is given no ``command``."""
    argv = [a for c in controllers for a in ("--controller", c)]
    argv += [a for pol in policies for a in ("--policy", pol)]
    argv += ["--policy-best"] if policy_best else []
    argv += ["--protocol", protocol, "--out", str(out)]
    argv += (["--quiet"] if quiet else []) + (["--overwrite"] if overwrite else [])
    return argv + ([] if axes is None else ["--axes", ",".join(axes)])


def benchmark(protocol: str = "drubble-v1", *, controllers: Sequence[str] = (),
              policies: Sequence[str] = (), policy_best: bool = False,
              axes: Sequence[str] | None = None, out: str | Path = "leaderboard",
              overwrite: bool = False, quiet: bool = False,
              command: str | None = None) -> int:
    """Run each controller (``[NAME=]SPEC``) and each policy (``[NAME=]RUN``: a run folder
    or a portable ``.npz``; the run's best with ``policy_best``) through ``protocol`` (all
    its axes, or ``axes``), writing one CSV each into ``out`` as its run ends.

    What ``python -m drubble_gym.benchmark`` does with the same options (module
    docstring); every CSV records ``command`` as the command that made it (default:
    :func:`command_line` of these arguments, absolute paths made relative). Refuses with
    ``SystemExit`` before any episode: an unknown protocol or axis, an empty ``out``, a
    bad spec, no controller at all, two controllers of one name, an existing CSV without
    ``overwrite``. Returns the exit status: 0, 1 when a controller failed (the others
    still written) or 2 when an axis's env keywords are refused. Prints progress (none
    with ``quiet``) and each controller's :func:`summary`.
    """
    try:
        proto = get_protocol(protocol)
    except ValueError as exc:
        raise SystemExit(f"error: {exc}") from exc
    axes = None if axes is None else _checked_axes(proto, axes)
    if not str(out).strip():
        raise SystemExit("error: --out must not be empty")
    try:
        entries = _entries(controllers, policies, policy_best)
    except ValueError as exc:
        raise SystemExit(f"error: {exc}") from exc
    if not entries:
        raise SystemExit("error: give at least one --controller or --policy")
    names = [file_name for _, _, file_name in entries]
    if len(set(names)) != len(names):
        raise SystemExit(f"error: two controllers share a name: {names}; name them NAME=SPEC")
    targets = _targets(Path(out), proto, axes, names, overwrite)
    if command is None:
        command = portable_command(PROG, command_line(
            protocol, controllers=controllers, policies=policies, policy_best=policy_best,
            axes=axes, out=out, overwrite=overwrite, quiet=quiet))
    return _run_entries(entries, targets, proto, axes, command, overwrite, quiet)


def _run_entries(entries: list[tuple[str, Any, str]], targets: list[Path], protocol: Protocol,
                 axes: list[str] | None, command: str, overwrite: bool, quiet: bool) -> int:
    """Run each entry through ``protocol`` and write its CSV to its target (the body of
    :func:`benchmark` once its arguments are checked); the exit status."""
    failures, written = [], []
    t0 = time.time()
    for (name, obj, _), path in zip(entries, targets):
        try:
            result = run_protocol(obj, protocol, name=name, axes=axes,
                                  progress=None if quiet else print)
        except ProtocolUnavailable as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        except ControllerError as exc:
            failures.append(str(exc))
            print(f"error: {exc}", file=sys.stderr)
            continue
        try:
            written.append(write_csv(result, path, command, overwrite=overwrite))
        except FileExistsError as exc:  # written by someone else while this one ran
            failures.append(str(exc))
            print(f"error: {exc}", file=sys.stderr)
            continue
        print(summary(result))
    print(f"wrote {', '.join(map(str, written)) or 'nothing'} ({time.time() - t0:.0f} s)")
    if failures:
        print(f"{len(failures)} controller(s) failed:\n  " + "\n  ".join(failures),
              file=sys.stderr)
        return 1
    return 0


def main(argv: list[str] | None = None, prog: str = PROG) -> int:
    """``python -m drubble_gym.benchmark``: parse ``argv`` (``sys.argv[1:]`` when None)
    and :func:`benchmark`, recording ``prog argv`` as each CSV's command."""
    args = build_parser().parse_args(argv)
    if args.list:
        print(describe_protocols())
        return 0
    return benchmark(args.protocol, controllers=args.controller, policies=args.policy,
                     policy_best=args.policy_best,
                     axes=None if args.axes is None else _axes_text(args.axes), out=args.out,
                     overwrite=args.overwrite, quiet=args.quiet,
                     command=portable_command(prog, sys.argv[1:] if argv is None else argv))
