"""The durable store of sample and learned trajectories, and its node."""
