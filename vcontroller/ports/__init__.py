"""The ports a station serves: console (docs/console.md), hybrid clients (docs/hybrid.md)."""

__all__: list[str] = []
