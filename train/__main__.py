"""``python -m train``: the training package's command line (``train/cli.py``)."""

import sys

from train.cli import main

if __name__ == "__main__":
    sys.exit(main())
