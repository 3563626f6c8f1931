"""A small, honest StationControl double for the CSI tests (tests/csi only).

Each channel is an actuator against a linear spring: force = k·displacement.  Ramps move the
active control mode's command linearly over *simulated* time, advanced by ``tick(dt)``, and
only while the HSM is at high pressure (with hydraulics off the actuator holds, as a tripped
793 does).  The HSM needs ``hsm_delay`` s at low before high; interlocks refuse power-on and
drop it.  The real station replaces this in the integration tests.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from vcontroller.station.control import (
    ChannelInfo,
    LimitInfo,
    ModeInfo,
    SignalInfo,
    StationError,
)


@dataclass
class _Ramp:
    channels: dict[str, tuple[float, float]]  # channel -> (start command, target)
    duration: float
    elapsed: float = 0.0
    superseded: bool = False

    @property
    def done(self) -> bool:
        return self.superseded or self.elapsed >= self.duration


class SimStation:
    """Channels "Ch 1".."Ch n", each with Displacement (mm) and Force (kN) modes."""

    system_rate = 1024

    def __init__(
        self,
        n_channels: int = 2,
        stiffness: float = 2.0,
        hsm_delay: float = 0.005,
        name: str = "Virtual Frame",
    ) -> None:
        self.name = name
        self.channel_names = [f"Ch {i + 1}" for i in range(n_channels)]
        self.k = {ch: stiffness * (i + 1) for i, ch in enumerate(self.channel_names)}  # kN/mm
        self.disp = {ch: 0.0 for ch in self.channel_names}  # mm
        self.mode = {ch: "Displacement" for ch in self.channel_names}
        self.hsm_delay = hsm_delay
        self.t = 0.0
        self._hsm = "off"
        self._hsm_target = "off"
        self._hsm_since = 0.0
        self._interlocks: list[str] = []
        self._ramps: dict[int, _Ramp] = {}
        self._active: dict[str, int] = {}
        self._next_ramp = 100
        self.calls: list[tuple[str, object]] = []
        self.temperature_c = 40.0

    # ------------------------------------------------------------ simulation

    def tick(self, dt: float) -> None:
        """Advance simulated time by ``dt`` s."""
        self.t += dt
        moving = self._hsm_target not in (self._hsm, "off")
        if moving and self.t - self._hsm_since >= self.hsm_delay:
            self._hsm = "low" if self._hsm == "off" else self._hsm_target
            self._hsm_since = self.t
        if self._hsm != "high":
            return
        for rid in set(self._active.values()):
            ramp = self._ramps[rid]
            ramp.elapsed = min(ramp.elapsed + dt, ramp.duration)
            frac = 1.0 if ramp.duration == 0.0 else ramp.elapsed / ramp.duration
            for ch, (start, target) in ramp.channels.items():
                cmd = target if frac >= 1.0 else start + (target - start) * frac
                self._set_command(ch, cmd)

    def trip(self, cause: str) -> None:
        """An interlock: hydraulics off at once, latched until clear()."""
        self._interlocks.append(cause)
        self._hsm = self._hsm_target = "off"

    def clear(self) -> None:
        self._interlocks.clear()

    def _command(self, ch: str) -> float:
        return self.disp[ch] if self.mode[ch] == "Displacement" else self.k[ch] * self.disp[ch]

    def _set_command(self, ch: str, cmd: float) -> None:
        self.disp[ch] = cmd if self.mode[ch] == "Displacement" else cmd / self.k[ch]

    # ------------------------------------------------------------ StationControl

    def time(self) -> float:
        return self.t

    def signals(self) -> Sequence[SignalInfo]:
        out = [SignalInfo("Time", "Time", "s", 0.0, 1e9)]
        for ch in self.channel_names:
            out.append(SignalInfo(f"{ch} Displacement", "Length", "mm", -100.0, 100.0))
            out.append(SignalInfo(f"{ch} Force", "Force", "kN", -500.0, 500.0))
            out.append(SignalInfo(f"{ch} Output", "Voltage", "V", -10.0, 10.0))
        out.append(SignalInfo("Oil Temperature", "Temperature", "deg_C", 0.0, 100.0))
        out.append(SignalInfo("Broken Gauge", "Strain", "mm/mm", -0.01, 0.01))
        return out

    def read(self, names: Sequence[str]) -> list[float]:
        values: list[float] = []
        for name in names:
            if name == "Time":
                values.append(self.t)
            elif name == "Oil Temperature":
                values.append(self.temperature_c)
            elif name == "Broken Gauge":
                values.append(math.nan)
            else:
                ch, _, what = name.rpartition(" ")
                if ch not in self.disp or what not in ("Displacement", "Force", "Output"):
                    raise StationError(f"unknown signal {name!r}")
                d = self.disp[ch]
                values.append({"Displacement": d, "Force": self.k[ch] * d, "Output": d / 10}[what])
        return values

    def signal_status(self, name: str) -> str:
        self.read([name])
        return "invalid" if name == "Broken Gauge" else "ok"

    def channels(self) -> Sequence[ChannelInfo]:
        return [
            ChannelInfo(
                ch,
                (ModeInfo("Displacement", f"{ch} Displacement"), ModeInfo("Force", f"{ch} Force")),
                self.mode[ch],
            )
            for ch in self.channel_names
        ]

    def set_control_mode(self, channel: str, mode: str) -> None:
        self.calls.append(("set_control_mode", (channel, mode)))
        if channel not in self.mode:
            raise StationError(f"unknown channel {channel!r}")
        if mode not in ("Displacement", "Force"):
            raise StationError(f"channel {channel!r} has no mode {mode!r}")
        self.mode[channel] = mode  # bumpless: the command follows the new feedback

    def hsm_state(self) -> str:
        return self._hsm

    def request_hsm(self, state: str) -> None:
        self.calls.append(("request_hsm", state))
        if state == "off":
            self._hsm = self._hsm_target = "off"
            return
        if state not in ("low", "high"):
            raise StationError(f"unknown HSM state {state!r}")
        if self._interlocks:
            raise StationError(
                "Cannot turn on hydraulic power: interlock set ("
                + "; ".join(self._interlocks)
                + ")"
            )
        if state == "high" and self._hsm == "off":
            raise StationError("HSM high needs HSM low first")
        self._hsm_target = state
        self._hsm_since = self.t

    def interlocks(self) -> list[str]:
        return list(self._interlocks)

    def reset_interlocks(self) -> list[str]:
        return list(self._interlocks)

    def program_state(self) -> str:
        return "run" if self._hsm == "high" else "stop"

    def ramp(self, targets: Mapping[str, float], ramp_time: float) -> int:
        self.calls.append(("ramp", (dict(targets), ramp_time)))
        if self._hsm != "high":
            raise StationError("cannot ramp: hydraulics are not at high pressure")
        for ch, target in targets.items():
            if ch not in self.disp:
                raise StationError(f"unknown channel {ch!r}")
            if not math.isfinite(target):
                raise StationError(f"target for {ch!r} is not finite")
        rid = self._next_ramp
        self._next_ramp += 1
        for ch in targets:
            old = self._active.get(ch)
            if old is not None:
                self._ramps[old].superseded = True
            self._active[ch] = rid
        self._ramps[rid] = _Ramp(
            {ch: (self._command(ch), float(v)) for ch, v in targets.items()}, ramp_time
        )
        return rid

    def ramp_done(self, ramp_id: int) -> bool:
        if ramp_id not in self._ramps:
            raise StationError(f"unknown ramp {ramp_id}")
        return self._ramps[ramp_id].done

    def set_setpoint(self, channel: str, value: float) -> None:
        if channel not in self.disp:
            raise StationError(f"unknown channel {channel!r}")
        self._set_command(channel, value)

    def limits(self) -> Sequence[LimitInfo]:
        return []

    def set_limit(
        self,
        signal: str,
        kind: str,
        value: float,
        action: str | None = None,
        enabled: bool | None = None,
    ) -> None:
        raise StationError("the simulated station has no limit detectors")

    def matrix(self, kind: str, dofs: Sequence[str]) -> list[list[float]]:
        n = len(dofs)
        out = [[0.0] * n for _ in range(n)]
        if kind in ("k_init", "k_tangent"):
            for i, ch in enumerate(dofs):
                out[i][i] = self.k[ch]
        return out
