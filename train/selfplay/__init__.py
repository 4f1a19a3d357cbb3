"""Self-play on the two-player envs: settings, pool, trainer, selection, default entry."""
