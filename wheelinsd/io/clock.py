"""Clock offset between two recordings by normalised cross-correlation, with its confidence.

`correlate` scores every lag of a +-search window (10 ms steps) by the Pearson correlation of
the overlapping parts (FFT cross-correlation and running sums, so a 2-minute recording takes
milliseconds). `best` picks the peak, refines it by a parabola, and reports how far it stands
above the best *separate* lag: a lag further from the peak than the main lobe of the signal's
own autocorrelation (its first minimum), i.e. one that the smoothness of the signal does not
explain. The thresholds and the measured figures are in docs/data-wid.md ("Clock alignment").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

STEP_S = 0.01
MIN_PEAK = 0.7
"""Below this peak correlation less than half the variance of one signal is explained by the
other: the import refuses (clean WID trials: 0.998-1.000; with 1-3 m GNSS jitter >= 0.84)."""
MIN_MARGIN = 0.3
"""The peak must stand this far above the best separate lag (clean WID trials: 0.70-0.81;
with 1-3 m GNSS jitter >= 0.5), or another offset explains the data nearly as well."""
MIN_OVERLAP = 0.5
"""Lags at which the recordings overlap by less than this share of the shorter are not scored."""


@dataclass(frozen=True)
class Correlation:
    """Offset (t_y = t_x + offset_s), its peak correlation, and the best separate lag."""

    offset_s: float
    peak: float
    next_best: float
    next_offset_s: float

    @property
    def margin(self) -> float:
        return self.peak - self.next_best

    @property
    def confident(self) -> bool:
        """Peak and margin at or above the thresholds (an unknown margin is not)."""
        return bool(self.peak >= MIN_PEAK and self.margin >= MIN_MARGIN)

    def describe(self) -> str:
        if not np.isfinite(self.next_best):
            return (f"correlation {self.peak:.4f}, no scored lag outside the main lobe: "
                    "margin unknown")
        return (f"correlation {self.peak:.4f}, next best {self.next_best:.4f} at "
                f"{self.next_offset_s:+.2f} s (margin {self.margin:.4f})")


def grid(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """`x` sampled at `t`, linearly interpolated on the STEP_S grid from t[0]."""
    return np.interp(np.arange(t[0], t[-1], STEP_S), t, x)


def box(x: np.ndarray, seconds: float) -> np.ndarray:
    """Moving average over `seconds` (centred) of a signal on the STEP_S grid."""
    n = max(int(round(seconds / STEP_S)) | 1, 1)
    return np.convolve(x, np.ones(n) / n, mode="same")


def correlate(x: np.ndarray, x_t0: float, y: np.ndarray, y_t0: float,
              search_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Lags (s) and correlations for offsets o (t_y = t_x + o) in +-search_s; x and y on the
    STEP_S grid from x_t0 and y_t0. NaN where the overlap is too short or a part is constant."""
    n, m = len(x), len(y)
    size = 1 << int(np.ceil(np.log2(n + m)))
    cross = np.fft.irfft(np.conj(np.fft.rfft(x, size)) * np.fft.rfft(y, size), size)
    cx, cx2 = (np.concatenate([[0.0], np.cumsum(v)]) for v in (x, x * x))
    cy, cy2 = (np.concatenate([[0.0], np.cumsum(v)]) for v in (y, y * y))
    lags = np.arange(-int(round(search_s / STEP_S)), int(round(search_s / STEP_S)) + 1)
    shift = np.rint((x_t0 - y_t0) / STEP_S).astype(int) + lags
    lo, hi = np.maximum(0, -shift), np.minimum(n, m - shift)
    count = hi - lo
    r = np.full(len(lags), np.nan)
    ok = count >= max(MIN_OVERLAP * min(n, m), 2)
    lo, hi, s, k = lo[ok], hi[ok], shift[ok], count[ok]
    sxy = cross[s % size]
    sx, sy = cx[hi] - cx[lo], cy[hi + s] - cy[lo + s]
    vx = cx2[hi] - cx2[lo] - sx * sx / k
    vy = cy2[hi + s] - cy2[lo + s] - sy * sy / k
    with np.errstate(invalid="ignore", divide="ignore"):
        rr = (sxy - sx * sy / k) / np.sqrt(vx * vy)
    r[ok] = np.where((vx > 0) & (vy > 0), rr, np.nan)
    return lags * STEP_S + (np.rint((x_t0 - y_t0) / STEP_S) * STEP_S - (x_t0 - y_t0)), r


def lobe_s(y: np.ndarray, max_s: float) -> float:
    """Half-width of the main lobe of y's autocorrelation: the lag of its first minimum."""
    lags, r = correlate(y, 0.0, y, 0.0, max_s)
    pos = r[lags > 0]
    d = np.diff(pos)
    turn = np.flatnonzero((d[:-1] < 0) & (d[1:] >= 0))
    return float(lags[lags > 0][turn[0] + 1]) if len(turn) else float(max_s)


def align_rates(t_x: np.ndarray, x: np.ndarray, t_y: np.ndarray, y: np.ndarray,
                search_s: float, smooth_s: float) -> Correlation | None:
    """Offset between two recordings of one rate (t_y = t_x + offset) within +-search_s:
    each put on the STEP_S grid and averaged over ``smooth_s``, then `correlate` and `best`;
    None if nothing could be scored."""
    a = box(grid(t_x, x), smooth_s)
    b = box(grid(t_y, y), smooth_s)
    lags, r = correlate(a, float(t_x[0]), b, float(t_y[0]), search_s)
    return best(lags, r, lobe_s(b, search_s))


def best(lags: np.ndarray, r: np.ndarray, lobe: float) -> Correlation | None:
    """Peak (parabola-refined) and the best lag further than `lobe` from it; None if nothing
    could be scored."""
    if not np.isfinite(r).any():
        return None
    k = int(np.nanargmax(r))
    frac = 0.0
    if 0 < k < len(r) - 1 and np.isfinite(r[k - 1]) and np.isfinite(r[k + 1]):
        y0, y1, y2 = r[k - 1], r[k], r[k + 1]
        denom = y0 - 2 * y1 + y2
        frac = 0.5 * (y0 - y2) / denom if denom < 0 else 0.0
    away = np.abs(lags - lags[k]) > lobe
    others = np.where(away & np.isfinite(r), r, -np.inf)
    j = int(np.argmax(others))
    if not np.isfinite(others[j]):  # no scored lag outside the lobe: no margin can be shown
        return Correlation(offset_s=float(lags[k] + frac * STEP_S), peak=float(r[k]),
                           next_best=float("nan"), next_offset_s=float("nan"))
    return Correlation(offset_s=float(lags[k] + frac * STEP_S), peak=float(r[k]),
                       next_best=float(others[j]), next_offset_s=float(lags[j]))
