"""The per-sample arrays of one update epoch, computed once from its raw rows and the
strapdown's log: steps, corrected sensors, DCMs, wheel speeds, distance, covariance integrals.

Two implementations give the same bits: `epoch_arrays` in numpy (every path: the daemon's
`FilterCore.step`, the default install) and the compiled `kernels.epoch` that `FilterCore.run`
uses when numba is installed (one call instead of ~35 small numpy calls per epoch). Both do the
same floating-point operations in the same order: only elementwise operations and sums in
sample order (`ekf.interval_sums`, `np.cumsum`), no matrix product or pairwise reduction whose
order numpy or BLAS would choose (`tests/test_core_kernels.py`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

from wheelinsd.core.attitude import QUAT_DCM_INDEX, QUAT_DCM_WEIGHT, dcms_from_quats
from wheelinsd.core.ekf import interval_sums, sample_terms
from wheelinsd.core.layout import (
    CORRECTED_ACCEL,
    CORRECTED_GYRO,
    LOG_QUAT,
    SAMPLE_IMU,
    SAMPLE_T,
    TERM_LEN,
)
from wheelinsd.core.models import wheel_speed


class EpochArrays(NamedTuple):
    """One epoch's k samples (and its j covariance sub-intervals)."""

    dt: np.ndarray
    """(k,) steps; the first from the previous epoch's last sample."""
    sensors: np.ndarray
    """(k, 6) corrected [gyro, accel] (`NavState.corrected`)."""
    c_all: np.ndarray
    """(k, 3, 3) C_b^n after each sample (`attitude.dcms_from_quats`)."""
    speed: np.ndarray
    """(k,) wheel speeds (`models.wheel_speed`), m/s."""
    distance: np.ndarray
    """(k,) distance travelled at each sample (trapezoid of |speed|, from ``distance0``)."""
    sums: np.ndarray
    """(j, 27) integrals of [C, C diag(w), C diag(f)] over the sub-intervals (`ekf`)."""
    span: np.ndarray
    """(j,) the sub-intervals' lengths, s."""
    moments: np.ndarray | None = None
    """(11, 4) with ``moments=True`` (`forward_moments`), else None."""
    wheel_path: np.ndarray | None = None
    """(2,) with ``moments=True`` (`forward_moments`), else None."""


def forward_moments(c9: np.ndarray, gyro: np.ndarray, dt: np.ndarray, speed: np.ndarray,
                    axle: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """What the displacement model integrates over an epoch, per sample and summed in sample
    order: ``moments`` (11, 4) = sum dt [C (row-major), x_v (north, east)] [w, 1]^T and
    ``wheel_path`` (2,) = sum (dt_i + dt_i+1) speed_i x_v,i (twice the trapezoid of the wheel
    velocity without its first half step; the last sample has no next step), with x_v the
    level forward axis (y1, -y0) / |y_h| of the axle y = C axle (`measurements.displacement`).
    The compiled epoch kernel computes the same bits."""
    k = len(dt)
    t = c9[:, 0:6].reshape(k, 2, 3) * axle
    y = t[:, :, 0] + t[:, :, 1]
    y += t[:, :, 2]
    sq = y * y
    rho = np.sqrt(sq[:, 0] + sq[:, 1])
    # samples last: the sums in sample order then run along contiguous rows (a third less
    # time than along the first axis)
    x = np.empty((11, k))
    x[:9] = c9.T
    np.divide(y[:, 1], rho, out=x[9])
    np.negative(y[:, 0] / rho, out=x[10])
    both = dt.copy()
    both[:-1] += dt[1:]
    path = np.add.accumulate((both * speed) * x[9:11], axis=1)[:, -1].copy()
    x *= dt
    g = np.empty((4, k))
    g[:3] = gyro.T
    g[3] = 1.0
    products = (x[:, None, :] * g[None, :, :]).reshape(44, k)
    moments = np.add.accumulate(products, axis=1)[:, -1].reshape(11, 4).copy()
    return moments, path


def travelled(dt: np.ndarray, speed: np.ndarray, speed0: float, distance0: float) -> np.ndarray:
    """(k,) distance travelled at each sample, from ``distance0``: the trapezoid of |speed|
    over the steps ``dt`` (``speed0`` the sample's before); the first sample's step is taken as
    the second's (a gap before it is bridged, not driven at this speed), but for one sample
    alone (an update interval of one sample, the samples since an epoch): its own."""
    steps = dt.copy()
    if len(dt) > 1:
        steps[0] = dt[1]
    spd = np.abs(speed)
    both = np.empty(len(dt))
    both[0] = abs(speed0)
    both[1:] = spd[:-1]
    both += spd
    both *= 0.5
    both *= steps
    distance: np.ndarray = distance0 + np.cumsum(both)
    return distance


def epoch_arrays(rows: np.ndarray, log: np.ndarray, t0: float, bias6: np.ndarray,
                 scale6: np.ndarray, axle: np.ndarray, radius: float, m: int, speed0: float,
                 distance0: float, moments: bool = False) -> EpochArrays:
    """The arrays of an epoch: raw ``rows`` (k, 7), the strapdown's ``log`` (k, 10), ``t0`` the
    time before the first row, the sensor correction (raw - ``bias6``) / ``scale6``, the wheel
    (``axle`` in b, ``radius``), ``m`` samples per covariance sub-interval, and the last wheel
    speed and distance of the epoch before; ``moments``: also `forward_moments`. numpy;
    `epoch_arrays_compiled` gives the same."""
    t = rows[:, SAMPLE_T]
    k = len(t)
    dt = np.empty(k)
    dt[0] = t[0] - t0
    np.subtract(t[1:], t[:-1], out=dt[1:])
    sensors: np.ndarray = (rows[:, SAMPLE_IMU] - bias6) / scale6
    gyro = sensors[:, CORRECTED_GYRO]
    c_all = dcms_from_quats(log[:, LOG_QUAT])
    speed = wheel_speed(gyro, axle, radius)
    distance = travelled(dt, speed, speed0, distance0)
    sums, span = interval_sums(sample_terms(c_all, gyro, sensors[:, CORRECTED_ACCEL]), dt, m)
    if not moments:
        return EpochArrays(dt, sensors, c_all, speed, distance, sums, span)
    return EpochArrays(dt, sensors, c_all, speed, distance, sums, span,
                       *forward_moments(c_all.reshape(k, 9), gyro, dt, speed, axle))


def epoch_arrays_compiled(kernel: Callable[..., Any], rows: np.ndarray, log: np.ndarray,
                          t0: float, bias6: np.ndarray, scale6: np.ndarray, axle: np.ndarray,
                          radius: float, m: int, speed0: float, distance0: float,
                          moments: bool = False) -> EpochArrays:
    """`epoch_arrays` through the compiled `kernels.epoch` (``kernel``): the same bits."""
    k = len(rows)
    j = -(-k // m)
    rows = np.ascontiguousarray(rows)
    log = np.ascontiguousarray(log)
    dt, speed, distance = np.empty(k), np.empty(k), np.empty(k)
    sensors, c9 = np.empty((k, 6)), np.empty((k, 9))
    acc = np.empty((j, TERM_LEN + 1))
    moment_sums, path = np.empty((11, 4)), np.empty(2)
    kernel(rows, log, float(t0), bias6, scale6, axle, float(radius), int(m), float(speed0),
           float(distance0), QUAT_DCM_INDEX, QUAT_DCM_WEIGHT, dt, sensors, c9, speed, distance,
           acc, moments, moment_sums, path)
    return EpochArrays(dt, sensors, c9.reshape(k, 3, 3), speed, distance, acc[:, :TERM_LEN],
                       acc[:, TERM_LEN], moment_sums if moments else None,
                       path if moments else None)
