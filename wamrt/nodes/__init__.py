"""Built-in runtime nodes (the drivers' nodes live with their drivers)."""
