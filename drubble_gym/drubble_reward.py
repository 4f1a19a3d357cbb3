"""The weights of Drubble-v0's reward (docs/design.md, section 7 "Drubble-v0"), in a
module that imports nothing, so that the env (``envs/drubble.py``) and the controllers
that plan on the same cost (``controllers/mpc.py``) read them from one place without
the controllers importing an env."""

#: m: the tracking reward falls by e per this much seat error
SEAT_LENGTH_SCALE = 0.25
#: the weight of the effort term, ``-EFFORT_WEIGHT · |a|² / 4``
EFFORT_WEIGHT = 0.05
