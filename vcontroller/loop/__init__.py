"""The station loop: clocks, the runner and its watchdog; import the modules themselves."""

__all__: list[str] = []
