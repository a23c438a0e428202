"""Names the compiled folder and every edge agree on."""

from __future__ import annotations


def drone_name(index: int) -> str:
    """drone_NNN of the drone at 0-based `index` (drone_001 is index 0)."""
    return f"drone_{index + 1:03d}"
