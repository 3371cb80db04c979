"""Simulator source: `wheelinsd.sim` as a live device, at its real sample rate.

The simulated run's link chunks (with the simulator's transport faults if asked, e.g.
`sim://loops?faults=corrupt=0.01,garbage=0.02`), computed a block of samples at a time so a
long four-chip run stays within a few tens of MB, are paced by their host times divided by
`speed` (1 = real time, 0 = as fast as possible) and stamped with the host clock when handed
over, like a real link; at speed 1 the daemon's holds gather them as a serial port's buffer would
(`hold`).
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import AsyncIterator, Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING

from wheelinsd.bounds import BATCH, RUN_SECONDS, SEED, SIM_CHIPS
from wheelinsd.errors import UserError
from wheelinsd.sources.base import Source, host_time_ns
from wheelinsd.sources.params import SPEED, param, typed
from wheelinsd.sources.serial import VMIN_MAX

if TYPE_CHECKING:
    from firmware_protocol import DeviceSession
    from wheelinsd.io.installation import Layer

YIELD_EVERY = 64


@dataclass(frozen=True)
class SimParams:
    """``sim://SCENARIO?seed=N&speed=X&duration=S&batch=N&chips=N&faults=SPEC``."""

    seed: int = param(0, SEED, "random seed of the sensor noise")
    speed: float = param(1.0, SPEED, "pacing, times real time")
    duration: float | None = param(None, RUN_SECONDS,
                                   "seconds simulated; the whole scenario if not given")
    batch: int = param(1, BATCH, "samples per IMU frame")
    chips: int = param(1, SIM_CHIPS, "IMU chips on the board")
    faults: str = param("", None, "transport faults, e.g. corrupt=0.01,garbage=0.02")


class SimSource(Source):
    """Bytes from a simulated module; ends when the scenario ends."""

    kind = "sim"
    finite = True
    scheme = "sim"
    target_name = "scenario name"
    Params = SimParams
    example = "sim://SCENARIO?seed=N"

    @classmethod
    def open(cls, target: str, options: object,
             session: DeviceSession | None = None) -> SimSource:
        """The scenario ``target``, checked to exist now; there is no device to command."""
        p = typed(options, SimParams)
        sim = cls(target, seed=p.seed, speed=p.speed, duration=p.duration, batch=p.batch,
                  chips=p.chips, faults=p.faults)
        sim.check()
        return sim

    def __init__(self, scenario: str, seed: int = 0, speed: float = 1.0,
                 duration: float | None = None, batch: int = 1, chips: int = 1,
                 faults: str = "") -> None:
        super().__init__(f"sim://{scenario}")
        self.scenario = scenario
        self.seed = int(seed)
        self.speed = float(speed)
        self.duration = duration
        self.batch = int(batch)
        self.chips = int(chips)
        self.faults = faults
        self._closing = False
        self.holds = self.speed == 1.0  # the pacing predicts on the device clock: real time
        self._hold: tuple[float, int] | None = None

    def check(self) -> None:
        """Refuse an unknown scenario before the daemon starts."""
        check_scenario(f"sim://{self.scenario}", self.scenario, self.faults)

    @classmethod
    def installation(cls, target: str) -> Layer | None:
        """The scenario's installation (its wheel, lever arm, mounting), provenance ``sim``;
        None for an unknown scenario."""
        from wheelinsd.io import installation
        from wheelinsd.sim import scenario_installation

        try:
            values = scenario_installation(target)
        except KeyError:
            return None
        return installation.Layer(f"sim://{target}", values, dict.fromkeys(values, "sim"))

    def hold(self, until_s: float, min_bytes: int) -> None:
        """Hand the next chunks over together once `min_bytes` are due, or at monotonic
        `until_s` with those due by then, as `SerialSource.hold` has the kernel do (only at
        `speed` 1, where the device clock is the host's), up to what VMIN can count."""
        if min_bytes <= VMIN_MAX:
            self._hold = (until_s, min_bytes)

    def _gather(self, hold: tuple[float, int], data: bytes, at: float,
                link: Iterator[tuple[int, bytes]], start: float,
                first_ns: int) -> tuple[bytes, float, tuple[int, bytes] | None]:
        """`data` and the chunks after it due before the hold ends, joined; when to hand them
        over; the chunk taken from `link` that falls after the hold, if any."""
        until_s, need = hold
        parts, size = [data], len(data)
        while size < need and at <= until_s:
            item = next(link, None)
            if item is None:
                return b"".join(parts), at, None
            due = start + (item[0] - first_ns) / 1e9
            if due > until_s:
                return b"".join(parts), until_s, item
            parts.append(item[1])
            size += len(item[1])
            at = due
        return b"".join(parts), at, None

    async def close(self) -> None:
        """Stop after the current chunk."""
        self._closing = True

    async def chunks(self) -> AsyncIterator[tuple[int, bytes]]:
        """Play the link chunks of the simulated run, generated block by block as they are
        due (`wheelinsd.sim.stream`: bounded memory, the same bytes as `simulate`)."""
        from wheelinsd.sim.stream import simulate_stream

        self._set_state("connecting")
        run = await asyncio.to_thread(simulate_stream, self.scenario, seed=self.seed,
                                      duration=self.duration, chips=self.chips)
        self._set_state("connected", scenario=self.scenario, seed=self.seed)
        start = time.monotonic()
        first_ns: int | None = None
        link = iter(run.chunks(batch=self.batch, faults=self.faults or None))
        ahead: tuple[int, bytes] | None = None  # taken from `link` by a hold, not yet due
        count = 0
        while not self._closing:
            item = ahead if ahead is not None else next(link, None)
            if item is None:
                break
            ahead, count = None, count + 1
            host_ns, data = item
            first_ns = host_ns if first_ns is None else first_ns
            due = (host_ns - first_ns) / 1e9 / self.speed if self.speed > 0 else 0.0
            at = start + due
            hold, self._hold = self._hold, None
            if hold is not None:  # what a serial port's buffer gathers until the bytes or time
                data, at, ahead = self._gather(hold, data, at, link, start, first_ns)
            delay = at - time.monotonic()
            if delay > 0:
                await asyncio.sleep(delay)
            elif count % YIELD_EVERY == 0:
                await asyncio.sleep(0)
            self.bytes_in += len(data)
            yield (host_time_ns(), bytes(data))
        self._set_state("finished")


def check_scenario(uri: str, scenario: str, faults: str) -> None:
    """Refuse, naming the source ``uri``, an unknown scenario or unreadable transport faults."""
    from wheelinsd.sim import scenario_names
    from wheelinsd.sim.transport import parse_faults

    names = list(scenario_names())
    if scenario not in names:
        raise UserError(f"source URI {uri}: unknown scenario {scenario!r}; have: "
                        f"{', '.join(names)}")
    try:
        parse_faults(faults)
    except UserError as exc:
        raise UserError(f"source URI {uri}: faults: {exc}") from None
