"""Training: expert data from exact multistart solves, and the learned warm-start policy."""
