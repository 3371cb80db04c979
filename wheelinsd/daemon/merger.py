"""Two modules' samples, arriving chunk by chunk, handed to the axle fusion in time order.

`DualCore.run` takes both wheels' whole sample arrays and steps them in *events*: each event
ends at the first sample at or past either core's next update epoch, both wheels are fed up to
that time, then the fusion settles (losses, rejoins, the axle constraint). `AxleMerger` builds
the same events from samples as they arrive: a module's samples are held until the event they
belong to is known, i.e. until every other module has samples past it, has finished, or is
declared lost (silent: `lost`); then `DualCore.advance`/`settle` replay exactly what `run` does,
so the same samples give the same bits whichever way they were cut into chunks. A sample of a
lost module that arrives for a time already settled cannot be taken back in: it is dropped and
counted (`late`). Poses are published on the `PoseSchedule` grid of the common timeline: within
an event both wheels are fed up to the sample that is due, so a pose is the state at that time.
Buffers are bounded: a module holding more than `MAX_HELD` samples declares the others lost.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable

import numpy as np

from wheelinsd.core.dual import SIDES, DualCore

MAX_HELD = 4096
"""Samples one module may hold waiting for the other (20 s at 200 Hz, far above the wait a
`vehicle.module_timeout_s` of up to 10 s causes): past it the other is declared lost."""


class AxleMerger:
    """Feeds `core` from both modules' timeline samples; `publish(t)` at each due pose."""

    def __init__(self, core: DualCore, due: Callable[[float], bool],
                 publish: Callable[[], None]) -> None:
        self.core = core
        self.due = due
        self.publish = publish
        self.times: dict[str, list[float]] = {s: [] for s in SIDES}
        self.rows: dict[str, list[list[float]]] = {s: [] for s in SIDES}
        self.lost = dict.fromkeys(SIDES, False)
        self.finished = dict.fromkeys(SIDES, False)
        self.late = dict.fromkeys(SIDES, 0)
        self.samples = dict.fromkeys(SIDES, 0)
        self.last_t: dict[str, float] = dict.fromkeys(SIDES, -math.inf)
        self.frontier = -math.inf
        """The time of the last settled event: every sample up to it has been fed."""

    def push(self, side: str, rows: list[list[float]]) -> None:
        """Take one chunk's samples [t, gyro, accel] on the timeline (ascending); samples at or
        before the newest one taken, or before the frontier, are dropped (`late`)."""
        last = max(self.last_t[side], self.frontier)
        times, held = self.times[side], self.rows[side]
        for row in rows:
            t = row[0]
            if not t > last:
                self.late[side] += 1
                continue
            times.append(t)
            held.append(row)
            last = t
        self.last_t[side] = max(self.last_t[side], last)
        if len(held) > MAX_HELD:
            for other in SIDES:
                if other != side:
                    self.lost[other] = True

    def release(self) -> int:
        """Run every event that is determined now; returns the number run."""
        events = 0
        while True:
            t_event = self._next_event()
            if t_event is None:
                return events
            self._run_event(t_event)
            events += 1

    def _next_event(self) -> float | None:
        """The next event's time, None while it depends on samples yet to come."""
        core = self.core
        triggers: dict[str, float] = {}
        waiting: dict[str, float] = {}
        for s in SIDES:
            times = self.times[s]
            if not times:
                if not (self.finished[s] or self.lost[s]):
                    waiting[s] = self.last_t[s]
                continue
            nxt = core.wheels[s].core.next_epoch_t
            if not math.isfinite(nxt):
                triggers[s] = times[0]
                continue
            j = bisect.bisect_left(times, nxt)
            if j < len(times):
                triggers[s] = times[j]
            elif self.finished[s]:
                triggers[s] = times[-1]  # as `run` at the end of a wheel's array
            elif not self.lost[s]:
                waiting[s] = times[-1]  # its trigger comes later than its newest sample
        if not triggers:
            return None
        t_event = min(triggers.values())
        if any(bound < t_event for bound in waiting.values()):
            return None
        return t_event

    def _run_event(self, t_event: float) -> None:
        """Feed both wheels up to ``t_event`` (publishing the poses due on the way), settle."""
        cut = {s: bisect.bisect_right(self.times[s], t_event) for s in SIDES}
        merged = sorted(t for s in SIDES for t in self.times[s][:cut[s]])
        fed = dict.fromkeys(SIDES, 0)
        settled = False
        for t in merged:
            if not self.due(t):
                continue
            self._advance(t, cut, fed)
            if t == t_event:
                self.core.settle(t_event)
                settled = True
            self.publish()
        self._advance(t_event, cut, fed)
        if not settled:
            self.core.settle(t_event)
        for s in SIDES:
            del self.times[s][:cut[s]]
            del self.rows[s][:cut[s]]
        self.frontier = t_event

    def _advance(self, t: float, cut: dict[str, int], fed: dict[str, int]) -> None:
        for s in SIDES:
            j = bisect.bisect_right(self.times[s], t, 0, cut[s])
            if j > fed[s]:
                self.core.advance(s, np.array(self.rows[s][fed[s]:j], dtype=float))
                self.samples[s] += j - fed[s]
                fed[s] = j

    def held(self) -> dict[str, int]:
        """Samples each module holds, waiting for their event."""
        return {s: len(self.times[s]) for s in SIDES}
