"""The output-sink protocol: what every output of the daemon (UDP stream, Foxglove, NMEA, MCAP)
implements, so that the pipeline calls outputs without knowing them (docs/daemon.md "Outputs").

A sink is built from its config table (`name` is the table's name), started on the daemon's
event loop, then fed on the loop's thread: every pose on the publish grid, the 1 Hz health
message, the fused samples of every processed block and every raw link chunk. The daemon of a
vehicle with two wheel modules gives samples and raw chunks with ``device``, the module's side
(`left`, `right`), and only to a sink whose method takes that keyword (so a sink written for
one module never gets two links' data mixed up). None of these calls may block (queue, drop
and count instead); an exception raised by one is counted and logged by the pipeline and
never reaches the other sinks or the filter.
"""

from __future__ import annotations

import asyncio
import inspect
from collections.abc import Mapping
from typing import TYPE_CHECKING, ClassVar, Protocol, Self, runtime_checkable

if TYPE_CHECKING:
    import numpy as np

    from wheelinsd.core.pose import VehiclePose
    from wheelinsd.geodesy import Origin
    from wheelinsd.schema.status import HeadingReference

HEADING_KEY = "initial_heading_deg"
"""The [filter] key whose presence in the daemon's configuration states the heading reference."""
HEADING_ADVICE = ("set [filter] initial_heading_deg, the vehicle heading at the start in deg "
                  "clockwise from true north")
"""What to do about a missing heading reference (health `reason`s and the start warning)."""
NO_HEADING = ("no heading reference: the frame's north is the vehicle's direction at the start, "
              f"not true north; {HEADING_ADVICE}")
"""Why a sink that gives latitude/longitude withholds them for want of a heading reference."""


def placement_problem(origin_known: bool, heading_known: bool, set_origin: str, withheld: str
                      ) -> tuple[str, str] | None:
    """Health `state` and `reason` of a sink that places poses on the Earth when it cannot:
    ``no_origin`` (``set_origin``: where to give one; the heading's advice added when it is
    missing too) or ``no_heading``, each ending with what is ``withheld``; None when both are
    known."""
    if not origin_known:
        reason = f"no geodetic origin: set {set_origin}; {withheld}"
        if not heading_known:
            reason += f" (nor a heading reference: {HEADING_ADVICE})"
        return "no_origin", reason
    if not heading_known:
        return "no_heading", f"{NO_HEADING}; {withheld}"
    return None


@runtime_checkable
class Sink(Protocol):
    """One output of the daemon; `describe()` goes into the health message's `outputs` map."""

    name: ClassVar[str]
    """Registry key and config table name: "publish" (UDP), "foxglove", "nmea", "mcap"."""

    @classmethod
    def from_config(cls, table: Mapping[str, object]) -> Self:
        """Build from the sink's config table; `ConfigError(key, problem)` on a bad value."""
        ...

    async def start(self, loop: asyncio.AbstractEventLoop) -> None:
        """Open sockets, files, servers (a `UserError` here stops the daemon with status 2)."""
        ...

    def pose(self, pose: VehiclePose, host_ns: int) -> None:
        """Every pose on the publish grid; `host_ns` = UTC ns of the receive clock."""
        ...

    def health(self, message: Mapping[str, object]) -> None:
        """The health message (docs/stream.md), at `health_rate_hz` and once at shutdown."""
        ...

    def samples(self, rows: np.ndarray, device: str | None = None) -> None:
        """Fused SI samples (N, 7): t_s, gyro xyz rad/s, accel xyz m/s^2, board b frame.
        ``device`` None: the one module's, t_s its device time; else the side of a vehicle's
        module, t_s on the vehicle's host timeline (the poses' `t_dev_s`)."""
        ...

    def raw(self, host_ns: int, data: bytes, device: str | None = None) -> None:
        """Each raw link chunk as received (`host_ns`: monotonic receive stamp); ``device``
        None: the one module's link, else the side of the vehicle's module it came from."""
        ...

    def set_origin(self, origin: Origin | None) -> None:
        """The geodetic origin of the navigation frame (`[origin]`, a `set_origin` command);
        None: not known. A sink that gives latitude/longitude uses it."""
        ...

    def set_heading_reference(self, reference: HeadingReference) -> None:
        """What the navigation frame's north is, once before `start`: `configured` (true north)
        or `start` (the vehicle's start direction). A sink that gives latitude/longitude or a
        true heading gives them only when `configured` (until told: not)."""
        ...

    async def close(self) -> None:
        """Flush and release; called once at shutdown, after the last health message."""
        ...

    def describe(self) -> dict[str, object]:
        """Endpoint and counters, for the health message."""
        ...


class SinkBase:
    """Base class with no-op `health`, `samples` and `raw`: a sink overrides what it uses (the
    pipeline does not even call the no-ops of a sink that keeps them)."""

    name: ClassVar[str] = ""

    def health(self, message: Mapping[str, object]) -> None:
        """Ignore the health message."""

    def samples(self, rows: np.ndarray, device: str | None = None) -> None:
        """Ignore the fused samples."""

    def raw(self, host_ns: int, data: bytes, device: str | None = None) -> None:
        """Ignore the raw chunks."""

    def set_origin(self, origin: Origin | None) -> None:
        """Ignore the geodetic origin (a sink that gives latitude/longitude uses it)."""

    def set_heading_reference(self, reference: HeadingReference) -> None:
        """Ignore the heading reference (a sink that gives latitude/longitude uses it)."""


def takes_device(method: object) -> bool:
    """Whether a sink's `raw` or `samples` accepts the ``device`` keyword (a vehicle's modules
    go only to such a sink)."""
    try:
        parameters = inspect.signature(method).parameters  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return False
    return "device" in parameters or any(
        p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters.values())
