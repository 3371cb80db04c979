"""Reading a capture of several wheel modules (format version 2, SPEC.md 9.2) per module.

Each device's records go through its own `Ingest` (decoder, clock, calibration), as a
single-device capture does through `capture_files.load_capture`; every module gets a
`CaptureData` whose metadata is the file's with that device's own installation record, so the
installation layering (`wheelinsd.io.installation.for_capture`) works per wheel unchanged.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from firmware_protocol import CAPTURE_MAGIC, CaptureError, CaptureReader
from wheelinsd.errors import UserError
from wheelinsd.ingest import Ingest
from wheelinsd.io.capture_files import READ_GROUP, CaptureData, open_capture
from wheelinsd.io.timeline import METHOD as TIMELINE_METHOD
from wheelinsd.io.timeline import HostTimeline

SIDES = ("left", "right")


@dataclass
class ModuleData:
    """One module of a multi-device capture: its name, side and samples."""

    name: str
    side: str
    data: CaptureData
    first_t_s: float | None = None
    """Its first and last sample's time on the common timeline (None: no sample)."""
    last_t_s: float | None = None


@dataclass
class MultiCapture:
    """A capture of several modules: each module's data and the vehicle's track width."""

    path: str
    modules: list[ModuleData]
    track_width_m: float
    track_from: str
    metadata: dict
    track_width_std_m: float | None = None
    """How well the track width is known (m), where the capture records it (the daemon's
    ``[vehicle] track_width_std_m``); None: `AxleConfig`'s default."""

    def by_side(self, side: str) -> ModuleData:
        """The module on ``side`` (each side holds exactly one, checked on reading)."""
        return next(m for m in self.modules if m.side == side)


def is_multi(path: str | os.PathLike) -> bool:
    """True if the file is a capture of several devices (a version 2 capture); False for
    anything else (a folder, a missing file, another format: its own reader judges it)."""
    try:
        with open(path, "rb") as fh:
            if not fh.read(len(CAPTURE_MAGIC)).startswith(CAPTURE_MAGIC):
                return False
    except OSError:
        return False
    try:
        with open_capture(path) as reader:
            return isinstance(reader, CaptureReader) and reader.devices > 1
    except CaptureError as exc:
        raise UserError(str(exc)) from exc


def _device_entries(name: str, meta: dict) -> list[tuple[str, str, float]]:
    """(name, side, time origin) of each listed device; a rear pair needs one left and one
    right. The time origin is where the device's own clock (0 at its first sample, as `Ingest`
    counts it) starts on the capture's common timeline."""
    out = []
    for i, dev in enumerate(meta.get("devices") or []):
        if not isinstance(dev, dict) or not isinstance(dev.get("name"), str):
            raise UserError(f"{name}: metadata devices[{i}]: needs a 'name' string")
        side = dev.get("side")
        if side not in SIDES:
            raise UserError(f"{name}: metadata devices[{i}] ({dev['name']}): side {side!r} is "
                            f"not valid, expected left or right")
        origin = dev.get("time_origin_s")
        if not isinstance(origin, int | float) or isinstance(origin, bool) or origin != origin:
            raise UserError(f"{name}: metadata devices[{i}] ({dev['name']}): time_origin_s "
                            f"{origin!r} is not valid, expected seconds on the common timeline")
        out.append((dev["name"], side, float(origin)))
    if sorted(e[1] for e in out) != sorted(SIDES):
        raise UserError(f"{name}: the devices' sides are {[e[1] for e in out]}; two modules, "
                        "one left and one right, are needed (a rear axle pair)")
    return out


def _track(name: str, meta: dict) -> tuple[float, str, float | None]:
    vehicle = meta.get("vehicle")
    value = vehicle.get("track_width_m") if isinstance(vehicle, dict) else None
    if not isinstance(value, int | float) or isinstance(value, bool) or not 0.1 <= value <= 5.0:
        raise UserError(f"{name}: metadata vehicle.track_width_m: {value!r} is not valid, "
                        "expected the wheel centres' distance in metres, 0.1..5")
    assert isinstance(vehicle, dict)
    std = vehicle.get("track_width_std_m")
    if std is not None and (not isinstance(std, int | float) or isinstance(std, bool)
                            or not 0.0 <= std < value):
        raise UserError(f"{name}: metadata vehicle.track_width_std_m: {std!r} is not valid, "
                        f"expected 0 or more and less than the track width {value!r} m")
    return float(value), str(vehicle.get("from", "capture")), \
        None if std is None else float(std)


def _timelines(name: str, meta: dict, devices: int) -> list[HostTimeline] | None:
    """A capture the daemon recorded (metadata `timeline.method` = host_receive): one
    `HostTimeline` per device, the live daemon's mapping of its clock to the host receive clock;
    None for the other captures (their devices' `time_origin_s` place them)."""
    spec = meta.get("timeline")
    if not isinstance(spec, dict) or spec.get("method") != TIMELINE_METHOD:
        return None
    epoch = spec.get("epoch_ns")
    if not isinstance(epoch, int) or isinstance(epoch, bool):
        raise UserError(f"{name}: metadata timeline.epoch_ns: {epoch!r} is not valid, expected the "
                        "host monotonic ns the times count from")
    return [HostTimeline(epoch) for _ in range(devices)]


def load_modules(path: str | os.PathLike, keep_samples: bool = True,
                 records: list[tuple[int, int, bytes, int]] | None = None) -> MultiCapture:
    """Read every module of a multi-device capture; errors raise UserError naming the file.

    ``keep_samples=False`` keeps only each module's count and first and last time (bounded
    memory: `wheelinsd inspect`). With a ``records`` list every record is fed through its
    device's ingest alone, as the daemon does live, and ``(device, host_ns, data, samples it
    completed)`` appended in file order (`wheelinsd export`; a device's flushed tail counts
    to its last record)."""
    name = os.fspath(path)
    try:
        with open_capture(path) as reader:
            if not isinstance(reader, CaptureReader) or reader.devices < 2:
                raise UserError(f"{name}: not a capture of several modules (format version 2)")
            meta = dict(reader.metadata)
            entries = _device_entries(name, meta)
            track, track_from, track_std = _track(name, meta)
            ingests = [Ingest() for _ in entries]
            groups: list[list[bytes]] = [[] for _ in entries]
            sizes = [0] * len(entries)
            kept = [_Kept(origin, keep_samples) for _, _, origin in entries]
            spans: list[list[int]] = [[] for _ in entries]
            last_record = [-1] * len(entries)
            mapped = _timelines(name, meta, len(entries))
            for device, host_ns, data in reader.device_records():
                if len(spans[device]) < 2:
                    spans[device].append(host_ns)
                else:
                    spans[device][1] = host_ns
                if mapped is not None or records is not None:  # chunk by chunk
                    rows = ingests[device].feed(data)
                    if mapped is not None:  # each chunk's samples by its own receive stamp
                        mapped[device].map_array(host_ns, rows)
                    kept[device].take(rows)
                    if records is not None:
                        last_record[device] = len(records)
                        records.append((device, host_ns, data, len(rows)))
                    continue
                groups[device].append(data)
                sizes[device] += len(data)
                if sizes[device] >= READ_GROUP:
                    kept[device].take(ingests[device].feed(b"".join(groups[device])))
                    groups[device], sizes[device] = [], 0
            for i, ing in enumerate(ingests):
                kept[i].take(ing.feed(b"".join(groups[i])))
                tail = ing.flush()
                if mapped is not None and spans[i]:
                    mapped[i].map_array(spans[i][-1], tail)
                kept[i].take(tail)
                if records is not None and len(tail) and last_record[i] >= 0:
                    d, h, b, n = records[last_record[i]]
                    records[last_record[i]] = (d, h, b, n + len(tail))
            truncated = reader.truncated_bytes
        file_bytes = os.path.getsize(path)
    except CaptureError as exc:
        raise UserError(str(exc)) from exc
    except OSError as exc:
        raise UserError(f"{name}: cannot read: {exc.strerror or exc}") from exc
    common = {k: v for k, v in meta.items() if k not in ("devices", "installation")}
    modules = []
    for i, (dev_name, side, _) in enumerate(entries):
        k = kept[i]
        own = {**common, **{key: v for key, v in meta["devices"][i].items()
                            if key not in ("name", "side", "time_origin_s")}, "module": dev_name}
        ing = ingests[i]
        modules.append(ModuleData(dev_name, side, CaptureData(
            path=f"{name}[{dev_name}]", kind="capture", samples=k.samples(),
            device_info=ing.device_info, status=ing.status, counters=ing.counters,
            frames_by_type=dict(ing.decoder.frames_by_type), truncated_bytes=truncated,
            duration=k.last - k.first if k.count else 0.0, metadata=own,
            host_span_s=(spans[i][-1] - spans[i][0]) * 1e-9 if spans[i] else None,
            sample_count=k.count, file_bytes=file_bytes),
            k.first if k.count else None, k.last if k.count else None))
    return MultiCapture(name, modules, track, track_from, meta, track_std)


class _Kept:
    """One module's samples as read: all of them, or only their count and first and last
    time; device times are moved to the common timeline by the device's time origin."""

    def __init__(self, origin: float, keep: bool) -> None:
        self.origin = origin
        self.keep = keep
        self.arrays: list[np.ndarray] = []
        self.count = 0
        self.first = self.last = 0.0

    def take(self, rows: np.ndarray) -> None:
        if not len(rows):
            return
        if self.keep:
            self.arrays.append(rows)
        if self.count == 0:
            self.first = float(rows[0, 0]) + self.origin
        self.last = float(rows[-1, 0]) + self.origin
        self.count += len(rows)

    def samples(self) -> np.ndarray | None:
        if not self.keep:
            return None
        samples = np.concatenate(self.arrays or [np.empty((0, 7))])
        samples[:, 0] += self.origin
        return samples
