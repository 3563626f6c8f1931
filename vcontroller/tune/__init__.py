"""Tuning a control channel as the 793 tuning panel does (docs/tuning.md)."""

__all__: list[str] = []
