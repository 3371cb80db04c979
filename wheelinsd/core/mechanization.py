"""Strapdown inertial mechanization in a local-level NED frame, scalar Python per sample.

Model and what it neglects (see docs/filter.md):

- Flat earth, constant gravity ``g`` along n's down axis, no Earth rotation and no transport
  rate. Earth rate (15 deg/h) is far below an ICM-20602's bias (200 deg/h, paper Table I) and the
  drives are short and local; the transport rate v/R is 2e-7 rad/s at 1.5 m/s and the Coriolis
  term 2 Omega x v is 2e-4 m/s^2 at 1.5 m/s, both well below the sensor errors.
- Samples are INSTANTANEOUS angular rate and specific force at their timestamps (contracts.md).
  Attitude: the rotation vector of one step is the integral of the rate plus the coning term
  (1/12)(w_prev x w_k) dt^2. The integral is the trapezoid of the two rates on the first step
  and after an irregular step, else the three-point rule dt(-w_{k-2} + 8 w_{k-1} + 5 w_k)/12
  (exact for a quadratic rate). Both are exact for rotation about a fixed axis with a linearly
  varying rate (the wheel's spin about its axle); the three-point rule also removes the
  (w dt)^2/12 scale error that the trapezoid leaves on the yaw rate seen by the spinning IMU
  (a 1e-4 relative heading error on a turning robot wheel). Velocity: trapezoid of the specific
  force resolved in n at each sample's own attitude, f^n_k = C_b^n(t_k) f^b_k, which has no
  scale error on the wheel's rotating specific force (two-sample sculling leaves (w dt)^2/6).
  Position: trapezoid of velocity.

The state lives in a flat list (see ``STATE_*`` indices) so that the hot loop works on local
floats only: no numpy and no object allocation per sample except the optional attitude log.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from wheelinsd.core import kernels
from wheelinsd.core.attitude import dcm_from_quat, dcms_from_quats, quat_from_dcm, quat_rotate
from wheelinsd.units import STANDARD_GRAVITY

GRAVITY = STANDARD_GRAVITY

# Layout of the flat state list used by `propagate`.
STATE_T = 0  # time of the last sample, s
STATE_W = 1  # corrected angular rate of the last sample, b, rad/s (3)
STATE_FN = 4  # specific force of the last sample resolved in n, m/s^2 (3)
STATE_Q = 7  # attitude quaternion C_b^n, scalar first (4)
STATE_V = 11  # velocity, n, m/s (3)
STATE_R = 14  # position, n, m (3)
STATE_W2 = 17  # corrected angular rate of the sample before the last (3)
STATE_DT = 20  # time step before the last sample, s (0 when unknown)
STATE_LEN = 21

NO_CORRECTION: tuple[float, ...] = (0.0, 0.0, 0.0, 1.0, 1.0, 1.0) * 2


def new_state(
    t: float,
    gyro: Sequence[float],
    accel: Sequence[float],
    quaternion: Sequence[float],
    velocity: Sequence[float],
    position: Sequence[float],
) -> list[float]:
    """A state list at time ``t`` whose last sample is (gyro, accel), already corrected."""
    q0, q1, q2, q3 = (float(x) for x in quaternion)
    fn = quat_rotate(q0, q1, q2, q3, *(float(x) for x in accel))
    w = [float(x) for x in gyro]
    state = [float(t), *w, *fn, q0, q1, q2, q3, *map(float, velocity),
             *map(float, position), *w, 0.0]
    if len(state) != STATE_LEN:
        raise ValueError("gyro, accel, velocity and position must have 3 components, q 4")
    return state


def refresh_fn(state: list[float], accel: Sequence[float]) -> None:
    """Recompute the stored f^n of the last sample after the attitude was corrected."""
    state[STATE_FN : STATE_FN + 3] = quat_rotate(*state[STATE_Q : STATE_Q + 4], *accel)


def propagate(
    state: list[float],
    rows: Sequence[Sequence[float]] | np.ndarray,
    correction: Sequence[float] = NO_CORRECTION,
    gravity: float = GRAVITY,
    qlog: list[float] | np.ndarray | None = None,
    kernel: str | None = None,
) -> tuple[float, float, float, float, float, float]:
    """Integrate the rows ``(t, gx, gy, gz, ax, ay, az)`` into ``state`` (in place).

    ``correction`` is ``(bgx, bgy, bgz, kgx, kgy, kgz, bax, bay, baz, kax, kay, kaz)``: the
    corrected rate is ``(g - bg) * kg`` and the corrected specific force ``(a - ba) * ka``. When
    ``qlog`` is given, the attitude quaternion, position and velocity after each row are
    appended to it (10 floats per row); a (k, 10) array ``qlog`` is filled instead, one row
    per row (the compiled kernel writes it directly: no list crosses out of it). Returns the
    corrected (wx, wy, wz, fx, fy, fz) of the last row.

    An (k, 7) float array of at least `kernels.MIN_ROWS` rows goes through the compiled
    kernel when it is enabled (`kernels`: same operations, same bits; ``kernel`` a core's own
    choice, `kernels.choice`); anything else through the Python loop below.
    """
    if isinstance(rows, np.ndarray):
        if rows.ndim != 2 or rows.shape[1] != 7:
            raise ValueError(f"rows must be an (k, 7) array, got shape {rows.shape}")
        compiled = kernels.strapdown_kernel(kernel) if len(rows) >= kernels.MIN_ROWS else None
        if compiled is not None:
            return _propagate_compiled(compiled, state, rows, correction, gravity, qlog)
        rows = rows.tolist()  # Python floats: unpacking numpy rows costs 3x the loop
    if isinstance(qlog, np.ndarray):
        if qlog.shape != (len(rows), 10):
            raise ValueError(f"qlog must be a ({len(rows)}, 10) array, got shape {qlog.shape}")
        flat: list[float] = []
        last = propagate(state, rows, correction, gravity, flat)
        qlog[:] = np.array(flat).reshape(-1, 10)
        return last
    bgx, bgy, bgz, kgx, kgy, kgz, bax, bay, baz, kax, kay, kaz = correction
    (tp, wpx, wpy, wpz, fpx, fpy, fpz, q0, q1, q2, q3, vx, vy, vz, px, py, pz,
     w2x, w2y, w2z, dtp) = state
    wx, wy, wz = wpx, wpy, wpz
    fx = fy = fz = 0.0
    g2 = 2.0 * gravity
    sqrt, cos, sin = math.sqrt, math.cos, math.sin
    log = qlog.extend if qlog is not None else None
    for t, gx, gy, gz, ax, ay, az in rows:
        dt = t - tp
        tp = t
        h = 0.5 * dt
        c12 = dt * dt * (1.0 / 12.0)
        wx = (gx - bgx) * kgx
        wy = (gy - bgy) * kgy
        wz = (gz - bgz) * kgz
        if -1e-6 < dt - dtp < 1e-6:
            k = dt * (1.0 / 12.0)
            rx = (8.0 * wpx + 5.0 * wx - w2x) * k + (wpy * wz - wpz * wy) * c12
            ry = (8.0 * wpy + 5.0 * wy - w2y) * k + (wpz * wx - wpx * wz) * c12
            rz = (8.0 * wpz + 5.0 * wz - w2z) * k + (wpx * wy - wpy * wx) * c12
        else:
            rx = (wpx + wx) * h + (wpy * wz - wpz * wy) * c12
            ry = (wpy + wy) * h + (wpz * wx - wpx * wz) * c12
            rz = (wpz + wz) * h + (wpx * wy - wpy * wx) * c12
        dtp = dt
        a2 = rx * rx + ry * ry + rz * rz
        if a2 < 1e-2:
            c = 1.0 - a2 * (0.125 - a2 * (1.0 / 384.0 - a2 * (1.0 / 46080.0)))
            s = 0.5 - a2 * (1.0 / 48.0 - a2 * (1.0 / 3840.0 - a2 * (1.0 / 645120.0)))
        else:
            a = sqrt(a2)
            c = cos(0.5 * a)
            s = sin(0.5 * a) / a
        ux = s * rx
        uy = s * ry
        uz = s * rz
        n0 = q0 * c - q1 * ux - q2 * uy - q3 * uz
        n1 = q0 * ux + q1 * c + q2 * uz - q3 * uy
        n2 = q0 * uy - q1 * uz + q2 * c + q3 * ux
        n3 = q0 * uz + q1 * uy - q2 * ux + q3 * c
        k = 1.5 - 0.5 * (n0 * n0 + n1 * n1 + n2 * n2 + n3 * n3)
        q0 = n0 * k
        q1 = n1 * k
        q2 = n2 * k
        q3 = n3 * k
        fx = (ax - bax) * kax
        fy = (ay - bay) * kay
        fz = (az - baz) * kaz
        tx = 2.0 * (q2 * fz - q3 * fy)
        ty = 2.0 * (q3 * fx - q1 * fz)
        tz = 2.0 * (q1 * fy - q2 * fx)
        fnx = fx + q0 * tx + q2 * tz - q3 * ty
        fny = fy + q0 * ty + q3 * tx - q1 * tz
        fnz = fz + q0 * tz + q1 * ty - q2 * tx
        nvx = vx + (fpx + fnx) * h
        nvy = vy + (fpy + fny) * h
        nvz = vz + (fpz + fnz + g2) * h
        px += (vx + nvx) * h
        py += (vy + nvy) * h
        pz += (vz + nvz) * h
        vx = nvx
        vy = nvy
        vz = nvz
        if log is not None:
            log((q0, q1, q2, q3, px, py, pz, vx, vy, vz))
        w2x = wpx
        w2y = wpy
        w2z = wpz
        wpx = wx
        wpy = wy
        wpz = wz
        fpx = fnx
        fpy = fny
        fpz = fnz
    state[:] = (tp, wpx, wpy, wpz, fpx, fpy, fpz, q0, q1, q2, q3, vx, vy, vz, px, py, pz,
                w2x, w2y, w2z, dtp)
    return wx, wy, wz, fx, fy, fz


def prefers_arrays(kernel: str | None = None) -> bool:
    """True if `propagate` should be given blocks as (k, 7) arrays (the compiled kernel is
    enabled, for ``kernel``: `kernels.choice`); else Python lists of rows are cheaper."""
    return kernels.enabled(kernel)


def _propagate_compiled(
    kernel: Callable[..., Any],
    state: list[float],
    rows: np.ndarray,
    correction: Sequence[float],
    gravity: float,
    qlog: list[float] | np.ndarray | None,
) -> tuple[float, float, float, float, float, float]:
    """`propagate` through the compiled kernel: the list state in and out; an array log is
    written by the kernel itself, a list log extended from it."""
    arr = np.array(state, dtype=float)
    block = np.ascontiguousarray(rows, dtype=float)
    if isinstance(qlog, np.ndarray):
        if qlog.shape != (len(block), 10) or qlog.dtype != np.float64 \
                or not qlog.flags.c_contiguous:
            raise ValueError(f"qlog must be a C-contiguous ({len(block)}, 10) float array, "
                             f"got {qlog.dtype} {qlog.shape}")
        log = qlog
    else:
        log = np.empty((len(block), 10) if qlog is not None else (0, 10))
    last = np.empty(6)
    kernel(arr, block, np.asarray(correction, dtype=float), float(gravity), log,
           qlog is not None, last)
    state[:] = arr.tolist()
    if isinstance(qlog, list):
        qlog.extend(log.ravel().tolist())
    wx, wy, wz, fx, fy, fz = last.tolist()
    return wx, wy, wz, fx, fy, fz


class Strapdown:
    """Pure strapdown navigation of one IMU from a known initial state (no filter).

    ``Strapdown(position, velocity, attitude, gravity)`` where ``attitude`` is C_b^n (3x3) or a
    quaternion (4,). The first ``update`` sets the sample at the initial state's time; each
    later one integrates from the previous sample.
    """

    def __init__(
        self,
        position: Sequence[float],
        velocity: Sequence[float],
        attitude: Sequence[float] | np.ndarray,
        gravity: float = GRAVITY,
    ) -> None:
        att = np.asarray(attitude, dtype=float)
        if att.shape == (3, 3):
            q = quat_from_dcm(att)
        elif att.shape == (4,):
            n = att / np.linalg.norm(att)
            q = (float(n[0]), float(n[1]), float(n[2]), float(n[3]))
        else:
            raise ValueError(f"attitude must be a 3x3 DCM or a quaternion, got shape {att.shape}")
        self.gravity = float(gravity)
        self._init = (q, tuple(map(float, velocity)), tuple(map(float, position)))
        self._state: list[float] | None = None

    def update(self, t: float, gyro: Sequence[float], accel: Sequence[float]) -> None:
        """Advance to the sample at ``t`` (instantaneous rate rad/s and specific force m/s^2)."""
        if self._state is None:
            q, v, r = self._init
            self._state = new_state(t, gyro, accel, q, v, r)
            return
        propagate(self._state, ((t, *gyro, *accel),), gravity=self.gravity)

    def run(self, t: np.ndarray, gyro: np.ndarray, accel: np.ndarray) -> dict[str, np.ndarray]:
        """Integrate arrays of samples; returns per-sample ``position``, ``velocity``, ``C_bn``."""
        rows = np.column_stack([t, gyro, accel]).tolist()
        pos, vel, quat = [], [], []
        for row in rows:
            self.update(row[0], row[1:4], row[4:7])
            s = self._state
            assert s is not None  # `update` made it
            pos.append(s[STATE_R : STATE_R + 3])
            vel.append(s[STATE_V : STATE_V + 3])
            quat.append(s[STATE_Q : STATE_Q + 4])
        return {
            "position": np.array(pos),
            "velocity": np.array(vel),
            "C_bn": dcms_from_quats(np.array(quat).reshape(-1, 4)),
        }

    def _require(self) -> list[float]:
        if self._state is None:
            raise RuntimeError("Strapdown has no sample yet: call update() first")
        return self._state

    @property
    def t(self) -> float:
        """Time of the last sample, s."""
        return self._require()[STATE_T]

    @property
    def position(self) -> np.ndarray:
        """Position in n, m."""
        return np.array(self._require()[STATE_R : STATE_R + 3])

    @property
    def velocity(self) -> np.ndarray:
        """Velocity in n, m/s."""
        return np.array(self._require()[STATE_V : STATE_V + 3])

    @property
    def quaternion(self) -> np.ndarray:
        """Attitude quaternion of C_b^n, scalar first."""
        return np.array(self._require()[STATE_Q : STATE_Q + 4])

    @property
    def C_bn(self) -> np.ndarray:
        """Attitude DCM C_b^n."""
        return dcm_from_quat(*self._require()[STATE_Q : STATE_Q + 4])
