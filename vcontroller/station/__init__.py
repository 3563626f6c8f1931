"""The station: its file (docs/station-file.md), its tick function and its runtime."""

__all__: list[str] = []
