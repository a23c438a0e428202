"""showc: a ground-station compiler for drone light shows."""

__version__ = "0.1.0"
