"""Stable-Baselines3 training: settings, envs, callbacks, checkpoints, policies, the run."""
