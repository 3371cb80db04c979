"""The displacement model (paper eq. 15-18): the INS wheel-centre displacement over the update
interval against the wheel speed integrated with the vehicle attitude at every IMU sample.

The NHC is part of it: the wheel displacement integrates (speed, 0, 0) of the vehicle frame
(eq. 15); stacking instantaneous NHC rows as well would count the lateral information twice
(docs/filter.md). The interval means of C, C diag(w), C diag(f) come from the covariance
propagation's integrals (`Epoch.sums`). `DisplacementModel` keeps what each interval starts
from: the wheel centre, the lever arm in n and the last wheel-speed vector of the previous one.
"""

from __future__ import annotations

import math

import numpy as np

from wheelinsd.core.attitude import mat_vec, skew
from wheelinsd.core.config import FilterConfig
from wheelinsd.core.epocharrays import forward_moments
from wheelinsd.core.layout import (
    ACCEL_BIAS,
    ACCEL_SCALE,
    ATTITUDE,
    GYRO_BIAS,
    GYRO_SCALE,
    N_STATES,
    TERM_C,
    TERM_CF,
    TERM_CW,
    VELOCITY,
    across,
)
from wheelinsd.core.measurements import Epoch, ModelBase, Update
from wheelinsd.core.models import Model, Wheel
from wheelinsd.core.navstate import NavState

_EYE3 = np.eye(3)


def displacement_model(
    delta_ins: np.ndarray, delta_wheel: np.ndarray, span: float, f_n_mean: np.ndarray,
    c_mean: np.ndarray, c_f_mean: np.ndarray, lever_increment: np.ndarray, c_lx_mean: np.ndarray,
    c_lxw_mean: np.ndarray, fwd_axle: np.ndarray, fwd_axle_w: np.ndarray,
    c_nv: np.ndarray, radius: float, std: np.ndarray, c_w_mean: np.ndarray | None = None,
) -> Model:
    """Eq. (15)-(18): INS wheel-centre displacement over the interval vs the wheel-speed
    velocity integrated with the vehicle attitude at every IMU epoch.

    Errors are taken constant over the interval (paper); the velocity error integral uses
    eq. (18): int dv = dv_k T - T^2/2 (f^n x phi + C (b_a + diag(f) s_a)), with ``c_f_mean``
    the mean of C diag(f) over the interval.
    ``lever_increment`` is the change of C_b^n l over the interval (int C (w x l) dt),
    ``c_lx_mean``/``c_lxw_mean`` the means of C (l x) and C (l x) diag(w), ``fwd_axle`` and
    ``fwd_axle_w`` the means of x_v axle^T and x_v axle^T diag(w) (wheel-speed gyro error).
    ``c_w_mean``, the mean of C diag(w), adds what holding phi constant leaves out: the gyro
    error turns phi within the interval, phi(t) = phi_k + (t_k - t) C dw, and the velocity
    error integral picks up -T^3/6 f^n x C dw (0.2 m per rad/s of axle-gyro bias at 0.5 s,
    four times the wheel-speed term; tests/test_core_jacobians.py).
    """
    z = delta_ins - delta_wheel
    H = np.zeros((3, N_STATES))
    H[:, VELOCITY] = span * _EYE3
    # -T^2/2 (f x) + (lever increment x) - heading_only(delta_wheel x), written out
    q = -0.5 * span * span
    f0, f1, f2 = f_n_mean.tolist()
    l0, l1, l2 = lever_increment.tolist()
    d0, d1, _ = delta_wheel.tolist()
    H[:, ATTITUDE] = [[0.0, -q * f2 - l2, q * f1 + l1 - d1],
                      [q * f2 + l2, 0.0, -q * f0 - l0 + d0],
                      [-q * f1 - l1, q * f0 + l0, 0.0]]
    H[:, ACCEL_BIAS] = q * c_mean
    H[:, ACCEL_SCALE] = q * c_f_mean
    H[:, GYRO_BIAS] = -span * c_lx_mean + span * radius * fwd_axle
    H[:, GYRO_SCALE] = -span * c_lxw_mean + span * radius * fwd_axle_w
    if c_w_mean is not None:
        k3 = -span**3 / 6.0 * skew(f_n_mean)
        H[:, GYRO_BIAS] += k3 @ c_mean
        H[:, GYRO_SCALE] += k3 @ c_w_mean
    s = std * span
    return z, H, (c_nv.T * (s * s)) @ c_nv  # C_v^n diag(s^2) C_n^v


def forward_axis(c_rows: tuple[tuple[float, ...], ...],
                 axle_b: tuple[float, ...]) -> tuple[float, float, float]:
    """The level vehicle's forward axis in n for one attitude given as row tuples: the
    horizontal part of the axle turned by -90 deg about down (as `models.vehicle_frame`;
    `epocharrays.forward_moments` the same for each sample of an epoch)."""
    y0, y1, _ = mat_vec(c_rows, axle_b)
    rho = math.hypot(y0, y1)
    return (y1 / rho, -y0 / rho, 0.0)


class DisplacementModel(ModelBase):
    """`displacement_model` over each update interval, its integrals pre-computed here."""

    name = "displacement"
    wants_moments = True

    def __init__(self, config: FilterConfig, wheel: Wheel) -> None:
        super().__init__(config, wheel)
        self._prev_wc = np.array(config.initial_position_m, dtype=float)
        self._prev_cl = np.zeros(3)
        self._prev_sx = np.zeros(3)
        self._means: tuple[float, np.ndarray, np.ndarray] = (0.0, np.zeros((11, 4)), np.zeros(3))

    def start(self, wheel_centre: np.ndarray, lever_n: np.ndarray) -> None:
        self._prev_wc = wheel_centre
        self._prev_cl = lever_n
        self._prev_sx = np.zeros(3)

    def shift(self, centre_n: np.ndarray, lever_n: np.ndarray) -> None:
        self._prev_wc = self._prev_wc + centre_n
        self._prev_cl = self._prev_cl + lever_n

    def settle(self, nav: NavState, speed: float) -> None:
        c_now = nav.dcm_rows()
        arm = mat_vec(c_now, self.wheel.lever_f)
        self._prev_cl = np.array(arm)
        self._prev_wc = np.array([r + a for r, a in zip(nav.position, arm, strict=True)])
        self._prev_sx = speed * np.array(forward_axis(c_now, self.wheel.axle_f))

    def measure(self, epoch: Epoch) -> Update:
        wh = self.wheel
        dt, c_all, gyro, c_bn = epoch.dt, epoch.c_all, epoch.gyro, epoch.c_bn
        span = float(dt.sum())
        moments, path = epoch.moments, epoch.wheel_path
        if moments is None or path is None:  # an Epoch made without them
            moments, path = forward_moments(c_all.reshape(-1, 9), gyro, dt, epoch.speed, wh.axle)
        means = moments / span
        # the trapezoid of the wheel velocity, its first half step from the previous epoch
        delta_wheel = 0.5 * (np.array((path[0], path[1], 0.0)) + dt[0] * self._prev_sx)
        cl = c_bn @ wh.lever
        delta_ins = epoch.r_n + cl - self._prev_wc
        mean = epoch.sums.sum(axis=0) / span
        c_mean = mean[TERM_C].reshape(3, 3)
        c_f = mean[TERM_CF].reshape(3, 3)
        f_n_mean = c_f.sum(axis=1)
        lx = wh.lever_skew
        c_lx = c_mean @ lx
        # mean of C (l x) diag(w): sum over m of mean(C[r, m] w[c]) (l x)[m, c]
        c_lxw = (means[:9, :3].reshape(3, 3, 3) * lx).sum(axis=1)
        fwd = np.zeros((3, 4))  # x_v (its down component is zero) times [w, 1]
        fwd[:2] = means[9:]
        fwd_axle = fwd[:, 3:4] * wh.axle
        fwd_axle_w = fwd[:, :3] * wh.axle
        z, H, R = displacement_model(
            delta_ins, delta_wheel, span, f_n_mean, c_mean, c_f, cl - self._prev_cl, c_lx,
            c_lxw, fwd_axle, fwd_axle_w, epoch.c_nv, wh.radius, wh.std,
            c_w_mean=mean[TERM_CW].reshape(3, 3),
        )
        self._means = (span, means, f_n_mean)
        return Update(z, H, R, delta_wheel)  # dz/dk: the wheel displacement of the interval

    def misalignment_columns(self, epoch: Epoch, update: Update, spin: int) -> np.ndarray:
        """The gyro-bias columns of the axes j across the spin axis a with every interval mean
        weighted by the spin rate w_a (the misalignment adds m_j w_a to axis j): mean C (l x)
        -> mean C w_a (l x), mean x_v axle_j -> mean x_v w_a axle_j, mean C -> mean C w_a;
        from the moments of the last `measure` (this epoch's)."""
        span, means, f_n_mean = self._means
        wh = self.wheel
        c_wa = means[:9, spin].reshape(3, 3)  # mean C[r, m] w_a
        fwd_wa = np.zeros(3)
        fwd_wa[:2] = means[9:, spin]
        cols = across(spin)
        out: np.ndarray = -span * (c_wa @ wh.lever_skew)[:, cols]
        out += span * wh.radius * np.outer(fwd_wa, wh.axle[cols])
        out += (-span**3 / 6.0 * skew(f_n_mean)) @ c_wa[:, cols]
        return out
