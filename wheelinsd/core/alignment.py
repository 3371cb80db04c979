"""Static alignment (paper IV-A) and standstill detection from windows of raw samples.

`Aligner` is the core's object for it: it tests each epoch's window for standstill, collects
the static windows until ``alignment_s`` of them (or motion) ends the alignment, keeps the
stillest window seen while waiting (to say why it waits: `Aligner.problem`), and turns the
static data into the start of navigation (`Alignment`: roll, pitch, gyro bias and what they
are known to).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from wheelinsd.core.config import FilterConfig
from wheelinsd.core.layout import SAMPLE_ACCEL, SAMPLE_GYRO
from wheelinsd.units import DEG


def is_static(
    gyro: np.ndarray, accel: np.ndarray, gyro_bias: np.ndarray | None,
    gyro_threshold: float, accel_threshold: float,
) -> bool:
    """True if a window of samples (k,3 each) looks like standstill.

    The gyro's per-axis spread (max - min, half) and the accelerometer's per-axis standard
    deviation must be small; once a gyro bias is known the bias-corrected mean rate must be small
    too (a wheel turning at constant speed has a steady axle rate but a rotating specific force).
    That mean is tested first: it is the cheapest test that fails while driving.
    """
    if len(gyro) < 2:
        return False
    if gyro_bias is not None:
        mean = gyro.sum(axis=0) / len(gyro) - gyro_bias  # gyro.mean's bits, 3 us less
        if math.sqrt(float(mean @ mean)) > gyro_threshold:
            return False
    if gyro_spread(gyro) > gyro_threshold:
        return False
    return accel_spread(accel) <= accel_threshold


def gyro_spread(gyro: np.ndarray) -> float:
    """Half the largest per-axis range of a window of rates (k,3): the standstill gyro figure."""
    return 0.5 * float(np.max(gyro.max(axis=0) - gyro.min(axis=0)))


def accel_spread(accel: np.ndarray) -> float:
    """The largest per-axis standard deviation of a window of specific forces (k,3)."""
    return float(np.max(accel.std(axis=0)))


def level_attitude(
    accel_mean: np.ndarray, axle_b: np.ndarray, vehicle_heading: float
) -> np.ndarray:
    """C_b^n from the mean static specific force (roll and pitch) and the vehicle heading.

    The down direction in b is -f/|f|; the axle (projected on the level plane) points to the
    vehicle's right, i.e. at vehicle heading + 90 deg (eq. 1).
    """
    down_b = -accel_mean / np.linalg.norm(accel_mean)
    a1 = axle_b - (axle_b @ down_b) * down_b
    a1 = a1 / np.linalg.norm(a1)
    body = np.column_stack([a1, down_b, np.cross(a1, down_b)])
    right_n = np.array([-math.sin(vehicle_heading), math.cos(vehicle_heading), 0.0])
    down_n = np.array([0.0, 0.0, 1.0])
    nav = np.column_stack([right_n, down_n, np.cross(right_n, down_n)])
    c_bn: np.ndarray = nav @ body.T
    return c_bn


def batch_mean_std(values: np.ndarray, batches: int = 10) -> np.ndarray:
    """Standard error of the per-axis mean of a static series (k,3) by batch means: the data is
    cut into `batches` consecutive pieces and the spread of their means is divided by
    sqrt(batches). Unlike std / sqrt(k) it holds for vibration, whose samples are correlated."""
    k = len(values)
    m = min(batches, k // 2)
    if m < 2:
        return np.full(values.shape[1], np.inf)
    # the pieces of np.array_split: the first k % m one sample longer
    q, r = divmod(k, m)
    starts = np.arange(m) * q + np.minimum(np.arange(m), r)
    counts = np.full((m, 1), float(q))
    counts[:r] += 1.0
    means = np.add.reduceat(values, starts, axis=0) / counts
    dev = means - means.sum(axis=0) / m  # the sample std (ddof 1) written out: np.std's
    std: np.ndarray = np.sqrt((dev * dev).sum(axis=0) / (m - 1)) / math.sqrt(m)  # costs 12 us
    return std



@dataclass(frozen=True)
class Alignment:
    """The static data that aligned the filter (k, 7 rows) and the rows of the epoch that ended
    it by moving (``after``, empty when the static time was enough on its own)."""

    static: np.ndarray
    after: np.ndarray
    axle_b: np.ndarray
    heading: float
    """Configured vehicle heading, rad."""

    @cached_property
    def gyro_bias(self) -> np.ndarray:
        """The mean static rate: the gyro bias estimate (b, rad/s)."""
        bias: np.ndarray = self.static[:, SAMPLE_GYRO].mean(axis=0)
        return bias

    @cached_property
    def c_bn(self) -> np.ndarray:
        """C_b^n from the mean static specific force and the configured heading."""
        return level_attitude(self.static[:, SAMPLE_ACCEL].mean(axis=0), self.axle_b,
                              self.heading)

    @property
    def last(self) -> np.ndarray:
        """The last static row: navigation starts at its time."""
        row: np.ndarray = self.static[-1]
        return row

    def tilt_std(self) -> float:
        """What the static data determined of roll and pitch: the largest per-axis standard
        error of its mean specific force over |f| (capped at 0.5 rad, beyond which the
        small-angle error model means nothing)."""
        f = self.static[:, SAMPLE_ACCEL]
        tilt = float(np.max(batch_mean_std(f))) / float(np.linalg.norm(f.mean(axis=0)))
        return min(tilt, 0.5)

    def gyro_bias_std(self) -> np.ndarray:
        """The standard error of the gyro bias estimate (per b axis, rad/s)."""
        return batch_mean_std(self.static[:, SAMPLE_GYRO])


class Aligner:
    """Static detection and coarse alignment for `FilterCore` (see the module docstring)."""

    def __init__(self, config: FilterConfig, axle_b: np.ndarray) -> None:
        self.config = config
        self.axle_b = axle_b
        self.gyro_threshold = config.static_gyro_dps * DEG
        self._static: list[np.ndarray] = []
        self._quietest: tuple[float, float, float] | None = None  # score, gyro, accel

    def is_static(self, rows: np.ndarray, gyro_bias: np.ndarray | None = None) -> bool:
        """Standstill test of one epoch's raw rows (k, 7) (`is_static`)."""
        return is_static(rows[:, SAMPLE_GYRO], rows[:, SAMPLE_ACCEL], gyro_bias,
                         self.gyro_threshold, self.config.static_accel_mps2)

    def window(self, rows: np.ndarray) -> Alignment | None:
        """Take one epoch's raw rows while aligning; the `Alignment` once the static data
        suffices (``alignment_s``) or a window moves after static data; else None."""
        cfg = self.config
        if self.is_static(rows):
            self._static.append(rows)
            data = np.concatenate(self._static)
            if data[-1, 0] - data[0, 0] >= cfg.alignment_s:
                return self._done(data, np.empty((0, rows.shape[1])))
            return None
        if self._static:
            return self._done(np.concatenate(self._static), rows)
        self._note_quietest(rows)
        return None

    def _done(self, static: np.ndarray, after: np.ndarray) -> Alignment:
        self._static = []
        return Alignment(static, after, self.axle_b, self.config.initial_heading_deg * DEG)

    def _note_quietest(self, rows: np.ndarray) -> None:
        """Keep the stillest window seen while waiting to align, to say why it waits."""
        cfg = self.config
        spread = gyro_spread(rows[:, SAMPLE_GYRO]) / DEG
        accel = accel_spread(rows[:, SAMPLE_ACCEL])
        score = max(spread / max(cfg.static_gyro_dps, 1e-9),
                    accel / max(cfg.static_accel_mps2, 1e-9))
        if self._quietest is None or score < self._quietest[0]:
            self._quietest = (score, spread, accel)

    def problem(self) -> str | None:
        """Why the filter is still aligning, when no window so far was static; else None."""
        if self._quietest is None:
            return None
        cfg = self.config
        _, spread, accel = self._quietest
        return (f"never aligned: no {cfg.alignment_s:g} s window was static; the stillest had "
                f"a gyro spread of {spread:.2f} deg/s (static_gyro_dps {cfg.static_gyro_dps:g}) "
                f"and an accelerometer std of {accel:.2f} m/s^2 (static_accel_mps2 "
                f"{cfg.static_accel_mps2:g}); a device that rests on a vibrating vehicle needs "
                f"these raised")
