"""What a running station offers to its ports (hybrid protocols, CSI, console).

Everything here is in station (system) units: mm, kN, s, unless a signal's unit says otherwise.
The running station (``vcontroller.loop.runner``) implements ``StationControl``; ports call it
between ticks, never from another thread.

An operation either does all it was asked or refuses with a StationError and changes nothing:
values must be finite, a command within its active mode's feedback full scale, a limit within
its signal's full scale (docs/console.md, "What is refused").
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

__all__ = ["ChannelInfo", "LimitInfo", "ModeInfo", "SignalInfo", "StationControl", "StationError"]


class StationError(Exception):
    """A request the station refuses, with the message a 793 operator would see."""


@dataclass(frozen=True, slots=True)
class SignalInfo:
    name: str
    dimension: str  # "Length", "Force", "Voltage", "Time", "Unitless", ...
    unit: str  # "mm", "kN", "V", "s", ...
    fullscale_min: float
    fullscale_max: float


@dataclass(frozen=True, slots=True)
class ModeInfo:
    name: str  # control mode name, e.g. "Displacement"
    feedback: str  # feedback signal name, e.g. "Ch 1 Displacement"


@dataclass(frozen=True, slots=True)
class ChannelInfo:
    name: str  # control channel name, e.g. "Ch 1"
    modes: tuple[ModeInfo, ...]
    active_mode: str


@dataclass(frozen=True, slots=True)
class LimitInfo:
    signal: str
    kind: str  # "upper" or "lower"
    value: float
    action: str  # "indicate", "station power off", "interlock", "program stop", "program hold"
    enabled: bool
    tripped: bool


class StationControl(Protocol):
    """The operations a port may ask of the running station."""

    name: str
    system_rate: int

    def time(self) -> float:
        """Station time in s (simulated time in the fast clock)."""
        ...

    def signals(self) -> Sequence[SignalInfo]: ...

    def read(self, names: Sequence[str]) -> list[float]:
        """Current values of the named signals (StationError for an unknown name)."""
        ...

    def signal_status(self, name: str) -> str:
        """"ok", "out of range", "saturated" or "invalid"."""
        ...

    def channels(self) -> Sequence[ChannelInfo]: ...

    def set_control_mode(self, channel: str, mode: str) -> None: ...

    def hsm_state(self) -> str:
        """"off", "low" or "high" (the state reached, not the one requested)."""
        ...

    def request_hsm(self, state: str) -> None:
        """Ask for HSM off/low/high; StationError when refused (e.g. an interlock is set)."""
        ...

    def interlocks(self) -> list[str]:
        """Causes of the latched interlocks, empty when none."""
        ...

    def reset_interlocks(self) -> list[str]:
        """Interlock Reset: clears latched interlocks whose cause is gone; returns the rest."""
        ...

    def program_state(self) -> str:
        """"run", "hold" or "stop"."""
        ...

    def set_program_state(self, state: str) -> None:
        """Run, hold or stop the program (command generators and ramps); StationError when
        the station is interlocked and ``run`` is asked for."""
        ...

    def ramp(self, targets: Mapping[str, float], ramp_time: float) -> int:
        """Ramp each named control channel's command to its target over ramp_time s.

        Targets are in the units of the channel's active control mode. Returns a ramp id.
        """
        ...

    def ramp_done(self, ramp_id: int) -> bool: ...

    def set_setpoint(self, channel: str, value: float, ramp_time: float = 0.0) -> None:
        """Move the channel's setpoint to ``value`` over ``ramp_time`` s.  The setpoint is
        added to the program command, as on the 793: command = setpoint + program."""
        ...

    def command_parts(self, channel: str) -> tuple[float, float]:
        """(setpoint, program command) as of the last tick; their sum is the command."""
        ...

    def set_gains(self, channel: str, **gains: float) -> None:
        """Change the active mode's P, I, D, F gains."""
        ...

    def auto_offset(self, signal: str) -> float:
        """Zero a sensor's reading (limited to half its full scale); returns the offset."""
        ...

    def limits(self) -> Sequence[LimitInfo]: ...

    def set_limit(
        self,
        signal: str,
        kind: str,
        value: float,
        action: str | None = None,
        enabled: bool | None = None,
    ) -> None: ...

    def matrix(self, kind: str, dofs: Sequence[str]) -> list[list[float]]:
        """Specimen matrix "k_init", "k_tangent", "damp" or "mass" for the named channels."""
        ...

    def add_listener(self, listener: Callable[[str], None]) -> None:
        """Have ``listener(message)`` called on each station event (limit trips, interlocks,
        HSM changes, faults, and what ``notify`` is given); the console pushes them."""
        ...

    def remove_listener(self, listener: Callable[[str], None]) -> None: ...

    def notify(self, message: str) -> None:
        """Report an event to every listener, e.g. a port's "client connected"."""
        ...
