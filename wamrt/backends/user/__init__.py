"""The simulated person: the synthetic user, its depth rendering, and the skeleton sources built on them."""
