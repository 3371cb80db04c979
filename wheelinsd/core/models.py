"""What the measurement models (`wheelinsd.core.measurements`) share: the wheel as configured,
the wheel speed, and the vehicle frame they are written in.

Sign convention of the wheel speed: the axle gyro (b x, to the vehicle's right) reads -v/r when
driving forward, so the wheel speed is -r (axle . w) of the corrected rate w (`wheel_speed`).
Vehicle frame: y is the axle direction in n (so it carries the vehicle roll), x the level
forward direction perpendicular to it, z = x cross y; the vehicle pitch is zero as in the paper
(eq. 12).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from wheelinsd.core.attitude import cross, skew
from wheelinsd.core.config import FilterConfig
from wheelinsd.units import DEG

Model = tuple[np.ndarray, np.ndarray, np.ndarray]
"""(z, H, R) of a measurement function."""


@dataclass(frozen=True)
class Wheel:
    """The wheel as configured: axle direction and lever arm in b (as arrays and as float
    tuples for the scalar paths), radius, and the wheel-speed / NHC noise (v frame)."""

    axle: np.ndarray
    lever: np.ndarray
    radius: float
    std: np.ndarray
    axle_f: tuple[float, ...]
    lever_f: tuple[float, ...]
    lever_skew: np.ndarray

    @classmethod
    def make(cls, axle: np.ndarray, lever: np.ndarray, radius: float,
             std: np.ndarray) -> Wheel:
        """From the axle direction and lever arm in b, the radius and the noise (v)."""
        return cls(axle, lever, radius, std, tuple(float(x) for x in axle),
                   tuple(float(x) for x in lever), skew(lever))

    @classmethod
    def from_config(cls, cfg: FilterConfig) -> Wheel:
        """The configured wheel: the axle from the mounting angles (eq. 3)."""
        return cls.make(axle_in_body(cfg.mounting_deg[0] * DEG, cfg.mounting_deg[1] * DEG),
                        np.array(cfg.lever_arm_m, dtype=float), cfg.wheel_radius_m,
                        np.array(cfg.meas_std_mps, dtype=float))


def wheel_speed(rate_b: np.ndarray, axle_b: np.ndarray, radius: float) -> np.ndarray:
    """The wheel speed v = -r (axle . w) of corrected rates w (b, rad/s; one (3,) or (k, 3)):
    the axle gyro reads -v/r when driving forward. The corrected rate is (raw - b_g) / (1 + s_g)
    (`NavState.corrected`), so the speed carries the gyro's estimated bias and scale factor.
    The axle components are summed in order (x, y, z), not by a matrix product, so one rate
    and the compiled epoch kernel (`kernels.epoch`) give the bits of a (k, 3) array's row."""
    speed: np.ndarray = -radius * (rate_b[..., 0] * axle_b[0] + rate_b[..., 1] * axle_b[1]
                                   + rate_b[..., 2] * axle_b[2])
    return speed


def spin_axis(axle_b: np.ndarray) -> int:
    """The board axis closest to the axle (the one the wheel spins about): the gyro
    misalignment states (`layout.GYRO_MISALIGNMENT`) are the other two axes' coupling to it."""
    return int(np.argmax(np.abs(axle_b)))


def axle_in_body(mounting_pitch: float, mounting_heading: float) -> np.ndarray:
    """The wheel frame's x (the axle) in b: the first row of C_b^w (eq. 3)."""
    ct, st = math.cos(mounting_pitch), math.sin(mounting_pitch)
    cp, sp = math.cos(mounting_heading), math.sin(mounting_heading)
    return np.array([ct * cp, -sp, st * cp])


def vehicle_frame(c_bn: np.ndarray, axle_b: np.ndarray) -> np.ndarray:
    """C_n^v (rows: forward, right, down in n) from the IMU attitude, for a level vehicle.

    y is the axle in n (so it carries the vehicle roll); x is the level forward direction
    perpendicular to it; z = x cross y (paper eq. 4 and 12: the vehicle pitch is taken as
    zero, because a wheel IMU cannot tell the wheel's rolling from the vehicle's pitching;
    see docs/filter.md).
    """
    y0, y1, y2 = (c_bn @ axle_b).tolist()
    n = math.sqrt(y0 * y0 + y1 * y1 + y2 * y2)
    y = (y0 / n, y1 / n, y2 / n)
    rho = math.hypot(y[0], y[1])
    x = (y[1] / rho, -y[0] / rho, 0.0)  # heading atan2(y1, y0) - 90 deg; already normal to y
    return np.array([x, y, cross(x, y)])


def heading_only(m: np.ndarray) -> np.ndarray:
    """Keep only the column acting on the heading error (paper: dpsi = [0, 0, phi_z])."""
    out = np.zeros_like(m)
    out[:, 2] = m[:, 2]
    return out
