"""Where DrubbleVolley-v0's observation keeps the score, in a module that imports
nothing, so that the env (``envs/volley.py``) and the run-folder rules
(``controllers/run_files.py``) read it from one place without importing each other."""

VOLLEY_ID = "DrubbleVolley-v0"
#: the observer's points, then the other player's
SCORE_OWN, SCORE_OTHER = 22, 23
