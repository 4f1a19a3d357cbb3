"""Minari datasets of the controllers and offline RL from them."""
