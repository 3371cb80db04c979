"""The navigating state: the mechanization's nominal state and the estimated sensor errors.

`NavState.state` is the flat list `mechanization.propagate` integrates in place (layout
``mechanization.STATE_*``); `sensor` the estimated errors ``[b_g, b_a, s_g, s_a]``
(``layout.SENSOR_*``) with the two forms of correction they give: `correction` for the scalar
mechanization, `bias6` / `scale6` for the epoch's arrays. `correct` applies an update's
error estimate to both (the feedback, paper Sec. II; its convention is pinned by
tests/test_core_jacobians.py), and to `misalignment` when the core estimates it (the raw rows
are then unmixed on arrival, `unmix`, before anything else sees them).
The core holds one from the alignment on (None before).
"""

from __future__ import annotations

import math

import numpy as np

from wheelinsd.core.attitude import dcm_rows, mat_vec, quat_from_dcm
from wheelinsd.core.layout import (
    ATTITUDE,
    CORRECTED_GYRO,
    GYRO_MISALIGNMENT,
    N_STATES,
    POS,
    SAMPLE_ACCEL,
    SAMPLE_GYRO,
    SAMPLE_IMU,
    SAMPLE_T,
    SENSOR_ACCEL_BIAS,
    SENSOR_ACCEL_SCALE,
    SENSOR_BIASES,
    SENSOR_ERRORS,
    SENSOR_GYRO_BIAS,
    SENSOR_GYRO_SCALE,
    SENSOR_LEN,
    SENSOR_SCALES,
    VEL,
    across,
)
from wheelinsd.core.mechanization import (
    STATE_Q,
    STATE_R,
    STATE_T,
    STATE_V,
    STATE_W,
    STATE_W2,
    new_state,
    refresh_fn,
)

Rows = tuple[tuple[float, ...], ...]


class NavState:
    """Nominal navigation state and sensor corrections (see the module docstring)."""

    def __init__(self, state: list[float], sensor: np.ndarray, spin_axis: int = 0) -> None:
        self.state = state
        self.sensor = sensor
        self.spin_axis = spin_axis
        """The board axis the wheel spins about (`models.spin_axis`)."""
        self.misalignment = np.zeros(2)
        """The estimated gyro misalignment M[j, a] of the two axes j across the spin axis a
        (rad; the states `layout.GYRO_MISALIGNMENT`); zero unless estimated."""
        self._refresh()

    @classmethod
    def aligned(cls, last_row: np.ndarray, gyro_bias: np.ndarray, c_bn: np.ndarray,
                imu_position: np.ndarray, spin_axis: int = 0) -> NavState:
        """At rest at ``last_row``'s time with attitude ``c_bn``, the IMU at ``imu_position``
        (n), the gyro bias known and every other sensor error zero."""
        sensor = np.concatenate([gyro_bias, np.zeros(SENSOR_LEN - 3)])
        state = new_state(float(last_row[SAMPLE_T]), (last_row[SAMPLE_GYRO] - gyro_bias).tolist(),
                          last_row[SAMPLE_ACCEL].tolist(), quat_from_dcm(c_bn), (0.0, 0.0, 0.0),
                          imu_position.tolist())
        return cls(state, sensor, spin_axis)

    # -- named accessors ---------------------------------------------------------------------

    @property
    def t(self) -> float:
        """Time of the last integrated sample, s."""
        return self.state[STATE_T]

    @property
    def position(self) -> list[float]:
        """IMU position in n, m (a copy)."""
        return self.state[STATE_R : STATE_R + 3]

    @property
    def velocity(self) -> list[float]:
        """IMU velocity in n, m/s (a copy)."""
        return self.state[STATE_V : STATE_V + 3]

    @property
    def quaternion(self) -> list[float]:
        """Attitude C_b^n as a quaternion, scalar first (a copy)."""
        return self.state[STATE_Q : STATE_Q + 4]

    @property
    def rate(self) -> list[float]:
        """Corrected angular rate of the last sample, b, rad/s (a copy)."""
        return self.state[STATE_W : STATE_W + 3]

    def dcm_rows(self) -> Rows:
        """C_b^n as row tuples (floats)."""
        return dcm_rows(*self.quaternion)

    def set_position_velocity(self, position: list[float], velocity: list[float]) -> None:
        """Replace the IMU position and velocity (n)."""
        self.state[STATE_V : STATE_V + 3] = velocity
        self.state[STATE_R : STATE_R + 3] = position

    def wheel_centre(self, lever: tuple[float, ...], c_rows: Rows | None = None) -> list[float]:
        """Wheel-centre position r + C l in n (``c_rows``: C_b^n if already at hand)."""
        arm = mat_vec(self.dcm_rows() if c_rows is None else c_rows, lever)
        s = self.state
        return [s[STATE_R + i] + arm[i] for i in range(3)]

    # -- sensor corrections ------------------------------------------------------------------

    def unmix(self, rows: np.ndarray, m: np.ndarray | None = None) -> np.ndarray:
        """Raw rows (k, 7) with the gyro misalignment ``m`` (default: the estimate) taken
        out, a copy: raw_j - m_j raw_a for the two axes j across the spin axis a. To first
        order that is the inverse of the misalignment's (I + M) (its products with the scale
        factors and biases are below 1e-6 of the rate); the bias and scale correction follow
        as for any row."""
        m = self.misalignment if m is None else m
        out = np.array(rows, dtype=float)
        a = self.spin_axis
        spin = out[:, SAMPLE_GYRO.start + a].copy()
        for m_j, j in zip(m.tolist(), across(a), strict=True):
            out[:, SAMPLE_GYRO.start + j] -= m_j * spin
        return out

    def corrected(self, rows: np.ndarray) -> np.ndarray:
        """Corrected [gyro, accel] (k, 6) of raw rows (k, 7): (raw - b) / (1 + s)."""
        out: np.ndarray = (rows[:, SAMPLE_IMU] - self.bias6) / self.scale6
        return out

    def corrected_gyro(self, rows: np.ndarray) -> np.ndarray:
        """Corrected rates (k, 3) of raw rows (k, 7)."""
        gyro = CORRECTED_GYRO  # the gyro part of bias6 / scale6
        out: np.ndarray = (rows[:, SAMPLE_GYRO] - self.bias6[gyro]) / self.scale6[gyro]
        return out

    def _refresh(self) -> None:
        """The mechanization's (b_g, 1/(1+s_g), b_a, 1/(1+s_a)) as floats, and the same
        biases and 1 + s as 6-vectors for the epoch arrays."""
        e = self.sensor.tolist()
        self.bias6 = self.sensor[SENSOR_BIASES]
        self.scale6 = 1.0 + self.sensor[SENSOR_SCALES]
        kg = [1.0 / (1.0 + x) for x in e[SENSOR_GYRO_SCALE]]
        ka = [1.0 / (1.0 + x) for x in e[SENSOR_ACCEL_SCALE]]
        self.correction: tuple[float, ...] = (*e[SENSOR_GYRO_BIAS], *kg, *e[SENSOR_ACCEL_BIAS],
                                              *ka)

    # -- feedback ----------------------------------------------------------------------------

    def correct(self, dx: np.ndarray, rows: np.ndarray) -> None:
        """Apply an estimated error state ``dx`` (21, or 23 with the misalignment) to the
        nominal state and the sensor corrections; ``rows`` are the epoch's raw rows (unmixed
        with the misalignment before this update: the last two give the corrected rates the
        mechanization continues from, unmixed by the change)."""
        s = self.state
        d = dx.tolist()  # Python floats: numpy scalars in the state would slow the loop 3x
        for i in range(3):
            s[STATE_R + i] -= d[POS + i]
            s[STATE_V + i] -= d[VEL + i]
        phi = d[ATTITUDE]
        a = math.sqrt(phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2])
        if a > 0.0:
            h = 0.5 * a
            p0, p = math.cos(h), [x * (math.sin(h) / a) for x in phi]
            q0, q1, q2, q3 = s[STATE_Q : STATE_Q + 4]
            n = (
                p0 * q0 - p[0] * q1 - p[1] * q2 - p[2] * q3,
                p0 * q1 + p[0] * q0 + p[1] * q3 - p[2] * q2,
                p0 * q2 - p[0] * q3 + p[1] * q0 + p[2] * q1,
                p0 * q3 + p[0] * q2 - p[1] * q1 + p[2] * q0,
            )
            norm = math.sqrt(sum(x * x for x in n))
            s[STATE_Q : STATE_Q + 4] = [float(x / norm) for x in n]
        self.sensor = self.sensor + dx[SENSOR_ERRORS]
        self._refresh()
        bgx, bgy, bgz, kgx, kgy, kgz, bax, bay, baz, kax, kay, kaz = self.correction
        if len(dx) > N_STATES:
            change = np.asarray(dx[GYRO_MISALIGNMENT], dtype=float)
            self.misalignment = self.misalignment + change
            rows = self.unmix(rows[-2:], change)
        last = rows[-2:].tolist()
        gx, gy, gz, ax, ay, az = last[-1][SAMPLE_IMU]
        s[STATE_W : STATE_W + 3] = [(gx - bgx) * kgx, (gy - bgy) * kgy, (gz - bgz) * kgz]
        if len(last) > 1:
            gx, gy, gz = last[0][SAMPLE_GYRO]
            s[STATE_W2 : STATE_W2 + 3] = [(gx - bgx) * kgx, (gy - bgy) * kgy, (gz - bgz) * kgz]
        refresh_fn(s, [(ax - bax) * kax, (ay - bay) * kay, (az - baz) * kaz])
