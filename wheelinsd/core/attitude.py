"""Attitude conversions: DCM C_b^n, Hamilton quaternion (scalar first) and ZYX Euler angles.

Euler angles follow the paper's eq. (2): C_b^n = R_z(heading) R_y(pitch) R_x(roll).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def dcm_from_euler(roll: float, pitch: float, heading: float) -> np.ndarray:
    """C_b^n from roll, pitch and heading (rad), eq. (2) of the paper."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(heading), math.sin(heading)
    return np.array(
        [
            [cp * cy, -cr * sy + sr * sp * cy, sr * sy + cr * sp * cy],
            [cp * sy, cr * cy + sr * sp * sy, -sr * cy + cr * sp * sy],
            [-sp, sr * cp, cr * cp],
        ]
    )


def euler_from_dcm(c: np.ndarray) -> tuple[float, float, float]:
    """Roll, pitch, heading (rad) of C_b^n; roll and heading in [-pi, pi] (atan2)."""
    pitch = math.atan2(-c[2, 0], math.hypot(c[2, 1], c[2, 2]))
    roll = math.atan2(c[2, 1], c[2, 2])
    heading = math.atan2(c[1, 0], c[0, 0])
    return roll, pitch, heading


def quat_from_dcm(c: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion (q0, q1, q2, q3) with the same rotation as the DCM (Shepperd's method)."""
    c = np.asarray(c, dtype=float)
    tr = c[0, 0] + c[1, 1] + c[2, 2]
    cands = (tr, c[0, 0], c[1, 1], c[2, 2])
    i = int(np.argmax(cands))
    if i == 0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = (0.25 * s, (c[2, 1] - c[1, 2]) / s, (c[0, 2] - c[2, 0]) / s, (c[1, 0] - c[0, 1]) / s)
    elif i == 1:
        s = 2.0 * math.sqrt(1.0 + c[0, 0] - c[1, 1] - c[2, 2])
        q = ((c[2, 1] - c[1, 2]) / s, 0.25 * s, (c[0, 1] + c[1, 0]) / s, (c[0, 2] + c[2, 0]) / s)
    elif i == 2:
        s = 2.0 * math.sqrt(1.0 + c[1, 1] - c[0, 0] - c[2, 2])
        q = ((c[0, 2] - c[2, 0]) / s, (c[0, 1] + c[1, 0]) / s, 0.25 * s, (c[1, 2] + c[2, 1]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + c[2, 2] - c[0, 0] - c[1, 1])
        q = ((c[1, 0] - c[0, 1]) / s, (c[0, 2] + c[2, 0]) / s, (c[1, 2] + c[2, 1]) / s, 0.25 * s)
    n = math.sqrt(sum(x * x for x in q))
    sign = 1.0 if q[0] >= 0.0 else -1.0
    return (float(sign * q[0] / n), float(sign * q[1] / n), float(sign * q[2] / n),
            float(sign * q[3] / n))


def dcm_from_quat(q0: float, q1: float, q2: float, q3: float) -> np.ndarray:
    """C_b^n of a unit quaternion."""
    return np.array(dcm_rows(q0, q1, q2, q3))


def dcm_rows(q0: float, q1: float, q2: float, q3: float) -> tuple[tuple[float, ...], ...]:
    """C_b^n of a unit quaternion as three row tuples of floats (no numpy: for one attitude
    the Python arithmetic is several times faster than building arrays)."""
    a, b, c, d = q0 * q0, q1 * q1, q2 * q2, q3 * q3
    return (
        (a + b - c - d, 2.0 * (q1 * q2 - q0 * q3), 2.0 * (q1 * q3 + q0 * q2)),
        (2.0 * (q1 * q2 + q0 * q3), a - b + c - d, 2.0 * (q2 * q3 - q0 * q1)),
        (2.0 * (q1 * q3 - q0 * q2), 2.0 * (q2 * q3 + q0 * q1), a - b - c + d),
    )


def quat_rotate(q0: float, q1: float, q2: float, q3: float,
                x: float, y: float, z: float) -> tuple[float, float, float]:
    """C_b^n v of a unit quaternion and a 3-vector, as floats: v + 2 q0 (u x v) + 2 u x (u x v)
    with u = (q1, q2, q3), written t = 2 u x v, v + q0 t + u x t (15 multiplications; the
    mechanization's inner loop writes the same expression inline)."""
    tx, ty, tz = 2 * (q2 * z - q3 * y), 2 * (q3 * x - q1 * z), 2 * (q1 * y - q2 * x)
    return (x + q0 * tx + q2 * tz - q3 * ty, y + q0 * ty + q3 * tx - q1 * tz,
            z + q0 * tz + q1 * ty - q2 * tx)


def _quat_products_to_dcm() -> tuple[np.ndarray, np.ndarray]:
    """For each entry of C_b^n (row-major) four products q_a q_b, as indices 4 a + b into the
    flattened outer product q q^T, and their weights (0 pads the two-term entries)."""
    terms = {
        (0, 0): [(0, 0, 1), (1, 1, 1), (2, 2, -1), (3, 3, -1)],
        (0, 1): [(1, 2, 2), (0, 3, -2)],
        (0, 2): [(1, 3, 2), (0, 2, 2)],
        (1, 0): [(1, 2, 2), (0, 3, 2)],
        (1, 1): [(0, 0, 1), (1, 1, -1), (2, 2, 1), (3, 3, -1)],
        (1, 2): [(2, 3, 2), (0, 1, -2)],
        (2, 0): [(1, 3, 2), (0, 2, -2)],
        (2, 1): [(2, 3, 2), (0, 1, 2)],
        (2, 2): [(0, 0, 1), (1, 1, -1), (2, 2, -1), (3, 3, 1)],
    }
    index = np.zeros((9, 4), dtype=np.intp)
    weight = np.zeros((9, 4))
    for (i, j), products in terms.items():
        for n, (a, b, w) in enumerate(products):
            index[3 * i + j, n] = 4 * a + b
            weight[3 * i + j, n] = w
    return index, weight


QUAT_DCM_INDEX, QUAT_DCM_WEIGHT = _quat_products_to_dcm()
"""C_ij = sum_n QUAT_DCM_WEIGHT[3i+j, n] (q q^T).flat[QUAT_DCM_INDEX[3i+j, n]], summed n = 0..3
in order: `dcms_from_quats` and the compiled epoch kernel (`kernels.epoch`) both do exactly
this, so both give the same bits."""


def dcms_from_quats(q: np.ndarray) -> np.ndarray:
    """(N, 3, 3) DCMs of an (N, 4) array of unit quaternions: one outer product, one gather of
    the weighted products and three additions for all N (few numpy calls, whatever N; each
    entry summed in a fixed order, no matrix product whose summation order BLAS chooses)."""
    n = len(q)
    qq = (q[:, :, None] * q[:, None, :]).reshape(n, 16)
    t = np.take(qq, QUAT_DCM_INDEX, axis=1)  # C order (``qq[:, index]`` is not)
    t *= QUAT_DCM_WEIGHT
    c: np.ndarray = t[:, :, 0] + t[:, :, 1]
    c += t[:, :, 2]
    c += t[:, :, 3]
    return c.reshape(n, 3, 3)


def cross(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float]:
    """a x b of two 3-vectors as floats (np.cross costs ~20 us per call on 3-vectors)."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def mat_vec(m: Sequence[Sequence[float]], v: Sequence[float]) -> tuple[float, float, float]:
    """m @ v for a 3x3 matrix given as rows and a 3-vector, as floats."""
    r0, r1, r2 = m
    return (r0[0] * v[0] + r0[1] * v[1] + r0[2] * v[2], r1[0] * v[0] + r1[1] * v[1] + r1[2] * v[2],
            r2[0] * v[0] + r2[1] * v[1] + r2[2] * v[2])


def skew(v: np.ndarray) -> np.ndarray:
    """The cross-product matrix (v x)."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def rotvec_dcm(phi: np.ndarray) -> np.ndarray:
    """exp((phi x)): the DCM of a rotation vector (Rodrigues)."""
    a = float(np.linalg.norm(phi))
    k = skew(phi)
    c: np.ndarray
    if a < 1e-8:
        c = np.eye(3) + k + 0.5 * k @ k
    else:
        c = np.eye(3) + math.sin(a) / a * k + (1.0 - math.cos(a)) / (a * a) * k @ k
    return c
