"""The controller benchmark: fixed, versioned, scored robustness protocols.

Bring your own controller and run it from Python::

    from drubble_gym.benchmark import run_protocol, write_csv

    result = run_protocol("mypackage.control:MyController", "drubble-v1")
    print(result.total, result.axis_scores)
    write_csv(result, "leaderboard/drubble-v1_mine.csv")

or from the command line, ``python -m drubble_gym.benchmark --controller
mypackage.control:MyController`` (:mod:`drubble_gym.benchmark.cli`). The
protocols (:mod:`~drubble_gym.benchmark.protocol`): ``drubble-v1`` on
``Drubble-v0`` and ``juggle-v1`` on ``DrubbleJuggle-v0``. What counts as a
controller: :mod:`~drubble_gym.benchmark.controllers`. The CSV layout:
:mod:`~drubble_gym.benchmark.results`.
"""

from .controllers import BUILTIN, build_controller
from .protocol import PROTOCOLS, RECORDED_DIGESTS, Axis, Level, Protocol, get_protocol
from .results import check_result, read_csv, result_file_name, result_rows, write_csv
from .runner import (
    CheckedController,
    ControllerError,
    ProtocolResult,
    ProtocolUnavailable,
    make_level_env,
    run_episode,
    run_protocol,
)

__all__ = [
    "BUILTIN", "PROTOCOLS", "RECORDED_DIGESTS", "Axis", "CheckedController", "ControllerError",
    "Level", "Protocol",
    "ProtocolResult", "ProtocolUnavailable", "build_controller", "check_result",
    "get_protocol", "make_level_env", "read_csv", "result_file_name", "result_rows",
    "run_episode", "run_protocol", "write_csv",
]
