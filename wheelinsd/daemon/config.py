"""The daemon's TOML configuration (`systemd/wheelinsd.toml` is the documented example).

One frozen table (`wheelinsd.schema.Table`) per TOML table, each key typed with its default and,
for a number, its range and reason (`BOUNDS` lists them). Every key is checked at start: a missing
file, a TOML syntax error, an unknown key (a typo) or a value of the wrong type or outside its
range raises `ConfigError`/`UserError` naming the file and the dotted key, so a misconfigured
unit fails at once with exit status 2 instead of running wrongly. The `[filter]` table is kept
as it is and validated by `wheelinsd.core.FilterConfig` over the installation's layers.
"""

from __future__ import annotations

import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, ClassVar, Literal

import msgspec

from wheelinsd.bounds import IMU_RATE_HZ, TRACK_WIDTH_M, Bound
from wheelinsd.daemon.recorder import DEFAULT_KEEP_S, DEFAULT_MAX_TOTAL_BYTES
from wheelinsd.errors import ConfigError, UserError
from wheelinsd.geodesy import Origin
from wheelinsd.io.tomlfile import read_toml
from wheelinsd.outputs import registry
from wheelinsd.outputs.sink import HEADING_ADVICE, HEADING_KEY
from wheelinsd.outputs.udp import DEFAULT_HOST, DEFAULT_PORT, MAX_PER_SOURCE, parse_udp_url
from wheelinsd.schema import tables as schema
from wheelinsd.schema.status import HeadingReference
from wheelinsd.schema.tables import Table, bounds, ranged
from wheelinsd.sources.uri import parse_source_uri

LogLevel = Literal["debug", "info", "warning", "error"]
LogFormat = Literal["auto", "json", "console"]
LOG_LEVELS: tuple[str, ...] = typing.get_args(LogLevel)
LOG_FORMATS: tuple[str, ...] = typing.get_args(LogFormat)
MAX_PER_SOURCE_BOUND = 65535
"""An IPv4 source address has at most 65535 ports, so a larger per-source limit means nothing."""
MAX_TOTAL_BYTES_LIMIT = 1 << 50
"""`record.max_total_bytes` above 1 PiB is no cap at all on any vehicle computer."""
MAX_KEEP_S = 10 * 365.25 * 86400
"""`record.keep_s` above 10 years outlives the vehicle; 0 turns the age limit off."""
STALE_TIMEOUT_RANGE_S = (0.1, 3600.0)
"""`publish.stale_timeout_s` bounds: below 0.1 s a USB adapter's latency timer (16 ms) plus a
scheduling hiccup would flap the status; above an hour "stale" would never be said."""




class SourceTable(Table, frozen=True):
    """``[source]``: where the samples come from."""

    prefix: ClassVar[str] = "source"
    uri: str = "sim://loops?seed=0"
    paced_reads: bool = True
    """Wake once per pose, not per frame, on a source that can wait (serial, sim at speed 1):
    ~0.7x the CPU, ~0.3 ms more pose latency at p50 (docs/daemon.md "Measured"); false wakes
    for every frame."""

    def check(self) -> None:
        try:
            parse_source_uri(self.uri)
        except UserError as exc:
            raise ConfigError("source.uri", str(exc)) from None


class PublishTable(Table, frozen=True):
    """``[publish]``: the UDP pose stream and its subscribers."""

    prefix: ClassVar[str] = "publish"
    address: str = f"udp://{DEFAULT_HOST}:{DEFAULT_PORT}"
    rate_hz: Annotated[float, ranged(Bound(
        0.1, IMU_RATE_HZ.hi, "poses per second: at least one every 10 s; a pose needs a new "
        "sample, so not above the highest IMU rate"))] = 50.0
    health_rate_hz: Annotated[float, ranged(Bound(
        0.01, 10.0, "health messages per second: at least one every 100 s; faster only costs "
        "CPU, its rates are 1 s averages"))] = 1.0
    allow_remote: bool = False
    keepalive_timeout_s: Annotated[float, ranged(Bound(
        4.0, 300.0, "seconds: twice the client's 2 s keepalive period, so one lost keepalive "
        "does not drop a consumer; at most 5 min of datagrams to a consumer that is gone"))] = 10.0
    max_subscribers: Annotated[int, ranged(Bound(
        1, 1024, "each costs a datagram per pose: 1024 at 50 Hz is 51k datagrams/s, more than a "
        "vehicle computer should send", integer=True))] = 64
    max_subscribers_per_source: Annotated[int, ranged(Bound(
        1, MAX_PER_SOURCE_BOUND, "slots one address (IPv6: one /64) may hold: at least one; a "
        "source has at most 65535 ports", integer=True))] = MAX_PER_SOURCE
    stale_timeout_s: Annotated[float, ranged(Bound(
        *STALE_TIMEOUT_RANGE_S, "seconds without a sample before 'stale': below 0.1 s a USB "
        "adapter's latency timer plus a scheduling hiccup would flap it; above an hour it would "
        "never be said"))] = 1.0

    def check(self) -> None:
        try:
            parse_udp_url(self.address)
        except UserError as exc:
            raise ConfigError("publish.address", str(exc)) from None


class RecordTable(Table, frozen=True):
    """``[record]``: capture files of the raw link ("" = off), their rotation and retention."""

    prefix: ClassVar[str] = "record"
    dir: str = ""
    max_bytes: Annotated[int, ranged(Bound(
        1 << 20, (4 << 30) - 1, "bytes per capture file: 1 MiB is a minute of a 4-chip module "
        "(14.6 KB/s), smaller makes a file every few seconds; below 4 GiB, the FAT32 limit of SD "
        "cards", integer=True))] = 256 << 20
    max_age_s: Annotated[float, ranged(Bound(
        60.0, 86400.0, "seconds per capture file: a file a minute is 1440 a day; a file a day at "
        "least, so deleting the oldest frees space in steps"))] = 3600.0
    queue_chunks: Annotated[int, ranged(Bound(
        256, 65536, "chunks waiting for the writer: a link delivers up to ~200 a second, so from "
        "about a second of a slow disk to five minutes; more only grows memory toward the unit's "
        "MemoryMax", integer=True))] = 8192
    max_total_bytes: Annotated[int, ranged(Bound(
        1 << 20, MAX_TOTAL_BYTES_LIMIT, "bytes of captures kept: at least one whole file (and at "
        "least max_bytes); above 1 PiB is no cap on any vehicle computer",
        integer=True))] = DEFAULT_MAX_TOTAL_BYTES
    keep_s: Annotated[float, ranged(Bound(
        60.0, MAX_KEEP_S, "seconds a capture is kept: at least max_age_s (a file outlives its own "
        "rotation); above 10 years outlives the vehicle", zero="no age limit"))] = DEFAULT_KEEP_S

    def check(self) -> None:
        if not self.max_bytes <= self.max_total_bytes:
            raise ConfigError("record.max_total_bytes", "must be at least record.max_bytes "
                              f"({self.max_bytes}, one whole file), got {self.max_total_bytes!r}")
        if not (self.keep_s == 0 or self.max_age_s <= self.keep_s):
            raise ConfigError("record.keep_s", "must be 0 (no age limit) or at least "
                              f"record.max_age_s ({self.max_age_s:g} s: a file outlives its own "
                              f"rotation), got {self.keep_s!r}")


class LogTable(Table, frozen=True):
    """``[log]``: the least severe level logged and the line format."""

    prefix: ClassVar[str] = "log"
    level: LogLevel = "info"
    format: LogFormat = "auto"


class OriginTable(Table, frozen=True):
    """``[origin]``: where the navigation frame's origin is on the Earth (docs/nmea.md): all
    three keys or none (unset: not known, so nothing is published as latitude/longitude)."""

    prefix: ClassVar[str] = "origin"
    lat_deg: float | None = None
    lon_deg: float | None = None
    height_m: float | None = None
    """Metres above the WGS84 ellipsoid."""

    def check(self) -> None:
        self.value()

    def value(self) -> Origin | None:
        """The origin, None when the table is empty; `ConfigError` naming the key."""
        given = {k: v for k, v in self.to_dict().items() if v is not None}
        return Origin.from_table(given) if given else None


class ControlTable(Table, frozen=True):
    """``[control]``: commands taken on the stream's control channel (off by default)."""

    prefix: ClassVar[str] = "control"
    allow_set_origin: bool = False
    """Take `set_origin` commands (loopback subscribers with a valid cookie only)."""


MODULE_SIDES = ("left", "right")
MODULE_KEYS = ("source", "name")
"""The keys of a ``[modules.SIDE]`` table that are not [filter] overrides."""


class VehicleTable(Table, frozen=True):
    """``[vehicle]``: the axle the two wheel modules sit on (used with ``[modules.*]``)."""

    prefix: ClassVar[str] = "vehicle"
    track_width_m: Annotated[float, ranged(TRACK_WIDTH_M)] | None = None
    """Distance between the two wheel centres, m; needed with two modules, no default."""
    track_width_std_m: Annotated[float, ranged(Bound(
        0.0, 1.0, "m: how well track_width_m is known (a tape measure between the tyres' "
        "centre lines: about 0.01); 0 takes it as exact, and it must stay below the track "
        "width"))] = 0.01
    """How well `track_width_m` is known, m (`AxleConfig.track_width_std_m`)."""
    module_timeout_s: Annotated[float, ranged(Bound(
        0.05, 10.0, "host seconds a module may be silent while the other sends before it is "
        "declared lost and the other's samples stop waiting for it (the poses' extra delay "
        "during an outage): above a USB adapter's 16 ms latency timer and a BLE connection "
        "interval; beyond 10 s the pose would stall"))] = 0.5


class ModuleTable(Table, frozen=True):
    """``[modules.SIDE]``: one wheel module of a two-module vehicle (docs/daemon.md, "Two
    modules"): its source URI, an optional name, and [filter] keys for this wheel alone
    (`filter`: every other key of the table, layered over the common ``[filter]``)."""

    internal: ClassVar[tuple[str, ...]] = ("filter",)
    source: str
    name: str = ""
    """The module's name in health messages and the capture ("" = its side)."""
    filter: dict[str, object] = msgspec.field(default_factory=dict)


class DaemonConfig(Table, frozen=True):
    """The checked daemon settings, one field per TOML table; `filter` is the raw ``[filter]``
    table for the core's installation layers; `path` the file this came from ("" otherwise)."""

    unknown_kind: ClassVar[str] = "table"
    internal: ClassVar[tuple[str, ...]] = ("path", "outputs")
    source: SourceTable = msgspec.field(default_factory=SourceTable)
    publish: PublishTable = msgspec.field(default_factory=PublishTable)
    record: RecordTable = msgspec.field(default_factory=RecordTable)
    log: LogTable = msgspec.field(default_factory=LogTable)
    origin: OriginTable = msgspec.field(default_factory=OriginTable)
    control: ControlTable = msgspec.field(default_factory=ControlTable)
    vehicle: VehicleTable = msgspec.field(default_factory=VehicleTable)
    modules: dict[str, ModuleTable] = msgspec.field(default_factory=dict)
    """The two wheel modules by side (``[modules.left]``, ``[modules.right]``); empty for the
    one-module daemon of ``[source]``."""
    filter: dict[str, object] = msgspec.field(default_factory=dict)
    outputs: dict[str, dict[str, object]] = msgspec.field(default_factory=dict)
    """The tables of the other output sinks (``[foxglove]``, ``[nmea]``, ``[mcap]``, ...) by
    name, as read: each sink's `from_config` checks its own (`wheelinsd.outputs.registry`)."""
    path: str = ""
    """The TOML file this came from ("" when built otherwise); names the [filter] origin."""

    def heading_reference(self) -> HeadingReference:
        """`configured` when the configuration states the vehicle heading at the start
        (``[filter] initial_heading_deg``, any value, 0.0 too; a vehicle with two modules: in
        ``[filter]`` or in both ``[modules.*]``), so the frame's north is true north; else
        `start`: north is the vehicle's start direction. A capture's or scenario's
        installation never holds the key (it is not an installation key), so only this file
        or the command line can state it."""
        if HEADING_KEY in self.filter or (
                self.modules and all(HEADING_KEY in m.filter for m in self.modules.values())):
            return HeadingReference.CONFIGURED
        return HeadingReference.START

    def heading_problem(self) -> str:
        """Why the heading reference is not known, naming the key to set ("" when it is)."""
        if self.heading_reference() is HeadingReference.CONFIGURED:
            return ""
        given = self.heading_modules()
        only = f" (only [modules.{given[0]}] gives one)" if given else ""
        return (f"no heading reference: [filter] {HEADING_KEY} is not set{only}, so the frame's "
                f"north is the vehicle's direction at the start, not true north; "
                f"{HEADING_ADVICE}")

    def heading_modules(self) -> list[str]:
        """The sides whose ``[modules.SIDE]`` table gives its own start heading."""
        return [side for side, m in self.modules.items() if HEADING_KEY in m.filter]

    def with_overrides(self, changes: Mapping[str, object]) -> DaemonConfig:
        """A copy with `changes` by dotted key (``{"publish.rate_hz": 20.0}``; None leaves a
        key as it is), checked again as a whole."""
        data = self.to_dict()
        del data["path"]
        data.update({name: dict(table) for name, table in data.pop("outputs").items()})
        data["modules"] = {side: {**{k: v for k, v in m.items() if k != "filter"},
                                  **m["filter"]} for side, m in data["modules"].items()}
        if not data["modules"]:
            del data["modules"]
        sinks = _sink_tables()
        for key, value in changes.items():
            if value is None:
                continue
            table, _, name = key.partition(".")
            if table in sinks:
                data.setdefault(table, {})
            section = data.get(table)
            if not name or not isinstance(section, dict):
                raise ConfigError(key, "not a TABLE.KEY of the daemon configuration")
            section[name] = value
        if data.get("modules") and data.get("source") == SourceTable().to_dict():
            del data["source"]  # not given: [modules.*] name their sources
        return from_mapping(data, path=self.path)


# Every numeric key's accepted range, with the reason (systemd/wheelinsd.toml shows the ranges),
# read from the tables' field constraints.
BOUNDS: dict[str, Bound] = {
    f"{table.prefix}.{name}": bound
    for table in (SourceTable, PublishTable, RecordTable, LogTable, OriginTable, ControlTable,
                  VehicleTable)
    for name, (_, bound) in bounds(table).items()
}


def from_mapping(data: Mapping[str, object], path: str = "") -> DaemonConfig:
    """Build and check a config from a parsed TOML document (`path`: the file it came from)."""
    sinks = _sink_tables()
    for name in DaemonConfig.internal:
        if name in data:
            known = ", ".join([k for k in DaemonConfig.__struct_fields__
                               if k not in DaemonConfig.internal] + sorted(sinks))
            raise ConfigError(name, f"unknown table; known: {known}")
    outputs: dict[str, dict[str, object]] = {}
    rest: dict[str, object] = {}
    tables = [k for k in DaemonConfig.__struct_fields__ if k not in DaemonConfig.internal]
    for table, content in data.items():
        if table not in sinks and table not in tables:
            raise ConfigError(table, f"unknown table; known: {', '.join(tables + sorted(sinks))}")
        if table in sinks:
            if not isinstance(content, dict):
                raise ConfigError(table, f"must be a table, got {content!r}")
            outputs[table] = dict(content)
        else:
            rest[table] = content
    if "modules" in rest:
        rest["modules"] = _module_tables(rest["modules"])
    config = schema.load(DaemonConfig, {**rest, "outputs": outputs, "path": path})
    if config.modules or config.vehicle.track_width_m is not None:
        _check_vehicle(config, given_source="source" in data)
    nmea = outputs.get("nmea")
    if nmea is not None:
        from wheelinsd.outputs.nmea import NmeaSink

        rate = NmeaSink.from_config(nmea).rate_hz
        if rate > config.publish.rate_hz:
            raise ConfigError("nmea.rate_hz", f"{rate:g} Hz is faster than the poses "
                              f"(publish.rate_hz = {config.publish.rate_hz:g} Hz)")
    return config


def _module_tables(content: object) -> object:
    """``[modules]`` as read, each module's [filter] keys moved under its internal `filter`
    (so that the Struct still refuses a key that is neither; `_check_vehicle` checks them)."""
    if not isinstance(content, dict):
        raise ConfigError("modules", f"must be a table of [modules.left] and [modules.right], "
                          f"got {content!r}")
    out: dict[str, object] = {}
    for side, table in content.items():
        if side not in MODULE_SIDES:
            raise ConfigError(f"modules.{side}", "unknown module side; known: left, right")
        if not isinstance(table, dict):
            raise ConfigError(f"modules.{side}", f"must be a table, got {table!r}")
        if "filter" in table:
            raise ConfigError(f"modules.{side}.filter", "a module's [filter] keys go in "
                              f"[modules.{side}] itself (wheel_radius_m = ...)")
        own = {k: v for k, v in table.items() if k in MODULE_KEYS}
        out[side] = {**own, "filter": {k: v for k, v in table.items() if k not in MODULE_KEYS}}
    return out


def module_filter_table(config: DaemonConfig, side: str) -> dict[str, object]:
    """The [filter] table of one module: the common ``[filter]`` under its own keys."""
    return {**config.filter, **config.modules[side].filter}


def _check_vehicle(config: DaemonConfig, given_source: bool) -> None:
    """Two modules: both sides, a track width, no ``[source]`` beside them, and each wheel's
    [filter] keys valid (errors name ``modules.SIDE.KEY`` or ``filter.KEY``)."""
    from wheelinsd.core.config import FilterConfig

    if not config.modules:
        raise ConfigError("vehicle.track_width_m", "is for a vehicle with two modules: give "
                          "[modules.left] and [modules.right] too")
    missing = [s for s in MODULE_SIDES if s not in config.modules]
    if missing:
        raise ConfigError(f"modules.{missing[0]}", "missing: a vehicle has two modules, "
                          "[modules.left] and [modules.right]")
    if given_source:
        raise ConfigError("source", "not used with [modules.*]: each module names its own "
                          "source (modules.left.source, modules.right.source)")
    if config.vehicle.track_width_m is None:
        raise ConfigError("vehicle.track_width_m", "missing: the distance between the two "
                          "wheel centres (m) has no default")
    if config.vehicle.track_width_std_m >= config.vehicle.track_width_m:
        raise ConfigError("vehicle.track_width_std_m", f"{config.vehicle.track_width_std_m!r}: "
                          "must be less than vehicle.track_width_m "
                          f"({config.vehicle.track_width_m!r})")
    models = set()
    for side in MODULE_SIDES:
        module = config.modules[side]
        try:
            parse_source_uri(module.source)
        except UserError as exc:
            raise ConfigError(f"modules.{side}.source", str(exc)) from None
        try:
            filt = FilterConfig.from_mapping(module_filter_table(config, side))
        except ConfigError as exc:
            where = "modules." + side if exc.key in module.filter else "filter"
            raise ConfigError(f"{where}.{exc.key}", exc.problem) from None
        models.add(filt.model)
    if len(models) > 1:
        raise ConfigError("modules.left.model", f"both wheels must use the same measurement "
                          f"model, got {', '.join(sorted(models))}")
    names = [config.modules[s].name or s for s in MODULE_SIDES]
    if names[0] == names[1]:
        raise ConfigError("modules.right.name", f"{names[1]!r} is the left module's name too")


def _sink_tables() -> set[str]:
    """The config tables of the output sinks other than ``[publish]`` (checked by each sink)."""
    return set(registry.names()) - {"publish"}


def load(path: str | Path) -> DaemonConfig:
    """Read and check a TOML config file; errors name the file, and the line or the key."""
    data = read_toml(path)
    try:
        return from_mapping(data, path=str(path))
    except ConfigError as exc:
        raise ConfigError(exc.key, f"{exc.problem} (in {path})") from None
