"""The command line's two consoles: results on stdout, errors and progress on stderr.

Their own module so that `showc.cli` (which prints errors) and the command modules of
`showc.commands` (which print results) share them without importing each other.
"""

from __future__ import annotations

from rich.console import Console

stderr = Console(stderr=True)
stdout = Console()
