"""Foxglove live view: a WebSocket server (the official `foxglove-sdk`) that the Foxglove app opens
at `ws://127.0.0.1:8765`, showing the vehicle move (docs/daemon.md "See the vehicle move").

Table `[foxglove]` (or `wheelinsd run --foxglove [HOST:PORT]`):

- `address` = "HOST:PORT", default "127.0.0.1:8765" (loopback: nothing off the host can connect;
  another address is logged as a warning, as the UDP stream does);
- `origin` = [latitude_deg, longitude_deg, height_m] of the start point (optional): adds the
  `/fix` channel (latitude/longitude via `pymap3d.ned2geodetic`), if the frame's north is true
  north (`[filter] initial_heading_deg` given, `set_heading_reference`); without it `/fix` is
  not advertised and `describe()["fix"]` says why (`world` is then the start frame: north is
  the vehicle's start direction, and a map position would be rotated by an unknown angle);
- `imu_rate_hz`, default 50: the fused samples on `/imu` are thinned to the first sample at or
  after each multiple of 1/imu_rate_hz of device time (0 = no `/imu` channel).

Channels: `/pose` (foxglove.PoseInFrame in frame `world`), `/tf` (foxglove.FrameTransform
world -> vehicle), `/fix` (foxglove.LocationFix, with an origin and a configured heading
reference), `/health` (the health message,
JSON with the JSON schema msgspec derives from `stream.Health`), `/imu` (JSON); a vehicle with
two wheel modules has `/left/imu` and `/right/imu` instead (each module's samples, thinned on
its own, on the vehicle's timeline; advertised with the first sample, when `/imu` is
withdrawn). Frames follow REP-103 so the 3D panel shows the ground as ground: `world` is
east-north-up from the start point, `vehicle` is forward-left-up at the wheel centre. The
vehicle pitch is not estimated: the orientation is level in pitch (roll and heading as the
pose's).

The SDK's server runs in its own thread; `log()` only queues, so no call here blocks the event
loop, and a slow viewer loses messages in its own queue, never the daemon's time. The SDK speaks
the Foxglove WebSocket protocol as subprotocol `foxglove.sdk.v1` (serverInfo, advertise,
subscribe, binary message data with opcode 1).
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import msgspec
import pymap3d
import structlog

from wheelinsd.errors import ConfigError, UserError

try:  # the optional extra: this module is imported only for a [foxglove] table
    import foxglove
    from foxglove.channels import FrameTransformChannel, LocationFixChannel, PoseInFrameChannel
    from foxglove.messages import (
        FrameTransform,
        LocationFix,
        LocationFixPositionCovarianceType,
        Pose,
        PoseInFrame,
        Quaternion,
        Timestamp,
        Vector3,
    )
    from foxglove.websocket import ChannelView, Client, ServerListener
except ImportError:
    raise UserError("the Foxglove sink needs foxglove-sdk: pip install 'wheelinsd[foxglove]'"
                    ) from None

from wheelinsd.outputs import stream
from wheelinsd.outputs.sink import NO_HEADING, SinkBase, placement_problem
from wheelinsd.outputs.udp import is_loopback
from wheelinsd.schema.status import HeadingReference

if TYPE_CHECKING:
    import numpy as np

    from wheelinsd.core.pose import VehiclePose
    from wheelinsd.geodesy import Origin

DEFAULT_ADDRESS = "127.0.0.1:8765"
DEFAULT_IMU_RATE_HZ = 50.0
"""Fused samples shown per second: a plot panel needs no more, and 200 Hz of JSON would cost the
daemon more than the filter does."""
IMU_RATE_RANGE_HZ = (0.0, 1000.0)
WORLD, VEHICLE = "world", "vehicle"
TOPICS = {"pose": "/pose", "tf": "/tf", "fix": "/fix", "health": "/health", "imu": "/imu"}
WITHHELD = "/fix is not published"

log = structlog.get_logger("wheelinsd.foxglove")


class ImuSample(msgspec.Struct):
    """One fused sample on `/imu` (board b frame, SI units)."""

    t_dev_s: float
    gyro_radps: tuple[float, float, float]
    accel_mps2: tuple[float, float, float]


def parse_address(text: str, key: str = "foxglove.address") -> tuple[str, int]:
    """"HOST:PORT" (also "[v6]:PORT" and "ws://HOST:PORT") to (host, port)."""
    body = text.removeprefix("ws://")
    host, sep, port = body.rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ConfigError(key, f"expected HOST:PORT (port 0-65535), got {text!r}")
    return host, int(port)


def _origin(value: object) -> tuple[float, float, float] | None:
    if value is None:
        return None
    if (not isinstance(value, list | tuple) or len(value) != 3
            or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)):
        raise ConfigError("foxglove.origin", "expected [latitude_deg, longitude_deg, height_m], "
                                             f"got {value!r}")
    lat, lon, h = (float(v) for v in value)
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0 and math.isfinite(h)):
        raise ConfigError("foxglove.origin", f"latitude in -90..90, longitude in -180..180 and a "
                                             f"finite height, got {value!r}")
    return lat, lon, h


def enu_quaternion(roll_deg: float, heading_deg: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) rotating the vehicle's forward-left-up axes into east-north-up, from the
    vehicle roll (right side down positive) and heading (clockwise from north); pitch level."""
    yaw = math.radians(90.0 - heading_deg)  # counter-clockwise from east
    roll = math.radians(roll_deg)  # about forward: right side down is left side up, same sign
    cy, sy, cr, sr = math.cos(yaw / 2), math.sin(yaw / 2), math.cos(roll / 2), math.sin(roll / 2)
    return (cy * sr, sy * sr, sy * cr, cy * cr)


def _stamp(ns: int) -> Timestamp:
    return Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)


class _Subscriptions(ServerListener):
    """The SDK's server listener: counts viewer subscriptions per topic (called from its
    thread; plain int updates under the GIL)."""

    def __init__(self) -> None:
        self.by_topic: dict[str, int] = {}

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        self.by_topic[channel.topic] = self.by_topic.get(channel.topic, 0) + 1

    def on_unsubscribe(self, client: Client, channel: ChannelView) -> None:
        self.by_topic[channel.topic] = max(0, self.by_topic.get(channel.topic, 0) - 1)


class FoxgloveSink(SinkBase):
    """Poses, transforms, fixes, health and thinned IMU samples to Foxglove viewers."""

    name = "foxglove"

    def __init__(self, host: str = "127.0.0.1", port: int = 8765,
                 origin: tuple[float, float, float] | None = None,
                 imu_rate_hz: float = DEFAULT_IMU_RATE_HZ) -> None:
        self.host, self.port = host, port
        self.origin = origin
        self.heading_reference = HeadingReference.START  # until told: true north not known
        self.withheld_no_heading = 0  # poses not given on /fix for want of a heading reference
        self._warned_no_heading = False
        self.imu_rate_hz = imu_rate_hz
        self.counts = dict.fromkeys(TOPICS, 0)
        self._listener = _Subscriptions()
        self._server: Any = None
        self._context: Any = None
        self._channels: dict[str, Any] = {}
        self._next_imu: dict[str | None, float] = {}  # per device: the next thinning point
        self.device_counts: dict[str, int] = {}  # per-module `/SIDE/imu`: messages logged

    @classmethod
    def from_config(cls, table: Mapping[str, object]) -> FoxgloveSink:
        """`[foxglove]`: `address`, `origin`, `imu_rate_hz` (see the module docstring)."""
        known = ("address", "origin", "imu_rate_hz")
        for key in table:
            if key not in known:
                raise ConfigError(f"foxglove.{key}", f"unknown key; foxglove has "
                                                     f"{', '.join(known)}")
        address = table.get("address", DEFAULT_ADDRESS)
        if not isinstance(address, str):
            raise ConfigError("foxglove.address", f"expected str HOST:PORT, got {address!r}")
        host, port = parse_address(address)
        rate = table.get("imu_rate_hz", DEFAULT_IMU_RATE_HZ)
        lo, hi = IMU_RATE_RANGE_HZ
        if (not isinstance(rate, int | float) or isinstance(rate, bool)
                or not lo <= float(rate) <= hi):
            raise ConfigError("foxglove.imu_rate_hz", f"expected a number in {lo:g}..{hi:g} "
                              f"(0 = no /imu channel; the IMU gives at most ~1 kHz), got {rate!r}")
        return cls(host, port, _origin(table.get("origin")), float(rate))

    @property
    def address(self) -> str:
        """Where viewers connect (the bound port once started)."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}"

    async def start(self, loop: asyncio.AbstractEventLoop) -> None:
        """Start the WebSocket server with its own context (so no other SDK user's channels
        appear in it) and advertise the channels."""
        context = self._context = foxglove.Context()  # kept: channels close with it
        try:
            self._server = foxglove.start_server(name="wheelinsd", host=self.host,
                                                 port=self.port, context=context,
                                                 server_listener=self._listener)
        except Exception as exc:  # the SDK raises its own error types for bind failures
            raise UserError(f"foxglove address {self.address}: {exc}") from None
        self.port = int(self._server.port)
        self._channels = {
            "pose": PoseInFrameChannel(TOPICS["pose"], context=context),
            "tf": FrameTransformChannel(TOPICS["tf"], context=context),
            "health": foxglove.Channel(TOPICS["health"], context=context,
                                       schema=_schema(stream.Health, "wheelinsd.Health")),
        }
        if self._geodetic():
            self._channels["fix"] = LocationFixChannel(TOPICS["fix"], context=context)
        elif self.origin is not None:
            self._warn_no_heading()
        if self.imu_rate_hz > 0:
            self._channels["imu"] = foxglove.Channel(
                TOPICS["imu"], context=context, schema=_schema(ImuSample, "wheelinsd.ImuSample"))
        log.info("foxglove_serving", address=self.address, origin=self.origin,
                 channels=sorted(TOPICS[k] for k in self._channels))
        if not is_loopback(self.host):
            log.warning("foxglove_beyond_loopback", address=self.address,
                        advice="any host that reaches this port sees the vehicle's position: "
                        "bind 127.0.0.1 unless remote viewers must connect")

    def set_origin(self, origin: Origin | None) -> None:
        """The daemon's `[origin]` or a `set_origin` command: `/fix` from now on (advertised
        then if the server runs already), given a configured heading reference. None leaves a
        configured origin as it is."""
        if origin is None:
            return
        self.origin = (origin.lat_deg, origin.lon_deg, origin.height_m)
        if not self._channels:
            return
        if not self._geodetic():
            self._warn_no_heading()
        elif "fix" not in self._channels:
            self._channels["fix"] = LocationFixChannel(TOPICS["fix"], context=self._context)

    def set_heading_reference(self, reference: HeadingReference) -> None:
        """`configured`: `world`'s north is true north, `/fix` can be given (with an origin);
        `start`: it is the vehicle's start direction, no `/fix` (the default until told)."""
        self.heading_reference = HeadingReference(reference)

    def _geodetic(self) -> bool:
        """Whether poses can be placed on the Earth: an origin and true north."""
        return self.origin is not None and self.heading_reference is HeadingReference.CONFIGURED

    def _warn_no_heading(self) -> None:
        if not self._warned_no_heading:
            self._warned_no_heading = True
            log.warning("foxglove_fix_no_heading", origin=self.origin,
                        problem=f"{NO_HEADING}; {WITHHELD}")

    def pose(self, pose: VehiclePose, host_ns: int) -> None:
        """`/pose`, `/tf` and (with an origin) `/fix` for one pose."""
        if not self._channels:
            return
        stamp = _stamp(host_ns)
        position = Vector3(x=pose.east_m, y=pose.north_m, z=-pose.down_m)
        x, y, z, w = enu_quaternion(pose.roll_deg, pose.heading_deg)
        orientation = Quaternion(x=x, y=y, z=z, w=w)
        self._channels["pose"].log(PoseInFrame(timestamp=stamp, frame_id=WORLD, pose=Pose(
            position=position, orientation=orientation)), log_time=host_ns)
        self._channels["tf"].log(FrameTransform(
            timestamp=stamp, parent_frame_id=WORLD, child_frame_id=VEHICLE,
            translation=position, rotation=orientation), log_time=host_ns)
        self.counts["pose"] += 1
        self.counts["tf"] += 1
        if "fix" in self._channels:
            self._fix(pose, stamp, host_ns)
        elif self.origin is not None:
            self.withheld_no_heading += 1

    def _fix(self, pose: VehiclePose, stamp: Timestamp, host_ns: int) -> None:
        assert self.origin is not None
        lat, lon, alt = pymap3d.ned2geodetic(pose.north_m, pose.east_m, pose.down_m,
                                             *self.origin)
        nn, ne, ee = pose.cov_ne_m2
        # ENU, row-major; the cross terms with up are not published (so: approximated)
        covariance = [ee, ne, 0.0, ne, nn, 0.0, 0.0, 0.0, pose.var_down_m2]
        known = all(math.isfinite(c) for c in covariance)
        self._channels["fix"].log(LocationFix(
            timestamp=stamp, frame_id=VEHICLE, latitude=float(lat), longitude=float(lon),
            altitude=float(alt), position_covariance=covariance if known else [0.0] * 9,
            position_covariance_type=(LocationFixPositionCovarianceType.Approximated if known
                                      else LocationFixPositionCovarianceType.Unknown),
            heading=math.radians(pose.heading_deg) % (2 * math.pi)), log_time=host_ns)
        self.counts["fix"] += 1

    def health(self, message: Mapping[str, object]) -> None:
        """`/health`: the health message as JSON (NaN as null)."""
        channel = self._channels.get("health")
        if channel is None:
            return
        channel.log(msgspec.json.encode(stream.to_json_safe(dict(message))))
        self.counts["health"] += 1

    def samples(self, rows: np.ndarray, device: str | None = None) -> None:
        """`/imu` (a vehicle's module: `/SIDE/imu`, ``device`` its side): the first sample at
        or after each multiple of 1/imu_rate_hz."""
        key = "imu" if device is None else f"imu:{device}"
        channel = self._channels.get(key)
        if channel is None:
            if device is None or not self._channels or self.imu_rate_hz <= 0:
                return
            single = self._channels.pop("imu", None)
            if single is not None:  # a vehicle: no one-module /imu that stays empty
                single.close()
            channel = self._channels[key] = foxglove.Channel(
                f"/{device}/imu", context=self._context,
                schema=_schema(ImuSample, "wheelinsd.ImuSample"))
            self.device_counts[f"/{device}/imu"] = 0
        rate = self.imu_rate_hz
        next_imu = self._next_imu.get(device, -math.inf)
        logged = 0
        for row in rows.tolist():
            k = row[0] * rate + 1e-6
            if k < next_imu:
                continue
            next_imu = math.floor(k) + 1
            channel.log(msgspec.json.encode(ImuSample(row[0], (row[1], row[2], row[3]),
                                                      (row[4], row[5], row[6]))))
            logged += 1
        self._next_imu[device] = next_imu
        if device is None:
            self.counts["imu"] += logged
        else:
            self.device_counts[f"/{device}/imu"] += logged

    async def close(self) -> None:
        """Stop the server (viewers see the connection close)."""
        server, self._server = self._server, None
        self._channels, self._context = {}, None
        if server is not None:
            await asyncio.to_thread(server.stop)

    def describe(self) -> dict[str, object]:
        """Address, messages logged per channel, viewer subscriptions per topic, and `fix`:
        the `/fix` channel's `state` (`no_origin`, `no_heading`, `publishing`), `reason` and
        `withheld_no_heading` (poses with an origin but no heading reference)."""
        state, reason = placement_problem(
            self.origin is not None, self.heading_reference is HeadingReference.CONFIGURED,
            "[origin], --origin or [foxglove] origin", WITHHELD) or ("publishing", "")
        return {"address": self.address, "origin": list(self.origin) if self.origin else None,
                "fix": {"state": state, "reason": reason,
                        "withheld_no_heading": self.withheld_no_heading},
                "logged": {**{TOPICS[k]: v for k, v in self.counts.items()},
                           **self.device_counts},
                "subscriptions": dict(self._listener.by_topic)}


def _schema(cls: type, title: str) -> dict[str, Any]:
    """The JSON schema msgspec derives for `cls`, inlined and titled (the SDK takes a dict)."""
    schema = msgspec.json.schema(cls)
    definitions = schema.get("$defs", {})
    ref = schema.get("$ref", "")
    body = dict(definitions.get(ref.rsplit("/", 1)[-1], schema)) if ref else dict(schema)
    if len(definitions) > 1:
        body["$defs"] = definitions
    body["title"] = title
    return body
