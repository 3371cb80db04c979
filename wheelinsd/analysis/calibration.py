"""Wheel calibration from data: radius against a reference distance, and the mounting angles
that show in the direction of the wheel's rotation axis in the b frame.

Inputs are SI board samples (N, 7) ``[t, gyro xyz, accel xyz]`` as `wheelinsd.ingest` gives
them: b x along the axle pointing to the vehicle's right, so rolling forward reads a *negative*
x rate (the wheel spins about the vehicle's left). The gyro bias comes from the static start.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from wheelinsd.errors import UserError
from wheelinsd.trajectory import Trajectory

STATIC_THRESHOLD_RAD_S = math.radians(10.0)
"""A rate magnitude above this (bias included; WID biases are a few deg/s) ends the static start."""
ROLLING_RAD_S = math.radians(90.0)
"""Spin rate above which a sample counts as rolling for the axle direction."""


def static_start(samples: np.ndarray, threshold: float = STATIC_THRESHOLD_RAD_S) -> float:
    """Duration (s) of the static start: until the gyro magnitude first exceeds `threshold`."""
    moving = np.flatnonzero(np.linalg.norm(samples[:, 1:4], axis=1) > threshold)
    end = samples[moving[0], 0] if len(moving) else samples[-1, 0]
    return float(end - samples[0, 0])


def static_bias(samples: np.ndarray, margin_s: float = 1.0, min_s: float = 2.0) -> np.ndarray:
    """Mean gyro over the static start, less `margin_s` before motion; UserError if too short."""
    duration = static_start(samples) - margin_s
    if duration < min_s:
        raise UserError(
            f"the static start is {duration + margin_s:.1f} s: at least {min_s + margin_s:.0f} s"
            " at rest are needed to estimate the gyro bias"
        )
    still = samples[:, 0] - samples[0, 0] < duration
    return samples[still, 1:4].mean(axis=0)


@dataclass
class RadiusEstimate:
    """Wheel radius (m) and its uncertainty from independent segments of the drive."""

    radius_m: float
    std_error_m: float
    segment_radii_m: list[float]
    distance_m: float
    rotation_rad: float
    bias_rad_s: list[float]

    def as_dict(self) -> dict:
        return {
            "radius_m": self.radius_m,
            "std_error_m": self.std_error_m,
            "segment_spread_m": float(np.std(self.segment_radii_m, ddof=1))
            if len(self.segment_radii_m) > 1 else float("nan"),
            "segments": len(self.segment_radii_m),
            "segment_radii_m": self.segment_radii_m,
            "distance_m": self.distance_m,
            "rotation_rad": self.rotation_rad,
            "gyro_bias_deg_s": [math.degrees(b) for b in self.bias_rad_s],
        }


def wheel_rotation(samples: np.ndarray, bias: np.ndarray) -> np.ndarray:
    """Cumulative forward wheel rotation (rad) at each sample: -integral of (gyro x - bias x),
    trapezoidal (samples are instantaneous rates)."""
    w = -(samples[:, 1] - bias[0])
    dt = np.diff(samples[:, 0])
    return np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * dt)])


def wheel_distance(truth: Trajectory, offset_m: float) -> np.ndarray:
    """The distance rolled by a wheel centre ``offset_m`` to the right (negative: left) of the
    truth's point across its heading, on a rigid axle: s_w = s - offset (psi - psi_0), psi the
    truth's unwrapped heading (positive turning right, NED). In a turn the outer wheel rolls
    farther: a right turn shortens the right wheel's path (docs: `wheelinsd.sim.two_wheels`).

    The heading column must be a heading at rest too (a simulator's; a GNSS truth holds its
    last course while it stands, so its stops add nothing): a turn on the spot is real wheel
    travel here. ``offset_m = 0`` is the truth's own distance, unchanged."""
    if offset_m == 0.0:
        return truth.distance_m
    psi = np.unwrap(np.radians(truth.heading_deg))
    return truth.distance_m - offset_m * (psi - psi[0])


def wheel_radius(
    samples: np.ndarray, truth: Trajectory, segment_m: float = 100.0, offset_m: float = 0.0
) -> RadiusEstimate:
    """Radius = reference distance / integrated wheel rotation over the overlap; the uncertainty
    is the standard error of the radii of consecutive `segment_m` pieces of the drive. The
    reference distance is that of a wheel centre ``offset_m`` to the right of the truth's point
    (`wheel_distance`; 0: the truth's own, a one-wheel capture's)."""
    bias = static_bias(samples)
    t = samples[:, 0]
    inside = (t >= truth.t_s[0]) & (t <= truth.t_s[-1])
    if inside.sum() < 2:
        raise UserError(
            f"truth ({truth.t_s[0]:.1f}..{truth.t_s[-1]:.1f} s) and capture ({t[0]:.1f}.."
            f"{t[-1]:.1f} s) do not overlap in time"
        )
    theta = wheel_rotation(samples, bias)[inside]
    dist = np.interp(t[inside], truth.t_s, wheel_distance(truth, offset_m))
    total_d, total_theta = dist[-1] - dist[0], theta[-1] - theta[0]
    if total_d < segment_m:
        raise UserError(f"the drive is {total_d:.1f} m, shorter than one {segment_m:g} m segment")
    if total_theta <= 0:
        raise UserError(
            f"the wheel turned {math.degrees(total_theta):.0f} deg backwards over a forward drive:"
            " the b x axis points to the left (check the chip orientation)"
        )
    marks = dist[0] + segment_m * np.arange(int(total_d // segment_m) + 1)
    # a wheel's own distance may step back a little (heading noise in a turn): the pieces end
    # where it first reaches each mark (for a distance that never goes back, the same indices)
    idx = np.searchsorted(np.maximum.accumulate(dist), marks)
    idx[-1] = min(idx[-1], len(dist) - 1)
    radii = [
        float((dist[b] - dist[a]) / (theta[b] - theta[a]))
        for a, b in zip(idx[:-1], idx[1:], strict=True)
        if theta[b] - theta[a] > 0
    ]
    se = float(np.std(radii, ddof=1) / math.sqrt(len(radii))) if len(radii) > 1 else float("nan")
    return RadiusEstimate(
        radius_m=float(total_d / total_theta),
        std_error_m=se,
        segment_radii_m=radii,
        distance_m=float(total_d),
        rotation_rad=float(total_theta),
        bias_rad_s=[float(b) for b in bias],
    )


@dataclass
class Mounting:
    """Mounting angles (eq. 3 of the paper) seen in the mean rotation axis while rolling."""

    pitch_deg: float
    heading_deg: float
    axis_b: list[float]
    samples: int

    def as_dict(self) -> dict:
        return {"mounting_pitch_deg": self.pitch_deg, "mounting_heading_deg": self.heading_deg,
                "axis_b": self.axis_b, "rolling_samples": self.samples}


def mounting_angles(samples: np.ndarray, bias: np.ndarray | None = None) -> Mounting:
    """The axle direction in b is the mean unit rotation vector while the wheel spins fast (the
    vehicle's turn rate rotates with the wheel and averages out). With C_b^w of eq. (3) the axle
    (w x) in b is (cos dtheta cos dpsi, -sin dpsi, sin dtheta cos dpsi), hence dpsi = -asin(a_y),
    dtheta = atan2(a_z, a_x). The roll about the axle is not observable (the wheel turns)."""
    if bias is None:
        bias = static_bias(samples)
    w = samples[:, 1:4] - bias
    norm = np.linalg.norm(w, axis=1)
    rolling = norm > ROLLING_RAD_S
    if rolling.sum() < 100:
        raise UserError(
            f"only {int(rolling.sum())} samples spin faster than "
            f"{math.degrees(ROLLING_RAD_S):.0f} deg/s: too little rolling to see the axle"
        )
    unit = w[rolling] / norm[rolling, None]
    unit *= np.sign(unit[:, 0:1])
    axis = unit.mean(axis=0)
    axis /= np.linalg.norm(axis)
    return Mounting(
        pitch_deg=math.degrees(math.atan2(axis[2], axis[0])),
        heading_deg=-math.degrees(math.asin(axis[1])),
        axis_b=[float(a) for a in axis],
        samples=int(rolling.sum()),
    )


@dataclass
class HeadingFit:
    """Initial-heading correction from the start of a drive (see `initial_heading_fit`)."""

    correction_deg: float
    distance_m: float
    epochs: int
    residual_rms_m: float

    def as_dict(self) -> dict:
        return {"heading_correction_deg": self.correction_deg, "fit_distance_m": self.distance_m,
                "fit_epochs": self.epochs, "fit_residual_rms_m": self.residual_rms_m}


def initial_heading_fit(
    truth: Trajectory, est: Trajectory, distance_m: float = 30.0, min_m: float = 2.0
) -> HeadingFit:
    """The rotation about the start that best maps the estimate's first `distance_m` metres onto
    the truth's (least squares over every epoch between `min_m` and `distance_m` travelled).

    Why: the filter is invariant to a rotation about the vertical, so a run started with heading
    h0 and corrected by this angle is the run started with h0 + angle. The GNSS course at the
    start of motion is noisy (a single fix pair is off by degrees on a car); a fit over the first
    tens of metres of the path averages the fix noise and follows a curving start. The heading
    change over the fitted piece times the unknown antenna offset limits it (docs/data-wid.md).
    """
    from wheelinsd.analysis.metrics import align

    if not distance_m > min_m >= 0:
        raise UserError(f"heading fit distance must exceed {min_m:g} m, got {distance_m}")
    a = align(truth, est)
    use = (a.distance_m >= min_m) & (a.distance_m <= distance_m)
    if a.distance_m[-1] < distance_m or use.sum() < 2:
        raise UserError(
            f"the drive is {a.distance_m[-1]:.1f} m: too short to fit the initial heading "
            f"over {distance_m:g} m"
        )
    en, ee = a.est_north_m[use] - a.est_north_m[0], a.est_east_m[use] - a.est_east_m[0]
    tn, te = a.truth_north_m[use] - a.truth_north_m[0], a.truth_east_m[use] - a.truth_east_m[0]
    # Angle from north towards east (NED heading sense) that rotates est onto truth.
    angle = math.atan2(float(np.sum(en * te - ee * tn)), float(np.sum(en * tn + ee * te)))
    c, s = math.cos(angle), math.sin(angle)
    rn, re = c * en - s * ee - tn, s * en + c * ee - te
    return HeadingFit(
        correction_deg=math.degrees(angle),
        distance_m=float(distance_m),
        epochs=int(use.sum()),
        residual_rms_m=float(np.sqrt(np.mean(rn * rn + re * re))),
    )
