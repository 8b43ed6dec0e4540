"""What researchers publish from runs: summary tables and learning curves."""
