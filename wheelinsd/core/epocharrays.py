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


def epoch_arrays(rows: np.ndarray, log: np.ndarray, t0: float, bias6: np.ndarray,
                 scale6: np.ndarray, axle: np.ndarray, radius: float, m: int, speed0: float,
                 distance0: float) -> EpochArrays:
    """The arrays of an epoch: raw ``rows`` (k, 7), the strapdown's ``log`` (k, 10), ``t0`` the
    time before the first row, the sensor correction (raw - ``bias6``) / ``scale6``, the wheel
    (``axle`` in b, ``radius``), ``m`` samples per covariance sub-interval, and the last wheel
    speed and distance of the epoch before. numpy; `epoch_arrays_compiled` gives the same."""
    t = rows[:, SAMPLE_T]
    k = len(t)
    dt = np.empty(k)
    dt[0] = t[0] - t0
    np.subtract(t[1:], t[:-1], out=dt[1:])
    sensors: np.ndarray = (rows[:, SAMPLE_IMU] - bias6) / scale6
    gyro = sensors[:, CORRECTED_GYRO]
    c_all = dcms_from_quats(log[:, LOG_QUAT])
    speed = wheel_speed(gyro, axle, radius)
    # distance: the trapezoid of |speed| over the steps; the first sample's step is taken as
    # the second's (a gap before it is bridged, not driven at this speed)
    steps = dt.copy()
    steps[0] = dt[1] if k > 1 else 0.0
    spd = np.abs(speed)
    both = np.empty(k)
    both[0] = abs(speed0)
    both[1:] = spd[:-1]
    both += spd
    both *= 0.5
    both *= steps
    distance = distance0 + np.cumsum(both)
    sums, span = interval_sums(sample_terms(c_all, gyro, sensors[:, CORRECTED_ACCEL]), dt, m)
    return EpochArrays(dt, sensors, c_all, speed, distance, sums, span)


def epoch_arrays_compiled(kernel: Callable[..., Any], rows: np.ndarray, log: np.ndarray,
                          t0: float, bias6: np.ndarray, scale6: np.ndarray, axle: np.ndarray,
                          radius: float, m: int, speed0: float,
                          distance0: float) -> EpochArrays:
    """`epoch_arrays` through the compiled `kernels.epoch` (``kernel``): the same bits."""
    k = len(rows)
    j = -(-k // m)
    rows = np.ascontiguousarray(rows)
    log = np.ascontiguousarray(log)
    dt, speed, distance = np.empty(k), np.empty(k), np.empty(k)
    sensors, c9 = np.empty((k, 6)), np.empty((k, 9))
    acc = np.empty((j, TERM_LEN + 1))
    kernel(rows, log, float(t0), bias6, scale6, axle, float(radius), int(m), float(speed0),
           float(distance0), QUAT_DCM_INDEX, QUAT_DCM_WEIGHT, dt, sensors, c9, speed, distance,
           acc)
    return EpochArrays(dt, sensors, c9.reshape(k, 3, 3), speed, distance, acc[:, :TERM_LEN],
                       acc[:, TERM_LEN])
