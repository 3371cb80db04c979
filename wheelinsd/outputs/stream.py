"""The pose stream's messages: msgpack maps, one per UDP datagram (see docs/stream.md).

Every message carries `schema` = [major, minor] and `kind`; `pose` and `health` also `seq`. The
kinds are msgspec Structs tagged by `kind` (`Message`, a union): `pose` (at the configured rate),
`health` (1 Hz), the consumer-to-daemon control messages `subscribe` and `unsubscribe`, which
carry nothing that could reach the device, and the daemon's answers to them, `cookie` (address
validation, schema 1.1) and `refused` (why a subscribe was not taken), each never larger than the
datagram it answers. The Structs are the schema: `check` validates a map against them, and
`docs/stream.md`'s key tables are generated from them (`python -m wheelinsd.outputs.stream_doc`).

A consumer accepts any message whose major equals `SCHEMA[0]` and ignores keys and kinds it does
not know; a minor bump only adds keys (with a default here, so an older daemon's messages still
check), kinds or enumerated values; a major bump changes or removes them. Builders return plain
maps (what goes on the wire), so a consumer of `decode` sees every key, known or not.

Imports only the standard library, msgpack and msgspec: `wheelinsd.client` rests on it.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from typing import TYPE_CHECKING, Annotated, Any, ClassVar
from urllib.parse import urlsplit

import msgpack
import msgspec

from wheelinsd.errors import UserError

if TYPE_CHECKING:
    from wheelinsd.core.pose import VehiclePose

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 29470
"""The daemon's default publish address, `udp://127.0.0.1:29470`."""
SCHEMA = (1, 5)
"""1.1 added the handshake's `cookie` and `refused`, the pose's `status_reason` and the status
`stale`; 1.2 added the pose's covariances, body twist and `pitch_deg` = NaN (not estimated);
1.3 the health's `wheels` (a vehicle with two modules); 1.4 each wheel's `imu_sample`,
`imu_sample_device` and `imu_sample_conflict`; 1.5 the health's `heading_reference`."""
HEADING_REFERENCES = ("configured", "start")
"""Health `heading_reference` values (`wheelinsd.schema.status.HeadingReference`)."""
STATUSES = ("aligning", "navigating", "degraded", "fault", "stale")
CONTROL_KINDS = ("subscribe", "unsubscribe")
"""Consumer to daemon."""
REPLY_KINDS = ("cookie", "refused")
"""Daemon to consumer, only in answer to a control datagram and never larger than it."""
MAX_CONTROL_BYTES = 256
"""A control datagram larger than this is ignored unread: subscribing costs nothing."""
COOKIE_BYTES = 8
"""A cookie is a 64-bit truncated HMAC: guessing one takes 2**63 tries on average."""
SUBSCRIBE_BYTES = 64
"""A subscribe is padded to this size, so that every answer (cookie, refused) fits in it."""
REFUSALS = {
    "remote_not_allowed": "the source address is not loopback and [publish] allow_remote is "
                          "false",
    "full": "all [publish] max_subscribers slots are taken",
    "source_limit": "this source already holds [publish] max_subscribers_per_source "
                    "subscriptions",
}
"""`refused` reasons (short codes on the wire) and what each means."""
COMMAND_KINDS = ("set_origin",)
"""Consumer to daemon commands, off unless configured (`[control] allow_set_origin`); each is
answered by an `origin` message, never larger than the command (docs/nmea.md)."""
ORIGIN_RESULTS = {
    "set": "the origin is now the one sent",
    "not_allowed": "[control] allow_set_origin is false",
    "remote_not_allowed": "commands are taken from loopback only",
    "not_subscribed": "the sender is not a subscriber with a valid cookie",
    "bad_origin": "latitude, longitude or height out of range (the origin is unchanged)",
}
"""`origin` message `result` codes."""
COMMAND_BYTES = 128
"""A command is padded to this size, so that its answer (an `origin` message) fits in it."""

NAN = math.nan


def _doc(text: str, **constraints: Any) -> msgspec.Meta:
    return msgspec.Meta(description=text, **constraints)


Vec3 = tuple[float, float, float]


class Envelope(msgspec.Struct, tag_field="kind", kw_only=True):
    """What every message has: `schema` and `kind` (the tag)."""

    schema: Annotated[list[int], _doc("[major, minor]", min_length=2)]
    direction: ClassVar[str] = ""
    """Who sends it (for the docs)."""


class Pose(Envelope, tag="pose", kw_only=True):
    """The vehicle pose at the wheel centre, on the publish grid."""

    direction = "daemon to consumer"
    seq: Annotated[int, _doc("pose counter from 0, +1 per pose datagram", ge=0)]
    t_dev_s: Annotated[float, _doc("device time of the sample, s from the first sample")]
    host_ns: Annotated[int, _doc(
        "host receive time of the chunk that carried the sample, UTC ns (the monotonic "
        "receive stamp through the wall-clock/monotonic pair taken at start, as a capture's "
        "`host_clock`); 1.1 daemons sent the wall clock when the datagram was built")]
    pos_ned_m: Annotated[Vec3, _doc(
        "position north, east, down, m, from the start point. North is true north when health "
        "`heading_reference` is `configured`; with `start` it is the vehicle's direction at the "
        "start (the frame of REP-105's `odom`), rotated from true north by an angle nobody "
        "stated")]
    vel_ned_mps: Annotated[Vec3, _doc("velocity north, east, down, m/s (the same north)")]
    roll_deg: Annotated[float, _doc("vehicle roll (camber of the axle), deg")]
    pitch_deg: Annotated[float, _doc(
        "vehicle pitch, deg: NaN since 1.2, the filter does not estimate it (its vehicle frame "
        "is level, paper eq. 12); 1.0-1.1 sent 0.0")]
    heading_deg: Annotated[float, _doc(
        "vehicle heading (IMU heading - 90 deg), deg, clockwise from north: from true north "
        "with `heading_reference` `configured`, from the start direction with `start` (then 0 "
        "at the start)")]
    speed_mps: Annotated[float, _doc("forward speed from the wheel rate, m/s")]
    distance_m: Annotated[float, _doc(
        "travelled distance at the pose's sample, m (the wheel speed's trapezoid; two modules: "
        "the mean of the two wheels' at the pose time). Daemons before 2026-12-16 sent the "
        "value of the last update epoch, up to `update_interval_s` behind")]
    std_pos_ned_m: Annotated[Vec3, _doc("position standard deviations, m")]
    std_vel_mps: Annotated[float, _doc("velocity standard deviation (rms of the three axes), m/s")]
    std_heading_deg: Annotated[float, _doc("heading standard deviation, deg")]
    model: Annotated[str, _doc("measurement model: `velocity`, `displacement`, `contact`")]
    status: Annotated[str, _doc(
        "`aligning` (static start, no navigation yet), `navigating`, `degraded` (the reported "
        "sigma may not describe the error; see `status_reason`), `fault` (filter failure "
        "reported by the core), `stale` (no sample from the device for `[publish] "
        "stale_timeout_s`, 1 s: see below)")]
    status_reason: Annotated[str, _doc(
        "why `degraded` (comma-separated): `rejected_updates` (two or more wheel updates in a "
        "row refused by the gate, the INS may be running away), `forced_update` (the lock-out "
        "guard applied an update outside the gate), `gap` (a data gap was bridged); each holds "
        "until an update passes the gate again and at least 2 s (device time) after the event. "
        "`covariance_reset` with `fault`. `\"\"` otherwise. Since 1.1")] = ""
    cov_ne_m2: Annotated[Vec3, _doc(
        "horizontal position covariance [nn, ne, ee], m^2 (the 2x2 matrix [[nn, ne], [ne, ee]]). "
        "Since 1.2")] = (NAN, NAN, NAN)
    var_down_m2: Annotated[float, _doc("down position variance, m^2. Since 1.2")] = NAN
    var_heading_deg2: Annotated[float, _doc("heading variance, deg^2. Since 1.2")] = NAN
    forward_mps: Annotated[float, _doc(
        "body twist: forward speed, m/s: the wheel speed (the same figure as `speed_mps`, "
        "given here beside its variance). Since 1.2")] = NAN
    var_forward_m2s2: Annotated[float, _doc(
        "variance of `forward_mps` (gyro bias and scale along the axle, one sample's white "
        "noise, `wheel_radius_std_m`), (m/s)^2. Since 1.2")] = NAN
    yaw_rate_dps: Annotated[float, _doc(
        "body twist: rate of `heading_deg` (clockwise positive), from the latest corrected gyro "
        "sample (the wheel's spin drops out), deg/s. Since 1.2")] = NAN
    var_yaw_rate_deg2s2: Annotated[float, _doc(
        "variance of `yaw_rate_dps` (gyro bias and scale-factor covariance, one sample's "
        "white noise, and the spin leaking through the gyro's cross-axis sensitivity "
        "`gyro_cross_axis_ppm`, which the filter does not estimate: see \"Pose uncertainty\"), "
        "(deg/s)^2. Since 1.2")] = NAN


class Health(Envelope, tag="health", kw_only=True):
    """The daemon's own figures, at `health_rate_hz` (1 Hz) and once at shutdown."""

    direction = "daemon to consumer"
    seq: Annotated[int, _doc("health counter from 0, +1 per health datagram", ge=0)]
    host_ns: Annotated[int, _doc("host wall clock (`time.time_ns()`), UTC ns")]
    uptime_s: Annotated[float, _doc("seconds since the daemon started")]
    source: Annotated[dict[str, Any], _doc(
        "`kind` (serial, ble, replay, sim), `name` (the URI), `state` (`idle`, `connecting`, "
        "`connected`, `disconnected`, `finished`), `connects` (successful connections so far), "
        "`bytes_in`, `last_error`")]
    packet_rate_hz: Annotated[float, _doc(
        "IMU samples per second received since the previous health message")]
    nominal_rate_hz: Annotated[float, _doc(
        "the device's output rate from its DeviceInfo (200 until one arrives)")]
    samples: Annotated[int, _doc("samples stepped through the filter so far")]
    crc_errors: Annotated[int, _doc("frames rejected by their CRC")]
    bytes_skipped: Annotated[int, _doc(
        "bytes discarded while resynchronising (garbage, broken frames)")]
    seq_gaps: Annotated[int, _doc("frame sequence gaps (lost frames)")]
    sample_gaps: Annotated[int, _doc("gaps in the sample counter (lost samples)")]
    saturations: Annotated[int, _doc(
        "chip readings dropped from the fusion (saturated or invalid)")]
    rejected_updates: Annotated[int, _doc(
        "measurement updates rejected by the chi-square gate")]
    filter_status: Annotated[str, _doc(
        "status of the latest pose, or `stale` during an outage (also before the first sample, "
        "once the timeout has passed)")]
    filter_status_reason: Annotated[str, _doc(
        "its `status_reason` (since 1.1); `filter_counters.degraded_epochs` counts the update "
        "epochs spent degraded")] = ""
    filter_counters: Annotated[dict[str, Any], _doc("all numeric counters of the filter core")]
    ingest_counters: Annotated[dict[str, Any], _doc(
        "all numeric counters of the decoder and ingest")] = {}
    recorder: Annotated[dict[str, Any], _doc(
        "`state` (`off`, `idle`, `recording`, `error`), `file`, `files` (this run's captures "
        "still on disk), `bytes` and `chunks` (in the files, whole records only), "
        "`dropped_chunks` and `dropped_bytes` (queue full), `lost_chunks` and `lost_bytes` "
        "(could not be written: disk full or unwritable), `errors` (failed writes and opens, "
        "retries included), `last_error`, `pruned_files` and `pruned_bytes` (deleted by "
        "retention)")]
    publisher: Annotated[dict[str, Any], _doc(
        "`subscribers`, `sent`, `dropped_eagain`, `send_errors`, `unreachable`, "
        "`refused_remote`, `refused_full`, `refused_source_limit`, `cookies_sent`, "
        "`bad_cookie`, `replies_withheld`, `bad_control` (see Handshake)")]
    outputs: Annotated[dict[str, dict[str, Any]], _doc(
        "every output sink by its table name (`publish`, `foxglove`, ...): its endpoint and "
        "counters (`describe()`), and `errors` (calls into it that raised: logged, counted, the "
        "other sinks and the filter go on). Since 1.2")] = {}
    pipeline_errors: Annotated[int, _doc(
        "chunks whose processing raised an unexpected error (logged; the daemon goes on)")] = 0
    commands_pending: Annotated[int, _doc(
        "commands sent to the device and awaiting its ACK (firmware_protocol/SPEC.md 7a)")] = 0
    commands_acked: Annotated[int, _doc("commands the device acknowledged OK")] = 0
    commands_failed: Annotated[int, _doc(
        "commands the device refused (UNKNOWN_COMMAND, INVALID_ARGUMENT, or BUSY on the last "
        "attempt)")] = 0
    commands_timed_out: Annotated[int, _doc(
        "commands given up after 3 sends without an ACK")] = 0
    device_session: Annotated[dict[str, Any], _doc(
        "`state` (`off` for replay and sim sources, else `disconnected`, `info_requested`, "
        "`starting`, `streaming`, `stopping`, `idle`, `failed`), `failure` (why `failed`), "
        "`commands_sent`, `commands_pending`, `commands_acked`, `commands_failed`, "
        "`commands_timed_out`, `commands_abandoned` (pending when the link dropped), "
        "`command_retries`, `frames_sent`, `acks_busy`, `acks_stale` (duplicate or late ACKs), "
        "`acks_unknown` (ACKs matching no command)")] = {}
    wheels: Annotated[dict[str, dict[str, Any]], _doc(
        "a vehicle with two wheel modules only (docs/daemon.md, \"Two modules\"; then the "
        "counters above are both modules' sums and `filter_status` the vehicle pose's): per "
        "side (`left`, `right`) `module` (its name), `source` and `device_session` (as above), "
        "`lost` "
        "(silent: the pose goes on from the other wheel), `losses` (times declared silent), "
        "`samples` (fed to the fusion), `held_samples` (waiting for the other module), "
        "`late_samples` (arrived for a time already fused: dropped), `filter_status` and "
        "`filter_status_reason` (its own wheel filter's), `crc_errors`, `bytes_skipped`, "
        "`seq_gaps`, `sample_gaps`, `rejected_updates`, `timeline_offset_s` (its device clock "
        "to the host receive clock, s; null before a sample) and `timeline_steps`. Since 1.3; "
        "since 1.4 also `imu_sample` (the sample convention its filter runs with), "
        "`imu_sample_device` (the one its DeviceInfo states; null: none) and "
        "`imu_sample_conflict` (true: the module stated, after its wheel had been fed, a "
        "convention its configuration would take but its filter does not run)")] = {}
    heading_reference: Annotated[str, _doc(
        "what the poses' north is: `configured` (true north: the configuration gives `[filter] "
        "initial_heading_deg`, the vehicle heading at the start, even 0.0) or `start` (not "
        "given: the vehicle's direction at the start; then nothing is sent as latitude, "
        "longitude or true heading: NMEA, Foxglove `/fix`). Since 1.5; an older daemon's "
        "message checks with `\"\"` (not said)")] = ""


class Subscribe(Envelope, tag="subscribe", kw_only=True):
    """Subscribe or keep alive (every 2 s)."""

    direction = "consumer to daemon"
    cookie: Annotated[bytes, _doc(
        "the daemon's cookie once it gave one (8 bytes)", max_length=32)] | None = None
    pad: Annotated[bytes, _doc("fills the datagram to 64 bytes, so every answer fits")] = b""


class Unsubscribe(Envelope, tag="unsubscribe", kw_only=True):
    """Leave at once."""

    direction = "consumer to daemon"
    cookie: Annotated[bytes, _doc("the daemon's cookie", max_length=32)] | None = None


class Cookie(Envelope, tag="cookie", kw_only=True):
    """Address validation: echo this in the next subscribe."""

    direction = "daemon to consumer"
    cookie: Annotated[bytes, _doc("64-bit HMAC of the consumer's address and a 30 s period",
                                  max_length=32)]


class Refused(Envelope, tag="refused", kw_only=True):
    """A subscribe that was not taken."""

    direction = "daemon to consumer"
    reason: Annotated[str, _doc("a code of the refusal table above")]


class SetOrigin(Envelope, tag="set_origin", kw_only=True):
    """Set the geodetic origin of the navigation frame (only with `[control] allow_set_origin`,
    from a loopback subscriber with a valid cookie; docs/nmea.md)."""

    direction = "consumer to daemon"
    origin: Annotated[Vec3, _doc("latitude deg, longitude deg, height m above the WGS84 "
                                 "ellipsoid")]
    cookie: Annotated[bytes, _doc("the daemon's cookie", max_length=32)] | None = None
    pad: Annotated[bytes, _doc("fills the datagram to 128 bytes, so the answer fits")] = b""


class Origin(Envelope, tag="origin", kw_only=True):
    """The answer to `set_origin`: its result and the origin now in force."""

    direction = "daemon to consumer"
    result: Annotated[str, _doc("a code of the origin result table (docs/nmea.md)")]
    origin: Annotated[Vec3, _doc("the origin in force (lat deg, lon deg, height m)")] | None = None


Message = Pose | Health | Subscribe | Unsubscribe | Cookie | Refused | SetOrigin | Origin
"""Every kind of this schema, tagged by `kind`."""
KINDS: dict[str, type[Envelope]] = {
    cls.__struct_config__.tag: cls  # type: ignore[misc]
    for cls in (Pose, Health, Subscribe, Unsubscribe, Cookie, Refused, SetOrigin, Origin)}


def parse_udp_url(url: str, what: str = "publish address") -> tuple[str, int]:
    """`udp://HOST:PORT` to `(host, port)`; `UserError` naming the bad part."""
    try:
        parts = urlsplit(url if "://" in url else f"udp://{url}")
    except ValueError as exc:  # e.g. an unclosed or invalid [IPv6] host
        raise UserError(f"{what} {url!r}: {exc}") from None
    if parts.scheme != "udp":
        raise UserError(f"{what} {url!r}: scheme must be udp://")
    try:
        port = parts.port
    except ValueError:
        raise UserError(f"{what} {url!r}: port is not a number in 0-65535") from None
    host = parts.hostname or DEFAULT_HOST
    if parts.path not in ("", "/") or parts.query:
        raise UserError(f"{what} {url!r}: expected udp://HOST:PORT and nothing else")
    return host, DEFAULT_PORT if port is None else port


class StreamError(ValueError):
    """A datagram that is not a valid message of this schema; the text names the key."""


def pose_message(pose: VehiclePose, seq: int, host_ns: int) -> dict[str, Any]:
    """Build a pose message from a `wheelinsd.core.VehiclePose` (attribute access)."""
    return {
        "schema": list(SCHEMA),
        "kind": "pose",
        "seq": int(seq),
        "t_dev_s": float(pose.t_s),
        "host_ns": int(host_ns),
        "pos_ned_m": [float(pose.north_m), float(pose.east_m), float(pose.down_m)],
        "vel_ned_mps": [float(pose.vn), float(pose.ve), float(pose.vd)],
        "roll_deg": float(pose.roll_deg),
        "pitch_deg": float(pose.pitch_deg),
        "heading_deg": float(pose.heading_deg),
        "speed_mps": float(pose.speed_mps),
        "distance_m": float(pose.distance_m),
        "std_pos_ned_m": [float(pose.std_north_m), float(pose.std_east_m),
                          float(pose.std_down_m)],
        "std_vel_mps": float(pose.std_vel_mps),
        "std_heading_deg": float(pose.std_heading_deg),
        "model": str(pose.model),
        "status": str(pose.status),
        "status_reason": str(pose.status_reason),
        "cov_ne_m2": [float(x) for x in pose.cov_ne_m2],
        "var_down_m2": float(pose.var_down_m2),
        "var_heading_deg2": float(pose.var_heading_deg2),
        "forward_mps": float(pose.forward_mps),
        "var_forward_m2s2": float(pose.var_forward_m2s2),
        "yaw_rate_dps": float(pose.yaw_rate_dps),
        "var_yaw_rate_deg2s2": float(pose.var_yaw_rate_deg2s2),
    }


def health_message(fields: Mapping[str, Any], seq: int) -> dict[str, Any]:
    """Build a health message from the daemon's figures (`fields` holds the health keys)."""
    message = {"schema": list(SCHEMA), "kind": "health", "seq": int(seq)}
    message.update(fields)
    return message


def control_message(kind: str, cookie: bytes | None = None) -> dict[str, Any]:
    """A `subscribe` (also the keepalive) or `unsubscribe` message, with the daemon's cookie."""
    if kind not in CONTROL_KINDS:
        raise ValueError(f"control kind {kind!r}: expected one of {', '.join(CONTROL_KINDS)}")
    message: dict[str, Any] = {"schema": list(SCHEMA), "kind": kind}
    if cookie is not None:
        message["cookie"] = bytes(cookie)
    return message


def control_datagram(kind: str, cookie: bytes | None = None) -> bytes:
    """The bytes of a control message; a subscribe is padded (key `pad`) to `SUBSCRIBE_BYTES`,
    so the daemon's answer, which it never makes larger than the request, fits."""
    message = control_message(kind, cookie)
    data = encode(message)
    if kind == "subscribe" and len(data) < SUBSCRIBE_BYTES:
        # The `pad` key adds 4 bytes of name and a 2-byte bin header to the map.
        message["pad"] = bytes(max(0, SUBSCRIBE_BYTES - len(data) - 6))
        data = encode(message)
    return data


def cookie_message(cookie: bytes) -> dict[str, Any]:
    """The daemon's answer to a subscribe from an address it has not validated yet."""
    return {"schema": list(SCHEMA), "kind": "cookie", "cookie": bytes(cookie)}


def refused_message(reason: str) -> dict[str, Any]:
    """The daemon's answer to a subscribe it does not take; `reason` is a key of `REFUSALS`."""
    if reason not in REFUSALS:
        raise ValueError(f"refusal reason {reason!r}: expected one of {', '.join(REFUSALS)}")
    return {"schema": list(SCHEMA), "kind": "refused", "reason": reason}


def set_origin_datagram(lat_deg: float, lon_deg: float, height_m: float,
                        cookie: bytes | None) -> bytes:
    """A `set_origin` command: the geodetic origin (deg, deg, m above the WGS84 ellipsoid)."""
    message: dict[str, Any] = {"schema": list(SCHEMA), "kind": "set_origin",
                               "origin": [float(lat_deg), float(lon_deg), float(height_m)]}
    if cookie is not None:
        message["cookie"] = bytes(cookie)
    data = encode(message)
    # padded as a subscribe is, so that every answer (at most ~90 bytes) fits in it
    message["pad"] = bytes(max(0, COMMAND_BYTES - len(data) - 6))
    return encode(message)


def origin_message(result: str, origin: tuple[float, float, float] | None) -> dict[str, Any]:
    """The daemon's answer to `set_origin`: a result code and the origin now in force."""
    if result not in ORIGIN_RESULTS:
        raise ValueError(f"origin result {result!r}: expected one of {', '.join(ORIGIN_RESULTS)}")
    message: dict[str, Any] = {"schema": list(SCHEMA), "kind": "origin", "result": result}
    if origin is not None:
        message["origin"] = [float(v) for v in origin]
    return message


def encode(message: Mapping[str, Any]) -> bytes:
    """Pack one message into datagram bytes (checked, so a sender cannot emit what fails decode)."""
    check(message)
    return msgpack.packb(dict(message), use_bin_type=True)


def decode(data: bytes) -> dict[str, Any]:
    """Unpack and check one datagram; raise `StreamError` naming the problem. The map is
    returned whole: keys of a later minor are kept (and ignored by who does not know them)."""
    try:
        message = msgpack.unpackb(data, raw=False, strict_map_key=True)
    except (msgpack.UnpackException, ValueError, TypeError) as exc:
        raise StreamError(f"datagram of {len(data)} bytes: not msgpack ({exc})") from None
    if not isinstance(message, dict):
        raise StreamError(f"datagram of {len(data)} bytes: expected a map, got "
                          f"{type(message).__name__}")
    check(message)
    return message


def parse(message: Mapping[str, Any]) -> Message:
    """A checked message as its Struct (`Pose`, `Health`, ...); unknown keys are dropped."""
    check(message)
    kind = message["kind"]
    if kind not in KINDS:
        raise StreamError(f"key 'kind': {kind!r} is not a kind of schema "
                          f"{SCHEMA[0]}.{SCHEMA[1]} ({', '.join(KINDS)})")
    return _convert(message, KINDS[kind])  # type: ignore[return-value]


def check(message: Mapping[str, Any]) -> None:
    """Check the envelope, and the message against its kind's Struct. A kind this schema does
    not know (a later minor's) needs only a valid `seq`."""
    schema = message.get("schema")
    if (not isinstance(schema, list | tuple) or len(schema) < 2
            or not all(isinstance(x, int) and not isinstance(x, bool) for x in schema[:2])):
        raise StreamError(f"key 'schema': expected [major, minor], got {schema!r}")
    if schema[0] != SCHEMA[0]:
        raise StreamError(f"key 'schema': major version {schema[0]} not supported "
                          f"(this is {SCHEMA[0]}.{SCHEMA[1]})")
    kind = message.get("kind")
    if not isinstance(kind, str):
        raise StreamError(f"key 'kind': expected a string, got {kind!r}")
    cls = KINDS.get(kind)
    if cls is None:
        seq = message.get("seq")
        if not isinstance(seq, int) or isinstance(seq, bool) or seq < 0:
            raise StreamError(f"key 'seq': expected an integer >= 0, got {seq!r}")
        return
    parsed = _convert(message, cls)
    if (isinstance(parsed, Pose) and parsed.status not in STATUSES
            and schema[1] <= SCHEMA[1]):
        raise StreamError(f"pose message: key 'status': {parsed.status!r} is not one of "
                          f"{', '.join(STATUSES)}")
    if (isinstance(parsed, Health) and parsed.heading_reference not in ("", *HEADING_REFERENCES)
            and schema[1] <= SCHEMA[1]):
        raise StreamError(f"health message: key 'heading_reference': "
                          f"{parsed.heading_reference!r} is not one of "
                          f"{', '.join(HEADING_REFERENCES)}")


_PATH = re.compile(r" - at `\$\.([A-Za-z_0-9]+)")


def _convert(message: Mapping[str, Any], cls: type[Envelope]) -> Envelope:
    """`message` as `cls`, or `StreamError` naming the kind and the key."""
    kind = cls.__struct_config__.tag
    try:
        return msgspec.convert(dict(message), cls, str_keys=True)
    except msgspec.ValidationError as exc:
        text = str(exc)
        missing = re.match(r"Object missing required field `(\w+)`", text)
        if missing:
            raise StreamError(f"{kind} message: missing key {missing.group(1)!r}") from None
        at = _PATH.search(text)
        if at:
            what = text[:at.start()]
            raise StreamError(f"{kind} message: key {at.group(1)!r}: {what}") from None
        raise StreamError(f"{kind} message: {text}") from None


def to_json_safe(value: Any) -> Any:
    """NaN and infinities become None, so a message prints as strict JSON."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: to_json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_json_safe(v) for v in value]
    if isinstance(value, bytes):
        return value.hex()
    return value
