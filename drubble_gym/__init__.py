"""drubble-gym: Gymnasium environments for the game dRuBbLe.

Importing the package registers the environment ids with Gymnasium.
"""

from .params import Params

__version__ = "0.1.0"
__all__ = ["Params", "__version__"]
