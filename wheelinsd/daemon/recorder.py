"""Recorder: every received chunk, before parsing, into rotating capture files.

The event loop only does `submit()`, an append to a bounded deque (no lock, no wake-up: the
writer thread drains it every `poll_s`, 0.1 s, about 20 chunks at 200 Hz, so the thread wakes
10 times a second rather than once per chunk); the writer thread owns the files. So a slow, full or
unwritable disk never stalls navigation.

Records are collected in the recorder's own buffer and written with `os.write` every `flush_s`,
so what reached the file is known to the byte: a chunk counts as written only once all its bytes
are in the file. A failed write (a full disk) truncates the file back to its last whole record,
counts the chunks and bytes that did not make it as lost, and keeps the file: the next attempt,
`retry_s` later, appends to it (no new file per retry; a file that never got its header is
removed when closed; only a too-large file or a vanished one is replaced by a new file). A file
is logged as opened, and the state as `recording`, once bytes actually reach it. Chunks
arriving while waiting to retry are lost and counted. Each state change is logged once. Files
rotate by size and by age, and on `rotate()` (SIGHUP); when a file is opened, the oldest
captures in the directory are deleted to keep its total under `max_total_bytes` and its files
younger than `keep_s` (retention). `close()` flushes and fsyncs.
"""

from __future__ import annotations

import collections
import contextlib
import enum
import errno
import os
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Final

import structlog

from firmware_protocol import CaptureWriter
from wheelinsd.schema.status import RecorderState

SUFFIX = ".wcap"
PREFIX = "wheelinsd-"


class _Signal(enum.Enum):
    """What the queue carries besides chunks: close the file, or stop the thread."""

    ROTATE = enum.auto()
    STOP = enum.auto()


_ROTATE: Final = _Signal.ROTATE
_STOP: Final = _Signal.STOP
_RECORD_HEAD = 12  # host_time_ns u64 + length u32 before each chunk (SPEC.md section 9)
_NEW_FILE = (errno.EFBIG, errno.EBADF, errno.ESTALE, errno.ENOENT)
"""Write errors after which the file is given up and the retry opens a new one (too large, or
the descriptor or file gone); after any other (a full disk, EIO) the retry appends to it."""
FLUSH_BYTES = 1 << 16
"""The buffer is also written out once it holds this much (a burst between two flushes)."""
DEFAULT_MAX_TOTAL_BYTES = 4 << 30
"""Retention default: 4 GiB of captures, about 3 days of a 4-chip module recorded day and night
(14.6 KB/s, 1.26 GB a day) or 8 days of a 1-chip one; it fits beside the system on a 16 GB card."""
DEFAULT_KEEP_S = 30 * 86400.0
"""Retention default: captures older than 30 days are deleted (0 = keep whatever the size cap
allows)."""

log = structlog.get_logger("wheelinsd.recorder")


def host_clock() -> dict[str, int]:
    """The wall-clock/monotonic pair at file start (capture metadata `host_clock`, SPEC.md
    section 9): `realtime_ns` (`time.time_ns()`) read between two `time.monotonic_ns()`, whose
    midpoint is `monotonic_ns`; `uncertainty_ns` is half their difference."""
    before = time.monotonic_ns()
    wall = time.time_ns()
    after = time.monotonic_ns()
    return {"realtime_ns": wall, "monotonic_ns": (before + after) // 2,
            "uncertainty_ns": (after - before + 1) // 2}


class _Sink:
    """What `CaptureWriter` writes to: the recorder's buffer."""

    def __init__(self) -> None:
        self.data = bytearray()

    def write(self, b: bytes) -> int:
        self.data += b
        return len(b)

    def flush(self) -> None:
        """Nothing to flush: the recorder writes `data` to the file itself."""


class Recorder:
    """Writes `(host_time_ns, data)` chunks to `directory/wheelinsd-<UTC time>-<n>.wcap`.

    `write` is the function that writes bytes to a file descriptor (`os.write`; tests pass one
    that fails as a full disk does).
    """

    def __init__(self, directory: str | Path, max_bytes: int = 256 << 20,
                 max_age_s: float = 3600.0, queue_chunks: int = 8192,
                 metadata: dict | None = None, retry_s: float = 5.0,
                 flush_s: float = 1.0, poll_s: float = 0.1,
                 max_total_bytes: int = DEFAULT_MAX_TOTAL_BYTES, keep_s: float = DEFAULT_KEEP_S,
                 write: Callable[[int, bytes | memoryview], int] = os.write) -> None:
        self.directory = Path(directory)
        self.max_bytes = max_bytes
        self.max_age_s = max_age_s
        self.max_total_bytes = max_total_bytes
        self.keep_s = keep_s
        self.metadata = dict(metadata or {})
        self.retry_s = retry_s
        self.flush_s = flush_s
        self.poll_s = poll_s
        self.queue_chunks = queue_chunks
        self.queue: collections.deque[tuple[int, bytes, int] | _Signal] = collections.deque()
        self.devices = 1
        """Devices whose links go into one capture (format 2 when more than one, SPEC.md 9.2:
        the metadata then lists them); set before `start`."""
        self._wake = threading.Event()
        self._os_write = write
        self.state = RecorderState.IDLE
        self.current: Path | None = None
        self.files: list[Path] = []
        self.bytes_written = 0
        self.chunks_written = 0
        self.dropped_chunks = 0
        self.dropped_bytes = 0
        self.lost_chunks = 0
        self.lost_bytes = 0
        self.errors = 0
        self.last_error = ""
        self.pruned_files = 0
        self.pruned_bytes = 0
        self._thread: threading.Thread | None = None
        self._fd: int | None = None
        self._capture: CaptureWriter | None = None
        self._sink = _Sink()
        self._header = b""  # the file header, until it is in the file
        self._sizes: list[int] = []  # chunk lengths of the records in the buffer
        self._file_bytes = 0  # bytes in the current file (whole records only)
        self._opened_at = 0.0
        self._retry_at = 0.0
        self._serial = 0

    def start(self) -> None:
        """Start the writer thread (files are opened on the first chunk)."""
        self._thread = threading.Thread(target=self._run, name="wheelinsd-recorder", daemon=True)
        self._thread.start()

    def submit(self, host_time_ns: int, data: bytes, device: int = 0) -> None:
        """Queue one chunk (of `device`, an index into the metadata's `devices`); never blocks
        (a full queue drops the chunk and counts it)."""
        if len(self.queue) >= self.queue_chunks:
            self.dropped_chunks += 1
            self.dropped_bytes += len(data)
            return
        self.queue.append((host_time_ns, data, device))

    def rotate(self) -> None:
        """Close the current file; the next chunk starts a new one (SIGHUP)."""
        self.queue.append(_ROTATE)

    def close(self, timeout: float = 10.0) -> None:
        """Write what is queued, flush, fsync and stop the thread."""
        if self._thread is None:
            return
        self.queue.append(_STOP)
        self._wake.set()
        self._thread.join(timeout)
        self._thread = None

    def describe(self) -> dict[str, object]:
        """State for the health message."""
        return {
            "state": self.state,
            "file": str(self.current) if self.current else None,
            "files": len(self.files),
            "bytes": self.bytes_written,
            "chunks": self.chunks_written,
            "dropped_chunks": self.dropped_chunks,
            "dropped_bytes": self.dropped_bytes,
            "lost_chunks": self.lost_chunks,
            "lost_bytes": self.lost_bytes,
            "errors": self.errors,
            "last_error": self.last_error,
            "pruned_files": self.pruned_files,
            "pruned_bytes": self.pruned_bytes,
        }

    def _set_state(self, state: RecorderState, **info: object) -> None:
        if state != self.state:
            self.state = state
            level = "error" if state == RecorderState.ERROR else "info"
            getattr(log, level)("recorder_state", state=state, **info)

    def _run(self) -> None:
        next_flush = time.monotonic() + self.flush_s
        queue = self.queue
        while True:
            self._wake.wait(self.poll_s)
            now = time.monotonic()
            while queue:
                item = queue.popleft()
                if item is _STOP:
                    self._close_file()
                    return
                if item is _ROTATE:
                    self._close_file()
                    continue
                host_ns, data, device = item
                self._write(host_ns, data, now, device)
            if now >= next_flush:
                next_flush = now + self.flush_s
                self._drain(now)

    def _lose(self, chunks: int, nbytes: int) -> None:
        self.lost_chunks += chunks
        self.lost_bytes += nbytes

    def _write(self, host_ns: int, data: bytes, now: float, device: int = 0) -> None:
        failing = self.state == RecorderState.ERROR
        if failing and now < self._retry_at:
            self._lose(1, len(data))
            return
        if self._fd is not None and not failing and (
                self._file_bytes + len(self._sink.data) >= self.max_bytes
                or now - self._opened_at >= self.max_age_s):
            self._close_file()
        if self._fd is None and not self._open(now):
            self._lose(1, len(data))
            return
        try:
            assert self._capture is not None
            self._capture.write(host_ns, data, device)
        except ValueError as exc:  # a chunk over MAX_RECORD: refused by the format
            self._lose(1, len(data))
            self.last_error = str(exc)
            return
        self._sizes.append(len(data))
        if failing or len(self._sink.data) >= FLUSH_BYTES:
            self._drain(now)  # a retry learns at once whether the disk has room again

    def _drain(self, now: float) -> None:
        """Write the buffer (after the header, if that is not in the file yet) to the file;
        while failing, only once the retry is due."""
        if self._fd is None or not (self._sink.data or self._header):
            return
        if self.state == RecorderState.ERROR and now < self._retry_at:
            return
        buf = memoryview(bytes(self._header) + bytes(self._sink.data))
        done = 0
        try:
            while done < len(buf):
                done += self._os_write(self._fd, buf[done:])
        except OSError as exc:
            self._partial(done, exc, now)
            return
        if self._header:
            log.info("capture_opened", file=str(self.current))
        self._file_bytes += len(buf)
        self.chunks_written += len(self._sizes)
        self.bytes_written += sum(self._sizes)
        self._header = b""
        self._sink.data.clear()
        self._sizes.clear()
        if self.state != RecorderState.RECORDING:
            self._set_state(RecorderState.RECORDING, file=str(self.current))

    def _partial(self, done: int, exc: OSError, now: float) -> None:
        """A write failed after `done` bytes: keep the whole records, cut the rest, count it."""
        keep = 0
        kept = 0
        head = _RECORD_HEAD + (2 if self.devices > 1 else 0)  # + the device index, u16
        if done >= len(self._header):
            edge = len(self._header)
            for size in self._sizes:
                if edge + head + size > done:
                    break
                edge += head + size
                kept += 1
            keep = edge
        written = self._sizes[:kept]
        lost = self._sizes[kept:]
        self.chunks_written += len(written)
        self.bytes_written += sum(written)
        self._lose(len(lost), sum(lost))
        if keep:
            log.info("capture_opened", file=str(self.current))
            self._header = b""
        self._sink.data.clear()
        self._sizes.clear()
        clean = True
        try:
            assert self._fd is not None
            os.ftruncate(self._fd, self._file_bytes + keep)
            os.lseek(self._fd, 0, os.SEEK_END)
        except OSError:
            clean = False  # a cut record stays at the tail: never append after it
        self._file_bytes += keep
        self._fail(exc, now, keep_file=clean and exc.errno not in _NEW_FILE)

    def _open(self, now: float) -> bool:
        if now < self._retry_at:
            return False
        self._serial += 1
        stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
        path = self.directory / f"{PREFIX}{stamp}-{os.getpid()}-{self._serial:04d}{SUFFIX}"
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o644)
        except OSError as exc:
            self._fail(exc, now)
            return False
        self._fd = fd
        self._sink = _Sink()
        self._capture = CaptureWriter(self._sink, metadata={**self.metadata,
                                                             "host_clock": host_clock()},
                                      devices=self.devices)
        self._header = bytes(self._sink.data)
        self._sink.data.clear()
        self.current = path
        self.files.append(path)
        self._file_bytes = 0
        self._opened_at = now
        self._prune()
        return True

    def _fail(self, exc: Exception, now: float, keep_file: bool = False) -> None:
        """Enter the error state (logged once); retry in `retry_s`, appending to the file if it
        is kept, else opening a new one."""
        self.errors += 1
        where = getattr(exc, "filename", None) or self.current or self.directory
        self.last_error = f"{where}: {exc}"
        self._retry_at = now + self.retry_s
        self._set_state(RecorderState.ERROR, error=self.last_error, retry_s=self.retry_s)
        if not keep_file:
            self._release()

    def _release(self) -> None:
        """Close the file without writing more; remove it if it never got its header."""
        if self._fd is not None:
            with contextlib.suppress(OSError):
                os.close(self._fd)
            if self._file_bytes == 0 and self.current is not None:
                with contextlib.suppress(OSError):
                    self.current.unlink()
                with contextlib.suppress(ValueError):
                    self.files.remove(self.current)
        if self._sizes:
            self._lose(len(self._sizes), sum(self._sizes))
        self._fd = None
        self._capture = None
        self._header = b""
        self._sink = _Sink()
        self._sizes = []
        self.current = None

    def _close_file(self) -> None:
        if self._fd is None:
            return
        now = time.monotonic()
        self._drain(now)
        if self._fd is not None:
            try:
                if self._file_bytes:
                    os.fsync(self._fd)
                log.info("capture_closed", file=str(self.current), bytes=self._file_bytes)
            except OSError as exc:
                self._fail(exc, now)
        self._release()

    def _prune(self) -> None:
        """Retention: delete the oldest captures (never the current one) while the directory
        would exceed `max_total_bytes` once the current file is full, and any older than
        `keep_s`. Only this recorder's own file names are considered."""
        try:
            entries = []
            for entry in os.scandir(self.directory):
                if (entry.name.startswith(PREFIX) and entry.name.endswith(SUFFIX)
                        and entry.is_file(follow_symlinks=False)
                        and self.current is not None and entry.path != str(self.current)):
                    st = entry.stat(follow_symlinks=False)
                    entries.append((st.st_mtime, entry.name, st.st_size))
        except OSError as exc:
            log.warning("retention_failed", error=str(exc))
            return
        entries.sort()
        total = sum(size for _, _, size in entries)
        budget = max(0, self.max_total_bytes - self.max_bytes)
        oldest_kept = time.time() - self.keep_s if self.keep_s > 0 else -float("inf")
        files = nbytes = 0
        for mtime, name, size in entries:
            if total <= budget and mtime >= oldest_kept:
                break
            try:
                (self.directory / name).unlink()
            except OSError as exc:
                log.warning("retention_failed", file=name, error=str(exc))
                continue
            with contextlib.suppress(ValueError):
                self.files.remove(self.directory / name)  # `files`: this run's, still there
            total -= size
            files += 1
            nbytes += size
        if files:
            self.pruned_files += files
            self.pruned_bytes += nbytes
            log.info("captures_pruned", files=files, bytes=nbytes, kept_bytes=total,
                     max_total_bytes=self.max_total_bytes, keep_s=self.keep_s)
