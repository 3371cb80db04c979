"""Simulator source for one module of a two-module vehicle: ``simpair://SCENARIO/SIDE``.

Both modules of `wheelinsd.sim.two_wheels.simulate_pair` (both rear wheels, the scenario's
track width, independent chip errors): each source plays its side's link bytes, paced by the
simulated receive times divided by `speed`. The chunks are stamped with the *simulated* link's
receive time (its latency and jitter included) on the host's monotonic clock from the moment the
first source of the pair started, so the two modules' stamps agree as two real links' would
whatever the pacing (`speed` > 1 plays faster than real time; host-clock alignment of the
modules, docs/daemon.md "Two modules", sees the same stamps). ``silence=START:END`` withholds
the chunks whose simulated time falls in [START, END) s: a module that goes silent and comes
back (its clock ran on).
"""

from __future__ import annotations

import asyncio
import functools
import time
from collections.abc import AsyncIterator
from dataclasses import dataclass
from typing import TYPE_CHECKING

from wheelinsd.bounds import BATCH, RUN_SECONDS, SEED
from wheelinsd.errors import UserError
from wheelinsd.sources.base import Source
from wheelinsd.sources.params import SPEED, param, typed
from wheelinsd.sources.sim import check_scenario

if TYPE_CHECKING:
    from firmware_protocol import DeviceSession
    from wheelinsd.io.installation import Layer

YIELD_EVERY = 64
SIDES = ("left", "right")
_ANCHORS: dict[tuple[str, int, float | None], int] = {}
"""Per simulated vehicle (scenario, seed, duration): the host time its first source started."""


@dataclass(frozen=True)
class SimPairParams:
    """``simpair://SCENARIO/SIDE?seed=N&speed=X&duration=S&batch=N&silence=A:B&faults=SPEC``."""

    seed: int = param(0, SEED, "random seed of the vehicle (each module its own noise)")
    speed: float = param(1.0, SPEED, "pacing, times real time")
    duration: float | None = param(None, RUN_SECONDS,
                                   "seconds simulated; the whole scenario if not given")
    batch: int = param(4, BATCH, "samples per IMU frame")
    silence: str = param("", None, "START:END seconds of simulated time the module is silent")
    faults: str = param("", None, "transport faults, e.g. corrupt=0.01,garbage=0.02")


def _split(target: str) -> tuple[str, str]:
    scenario, _, side = target.rpartition("/")
    return scenario, side


def _silence(uri: str, text: str) -> tuple[float, float] | None:
    if not text:
        return None
    try:
        a, b = (float(v) for v in text.split(":"))
    except ValueError:
        raise UserError(f"source URI {uri}: silence {text!r} is not valid, expected "
                        "START:END seconds") from None
    if not 0.0 <= a < b:
        raise UserError(f"source URI {uri}: silence {text!r} is not valid, expected "
                        "0 <= START < END seconds")
    return a, b


@functools.cache
def _installation_values(scenario: str, side: str) -> dict[str, object]:
    from wheelinsd.sim.two_wheels import simulate_pair

    return dict(simulate_pair(scenario, duration=0.1).installation(side))


class SimPairSource(Source):
    """Bytes of one simulated module of a vehicle pair; ends when the scenario ends."""

    kind = "simpair"
    finite = True
    scheme = "simpair"
    target_name = "scenario name / side (left or right)"
    Params = SimPairParams
    example = "simpair://SCENARIO/left?seed=N"

    @classmethod
    def open(cls, target: str, options: object,
             session: DeviceSession | None = None) -> SimPairSource:
        """The module ``SCENARIO/SIDE``, checked now; there is no device to command."""
        p = typed(options, SimPairParams)
        uri = f"simpair://{target}"
        scenario, side = _split(target)
        if side not in SIDES:
            raise UserError(f"source URI {uri}: side {side!r} is not valid, expected "
                            "SCENARIO/left or SCENARIO/right")
        check_scenario(uri, scenario, p.faults)
        return cls(scenario, side, p, _silence(uri, p.silence))

    def __init__(self, scenario: str, side: str, params: SimPairParams,
                 silence: tuple[float, float] | None) -> None:
        super().__init__(f"simpair://{scenario}/{side}")
        self.scenario, self.side, self.params, self.silence = scenario, side, params, silence
        self._closing = False

    @classmethod
    def installation(cls, target: str) -> Layer | None:
        """The simulated module's installation (its wheel, lever arm, mounting), provenance
        ``sim``; None for an unknown scenario or side."""
        from wheelinsd.io import installation
        from wheelinsd.sim import scenario_names

        scenario, side = _split(target)
        if side not in SIDES or scenario not in scenario_names():
            return None
        values = _installation_values(scenario, side)
        return installation.Layer(f"simpair://{target}", values, dict.fromkeys(values, "sim"))

    async def close(self) -> None:
        """Stop after the current chunk."""
        self._closing = True

    async def chunks(self) -> AsyncIterator[tuple[int, bytes]]:
        from wheelinsd.sim.transport import HOST_T0_NS
        from wheelinsd.sim.two_wheels import simulate_pair

        p = self.params
        self._set_state("connecting")
        pair = await asyncio.to_thread(simulate_pair, self.scenario, seed=p.seed,
                                       duration=p.duration)
        anchor = _ANCHORS.setdefault((self.scenario, p.seed, p.duration), time.monotonic_ns())
        self._set_state("connected", scenario=self.scenario, side=self.side, seed=p.seed)
        start = time.monotonic()
        first = (anchor - time.monotonic_ns()) * 1e-9  # the pair's start, from now (<= 0)
        link = pair.runs[self.side].chunks(batch=p.batch, faults=p.faults or None)
        for count, (sim_ns, data) in enumerate(link, 1):
            if self._closing:
                break
            t_sim = (sim_ns - HOST_T0_NS) * 1e-9
            if self.silence is not None and self.silence[0] <= t_sim < self.silence[1]:
                continue
            due = first + t_sim / p.speed if p.speed > 0 else 0.0
            delay = start + due - time.monotonic()
            if delay > 0:
                await asyncio.sleep(delay)
            elif count % YIELD_EVERY == 0:
                await asyncio.sleep(0)
            self.bytes_in += len(data)
            yield anchor + int(sim_ns - HOST_T0_NS), bytes(data)
        self._set_state("finished")
