"""The abstract source: an async stream of `(host_time_ns, bytes)` chunks from the device link.

Every backend (serial, BLE, replay, simulator) yields raw bytes exactly as they arrived, stamped
by `host_time_ns()` at receipt (the host's monotonic clock, as SPEC.md section 9 says: an NTP step
of the wall clock must not move them), so the recorder can keep them before any parsing. The
recorder writes the wall-clock/monotonic pair at the start of each capture, which joins these
stamps to other sensors' wall-clock times. Live backends reconnect by themselves; `state` says
where they are, and every change is logged once.

A live backend that can write to the device (serial, BLE) is given a
`firmware_protocol.DeviceSession`: on every connect it tells the session and writes the greeting
the session returns, at the session's deadlines it lets it resend or give up, and when the link
drops it tells it so. The session decides every byte; the source only moves them. Its time is
`session_time()`, the monotonic clock in seconds.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import AsyncIterator, Callable, Iterable
from typing import TYPE_CHECKING, ClassVar

import structlog

from wheelinsd.sources.params import NoParams

if TYPE_CHECKING:
    from firmware_protocol import DeviceSession, SessionEvent
    from wheelinsd.io.installation import Layer

STATES = ("idle", "connecting", "connected", "disconnected", "finished")



def host_time_ns() -> int:
    """The receive stamp of a chunk: `time.monotonic_ns()`, the one clock every source uses.

    Monotonic so that pacing a replay and measuring gaps never sees a wall-clock step; the
    capture metadata's `host_clock` pair maps it to wall-clock time (SPEC.md section 9).
    """
    return time.monotonic_ns()


def session_time() -> float:
    """The time a source and the daemon give the device session: `time.monotonic()`, s."""
    return time.monotonic()


MAX_SESSION_LOGS = 20
"""Commands settled other than by an OK ack, and ignored acks, are logged this many times per
source, then only counted (health `device_session`): a device answering garbage cannot flood."""


class Source(ABC):
    """A device link. Iterate `chunks()` once; `close()` stops it from any task.

    A concrete source declares what the registry (`wheelinsd.sources.registry`) needs: its URI
    ``scheme``, what the target is (``target_name``; ``path_target`` when the target is a file
    system path and keeps its slashes), its query parameters (``Params``, a frozen dataclass of
    `wheelinsd.sources.params.param` fields), an ``example`` URI, and ``open``.
    """

    kind = "source"
    finite = False
    holds = False
    """Whether `hold` does anything (the pipeline then paces its reads, `daemon.pacing`)."""
    deliver: Callable[[int, bytes], None] | None = None
    """Set by the consumer before iterating `chunks()`: a source that reads in an event-loop
    callback (serial) then calls it with each chunk there and then, instead of waking the
    iterating task to yield it (one task switch fewer per chunk on the live path); others
    ignore it. `chunks()` must still be iterated: it runs the link and yields the rest; what
    `deliver` raises comes out of it."""
    scheme: ClassVar[str] = ""
    target_name: ClassVar[str] = "target"
    path_target: ClassVar[bool] = False
    Params: ClassVar[type] = NoParams
    example: ClassVar[str] = ""

    @classmethod
    def open(cls, target: str, options: object,
             session: DeviceSession | None = None) -> Source:
        """The source for a parsed URI: ``target`` and ``options`` (an instance of ``Params``);
        ``session`` for links that command the device. Checks that can fail before the daemon
        starts (a missing file, an unknown scenario) raise UserError here."""
        raise NotImplementedError(f"{cls.__name__} does not declare how it opens")

    @classmethod
    def installation(cls, target: str) -> Layer | None:
        """The installation the source's data states (a replayed capture's record, a simulated
        scenario's wheel) as the daemon's base layer under its [filter] table; None when it
        states none or cannot be read (`open` then refuses it at start)."""
        return None

    def __init__(self, name: str, session: DeviceSession | None = None) -> None:
        self.name = name
        self.session = session
        self._session_warnings = 0
        self.state = "idle"
        self.state_since_ns = time.time_ns()
        self.connects = 0
        self.bytes_in = 0
        self.last_error = ""
        self.log = structlog.get_logger("wheelinsd.source").bind(source=name)

    def _set_state(self, state: str, **info: object) -> None:
        """Move to `state`; log only actual changes so an unplugged device does not flood logs.

        Backends retrying a dead link stay in "disconnected" (they do not pass through
        "connecting" again) until a connection succeeds, so one outage is one log line.
        """
        if state == self.state:
            return
        if "error" in info:
            self.last_error = str(info["error"])
        if state == "connected":
            self.connects += 1
        self.state = state
        self.state_since_ns = time.time_ns()
        level = "warning" if state == "disconnected" else "info"
        getattr(self.log, level)("source_state", state=state, **info)

    @abstractmethod
    def chunks(self) -> AsyncIterator[tuple[int, bytes]]:
        """Yield `(host_time_ns, data)` in arrival order; finite sources end, live ones do not."""

    async def close(self) -> None:  # noqa: B027 - optional hook, default does nothing
        """Release the link; the iterator of `chunks()` then ends."""

    def log_session(self, events: Iterable[SessionEvent]) -> None:
        """Log what the session reports: an acked or abandoned command at info, anything else
        (refused, timed out, an ack that matches nothing) as a warning, at most
        `MAX_SESSION_LOGS` warnings."""
        from firmware_protocol import CommandSettled

        for event in events:
            if isinstance(event, CommandSettled) and event.outcome in ("acked", "abandoned"):
                self.log.info("device_command", command=event.code.name, token=event.token,
                              outcome=event.outcome, attempts=event.attempts,
                              latency_s=round(event.latency_s, 4))
                continue
            self._session_warnings += 1
            if self._session_warnings > MAX_SESSION_LOGS:
                continue
            if isinstance(event, CommandSettled):
                self.log.warning("device_command", command=event.code.name, token=event.token,
                                 outcome=event.outcome, attempts=event.attempts,
                                 result=None if event.result is None else event.result.name)
            else:
                self.log.warning("device_ack_ignored", reason=event.reason,
                                 token=event.ack.token, command=event.ack.code.name,
                                 result=event.ack.result.name)

    def hold(self, until_s: float, min_bytes: int) -> None:  # noqa: B027 - optional hook
        """The consumer needs nothing before `min_bytes` more bytes have arrived or monotonic
        time `until_s` (s), whichever comes first (`wheelinsd.daemon.pacing`): a source whose
        bytes wait safely meanwhile (in the kernel's buffer) may deliver them together then,
        stamped when read. Chunks keep their order and every byte. Applies to the next wait
        only; sources that set `holds` implement it."""

    def poke(self) -> None:  # noqa: B027 - optional hook, default does nothing
        """A command was put on the session from outside: write its bytes now, not at the next
        arrival or deadline."""

    def describe(self) -> dict[str, object]:
        """State for the health message."""
        return {
            "kind": self.kind,
            "name": self.name,
            "state": self.state,
            "connects": self.connects,
            "bytes_in": self.bytes_in,
            "last_error": self.last_error,
        }


class Backoff:
    """Exponential backoff, `initial` doubling up to `cap` seconds; `reset()` after a success."""

    def __init__(self, initial: float = 0.1, cap: float = 5.0) -> None:
        self.initial = initial
        self.cap = cap
        self._next = initial

    def next(self) -> float:
        """The delay to wait now; the following one doubles."""
        delay = self._next
        self._next = min(self.cap, self._next * 2)
        return delay

    def reset(self) -> None:
        """Start again from `initial` (call once a connection worked)."""
        self._next = self.initial
