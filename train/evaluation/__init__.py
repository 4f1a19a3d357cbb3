"""Evaluate, benchmark, matches, leaderboard rows, ceiling and the report after training."""
