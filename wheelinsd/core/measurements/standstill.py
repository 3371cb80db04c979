"""The standstill update: zero wheel-centre velocity and zero angular rate, applied by the core
instead of the configured model when an epoch's window is static."""

from __future__ import annotations

import math

import numpy as np

from wheelinsd.core.alignment import batch_mean_std
from wheelinsd.core.attitude import cross, skew
from wheelinsd.core.layout import ATTITUDE, GYRO_BIAS, GYRO_SCALE, N_STATES, VELOCITY
from wheelinsd.core.measurements import Epoch, ModelBase, Update, misalignment_columns
from wheelinsd.core.models import Model
from wheelinsd.units import DEG

_EYE3 = np.eye(3)


def standstill_model(
    v_wc: np.ndarray, w_mean: np.ndarray, c_bn: np.ndarray, lever: np.ndarray,
    zupt_std: float, zaru_std: float | np.ndarray,
) -> Model:
    """Zero velocity of the wheel centre and zero angular rate at a detected standstill
    (``zaru_std``: one figure or one per b axis)."""
    z = np.concatenate([v_wc, w_mean])
    H = np.zeros((6, N_STATES))
    H[0:3, VELOCITY] = _EYE3
    H[0:3, ATTITUDE] = skew(c_bn @ np.array(cross(w_mean.tolist(), lever.tolist())))
    lx = c_bn @ skew(lever)  # the lever-arm velocity's gyro error, as in the velocity model
    H[0:3, GYRO_BIAS] = -lx
    H[0:3, GYRO_SCALE] = -lx * w_mean
    H[3:6, GYRO_BIAS] = _EYE3
    H[3:6, GYRO_SCALE] = np.diag(w_mean)
    variance = np.empty(6)
    variance[:3] = zupt_std**2
    variance[3:] = np.square(zaru_std)
    return z, H, np.diag(variance)


class StandstillUpdate(ModelBase):
    """`standstill_model` over the epoch's window. The zero-rate rows' noise includes what the
    window shows: on a mount that shakes at rest its mean rate is far less certain than the
    gyro's noise figure (the larger of the configured figure with the angle random walk over
    the window, and the window's standard error of its mean rate from 5 batch means)."""

    name = "standstill"
    selectable = False

    def measure(self, epoch: Epoch) -> Update:
        cfg, wh = self.config, self.wheel
        c_bn, gyro = epoch.c_bn, epoch.gyro
        v_wc = epoch.v_n + c_bn @ np.array(cross(epoch.w.tolist(), wh.lever_f))
        zaru = np.maximum(math.hypot(cfg.zaru_std_dps * DEG, cfg.arw_deg_sqrt_h * DEG / 60.0
                                     / math.sqrt(max(float(np.sum(epoch.dt)), 1e-3))),
                          batch_mean_std(gyro, 5))
        z, H, R = standstill_model(v_wc, gyro.mean(axis=0), c_bn, wh.lever, cfg.zupt_std_mps,
                                   zaru)
        if not np.isfinite(zaru).all():  # a window too short for batch means (a few samples:
            z, H, R = z[:3], H[:3], R[:3, :3]  # short update intervals): zero velocity alone
        return Update(z, H, R, None)  # at rest the radius does not enter

    def misalignment_columns(self, epoch: Epoch, update: Update, spin: int) -> np.ndarray:
        """The rows use the window's mean rate (as for the scale factors)."""
        return misalignment_columns(update.H, epoch.gyro.mean(axis=0), spin)
