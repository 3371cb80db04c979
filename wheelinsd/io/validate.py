"""Validate every imported IMU sample before anything else uses it (both importers).

A packet is bad when any of its six channels is non-finite, subnormal (for the source's float
type), beyond the sensor's range, or all six are exactly 0 (an empty packet: no real IMU reads
exactly 0 on six noisy axes at once), or when its timestamp is out of line with its neighbours
(repeated, going back, or jumping away and back). An isolated bad packet (good neighbours on
both sides, one nominal period away each) is replaced by the linear interpolation of its
neighbours; longer runs, and bad packets at either end, are dropped: the capture then has a
time gap that the filter bridges. Counts of each kind are kept (`Validation.counts`) for the
import's output and the capture's `import_validation` metadata.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from wheelinsd.errors import UserError

MAX_BAD_FRACTION = 0.05
"""More bad packets than this share of the file (and more than one): refused rather than
repaired (the filter would be bridging rather than integrating)."""
TIME_TOLERANCE = 0.5
"""A timestamp further than this many nominal periods from the line of its neighbours is bad."""
EXAMPLES = 5
"""How many bad packets are named in the report."""
KINDS = ("non_finite", "denormal", "out_of_range", "all_zero", "bad_timestamp")


@dataclass(frozen=True)
class SensorBounds:
    """The largest magnitude each sensor can output (SI), the smallest normal value of the
    source's float type (smaller non-zero values are subnormal), and where the figures come
    from."""

    gyro_rad_s: float
    accel_m_s2: float
    tiny: float
    source: str


@dataclass
class Validation:
    """Samples after repair, each kept sample's index in the input, and what was found."""

    t_s: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray
    index: np.ndarray
    counts: dict[str, int]
    examples: list[str] = field(default_factory=list)
    label: str = "packet"

    def summary(self) -> str:
        """One line for the import's output."""
        c = self.counts
        kinds = ", ".join(f"{k.replace('_', ' ')} {c[k]}" for k in KINDS)
        return (f"validation: {c['packets']} {self.label}s, {c['bad']} bad ({kinds}); "
                f"{c['interpolated']} interpolated, {c['dropped']} dropped in {c['gaps']} gap(s)")


def validate(t_s: np.ndarray, gyro: np.ndarray, accel: np.ndarray, bounds: SensorBounds,
             name: str, label: str = "packet") -> Validation:
    """Check and repair; `t_s` increasing in a good file (any origin), gyro rad/s, accel m/s^2.

    Raises UserError naming `name` when more than MAX_BAD_FRACTION of the packets are bad or
    fewer than 2 good ones remain."""
    t = np.asarray(t_s, dtype=float)
    g = np.asarray(gyro, dtype=float).reshape(-1, 3)
    a = np.asarray(accel, dtype=float).reshape(-1, 3)
    n = len(t)
    six = np.column_stack([g, a])
    with np.errstate(invalid="ignore"):
        finite = np.isfinite(six)
        non_finite = ~finite.all(axis=1)
        mag = np.where(finite, np.abs(six), 0.0)
        denormal = ((mag > 0) & (mag < bounds.tiny)).any(axis=1)
        beyond = ((mag[:, :3] > bounds.gyro_rad_s).any(axis=1)
                  | (mag[:, 3:] > bounds.accel_m_s2).any(axis=1))
        all_zero = finite.all(axis=1) & (six == 0.0).all(axis=1)
    bad_time = _bad_timestamps(t)
    kinds = {"non_finite": non_finite, "denormal": denormal, "out_of_range": beyond,
             "all_zero": all_zero, "bad_timestamp": bad_time}
    bad = np.logical_or.reduce(list(kinds.values())) if n else np.zeros(0, bool)
    counts = {"packets": n, **{k: int(v.sum()) for k, v in kinds.items()}, "bad": int(bad.sum())}
    if counts["bad"] > max(MAX_BAD_FRACTION * n, 1):
        raise UserError(f"{name}: {counts['bad']} of {n} {label}s are bad "
                        f"({', '.join(f'{k} {counts[k]}' for k in KINDS)}): more than "
                        f"{MAX_BAD_FRACTION:.0%}, refused rather than repaired")
    examples = [f"{label} {i}: {', '.join(k.replace('_', ' ') for k, v in kinds.items() if v[i])}"
                for i in np.flatnonzero(bad)[:EXAMPLES].tolist()]
    t_out, g_out, a_out = t.copy(), g.copy(), a.copy()
    keep = ~bad
    period = _period(t, bad)
    interpolated = 0
    for i in np.flatnonzero(bad).tolist():
        if 0 < i < n - 1 and not bad[i - 1] and not bad[i + 1]:
            span = t[i + 1] - t[i - 1]
            if abs(span - 2 * period) <= TIME_TOLERANCE * period:
                ti = t[i] if not bad_time[i] else 0.5 * (t[i - 1] + t[i + 1])
                w = (ti - t[i - 1]) / span
                t_out[i] = ti
                g_out[i] = (1 - w) * g[i - 1] + w * g[i + 1]
                a_out[i] = (1 - w) * a[i - 1] + w * a[i + 1]
                keep[i] = True
                interpolated += 1
    dropped = ~keep
    gaps = int(np.count_nonzero(np.diff(np.concatenate([[0], dropped.astype(int)])) == 1))
    counts.update(interpolated=interpolated, dropped=int(dropped.sum()), gaps=gaps)
    idx = np.flatnonzero(keep)
    if len(idx) < 2:
        raise UserError(f"{name}: fewer than 2 good {label}s")
    return Validation(t_s=t_out[idx], gyro=g_out[idx], accel=a_out[idx], index=idx,
                      counts=counts, examples=examples, label=label)


def _period(t: np.ndarray, bad: np.ndarray) -> float:
    """Nominal sample period: median step between consecutive good packets."""
    good = ~bad
    pair = good[1:] & good[:-1]
    steps = np.diff(t)[pair]
    steps = steps[steps > 0]
    if len(steps) == 0:
        steps = np.diff(t)[np.diff(t) > 0]
    return float(np.median(steps)) if len(steps) else 0.0


def _bad_timestamps(t: np.ndarray) -> np.ndarray:
    """Timestamps out of line: the residual of t against the sample index (t - i P) is
    piecewise constant in a good file (it steps up by k P where k packets were lost); a
    timestamp further than TIME_TOLERANCE P from the running median of 5 residuals is bad, and
    so is a non-finite one or one that does not increase after the others are set aside."""
    # stamps near the float range (a corrupted file) overflow in the differences and
    # residuals below: inf or nan there fails every test, so the stamp is bad, as it should be
    with np.errstate(over="ignore", invalid="ignore"):
        return _out_of_line(t)


def _out_of_line(t: np.ndarray) -> np.ndarray:
    n = len(t)
    bad = ~np.isfinite(t)
    if n < 3:
        return bad | np.concatenate([[False], ~(np.diff(t) > 0)]) if n else bad
    steps = np.diff(t)
    ok_steps = steps[np.isfinite(steps) & (steps > 0)]
    if len(ok_steps) == 0:
        return np.ones(n, bool)
    period = float(np.median(ok_steps))
    resid = np.where(bad, np.nan, t - np.arange(n) * period)
    pad = np.concatenate([[np.nan] * 2, resid, [np.nan] * 2])
    windows = np.lib.stride_tricks.sliding_window_view(pad, 5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN windows: median NaN, bad
        med = np.nanmedian(windows, axis=1)
        bad |= ~(np.abs(resid - med) <= TIME_TOLERANCE * period)
    # whatever still does not increase (e.g. a run of repeated stamps longer than the window):
    # bad if not above every earlier kept stamp (earlier bad ones never raise that maximum)
    kept = np.where(bad, -np.inf, t)
    before = np.maximum.accumulate(np.concatenate([[-np.inf], kept[:-1]]))
    return bad | ~(t > before)


def validation_record(v: Validation, bounds: SensorBounds) -> dict:
    """The `import_validation` metadata: counts of each kind and the bounds applied."""
    return {**v.counts, "gyro_bound_rad_s": bounds.gyro_rad_s,
            "accel_bound_m_s2": bounds.accel_m_s2, "bounds_source": bounds.source}
