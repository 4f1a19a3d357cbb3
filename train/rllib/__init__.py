"""Ray RLlib PPO, league self-play on Volley and Ray Tune sweeps."""
