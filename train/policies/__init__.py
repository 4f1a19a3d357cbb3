"""A policy from any run folder, and its portable numpy export."""
