"""``python -m codegen``: derive, verify and write the generated dynamics module.

Writes ``drubble_gym/generated_dynamics.py`` (numba) and
``drubble_gym/generated_casadi.py`` (the same model for CasADi).
``python -m codegen --check`` regenerates both in memory and exits 1, showing
the difference, when a committed module is out of date.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from . import casadi_model
from .committed import staleness
from .generate import COMMAND, GENERATED_PATH, generate_source

ROOT = Path(__file__).resolve().parent.parent


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog=COMMAND, description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true",
                        help="compare with the committed module instead of writing it")
    parser.add_argument("--output", type=Path, default=ROOT / GENERATED_PATH,
                        help=f"where the module lives (default: {GENERATED_PATH})")
    args = parser.parse_args(argv)

    start = time.perf_counter()
    source = generate_source()
    elapsed = time.perf_counter() - start
    target: Path = args.output

    if args.check:
        casadi_ok, casadi_report = casadi_model.check()
        print(casadi_report)
        stale = staleness(target, source, COMMAND)
        if stale is None and casadi_ok:
            print(f"{target} is up to date (Kane = Lagrange verified; {elapsed:.1f} s)")
            return 0
        if stale is None:
            return 1
        diff, message = stale
        sys.stdout.write(diff)
        print(f"\n{message}", file=sys.stderr)
        return 1

    target.write_text(source)
    print(f"wrote {target} ({len(source.splitlines())} lines; derived, verified and "
          f"generated in {elapsed:.1f} s)")
    print(casadi_model.write())
    return 0


if __name__ == "__main__":
    sys.exit(main())
