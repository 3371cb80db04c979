"""MCAP recordings: the channels wheelinsd writes (JSON messages under JSON schemas, the
Foxglove schema set where one fits) and the daemon sink that records them with rotation.

Channels (docs/formats.md "MCAP"), all ``message_encoding = "json"``, schemas
``encoding = "jsonschema"``:

- ``/wheelinsd/raw`` (``wheelinsd.RawChunk``): each link chunk exactly as received, base64;
- ``/wheelinsd/imu`` (``wheelinsd.ImuSample``): each fused SI sample, board b frame;
- ``/wheelinsd/pose`` (``foxglove.PoseInFrame``) and ``/tf`` (``foxglove.FrameTransform``):
  the vehicle pose in the ROS convention, frame ``odom`` (ENU) -> ``base_link`` (FLU);
- ``/wheelinsd/state`` (``wheelinsd.VehicleState``): the same pose in our own NED numbers, with
  standard deviations, speed, distance (and status, model from the daemon);
- ``/wheelinsd/health`` (``wheelinsd.Health``): the health message.

A vehicle with two wheel modules has no ``/wheelinsd/raw`` and ``/wheelinsd/imu``: each module's
link and samples are ``/wheelinsd/SIDE/raw`` and ``/wheelinsd/SIDE/imu`` (SIDE ``left``,
``right``; the same schemas, the samples in frame ``imu_SIDE``; channel metadata ``device``).
These per-link channels are registered with their first message (`device_topic`).

Log time is the host receive clock (UTC ns) where it is known, else device time (ns from the
first sample) and the file's metadata says which (``time_base``).
"""

from __future__ import annotations

import asyncio
import base64
import collections
import contextlib
import json
import math
import os
import threading
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import IO, Any, ClassVar

import numpy as np

from wheelinsd import __version__
from wheelinsd.core.pose import VehiclePose
from wheelinsd.errors import ConfigError, UserError
from wheelinsd.outputs.sink import SinkBase
from wheelinsd.trajectory import COLUMNS, STD_COLUMNS, Trajectory, enu_pose

WORLD_FRAME = "odom"
"""The world frame of poses and transforms: east-north-up at the start point (REP-105's
``odom``, the frame of continuous dead reckoning)."""
BODY_FRAME = "base_link"
"""The vehicle frame, forward-left-up at the wheel centre."""
IMU_FRAME = "imu"
"""The board b frame of the samples (it turns with the wheel)."""

_VEC3 = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
_QUAT = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}
_TIME = {"type": "object", "title": "time",
         "properties": {"sec": {"type": "integer", "minimum": 0},
                        "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}}}


def _schema(title: str, description: str, properties: dict[str, Any]) -> dict[str, Any]:
    return {"$schema": "http://json-schema.org/draft-07/schema#", "title": title,
            "description": description, "type": "object", "properties": properties}


SCHEMAS: dict[str, dict[str, Any]] = {
    "wheelinsd.RawChunk": _schema(
        "wheelinsd.RawChunk", "One chunk of the device link exactly as received",
        {"host_ns": {"type": ["integer", "null"],
                     "description": "host receive stamp as a capture records it (the monotonic "
                     "clock when live; null: a raw dump has none)"},
         "data": {"type": "string", "contentEncoding": "base64"}}),
    "wheelinsd.ImuSample": _schema(
        "wheelinsd.ImuSample", "One fused IMU sample in the board b frame, SI units",
        {"timestamp": _TIME, "frame_id": {"type": "string"},
         "t_dev_s": {"type": "number", "description": "device time from the first sample (a "
                     "vehicle's module, /wheelinsd/SIDE/imu: the vehicle's timeline, as the "
                     "poses' t_dev_s)"},
         "angular_velocity": _VEC3, "linear_acceleration": _VEC3}),
    "foxglove.PoseInFrame": _schema(
        "foxglove.PoseInFrame", "A timestamped pose for an object in a reference frame",
        {"timestamp": _TIME, "frame_id": {"type": "string"},
         "pose": {"type": "object", "properties": {"position": _VEC3, "orientation": _QUAT}}}),
    "foxglove.FrameTransform": _schema(
        "foxglove.FrameTransform", "A transform between two reference frames in 3D space",
        {"timestamp": _TIME, "parent_frame_id": {"type": "string"},
         "child_frame_id": {"type": "string"}, "translation": _VEC3, "rotation": _QUAT}),
    "wheelinsd.VehicleState": _schema(
        "wheelinsd.VehicleState", "The vehicle pose at the wheel centre in the local NED frame "
        "(docs/formats.md trajectory columns; null where not estimated)",
        {"t_s": {"type": "number"}, **{k: {"type": ["number", "null"]} for k in (
            "north_m", "east_m", "down_m", "roll_deg", "pitch_deg", "heading_deg",
            "speed_mps", "distance_m", *STD_COLUMNS)}}),
    "wheelinsd.Health": {**_schema("wheelinsd.Health", "The daemon's health message "
                                   "(docs/stream.md)", {}), "additionalProperties": True},
}

DEVICE_TOPICS = ("/wheelinsd/raw", "/wheelinsd/imu")
"""The per-link channels: one each per module of a vehicle (`device_topic`)."""
_DEVICE_CHARS = frozenset("abcdefghijklmnopqrstuvwxyz0123456789_")

TOPICS: dict[str, str] = {
    "/wheelinsd/raw": "wheelinsd.RawChunk",
    "/wheelinsd/imu": "wheelinsd.ImuSample",
    "/wheelinsd/pose": "foxglove.PoseInFrame",
    "/tf": "foxglove.FrameTransform",
    "/wheelinsd/state": "wheelinsd.VehicleState",
    "/wheelinsd/health": "wheelinsd.Health",
}


def device_topic(topic: str, device: str | None) -> str:
    """``/wheelinsd/raw`` of the one-module daemon (``device`` None); ``/wheelinsd/left/raw``
    of a vehicle's left module (the side is a ROS-style namespace after ``/wheelinsd``)."""
    if device is None:
        return topic
    if topic not in DEVICE_TOPICS:
        raise ValueError(f"{topic} is not a per-device channel ({', '.join(DEVICE_TOPICS)})")
    if not device or not set(device) <= _DEVICE_CHARS:
        raise ValueError(f"device {device!r}: expected lower-case letters, digits, _")
    return f"/wheelinsd/{device}/{topic.rsplit('/', 1)[1]}"


def _finite(value: Any) -> Any:
    """NaN and infinities as null (JSON has no NaN); containers converted throughout."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    if isinstance(value, bytes | bytearray | memoryview):
        return base64.b64encode(bytes(value)).decode("ascii")
    if isinstance(value, np.generic):
        return _finite(value.item())
    return value


def _encode(obj: Mapping[str, Any]) -> bytes:
    """JSON bytes; NaN and infinities as null (the fast path when there are none: a text
    without the tokens ``NaN``/``Infinity``, which a string value may also hold)."""
    text = json.dumps(obj, separators=(",", ":"), default=_finite)
    if "NaN" in text or "Infinity" in text:
        text = json.dumps(_finite(obj), allow_nan=False, separators=(",", ":"))
    return text.encode()


def _stamp(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


class McapLog:
    """One MCAP file of the channels in `TOPICS` (zstd-compressed chunks, indexed summary)."""

    def __init__(self, stream: IO[bytes], metadata: Mapping[str, str] | None = None,
                 chunk_size: int = 1 << 20) -> None:
        from mcap.writer import CompressionType, Writer

        self.stream = stream
        self.writer = Writer(stream, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self.writer.start(profile="", library=f"wheelinsd {__version__}")
        self.channels: dict[str, int] = {}
        self.schemas: dict[str, int] = {}
        for topic, name in TOPICS.items():
            schema = self.writer.register_schema(name, "jsonschema",
                                                 json.dumps(SCHEMAS[name]).encode())
            self.schemas[name] = schema
            if topic not in DEVICE_TOPICS:  # those with their first message
                self.channels[topic] = self.writer.register_channel(topic, "json", schema)
        if metadata:
            self.writer.add_metadata("wheelinsd", dict(metadata))
        self.messages = 0
        self._seq: dict[str, int] = collections.defaultdict(int)
        self._written = stream.tell()
        self._pending = 0  # message bytes added since the stream last grew (a chunk was cut)

    def _device_channel(self, topic: str, device: str | None) -> str:
        """The topic of ``topic`` for ``device`` (`device_topic`), its channel registered with
        the first message."""
        name = device_topic(topic, device)
        if name not in self.channels:
            self.channels[name] = self.writer.register_channel(
                name, "json", self.schemas[TOPICS[topic]],
                metadata={} if device is None else {"device": device})
        return name

    def _add(self, topic: str, log_ns: int, obj: Mapping[str, Any]) -> None:
        seq = self._seq[topic]
        self._seq[topic] = seq + 1
        data = _encode(obj)
        self.writer.add_message(self.channels[topic], log_time=log_ns, data=data,
                                publish_time=log_ns, sequence=seq)
        self.messages += 1
        self._pending += len(data)
        position = self.stream.tell()
        if position != self._written:
            self._written, self._pending = position, 0

    def size(self) -> int:
        """Bytes in the file once the chunk in progress is written (uncompressed: an upper
        bound), so rotation by size does not wait for a chunk to be cut."""
        return self._written + self._pending

    def flush(self) -> None:
        """Write the chunk in progress and flush the stream (not fsync)."""
        self.writer.flush()
        self._written, self._pending = self.stream.tell(), 0

    def raw(self, log_ns: int, host_ns: int | None, data: bytes,
            device: str | None = None) -> None:
        """One link chunk; ``host_ns`` None for a raw dump (no receive time); ``device`` the
        side of a vehicle's module (`device_topic`)."""
        topic = self._device_channel("/wheelinsd/raw", device)
        self._add(topic, log_ns, {"host_ns": host_ns, "data": data})

    def samples(self, log_ns: np.ndarray, rows: np.ndarray, device: str | None = None) -> None:
        """Fused samples ``(N, 7)`` [t_s, gyro xyz, accel xyz], one message each; ``device``
        the side of a vehicle's module (`device_topic`, frame ``imu_SIDE``)."""
        topic = self._device_channel("/wheelinsd/imu", device)
        frame = IMU_FRAME if device is None else f"{IMU_FRAME}_{device}"
        for ns, r in zip(log_ns.tolist(), np.asarray(rows, dtype=float).tolist(), strict=True):
            ns = int(ns)
            self._add(topic, ns, {
                "timestamp": _stamp(ns), "frame_id": frame, "t_dev_s": r[0],
                "angular_velocity": {"x": r[1], "y": r[2], "z": r[3]},
                "linear_acceleration": {"x": r[4], "y": r[5], "z": r[6]}})

    def poses(self, log_ns: np.ndarray, traj: Trajectory,
              states: list[Mapping[str, Any]] | None = None) -> None:
        """Each trajectory row as PoseInFrame, FrameTransform and VehicleState (``states``
        replaces the last: the daemon's full pose with status and model)."""
        xyz, quat = enu_pose(traj)
        self.pose_rows(log_ns, xyz, quat, state_rows(traj) if states is None else states)

    def pose_rows(self, log_ns: np.ndarray, xyz: np.ndarray, quat: np.ndarray,
                  states: Sequence[Mapping[str, Any]]) -> None:
        """`poses` from the ENU positions and quaternions (`enu_pose`) and the state rows."""
        for ns, position_enu, q, state in zip(log_ns.tolist(), xyz.tolist(), quat.tolist(),
                                              states, strict=True):
            ns = int(ns)
            stamp = _stamp(ns)
            position = {"x": position_enu[0], "y": position_enu[1], "z": position_enu[2]}
            orientation = {"x": q[0], "y": q[1], "z": q[2], "w": q[3]}
            self._add("/wheelinsd/pose", ns, {
                "timestamp": stamp, "frame_id": WORLD_FRAME,
                "pose": {"position": position, "orientation": orientation}})
            self._add("/tf", ns, {
                "timestamp": stamp, "parent_frame_id": WORLD_FRAME,
                "child_frame_id": BODY_FRAME, "translation": position, "rotation": orientation})
            self._add("/wheelinsd/state", ns, state)

    def health(self, log_ns: int, message: Mapping[str, Any]) -> None:
        """One health message (or an export's summary of the same keys)."""
        self._add("/wheelinsd/health", log_ns, message)

    def finish(self) -> None:
        """Write the last chunk, the summary and the footer (the stream stays open)."""
        self.writer.finish()


def state_rows(traj: Trajectory) -> list[dict[str, float]]:
    """The trajectory's rows as VehicleState maps (its columns and std columns by name)."""
    names = list(COLUMNS) + [n for n in STD_COLUMNS if n in traj.std]
    columns = [getattr(traj, n).tolist() for n in COLUMNS] + [
        traj.std[n].tolist() for n in names[len(COLUMNS):]]
    return [dict(zip(names, row, strict=True)) for row in zip(*columns, strict=True)]


def pose_trajectory(pose: VehiclePose) -> Trajectory:
    """A daemon pose as a one-row trajectory (what `McapLog.poses` writes)."""
    return Trajectory(**{k: np.array([float(getattr(pose, k))]) for k in (
        "t_s", "north_m", "east_m", "down_m", "roll_deg", "pitch_deg", "heading_deg",
        "speed_mps", "distance_m")},
        std={n: np.array([float(getattr(pose, n))]) for n in STD_COLUMNS if hasattr(pose, n)})


PREFIX = "wheelinsd-"
SUFFIX = ".mcap"


class _Stop:
    pass


_STOP = _Stop()


class McapSink(SinkBase):
    """The ``[mcap]`` daemon sink: records raw chunks, samples, poses and health into
    ``directory/wheelinsd-<UTC time>-<pid>-<n>.mcap``, a new file every ``max_bytes`` or
    ``max_age_s`` (as the capture recorder rotates). A writer thread does the file work; the
    pipeline's calls only queue (a full queue drops the item and counts it), so they never
    block. Each closed file is complete (summary and footer); a file cut by a power loss is
    still readable in order by the MCAP stream reader up to its last whole chunk, at most
    ``flush_s`` of data lost."""

    name: ClassVar[str] = "mcap"
    KEYS: ClassVar[dict[str, str]] = {
        "directory": "folder for the recordings (required)",
        "max_bytes": "start a new file at this size, bytes (default 256 MiB)",
        "max_age_s": "start a new file after this many seconds (default 3600)",
        "flush_s": "write buffered messages to disk at least this often, s (default 1)",
        "queue": "items queued for the writer thread before new ones are dropped (8192)",
    }

    def __init__(self, directory: str | Path, max_bytes: int = 256 << 20,
                 max_age_s: float = 3600.0, flush_s: float = 1.0, queue: int = 8192,
                 retry_s: float = 5.0) -> None:
        self.directory = Path(directory)
        self.max_bytes = max_bytes
        self.max_age_s = max_age_s
        self.flush_s = flush_s
        self.queue_items = queue
        self.retry_s = retry_s
        self.queue: collections.deque[tuple[str, Any] | _Stop] = collections.deque()
        self._wake = threading.Event()
        self._thread: threading.Thread | None = None
        self._log: McapLog | None = None
        self._file: IO[bytes] | None = None
        self._opened_at = 0.0
        self._retry_at = 0.0
        self._serial = 0
        self._host_ns: dict[str | None, int] = {}  # per device: UTC receive time of its
        # latest raw chunk, the log time of its samples
        self._utc_offset = 0  # UTC minus monotonic ns, read at start (raw chunks' stamps)
        self.state = "idle"
        self.current: Path | None = None
        self.files: list[Path] = []
        self.messages = 0
        self.dropped = 0
        self.lost = 0
        self.errors = 0
        self.last_error = ""

    @classmethod
    def from_config(cls, table: Mapping[str, object]) -> McapSink:
        """Build from the ``[mcap]`` table; a missing, unknown or bad key is a ConfigError."""
        unknown = sorted(set(table) - set(cls.KEYS))
        if unknown:
            raise ConfigError(f"mcap.{unknown[0]}", f"unknown key (known: {', '.join(cls.KEYS)})")
        directory = table.get("directory")
        if not isinstance(directory, str) or not directory:
            raise ConfigError("mcap.directory", "required: the folder for the recordings")
        kwargs: dict[str, Any] = {}
        for key, kind, low in (("max_bytes", int, 4096), ("max_age_s", float, 1.0),
                               ("flush_s", float, 0.01), ("queue", int, 1)):
            if key not in table:
                continue
            value = table[key]
            if isinstance(value, bool) or not isinstance(value, int | float) or (
                    kind is int and not isinstance(value, int)):
                wanted = "an integer" if kind is int else "a number"
                raise ConfigError(f"mcap.{key}", f"expected {wanted}, got {value!r}")
            if not math.isfinite(value):
                raise ConfigError(f"mcap.{key}", f"{value!r} is not a finite number")
            if value < low:
                raise ConfigError(f"mcap.{key}", f"{value!r} is below {low}")
            kwargs[key] = kind(value)
        return cls(directory, **kwargs)

    async def start(self, loop: asyncio.AbstractEventLoop) -> None:
        """Start the writer thread; the first file opens with the first item."""
        before = time.monotonic_ns()
        wall = time.time_ns()
        self._utc_offset = wall - (before + time.monotonic_ns()) // 2
        self._thread = threading.Thread(target=self._run, name="wheelinsd-mcap", daemon=True)
        self._thread.start()

    def _put(self, item: tuple[str, Any]) -> None:
        if len(self.queue) >= self.queue_items:
            self.dropped += 1
            return
        self.queue.append(item)

    def pose(self, pose: VehiclePose, host_ns: int) -> None:
        """Queue one pose (PoseInFrame, FrameTransform, VehicleState)."""
        self._put(("pose", (host_ns, pose)))

    def health(self, message: Mapping[str, object]) -> None:
        """Queue the health message, encoded now (the caller may change its maps later)."""
        ns = message.get("host_ns")
        self._put(("health", (ns if isinstance(ns, int) else time.time_ns(), _finite(message))))

    def samples(self, rows: np.ndarray, device: str | None = None) -> None:
        """Queue fused samples; their log time is the receive time of the latest raw chunk of
        their link (``device``: a vehicle module's side, its own channel)."""
        ns = self._host_ns.get(device) or time.time_ns()
        self._put(("samples", (ns, (np.array(rows, dtype=float), device))))

    def raw(self, host_ns: int, data: bytes, device: str | None = None) -> None:
        """Queue one raw link chunk (``host_ns`` its monotonic receive stamp, as captures
        record it; its log time is that stamp on the UTC clock; ``device``: a vehicle
        module's side, its own channel)."""
        self._host_ns[device] = host_ns + self._utc_offset
        self._put(("raw", (host_ns, (bytes(data), device))))

    async def close(self) -> None:
        """Write what is queued, finish the file and stop the thread."""
        if self._thread is None:
            return
        self.queue.append(_STOP)
        self._wake.set()
        await asyncio.get_running_loop().run_in_executor(None, self._thread.join, 30.0)
        self._thread = None

    def describe(self) -> dict[str, object]:
        """Endpoint and counters for the health message's ``outputs``."""
        return {"kind": self.name, "directory": str(self.directory), "state": self.state,
                "file": str(self.current) if self.current else None, "files": len(self.files),
                "messages": self.messages, "dropped": self.dropped, "lost": self.lost,
                "errors": self.errors, "last_error": self.last_error}

    # the writer thread

    def _run(self) -> None:
        next_flush = time.monotonic() + self.flush_s
        while True:
            self._wake.wait(min(self.flush_s, 0.1))
            self._wake.clear()
            while self.queue:
                item = self.queue.popleft()
                if isinstance(item, _Stop):
                    self._close_file()
                    return
                self._write(*item)
            now = time.monotonic()
            if now >= next_flush:
                next_flush = now + self.flush_s
                self._guard(lambda log: log.flush())

    def _write(self, kind: str, payload: Any) -> None:
        now = time.monotonic()
        if self._log is not None and (self._log.size() >= self.max_bytes
                                      or now - self._opened_at >= self.max_age_s):
            self._close_file()
        if self._log is None and not self._open(now):
            self.lost += 1
            return
        assert self._log is not None
        before = self._log.messages
        ns, value = payload
        if kind == "raw":
            data, device = value
            done = self._guard(lambda log: log.raw(ns + self._utc_offset, ns, data, device))
        elif kind == "samples":
            rows, device = value
            done = self._guard(lambda log: log.samples(np.full(len(rows), ns, dtype=np.int64),
                                                       rows, device))
        elif kind == "pose":
            done = self._guard(lambda log: log.poses(np.array([ns]), pose_trajectory(value),
                                                     [value.as_dict()]))
        else:
            done = self._guard(lambda log: log.health(ns, value))
        if done:
            assert self._log is not None
            self.messages += self._log.messages - before
        else:
            self.lost += 1

    def _guard(self, action: Any) -> bool:
        """Run one write on the open file; an OSError closes it (as far as it goes) and enters
        the error state, retried with a new file after ``retry_s``. False when it failed."""
        if self._log is None:
            return False
        try:
            action(self._log)
        except OSError as exc:
            self._fail(exc)
            return False
        return True

    def _open(self, now: float) -> bool:
        if now < self._retry_at:
            return False
        self._serial += 1
        stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
        path = self.directory / f"{PREFIX}{stamp}-{os.getpid()}-{self._serial:04d}{SUFFIX}"
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o644)
            self._file = os.fdopen(fd, "wb")
            self._log = McapLog(self._file, {"time_base": "host_utc_ns", "source": "wheelinsd run",
                                             "utc_minus_monotonic_ns": str(self._utc_offset)},
                                chunk_size=256 << 10)
        except OSError as exc:
            self._fail(exc)
            return False
        self.current = path
        self.files.append(path)
        self._opened_at = now
        self.state = "recording"
        return True

    def _fail(self, exc: OSError) -> None:
        self.errors += 1
        self.last_error = f"{exc.filename or self.current or self.directory}: {exc.strerror or exc}"
        self.state = "error"
        self._retry_at = time.monotonic() + self.retry_s
        if self._file is not None:
            with contextlib.suppress(OSError):
                self._file.close()
        self._file = None
        self._log = None
        self.current = None

    def _close_file(self) -> None:
        if self._log is None or self._file is None:
            return
        try:
            self._log.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()
        except OSError as exc:
            self._fail(exc)
            return
        self._log = None
        self._file = None
        self.current = None
        self.state = "idle"


def open_for_export(path: str | Path) -> IO[bytes]:
    """The export's output file, opened for writing; an unwritable path is a UserError."""
    try:
        return open(path, "wb")
    except OSError as exc:
        raise UserError(f"{path}: cannot write: {exc.strerror}") from None
