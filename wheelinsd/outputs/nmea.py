"""NMEA 0183 output sink (`[nmea]`, `run --nmea URI`): the pose as a dead-reckoning GNSS
receiver would report it, for gpsd, chart plotters and autopilots (docs/nmea.md).

Epochs go out at `rate_hz` on the device clock (the first pose at or after each multiple of
1/rate_hz, as the UDP stream's grid), plus at once when the fix appears or goes away. Positions
are given only once a geodetic origin is set (`[origin]`, `--origin`) and the frame's north is
known to be true north (`[filter] initial_heading_deg` given: `set_heading_reference`): without
either nothing is sent and `describe()` says why; a latitude is never invented, nor a map
position rotated about the origin by an unknown angle. A pose the filter does not stand
behind (aligning, fault, stale) gives "no fix" sentences (time only), so a reader sees the fix
go instead of the last position frozen.
"""

from __future__ import annotations

import asyncio
import math
import re
from collections.abc import Mapping
from typing import TYPE_CHECKING, ClassVar

import structlog

from wheelinsd.bounds import Bound
from wheelinsd.errors import ConfigError, UserError
from wheelinsd.geodesy import Origin
from wheelinsd.outputs import byte_transports, nmea_sentences
from wheelinsd.outputs.nmea_sentences import SENTENCES, Fix, error_ellipse
from wheelinsd.outputs.sink import NO_HEADING, SinkBase, placement_problem
from wheelinsd.schema.status import HeadingReference

if TYPE_CHECKING:
    from wheelinsd.core.pose import VehiclePose

RATE_HZ = Bound(0.1, 50.0, "epochs per second: GNSS receivers report at 1 to 20 Hz; not faster "
                "than the poses (publish.rate_hz), and at least one every 10 s")
GEOID_SEPARATION_M = Bound(-120.0, 100.0, "metres of the geoid above the WGS84 ellipsoid (EGM96 "
                           "ranges from -107 to +86 m); read it from a GNSS receiver's GGA or a "
                           "geoid model at your origin")
DEFAULT_TALKER = "IN"
"""NMEA 0183's talker for integrated navigation: what this is (not a GPS receiver)."""
FIX_STATUSES = {"navigating": False, "degraded": True}
"""Filter statuses that give a position, and whether it carries the RMC warning status."""
COURSE_SIGMAS = 2.0
"""Course over ground is given when the horizontal speed exceeds this many velocity sigmas;
below that the direction of the velocity is noise (at standstill it is undefined)."""
KEYS = ("uri", "rate_hz", "talker", "sentences", "geoid_separation_m")
WITHHELD = "nothing is sent"

log = structlog.get_logger("wheelinsd.nmea")


class NmeaSink(SinkBase):
    """Implements the output-sink protocol (docs/architecture: outputs.sink.Sink)."""

    name: ClassVar[str] = "nmea"

    def __init__(self, uri: str, rate_hz: float = 1.0, talker: str = DEFAULT_TALKER,
                 sentences: tuple[str, ...] = SENTENCES,
                 geoid_separation_m: float | None = None) -> None:
        self.target = byte_transports.parse_uri(uri, "nmea.uri")
        self.rate_hz = float(rate_hz)
        self.talker = talker
        self.sentences = sentences
        self.geoid_separation_m = geoid_separation_m
        self.origin: Origin | None = None
        self.heading_reference = HeadingReference.START  # until told: true north not known
        self.transport = byte_transports.open_transport(self.target)
        self.epochs = self.no_fix_epochs = self.withheld_no_origin = self.withheld_no_heading = 0
        self._next = -math.inf
        self._had_fix: bool | None = None

    @classmethod
    def from_config(cls, table: Mapping[str, object]) -> NmeaSink:
        """From the `[nmea]` table; `ConfigError("nmea.KEY", problem)` for a bad value."""
        unknown = sorted(set(table) - set(KEYS))
        if unknown:
            raise ConfigError(f"nmea.{unknown[0]}", f"unknown key; nmea has {', '.join(KEYS)}")
        uri = table.get("uri")
        if not isinstance(uri, str):
            raise ConfigError("nmea.uri", "required: udp://HOST:PORT, tcp://HOST:PORT "
                              f"(listen) or pty://PATH, got {uri!r}")
        rate = _number(table, "rate_hz", RATE_HZ, 1.0)
        talker = table.get("talker", DEFAULT_TALKER)
        if not isinstance(talker, str) or not re.fullmatch(r"[A-Z]{2}", talker):
            raise ConfigError("nmea.talker", f"two upper-case letters (IN integrated "
                              f"navigation, GP, GN, ...), got {talker!r}")
        names = table.get("sentences", list(SENTENCES))
        if (not isinstance(names, list) or not names
                or not all(isinstance(n, str) and n in SENTENCES for n in names)
                or len(set(names)) != len(names)):
            raise ConfigError("nmea.sentences", f"a non-empty list of distinct names from "
                              f"{', '.join(SENTENCES)}, got {names!r}")
        sep = (None if table.get("geoid_separation_m") is None
               else _number(table, "geoid_separation_m", GEOID_SEPARATION_M, 0.0))
        try:
            return cls(uri, rate, talker, tuple(names), sep)
        except UserError as exc:
            raise ConfigError("nmea.uri", str(exc)) from None

    def set_origin(self, origin: Origin | None) -> None:
        """Place the navigation frame (from config, or changed at run time); None: unknown."""
        self.origin = origin

    def set_heading_reference(self, reference: HeadingReference) -> None:
        """`configured`: the frame's north is true north, positions can be sent; `start`: it is
        the vehicle's start direction, nothing is sent (the default until told)."""
        self.heading_reference = HeadingReference(reference)

    async def start(self, loop: asyncio.AbstractEventLoop) -> None:
        await self.transport.start(loop)
        if self.heading_reference is not HeadingReference.CONFIGURED:
            log.warning("nmea_no_heading", endpoint=str(self.target),
                        problem=f"{NO_HEADING}; {WITHHELD}")

    def pose(self, pose: VehiclePose, host_ns: int) -> None:
        """One pose on the publish grid; sends an epoch when due. Never blocks."""
        if self.origin is None:  # counted under the first thing missing: origin, then heading
            self.withheld_no_origin += 1
            return
        if self.heading_reference is not HeadingReference.CONFIGURED:
            self.withheld_no_heading += 1
            return
        has_fix = pose.status in FIX_STATUSES and all(
            math.isfinite(v) for v in (pose.north_m, pose.east_m, pose.down_m))
        k = pose.t_s * self.rate_hz + 1e-6
        if k < self._next and has_fix == self._had_fix:
            return
        self._next = math.floor(k) + 1
        self._had_fix = has_fix
        fix = self.fix(pose, host_ns) if has_fix else Fix(host_ns=host_ns, valid=False)
        self.no_fix_epochs += not has_fix
        self.epochs += 1
        self.transport.send(nmea_sentences.epoch(fix, self.talker, self.sentences))

    def fix(self, pose: VehiclePose, host_ns: int) -> Fix:
        """The NMEA view of a pose the filter stands behind (needs the origin; `pose` calls it
        only with a configured heading reference)."""
        assert self.origin is not None
        lat, lon, h = self.origin.to_geodetic(pose.north_m, pose.east_m, pose.down_m)
        speed = math.hypot(pose.vn, pose.ve)
        moving = speed > COURSE_SIGMAS * pose.std_vel_mps  # False for a NaN sigma
        course = math.degrees(math.atan2(pose.ve, pose.vn)) if moving else math.nan
        nn, ne, ee = pose.cov_ne_m2  # NaN where the pose gives none: then its std
        if not (math.isfinite(nn) and math.isfinite(ne) and math.isfinite(ee)):
            nn, ne, ee = pose.std_north_m ** 2, 0.0, pose.std_east_m ** 2
        return Fix(host_ns=host_ns, valid=True, warning=FIX_STATUSES[pose.status],
                   lat_deg=float(lat), lon_deg=float(lon), height_m=float(h),
                   geoid_separation_m=self.geoid_separation_m, speed_mps=speed,
                   course_deg=course, heading_deg=pose.heading_deg,
                   std_north_m=pose.std_north_m, std_east_m=pose.std_east_m,
                   std_down_m=pose.std_down_m,
                   ellipse=error_ellipse(float(nn), float(ne), float(ee)))

    async def close(self) -> None:
        await self.transport.close()

    def describe(self) -> dict[str, object]:
        """Endpoint, state and counters (health `outputs`)."""
        problem = placement_problem(self.origin is not None,
                                    self.heading_reference is HeadingReference.CONFIGURED,
                                    "[origin] or --origin", WITHHELD)
        if problem is not None:
            state, reason = problem
        elif not self._had_fix:
            state, reason = "no_fix", "the filter gives no position yet (or not now)"
        else:
            state, reason = "sending", ""
        return {**self.transport.describe(), "state": state, "reason": reason,
                "origin": None if self.origin is None else self.origin.describe(),
                "rate_hz": self.rate_hz, "talker": self.talker, "epochs": self.epochs,
                "no_fix_epochs": self.no_fix_epochs,
                "withheld_no_origin": self.withheld_no_origin,
                "withheld_no_heading": self.withheld_no_heading}


def _number(table: Mapping[str, object], key: str, bound: Bound, default: float) -> float:
    """`table[key]` (or `default`) checked by `bound`; ConfigError naming `nmea.key`."""
    value = table.get(key, default)
    problem = bound.problem(value)
    if problem or not isinstance(value, int | float):
        raise ConfigError(f"nmea.{key}", problem or f"{value!r} is not a number")
    return float(value)
