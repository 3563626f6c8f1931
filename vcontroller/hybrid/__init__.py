"""Hybrid simulation (docs/hybrid.md); the ports themselves live in vcontroller.ports."""

__all__: list[str] = []
