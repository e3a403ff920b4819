"""ResBench baselines: ProMP, gates, residual composition and RL glue, one file per idea."""
