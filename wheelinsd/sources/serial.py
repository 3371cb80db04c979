"""Serial source (USB-serial or UART): pyserial opens and configures the port, the loop reads it.

Why no reader thread: at 200 frames a second a thread that blocks in `read()` and hands every
chunk over with `call_soon_threadsafe` costs a thread wake-up, a self-pipe write and read and a
GIL hand-over per frame (measured: the thread alone took 1.6 % of a core, the daemon 5.6-7.8 %).
pyserial's POSIX port keeps its descriptor non-blocking, so the event loop watches it with
`add_reader` and reads whatever is there in one `os.read`, on the thread that handles the
chunk; a consumer that sets `deliver` gets it from that callback, without a task switch. A
frame written in one piece arrives in one chunk.

The daemon asks for fewer wake-ups (`hold`, paced by `wheelinsd.daemon.pacing`): the port's
termios VMIN is raised to the bytes through the next frame that makes a pose, so Linux's tty
line discipline wakes the loop only once those are in its buffer (poll honours VMIN like read;
the read stays non-blocking and takes what is there), with a deadline after which whatever
waits is read. The frames before a pose are then read together with it (one wake-up per pose,
not per frame), each chunk stamped when read.

Opening (which can block on a slow USB adapter) and writes run in a worker thread. What to write
is the device session's (`firmware_protocol.DeviceSession`): its greeting on every connect, its
resends at its deadlines (the loop wakes for them), whatever it holds after a `poke()`.
Any read or open error closes the port, the state goes to `disconnected`, and opening is retried
with exponential backoff (0.1 s doubling to 5 s); each state change is logged once. The port is
opened `exclusive` (flock): two daemons cannot share a device. POSIX only, like the daemon.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import os
import termios
import time
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from wheelinsd.bounds import Bound
from wheelinsd.errors import UserError
from wheelinsd.sources.base import Backoff, Source, host_time_ns, session_time
from wheelinsd.sources.params import param, typed

if TYPE_CHECKING:
    from firmware_protocol import DeviceSession

READ_SIZE = 1 << 16
VMIN_MAX = 255
"""termios' VMIN is one byte: a hold waits for at most this many bytes."""
TTY_READ_PIECE = 64
"""With VMIN above this, Linux's tty read returns at most this many bytes per call (it copies
through a 64-byte kernel buffer and stops when VMIN is not met by one piece; measured on 6.18),
so what a hold gathered is read in a few calls, into one chunk."""


def _pyserial_open() -> Callable[..., Any]:
    """pyserial's `Serial`, imported when a port is opened: pyserial is the optional extra
    ``[serial]``, so the source registry can list this class without it."""
    try:
        import serial as pyserial
    except ImportError:
        raise UserError("a serial:// source needs pyserial: pip install 'wheelinsd[serial]'"
                        ) from None
    return pyserial.Serial


def _close_quietly(port: Any) -> None:
    """Close a port that may already be gone (unplugged): errors closing it do not matter."""
    with contextlib.suppress(OSError,):
        port.close()


class _TtyMin:
    """A tty's termios VMIN: read once at open, set with one `tcsetattr` when it changes."""

    def __init__(self, fd: int, attrs: list[Any]) -> None:
        self.fd = fd
        self.attrs = attrs
        self.plain = self.vmin = _as_int(attrs[6][termios.VMIN])

    @classmethod
    def of(cls, fd: int) -> _TtyMin | None:
        """The tty behind `fd`, or None (not a tty, or VTIME set: then VMIN means otherwise)."""
        try:
            attrs = termios.tcgetattr(fd)
        except (OSError, termios.error):
            return None
        if _as_int(attrs[6][termios.VTIME]) != 0:
            return None
        return cls(fd, attrs)

    def set(self, vmin: int) -> None:
        cc = self.attrs[6]
        cc[termios.VMIN] = vmin if isinstance(cc[termios.VMIN], int) else bytes([vmin])
        termios.tcsetattr(self.fd, termios.TCSANOW, self.attrs)
        self.vmin = vmin


def _as_int(cc: int | bytes) -> int:
    """A termios control character as tcgetattr gives it (an int in raw mode, else a byte)."""
    return cc if isinstance(cc, int) else cc[0]


@dataclass(frozen=True)
class SerialParams:
    """``serial://DEVICE?baud=N``."""

    baud: int = param(921600, Bound(50, 20_000_000, "from the slowest standard rate to beyond "
                                    "any USB-UART", integer=True), "line rate, bit/s")


class SerialSource(Source):
    """Bytes from a serial port; survives the port vanishing and coming back."""

    kind = "serial"
    scheme = "serial"
    target_name = "device path"
    path_target = True
    Params = SerialParams
    example = "serial:///dev/ttyUSB0?baud=921600"
    holds = True

    @classmethod
    def open(cls, target: str, options: object,
             session: DeviceSession | None = None) -> SerialSource:
        """The port ``target`` at the given baud rate, commanded through ``session``."""
        return cls(target, baud=typed(options, SerialParams).baud, session=session)

    def __init__(
        self,
        port: str,
        baud: int = 921600,
        session: DeviceSession | None = None,
        backoff: Backoff | None = None,
        open_port: Callable[..., Any] | None = None,
    ) -> None:
        super().__init__(f"serial://{port}", session)
        self.port = port
        self.baud = baud
        self.backoff = backoff or Backoff()
        self._open_port = open_port or _pyserial_open()
        self._closed = False
        self._pending: collections.deque[tuple[int, bytes]] = collections.deque()
        self._error: str | None = None
        self._waiter: asyncio.Future[None] | None = None
        self._tty: _TtyMin | None = None  # the open port's VMIN, while `chunks` reads it
        self._want = 0  # the VMIN the next wait should have (the port's own: no hold)
        self._until = 0.0  # monotonic end of the hold asked for
        self._deadline: asyncio.TimerHandle | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._failure: Exception | None = None  # raised by `deliver`, re-raised by `chunks`
        self._timed: float | None = None  # the session deadline `chunks` waits for
        self.holds_made = 0

    async def chunks(self) -> AsyncIterator[tuple[int, bytes]]:
        """Open (retrying), greet, and yield what arrives until `close()`."""
        loop = asyncio.get_running_loop()
        try:
            while not self._closed:
                port = await self._connect()
                if port is None:
                    break
                fd = port.fileno()
                self._error = None
                self._tty, self._loop = _TtyMin.of(fd), loop
                self._want = 0 if self._tty is None else self._tty.plain
                loop.add_reader(fd, self._on_readable, fd)
                try:
                    while True:
                        while self._pending:
                            self._end_hold()  # the consumer may ask for a new one
                            yield self._pending.popleft()
                        await self._service(port)
                        if self._failure is not None:
                            failure, self._failure = self._failure, None
                            raise failure
                        if self._closed or self._error is not None:
                            break
                        if self._pending or (self.session and self.session.has_data):
                            continue
                        self._arm(loop)
                        if self._error is not None:
                            break
                        self._waiter = loop.create_future()
                        timer = self._session_timer(loop)
                        try:
                            await self._waiter
                        finally:
                            if timer is not None:
                                timer.cancel()
                finally:
                    self._end_hold()
                    tty = self._tty
                    if tty is not None and tty.vmin != tty.plain:  # leave the port as found
                        with contextlib.suppress(OSError, termios.error):
                            tty.set(tty.plain)
                    self._tty = None
                    loop.remove_reader(fd)
                    _close_quietly(port)
                    if self.session is not None:
                        self.log_session(self.session.disconnected(session_time()))
                if self._error is not None and not self._closed:
                    self._set_state("disconnected", error=self._error)
                    await self._sleep(self.backoff.next())
        finally:
            self._closed = True
            self._set_state("finished")

    async def close(self) -> None:
        """End `chunks()`: the port is closed and the iterator stops."""
        self._closed = True
        self._wake()

    def _on_readable(self, fd: int) -> None:
        """Loop callback: read what arrived in one call; EOF or an error ends the connection."""
        try:
            data = os.read(fd, READ_SIZE)
            tty = self._tty
            if tty is not None and tty.vmin > TTY_READ_PIECE:
                piece = data
                while len(piece) == TTY_READ_PIECE:
                    try:
                        piece = os.read(fd, READ_SIZE)
                    except BlockingIOError:
                        break
                    data += piece
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:
            self._error = f"{self.port}: {exc.strerror or exc}"
        else:
            if data:
                self.bytes_in += len(data)
                deliver = self.deliver
                if deliver is None or self._pending or self._failure is not None:
                    self._pending.append((host_time_ns(), data))
                else:
                    self._end_hold()  # the consumer may ask for a new one
                    try:
                        deliver(host_time_ns(), data)
                    except Exception as exc:  # ends `chunks()` with it, as in its consumer
                        self._failure = exc
                    else:
                        if self._loop is not None:
                            self._arm(self._loop)
                        session = self.session
                        if self._error is None and (session is None or not session.has_data
                                                    and session.next_deadline() == self._timed):
                            return  # nothing for `chunks()` to do: no task switch
            else:
                self._error = f"{self.port}: device disconnected (end of file)"
        self._wake()

    def hold(self, until_s: float, min_bytes: int) -> None:
        """Have the kernel wake the loop only once `min_bytes` wait in the tty buffer, or at
        monotonic `until_s`: termios VMIN, which Linux's tty line discipline applies to poll as
        to read (the read itself stays non-blocking and takes what is there). Lasts until the
        next chunk is read; nothing without a tty, nor beyond `VMIN_MAX` (waking at 255 bytes
        would cut a frame, and a frame that large comes seldom anyway: the consumer asks again
        after the next chunk, for fewer)."""
        if self._tty is None or not 2 <= min_bytes <= VMIN_MAX:
            return
        self._want = min_bytes
        self._until = until_s

    def _arm(self, loop: asyncio.AbstractEventLoop) -> None:
        """Before waiting: give the port the VMIN asked for (a syscall only when it changes)
        and, for a hold, a timer that ends it at its deadline."""
        tty = self._tty
        if tty is None:
            return
        if self._want != tty.plain and self._deadline is None:
            delay = self._until - time.monotonic()
            if delay <= 0:
                self._want = tty.plain
            else:
                self._deadline = loop.call_later(delay, self._expire)
                self.holds_made += 1
        self._set_min(self._want)

    def _expire(self) -> None:
        """The hold's deadline: read whatever waits (lowering VMIN makes the port readable)."""
        self._deadline = None
        if self._tty is not None:
            self._want = self._tty.plain
            self._set_min(self._want)

    def _end_hold(self) -> None:
        """A chunk was read: the hold is over (the port keeps its VMIN until the next wait)."""
        if self._deadline is not None:
            self._deadline.cancel()
            self._deadline = None
        if self._tty is not None:
            self._want = self._tty.plain

    def _set_min(self, vmin: int) -> None:
        tty = self._tty
        if tty is None or tty.vmin == vmin:
            return
        try:
            tty.set(vmin)
        except (OSError, termios.error) as exc:
            self._error = f"{self.port}: cannot set VMIN: {exc}"
            self._wake()

    def poke(self) -> None:
        """Write what the session holds now (see `Source.poke`)."""
        self._wake()

    def _session_timer(self, loop: asyncio.AbstractEventLoop) -> asyncio.TimerHandle | None:
        """Wake the loop at the session's next deadline (a resend or a timeout)."""
        deadline = self._timed = None if self.session is None else self.session.next_deadline()
        if deadline is None:
            return None
        return loop.call_later(max(0.0, deadline - session_time()), self._wake)

    async def _service(self, port: Any) -> None:
        """Let the session act on the time (resends, timeouts) and write what it holds; a write
        error ends the connection like a read error."""
        session = self.session
        if session is None or self._error is not None:
            return
        now = session_time()
        deadline = session.next_deadline()
        if deadline is not None and deadline <= now:
            self.log_session(session.tick(now))
        data = session.data_to_send()
        if not data:
            return
        try:
            await asyncio.to_thread(port.write, data)
        except OSError as exc:
            self._error = f"{self.port}: write failed: {exc}"

    def _wake(self) -> None:
        waiter = self._waiter
        if waiter is not None and not waiter.done():
            waiter.set_result(None)

    async def _connect(self) -> Any | None:
        """The opened and greeted port, retrying with backoff; None once closed."""
        while not self._closed:
            if self.state != "disconnected":
                self._set_state("connecting")
            try:
                port = await asyncio.to_thread(self._open_port, self.port, self.baud, timeout=0,
                                               exclusive=True)
                await self._greet(port)
            except (OSError, ValueError) as exc:
                self._set_state("disconnected", error=str(exc))
                self.last_error = str(exc)
                await self._sleep(self.backoff.next())
                continue
            if self._closed:
                _close_quietly(port)
                if self.session is not None:
                    self.log_session(self.session.disconnected(session_time()))
                return None
            self._set_state("connected", baud=self.baud)
            self.backoff.reset()
            return port
        return None

    async def _greet(self, port: Any) -> None:
        """Tell the session the link is up and write its greeting; on failure close the port
        and tell the session the link is gone again."""
        if self.session is None:
            return
        self.log_session(self.session.connected(session_time()))
        try:
            await asyncio.to_thread(port.write, self.session.data_to_send())
        except BaseException:
            _close_quietly(port)
            self.log_session(self.session.disconnected(session_time()))
            raise

    async def _sleep(self, delay: float) -> None:
        """Wait `delay` seconds, or less if `close()` is called meanwhile."""
        loop = asyncio.get_running_loop()
        self._waiter = loop.create_future()
        handle = loop.call_later(delay, self._wake)
        try:
            await self._waiter
        finally:
            handle.cancel()
