"""One timeline for several wheel modules: each device clock mapped onto the host receive clock.

Two modules have two clocks, each starting at 0 at its first sample (`wheelinsd.ingest.Ingest`)
and each off the other by its crystal's error (tens of ppm). The axle fusion compares the two
wheels' states at the same instant, so both are put on the host's monotonic receive clock, which
stamps every chunk of every link (SPEC.md 9): a sample taken at device time ``t`` was received
at host time ``h >= t + offset`` (the link's latency is never negative), so the smallest
``h - t`` over the recent chunks (the newest sample of each) is the offset plus the link's
smallest latency; the same kind of link on both modules gives nearly the same smallest latency.

`HostTimeline.map` applies ``t + offset`` with the offset following that windowed minimum
(`WINDOW_S` of host time) by slewing at most `MAX_SLEW` seconds per second, and by a step
forward when the minimum over the last `STEP_WINDOW_S` is more than `STEP_S` above it (the device
clock fell behind the host: a module that restarted, whose clock resumes from where it was).
Slow on purpose: a wheel filter integrates its gyro over the mapped sample spacing, so an offset
change of d while the wheel spins at w turns its attitude by w d (1 ms at a car wheel's
100 rad/s is 0.1 rad). The offset should therefore follow only the crystals' drift (up to about
100 ppm between two modules, which the slew covers twice over), not each change of the link's
latency: over 10 s a USB or BLE link delivers hundreds of chunks, so the minimum is steady, and
it lags a 50 ppm drift by 0.5 ms. It is causal and depends only on the chunks' host stamps and
bytes, so the live daemon and a reader of its capture (`wheelinsd.io.modules.load_modules`)
compute the same times, bit for bit. docs/daemon.md, "Two modules".
"""

from __future__ import annotations

import collections

import numpy as np

METHOD = "host_receive"
"""The capture metadata's `timeline.method` for times mapped by `HostTimeline`."""
WINDOW_S = 10.0
"""Host seconds over which the smallest receive delay is taken: hundreds of chunks of a USB or
BLE link, so one came through with the link's smallest latency; lags a 50 ppm drift by 0.5 ms."""
MAX_SLEW = 2e-4
"""Largest change of the offset per second of samples (200 ppm: twice two poor crystals'
difference; the sample spacing changes by 0.02 % at most, never backwards)."""
STEP_S = 0.25
"""A short-window minimum this far above the offset (longer than any latency of a live link,
far more than drift) is a device clock that fell behind: the offset steps forward to it."""
STEP_WINDOW_S = 2.0
"""The window of that test: a restarted module's samples map into the past this long."""


class HostTimeline:
    """Maps one module's device times (s) onto the host receive clock (s since ``epoch_ns``)."""

    def __init__(self, epoch_ns: int) -> None:
        self.epoch_ns = int(epoch_ns)
        self.offset: float | None = None
        self.steps = 0
        self._window: collections.deque[tuple[float, float]] = collections.deque()
        self._short: collections.deque[tuple[float, float]] = collections.deque()
        self._last_t: float | None = None

    def _observe(self, host_ns: int, newest_t: float) -> tuple[float, float]:
        """Take one chunk's receive stamp and its newest sample's device time; return the
        smallest receive delay over `WINDOW_S` and over `STEP_WINDOW_S`."""
        host_s = (host_ns - self.epoch_ns) * 1e-9
        delay = host_s - newest_t
        out = []
        for window, span in ((self._window, WINDOW_S), (self._short, STEP_WINDOW_S)):
            while window and window[-1][1] >= delay:
                window.pop()
            window.append((host_s, delay))
            while window[0][0] < host_s - span:
                window.popleft()
            out.append(window[0][1])
        return out[0], out[1]

    def map_times(self, host_ns: int, times: list[float]) -> list[float]:
        """The host-timeline times of one chunk's samples (device times, ascending)."""
        if not times:
            return []
        target, recent = self._observe(host_ns, times[-1])
        offset = self.offset
        last = self._last_t
        if offset is not None and recent - offset > STEP_S:
            offset = target = recent
            self._window.clear()
            self._window.append(self._short[-1])
            self.steps += 1
        out = []
        for t in times:
            if offset is None:
                offset = target
            else:
                dt = t - last if last is not None else 0.0
                limit = MAX_SLEW * dt if dt > 0.0 else 0.0
                offset += min(max(target - offset, -limit), limit)
            last = t
            out.append(t + offset)
        self.offset, self._last_t = offset, last
        return out

    def map_rows(self, host_ns: int, rows: list[list[float]]) -> list[list[float]]:
        """`map_times` on the first column of rows [t, gyro, accel] (in place; returned)."""
        mapped = self.map_times(host_ns, [r[0] for r in rows])
        for r, t in zip(rows, mapped, strict=True):
            r[0] = t
        return rows

    def map_array(self, host_ns: int, samples: np.ndarray) -> np.ndarray:
        """`map_times` on the first column of an (N, 7) array (in place; returned): the same
        bits as `map_rows` (the same scalar arithmetic)."""
        if len(samples):
            samples[:, 0] = self.map_times(host_ns, samples[:, 0].tolist())
        return samples


def describe() -> dict[str, object]:
    """The method and its constants, for a capture's metadata (`timeline`)."""
    return {"method": METHOD, "window_s": WINDOW_S, "max_slew": MAX_SLEW, "step_s": STEP_S,
            "step_window_s": STEP_WINDOW_S}
