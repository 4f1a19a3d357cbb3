"""The run folder: its layout, safe writes, lock and learning curves."""
