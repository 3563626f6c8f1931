"""The subcommands of `vcontroller` (vcontroller/cli.py), one module each; nothing here."""

__all__: list[str] = []
