"""``python -m train [fit]``: an env's default entry, trained and then reported on.

The training is :mod:`train.sb3.fit` (its flags); a run that trains to its end is
reported on by :func:`train.evaluation.report.finish`: the baseline on the
evaluation seeds, the time to reach it, the learning curve, the GIF and the final
evaluation on the benchmark seeds.
"""

from __future__ import annotations

import argparse

from train.evaluation.report import finish
from train.sb3 import fit


def build_parser() -> argparse.ArgumentParser:
    return fit.build_parser()


def run(args: argparse.Namespace) -> int:
    return fit.run(args, finish)
