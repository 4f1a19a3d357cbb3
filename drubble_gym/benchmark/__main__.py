"""``python -m drubble_gym.benchmark`` (see :mod:`drubble_gym.benchmark.cli`)."""

import sys

from .cli import main

sys.exit(main())
