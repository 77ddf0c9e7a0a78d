"""The intervention state machine (Algorithm 1), trajectory execution and the durable trajectory store."""
