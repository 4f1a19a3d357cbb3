"""Ray RLlib PPO and Ray Tune sweeps."""
