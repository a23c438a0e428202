"""The edges' commands. Each module collects its commands on a module-level
`commands = typer.Typer()` and exposes `register(app)`, which `showc.cli` calls: the command
modules never import `showc.cli`, so there is no import cycle."""
