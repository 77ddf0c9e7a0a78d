"""Benchmarks behind ``wamrt bench``: ``bus`` times wamrt's bus layer against raw zenoh-python."""
