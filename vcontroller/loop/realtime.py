"""Real-time scheduling for the thread that paces the ticks: SCHED_FIFO, one CPU, locked memory.

``vcontroller run`` and ``rehearse`` turn ``--rt-priority N``, ``--cpu N`` and ``--require-rt``
into a ``Request`` (``parse_request``) and ``configure`` it for this process; the real-time
clock ``engage``s it in the thread that waits for the deadlines when it starts, after the
recorder's writer and a ``--client`` model were started, so neither inherits the loop's CPU
or priority (SCHED_RESET_ON_FORK keeps children started later at normal scheduling too).
With a priority, memory is locked (``mlockall(MCL_CURRENT | MCL_FUTURE)``: no page fault in
the loop) and the garbage collector frozen.  What the system refuses is said in one line that
names the remedy, and the loop goes on with what it was granted, unless the request requires
it (``RealtimeRefused``).  ``Scheduling`` is what is in force, read back from the kernel, for
the run summary and the status line.  See docs/realtime.md.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import errno
import gc
import os
import resource
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass, field

from vcontroller.loop.clocks import SPIN_MARGIN_NS

__all__ = ["FIFO_SPIN_MARGIN_NS", "RealtimeRefused", "Request", "Scheduling", "compact",
           "configure", "configured", "describe", "engage", "last_engaged", "parse_request",
           "probe", "refusal_line", "release", "say"]

# sleep-spin's spin window under SCHED_FIFO: a FIFO thread has no timer slack and preempts
# normal threads when its timer fires, so its sleep overshoots by p50 21-35 us, p99 50-77 us
# (measured on the project's 2-core VM under load, docs/realtime.md); 100 us covers the p99
# and keeps the spinning share of a 4096 Hz period at about 40 %, far below the kernel's
# real-time throttling (95 % of each second)
FIFO_SPIN_MARGIN_NS = 100_000

MCL_CURRENT, MCL_FUTURE = 1, 2
CAP_IPC_LOCK, CAP_SYS_NICE = 14, 23
SETCAP = "sudo setcap cap_sys_nice,cap_ipc_lock+ep $(readlink -f .venv/bin/python)"
SPIN_UNDER_FIFO = (
    "real time: this thread already runs under {policy} (chrt?) and the strategy is spin: the "
    "kernel's real-time throttling (/proc/sys/kernel/sched_rt_runtime_us) will stall it for "
    "tens of ms every second; use --strategy sleep-spin"
)
STRATEGY_REFUSED = (
    "--rt-priority with --strategy spin is refused: a SCHED_FIFO thread that never sleeps is "
    "throttled by the kernel's real-time bandwidth limit (/proc/sys/kernel/sched_rt_runtime_us"
    ", 95 % of each second by default) and stalls for tens of ms; use sleep-spin (the default)"
)


class RealtimeRefused(RuntimeError):
    """The system refused scheduling that ``--require-rt`` requires (exit status 1)."""


@dataclass(frozen=True)
class Request:
    """What the command line asked: a FIFO priority (1-99), a CPU, whether it is required."""

    priority: int | None = None
    cpu: int | None = None
    require: bool = False

    @property
    def empty(self) -> bool:
        return self.priority is None and self.cpu is None

    def as_dict(self) -> dict:
        return {"priority": self.priority, "cpu": self.cpu, "require": self.require}


@dataclass
class Scheduling:
    """The scheduling in force in the loop's thread, and what was refused on the way."""

    policy: str
    priority: int
    cpus: list[int]
    memory_locked: bool
    gc_frozen: bool
    spin_margin_us: float
    request: Request = field(default_factory=Request)
    refused: list[str] = field(default_factory=list)

    @property
    def fifo(self) -> bool:
        return self.policy in ("SCHED_FIFO", "SCHED_RR")

    def as_dict(self) -> dict:
        return {"policy": self.policy, "priority": self.priority, "cpus": self.cpus,
                "memory_locked": self.memory_locked, "gc_frozen": self.gc_frozen,
                "spin_margin_us": self.spin_margin_us, "requested": self.request.as_dict(),
                "refused": list(self.refused)}


def _cpu_list(cpus: list[int]) -> str:
    """[0, 1, 2, 5] -> "0-2,5" (the kernel's cpu-list format)."""
    runs: list[list[int]] = []
    for c in sorted(cpus):
        if runs and runs[-1][1] == c - 1:
            runs[-1][1] = c
        else:
            runs.append([c, c])
    return ",".join(str(a) if a == b else f"{a}-{b}" for a, b in runs)


def describe(s: dict) -> str:
    """The summary's line: ``SCHED_FIFO priority 50, CPU 1, memory locked``."""
    policy = (f"{s['policy']} priority {s['priority']}" if s["priority"]
              else f"normal ({s['policy']})")
    cpus = s["cpus"]
    text = (f"{policy}, {'CPU' if len(cpus) == 1 else 'CPUs'} {_cpu_list(cpus)}, memory "
            f"{'locked' if s['memory_locked'] else 'not locked'}")
    if s["refused"]:
        text += "; refused: " + "; ".join(s["refused"])
    return text


def compact(s: dict) -> str:
    """The status line's form: ``FIFO 50 cpu 1 mlock``, ``normal``, ``normal (refused)``."""
    text = f"FIFO {s['priority']}" if s["priority"] else "normal"
    if s["requested"]["cpu"] is not None:
        text += f" cpu {_cpu_list(s['cpus'])}"
    if s["memory_locked"]:
        text += " mlock"
    if s["refused"]:
        text += " (refused)"
    return text


def parse_request(priority: str | None, cpu: str | None, require: bool = False,
                  strategy: str = "sleep-spin", clock: str = "realtime") -> Request:
    """Check the options' values before anything starts; ValueError says what is wrong."""
    if priority is None and cpu is None:
        if require:
            raise ValueError("--require-rt needs --rt-priority N and/or --cpu N")
        return Request()
    if clock != "realtime":
        raise ValueError("--rt-priority and --cpu set the real-time loop's scheduling; with "
                         "--clock fast there is no real-time loop (give --clock realtime)")
    prio = None
    if priority is not None:
        lo, hi = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(
            os.SCHED_FIFO)
        try:
            prio = int(priority)
        except ValueError:
            raise ValueError(f"--rt-priority {priority!r}: give an integer SCHED_FIFO "
                             f"priority from {lo} to {hi}") from None
        if not lo <= prio <= hi:
            raise ValueError(f"--rt-priority {prio}: SCHED_FIFO priorities go from {lo} to "
                             f"{hi} (50 is chrt's usual choice)")
        if strategy == "spin":
            raise ValueError(STRATEGY_REFUSED)
    core = None
    if cpu is not None:
        allowed = sorted(os.sched_getaffinity(0))
        try:
            core = int(cpu)
        except ValueError:
            raise ValueError(f"--cpu {cpu!r}: give one CPU number among those this process "
                             f"may use ({_cpu_list(allowed)})") from None
        if core not in allowed:
            raise ValueError(f"--cpu {core}: not among the CPUs this process may use "
                             f"({_cpu_list(allowed)})")
    return Request(prio, core, require)


_lock = threading.Lock()
_request = Request()
_say: Callable[[str], None] | None = None
_engaged: dict | None = None  # the thread engaged, and what to restore
_last: Scheduling | None = None


def configure(request: Request, say: Callable[[str], None] | None = None) -> None:
    """Set this process's request; ``say`` gets the refusal line at ``engage`` (default:
    stderr)."""
    global _request, _say
    _request, _say = request, say


def configured() -> Request:
    return _request


def say(line: str) -> None:
    """A line for the user: to the configured ``say``, or stderr."""
    (_say or (lambda text: sys.stderr.write(text + "\n")))(line)


def _caps() -> int:
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("CapEff:"):
                    return int(line.split()[1], 16)
    except OSError:
        pass
    return 0


def _libc():
    return ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)


def _kb(limit: int) -> str:
    return "unlimited" if limit == resource.RLIM_INFINITY else f"{limit // 1024} kB"


def _set_fifo(priority: int) -> str | None:
    """SCHED_FIFO for the calling thread; the refusal's text, or None."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK,
                              os.sched_param(priority))
        return None
    except OSError as exc:
        soft = resource.getrlimit(resource.RLIMIT_RTPRIO)[0]
        if exc.errno == errno.EPERM and not _caps() >> CAP_SYS_NICE & 1:
            why = f"no CAP_SYS_NICE and RLIMIT_RTPRIO {soft}"
        elif exc.errno == errno.EPERM:
            why = ("EPERM with CAP_SYS_NICE: the container's cgroup grants no real-time CPU "
                   "time (cpu.rt_runtime_us)")
        else:
            why = os.strerror(exc.errno or 0)
        return f"SCHED_FIFO priority {priority} ({why})"


def _lock_memory() -> str | None:
    """mlockall(MCL_CURRENT | MCL_FUTURE); the refusal's text, or None.

    Under a finite RLIMIT_MEMLOCK without CAP_IPC_LOCK the lock is refused before it is
    tried: locking future allocations would make them fail once the limit is reached, in the
    middle of a run.
    """
    soft = resource.getrlimit(resource.RLIMIT_MEMLOCK)[0]
    if not _caps() >> CAP_IPC_LOCK & 1 and soft != resource.RLIM_INFINITY:
        return f"memory lock (no CAP_IPC_LOCK and RLIMIT_MEMLOCK {_kb(soft)})"
    try:
        libc = _libc()
        if libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0:
            return None
        err = ctypes.get_errno()
    except (OSError, AttributeError) as exc:
        return f"memory lock (mlockall unavailable: {exc})"
    return f"memory lock ({errno.errorcode.get(err, err)}: {os.strerror(err)}, " \
           f"RLIMIT_MEMLOCK {_kb(soft)})"


def _unlock_memory() -> None:
    with contextlib.suppress(OSError, AttributeError):
        _libc().munlockall()


def _set_cpu(cpu: int) -> str | None:
    try:
        os.sched_setaffinity(0, {cpu})
        return None
    except OSError as exc:
        allowed = _cpu_list(sorted(os.sched_getaffinity(0)))
        return f"CPU {cpu} ({os.strerror(exc.errno or 0)}; this process may use {allowed})"


def refusal_line(refused: list[str], require: bool) -> str:
    """One line: what was refused, how to allow it, and what happens now."""
    hints = []
    if any(r.startswith("SCHED_FIFO") for r in refused):
        hints.append("`ulimit -r 99` (limits.conf: `USER - rtprio 99`)")
    if any(r.startswith("memory lock") for r in refused):
        hints.append("`ulimit -l unlimited` (limits.conf: `USER - memlock unlimited`)")
    allow = (f"; allow it with `{SETCAP}` or " + " and ".join(hints)) if hints else ""
    then = ("--require-rt: not running" if require
            else "going on with normal scheduling (--require-rt stops instead)")
    return f"real time: refused {'; '.join(refused)}{allow}; {then}"


def _apply(request: Request) -> tuple[list[str], dict]:
    """Apply the request to the calling thread; the refusals and what to restore."""
    before = {"policy": os.sched_getscheduler(0), "param": os.sched_getparam(0),
              "cpus": os.sched_getaffinity(0), "locked": False, "gc": False}
    # pinned, then locked, then FIFO: once the thread is FIFO, the rest is in force
    cpu = _set_cpu(request.cpu) if request.cpu is not None else None
    lock = fifo = None
    if request.priority is not None:
        lock = _lock_memory()
        before["locked"] = lock is None
        fifo = _set_fifo(request.priority)
    refused = [why for why in (fifo, lock, cpu) if why]
    return refused, before


def _restore(before: dict) -> None:
    policy = before["policy"] & ~os.SCHED_RESET_ON_FORK
    with contextlib.suppress(OSError):
        os.sched_setscheduler(0, policy, before["param"])
    with contextlib.suppress(OSError):
        os.sched_setaffinity(0, before["cpus"])
    if before["locked"]:
        _unlock_memory()
    if before["gc"]:
        gc.unfreeze()


def probe(request: Request) -> list[str]:
    """Try the request on the calling thread and undo it: what the system would refuse."""
    if request.empty:
        return []
    refused, before = _apply(request)
    _restore(before)
    return refused


_POLICIES = {os.SCHED_OTHER: "SCHED_OTHER", os.SCHED_FIFO: "SCHED_FIFO",
             os.SCHED_RR: "SCHED_RR", os.SCHED_BATCH: "SCHED_BATCH",
             os.SCHED_IDLE: "SCHED_IDLE"}


def _in_force(request: Request, refused: list[str], locked: bool, frozen: bool) -> Scheduling:
    policy = os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK
    fifo = policy in (os.SCHED_FIFO, os.SCHED_RR)
    return Scheduling(_POLICIES.get(policy, str(policy)), os.sched_getparam(0).sched_priority,
                      sorted(os.sched_getaffinity(0)), locked, frozen,
                      (FIFO_SPIN_MARGIN_NS if fifo else SPIN_MARGIN_NS) / 1000,
                      request, list(refused))


def engage(request: Request | None = None) -> Scheduling:
    """Apply the configured request to the calling thread (once: again is a no-op) and
    return what is in force.  Raises RealtimeRefused when a required part is refused (what
    was granted is undone first)."""
    global _engaged, _last
    request = _request if request is None else request
    me = threading.get_ident()
    with _lock:
        if _engaged is not None and _engaged["thread"] == me:
            return _engaged["scheduling"]
        refused, before = ([], None) if request.empty else _apply(request)
        if refused and request.require:
            _restore(before)
            raise RealtimeRefused(refusal_line(refused, True))
        if refused:
            say(refusal_line(refused, False))
        frozen = False
        if request.priority is not None and before is not None:
            gc.collect()
            gc.freeze()
            before["gc"] = frozen = True
        sched = _in_force(request, refused, bool(before and before["locked"]), frozen)
        if before is not None:
            _engaged = {"thread": me, "before": before, "scheduling": sched}
        _last = sched
        return sched


def release() -> None:
    """Undo what ``engage`` applied, if the calling thread engaged it."""
    global _engaged
    with _lock:
        if _engaged is not None and _engaged["thread"] == threading.get_ident():
            _restore(_engaged["before"])
            _engaged = None


def last_engaged() -> Scheduling | None:
    """What the last ``engage`` put in force (the rehearsal's summary reads it)."""
    return _last
