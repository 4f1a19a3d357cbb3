"""docs/leaderboard.md from the committed benchmark CSVs."""
