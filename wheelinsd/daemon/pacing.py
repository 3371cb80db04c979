"""When the live pipeline needs the next chunk: wake for what must be published, not every frame.

Poses go out at `publish.rate_hz` (50 Hz) while a module sends 200 frames a second, and on a
shared VM each wake-up costs more than the frame it brings (docs/daemon.md "Measured"). So after
each chunk the pipeline tells the source how many more bytes it needs before anything is due:
those through the next pose-due sample (the first at or after the next publish grid point,
`PoseSchedule`). The serial source has the kernel wake it only once that many bytes wait in the
tty buffer (`SerialSource.hold`, termios VMIN), so the frames before a pose are read together
with the frame that makes it, as soon as that frame is complete: one wake-up per pose, and the
pose is not later than before.

The prediction, from what the stream showed over the last two pose periods:

- samples still to come through the due one: the device time to the next grid point over the
  mean device-time step per sample (a gap only lengthens the step, so it predicts fewer),
  rounded down when within a quarter sample of a whole number (sample times on the grid);
- bytes: that many samples at the fewest bytes per sample any chunk showed (one that also
  carried a status or an ACK shows more; the pipeline starts a new pacer with each DeviceInfo,
  which may change the frames), less what the decoder already holds of a frame;
- a deadline: when the due sample should have arrived, one sample late, from the smallest
  host-minus-device time seen (a chunk read late can only make it early). Then the source reads
  whatever waits, so a wrong count (frames of another size, a device that stopped) costs at most
  about that, and the bytes are never left for long; a link whose frames come up to a sample
  late (USB, a loaded host) still gets one wake-up per pose.

Each error goes the cheap way: too few bytes predicted is one more wake-up, not a later pose.
No hold before two chunks that made a pose have been seen, nor when the next sample is the due
one. Pure arithmetic on the figures it is given, so it is tested without a clock.
"""

from __future__ import annotations

import math

ROUND_DOWN = 0.25
"""Samples to come are rounded down when this close (in samples) above a whole number: device
times on the publish grid, with the jitter of a mean step, must not predict one sample more."""


class ReadPacer:
    """Feed `after` every chunk; it says what the source may wait for, or None. One per device
    layout: a new DeviceInfo (other chips, other frames) starts a new one."""

    def __init__(self) -> None:
        self._last_t: float | None = None  # device time of the newest sample so far
        self._samples = 0  # samples so far
        self._marks: list[tuple[float, int]] = []  # (device time, samples) at the last two poses
        self._bps = math.inf  # fewest bytes per sample in any chunk
        self._lag = math.inf  # smallest host-minus-device time, this pose period
        self._lag_seen = math.inf

    def after(self, host_s: float, t_dev_s: float, samples: int, consumed: int, posed: bool,
              next_due_s: float, pending: int) -> tuple[float, int] | None:
        """(until, bytes): nothing is due before `bytes` more have arrived or monotonic time
        `until` (s), whichever comes first; None: read on as they come.

        `host_s`: the chunk's receive time (monotonic s); `t_dev_s`: the device time of the
        newest sample (the chunk's, or an earlier one's if it brought none); `samples`: samples
        it brought; `consumed`: bytes the decoder took in for them (the chunk's, plus what it
        held before, less what it holds now: `pending`); `posed`: whether it made a pose;
        `next_due_s`: the device time of the next grid point.
        """
        if posed:  # a new period starts with this chunk; the one before stays in view
            self._lag_seen, self._lag = self._lag, math.inf
        if samples:
            self._last_t = t_dev_s
            self._samples += samples
            self._bps = min(self._bps, consumed / samples)
            self._lag = min(self._lag, host_s - t_dev_s)
        if posed:
            self._marks = [*self._marks[-1:], (t_dev_s, self._samples)]
        last = self._last_t
        if last is None or len(self._marks) < 2:
            return None
        t0, n0 = self._marks[0]
        if self._samples <= n0 or last <= t0:
            return None
        step = (last - t0) / (self._samples - n0)
        ahead = math.ceil((next_due_s - last) / step - ROUND_DOWN)
        if ahead < 2:
            return None
        need = math.floor(ahead * self._bps) - pending
        if need < 2:
            return None
        lag = min(self._lag, self._lag_seen)
        return last + (ahead + 1) * step + lag, need
