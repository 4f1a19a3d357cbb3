"""``python -m train``: PPO on Drubble-v0 by default (see ``train/train.py``)."""

import sys

from train.train import main

if __name__ == "__main__":
    sys.exit(main())
