"""The paper's accuracy metrics (Wu, Niu, Kuang, IEEE TVT 2021, Section IV-B).

Horizontal drift rate: at every ``segment_m`` metres travelled from the start (truth distance),
the largest horizontal error so far divided by the distance so far; MEAN and STD (1 sigma,
population) over those points. Heading error (wrapped to [-180, 180)): MAX of its magnitude and
RMSE.

Epochs: the comparison is made at the *estimate's* times that lie inside the truth's time span;
the truth is interpolated linearly there (heading unwrapped first). Distances are the truth's
``distance_m`` relative to its value at the first compared epoch, so a truth file whose distance
does not start at zero is handled.

Optionally (``heading_min_speed_mps``) the heading error is taken only where the truth moves at
least that fast: a GNSS truth has no heading at rest and a noisy course at walking pace, so
there it would measure the reference, not the filter (docs/data-wid.md).

Consistency of the published uncertainty (`consistency`), when the estimate carries
``std_north_m`` / ``std_east_m``: per compared epoch and horizontal axis the normalised error
e / sigma, where sigma^2 = the estimate's variance + the truth's own variance on that axis (see
`truth_variance`; zero for a simulator truth). ``coverage_3sigma_pct``: the share of epochs whose
north AND east errors both lie within 3 sigma (per axis, because the pose publishes one standard
deviation per axis and no north-east correlation); ``nees_north`` / ``nees_east``: the mean of
(e / sigma)^2 per axis (1 for a filter whose sigma is right, below 1 pessimistic, above
optimistic); ``max_sigma_ratio``: the largest |e| / sigma over both axes and all epochs;
``epochs_above_10sigma``: how many epochs exceed 10 sigma on either axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wheelinsd.errors import UserError
from wheelinsd.trajectory import Trajectory, wrap_deg


@dataclass
class Aligned:
    """Truth and estimate on common epochs: the inputs of every metric and plot."""

    t_s: np.ndarray
    distance_m: np.ndarray
    truth_north_m: np.ndarray
    truth_east_m: np.ndarray
    est_north_m: np.ndarray
    est_east_m: np.ndarray
    horizontal_error_m: np.ndarray
    heading_error_deg: np.ndarray
    truth_speed_mps: np.ndarray
    truth_heading_deg: np.ndarray | None = None
    est_std_north_m: np.ndarray | None = None
    est_std_east_m: np.ndarray | None = None


def _interp_heading(t: np.ndarray, tp: np.ndarray, heading_deg: np.ndarray) -> np.ndarray:
    unwrapped = np.degrees(np.unwrap(np.radians(heading_deg)))
    return np.interp(t, tp, unwrapped)


def align(truth: Trajectory, est: Trajectory) -> Aligned:
    """Interpolate the truth at the estimate's epochs inside the truth's time span."""
    if len(truth) < 2:
        raise UserError(f"truth has {len(truth)} row(s); at least 2 are needed to interpolate")
    if len(est) < 1:
        raise UserError("the estimated trajectory is empty")
    if np.any(np.diff(truth.t_s) <= 0):
        bad = int(np.argmax(np.diff(truth.t_s) <= 0)) + 1
        raise UserError(
            f"truth times must increase strictly: data row {bad + 1} (after the header) has "
            f"t_s={truth.t_s[bad]:.6f} after {truth.t_s[bad - 1]:.6f}"
        )
    t0, t1 = truth.t_s[0], truth.t_s[-1]
    keep = (est.t_s >= t0) & (est.t_s <= t1)
    if not np.any(keep):
        raise UserError(
            f"truth ({t0:.3f}..{t1:.3f} s) and estimate ({est.t_s[0]:.3f}..{est.t_s[-1]:.3f} s) "
            "do not overlap in time"
        )
    e = est.slice(keep)
    t = e.t_s
    tn = np.interp(t, truth.t_s, truth.north_m)
    te = np.interp(t, truth.t_s, truth.east_m)
    dist = np.interp(t, truth.t_s, truth.distance_m)
    th = _interp_heading(t, truth.t_s, truth.heading_deg)
    herr = np.hypot(e.north_m - tn, e.east_m - te)
    return Aligned(
        t_s=t,
        distance_m=dist - dist[0],
        truth_north_m=tn,
        truth_east_m=te,
        est_north_m=e.north_m,
        est_east_m=e.east_m,
        horizontal_error_m=herr,
        heading_error_deg=np.asarray(wrap_deg(e.heading_deg - th), dtype=float),
        truth_speed_mps=np.interp(t, truth.t_s, truth.speed_mps),
        truth_heading_deg=th,
        est_std_north_m=e.std.get("std_north_m"),
        est_std_east_m=e.std.get("std_east_m"),
    )


def drift_points(aligned: Aligned, segment_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Distances l, 2l, ... reached and the drift rate (max error so far / distance) at each, %."""
    if not segment_m > 0:
        raise UserError(f"segment length must be positive, got {segment_m}")
    total = float(aligned.distance_m[-1])
    count = int(np.floor(total / segment_m + 1e-9))
    if count < 1:
        raise UserError(
            f"the drive is {total:.1f} m long (truth distance over the compared time), shorter "
            f"than one {segment_m:g} m segment: no drift-rate point; use a shorter --segment"
        )
    marks = segment_m * np.arange(1, count + 1)
    running_max = np.maximum.accumulate(aligned.horizontal_error_m)
    # Last epoch whose distance does not exceed the mark (distance is non-decreasing).
    idx = np.searchsorted(aligned.distance_m, marks + 1e-9 * segment_m, side="right") - 1
    return marks, 100.0 * running_max[idx] / marks


def truth_variance(aligned: Aligned, truth_std_m: float = 0.0,
                   truth_offset_std_m: float = 0.0,
                   truth_offset_fwd_std_m: float = 0.0) -> np.ndarray:
    """Per-epoch variance of the truth itself on the north and east axes (m^2), shape (2, n).

    ``truth_std_m``: the truth's position noise per axis. ``truth_offset_std_m``: the per-axis
    standard deviation of an unknown constant horizontal offset a between the truth's point and
    the wheel centre (WID: the GNSS antenna, docs/data-wid.md); ``truth_offset_fwd_std_m``: a
    further standard deviation of a along the vehicle's forward axis (an antenna somewhere
    between the axles is up to a wheelbase ahead of or behind a wheel), so that a has the
    covariance diag(s^2 + f^2, s^2) in the vehicle frame (forward, right). Initialised at the
    truth, the estimate then differs from the truth by D a, D = R(psi_0) - R(psi) with
    R(psi) the vehicle-to-north-east rotation; its covariance is D diag(s^2 + f^2, s^2) D^T.
    With D = [[p, -q], [q, p]], p = cos psi_0 - cos psi, q = sin psi_0 - sin psi, the north and
    east variances are p^2 A + q^2 B and q^2 A + p^2 B (A, B the forward and right variances);
    for f = 0 both are 4 s^2 sin^2(dpsi / 2), dpsi the truth's heading change since the first
    compared epoch: zero on a straight start, 2 s per axis after a U-turn.
    """
    if aligned.truth_heading_deg is None:
        raise ValueError("truth_variance needs the truth's heading (Aligned.truth_heading_deg)")
    psi = np.radians(aligned.truth_heading_deg)
    p = np.cos(psi[0]) - np.cos(psi)
    q = np.sin(psi[0]) - np.sin(psi)
    fwd = truth_offset_std_m**2 + truth_offset_fwd_std_m**2
    right = truth_offset_std_m**2
    return truth_std_m**2 + np.array([p * p * fwd + q * q * right, q * q * fwd + p * p * right])


def consistency(aligned: Aligned, truth_std_m: float = 0.0,
                truth_offset_std_m: float = 0.0, truth_offset_fwd_std_m: float = 0.0) -> dict:
    """Coverage and NEES of the published horizontal sigma (module docstring); every value
    None when the estimate has no standard-deviation columns."""
    keys = ("coverage_3sigma_pct", "nees_north", "nees_east", "max_sigma_ratio",
            "epochs_above_10sigma")
    if aligned.est_std_north_m is None or aligned.est_std_east_m is None:
        return dict.fromkeys(keys)
    extra = truth_variance(aligned, truth_std_m, truth_offset_std_m, truth_offset_fwd_std_m)
    sn = np.sqrt(aligned.est_std_north_m**2 + extra[0])
    se = np.sqrt(aligned.est_std_east_m**2 + extra[1])
    with np.errstate(divide="ignore", invalid="ignore"):
        rn = np.abs(aligned.est_north_m - aligned.truth_north_m) / sn
        re = np.abs(aligned.est_east_m - aligned.truth_east_m) / se
    rn = np.where(np.isfinite(rn), rn, np.inf)  # a zero or NaN sigma covers nothing
    re = np.where(np.isfinite(re), re, np.inf)
    worst = np.maximum(rn, re)
    return {
        "coverage_3sigma_pct": float(100.0 * np.mean(worst <= 3.0)),
        "nees_north": float(np.mean(rn**2)),
        "nees_east": float(np.mean(re**2)),
        "max_sigma_ratio": float(np.max(worst)),
        "epochs_above_10sigma": int(np.sum(worst > 10.0)),
    }


def evaluate(truth: Trajectory, est: Trajectory, segment_m: float = 100.0,
             heading_min_speed_mps: float = 0.0, early_m: float = 20.0,
             truth_std_m: float = 0.0, truth_offset_std_m: float = 0.0,
             truth_offset_fwd_std_m: float = 0.0) -> dict:
    """The paper's metrics for one estimated trajectory against its truth.

    Keys: drift_mean_pct, drift_std_pct, heading_max_deg, heading_rmse_deg, heading_epochs,
    distance_m, final_error_m, max_error_m, duration_s, epochs, segment_m and points (a list of
    ``[distance_m, drift_pct]``); ``early_error_m``, the largest horizontal error while the
    truth has travelled at most ``early_m`` (the start, where a bad alignment shows); and the
    consistency figures of `consistency` (None without standard deviations in the estimate).
    The heading metrics use the epochs where the truth speed is at least
    `heading_min_speed_mps` (all epochs by default).
    """
    aligned = align(truth, est)
    marks, rates = drift_points(aligned, segment_m)
    fast = aligned.truth_speed_mps >= heading_min_speed_mps
    if not np.any(fast):
        raise UserError(f"the truth never moves at {heading_min_speed_mps:g} m/s or faster: "
                        "no epoch for the heading error")
    heading = aligned.heading_error_deg[fast]
    return {
        "drift_mean_pct": float(np.mean(rates)),
        "drift_std_pct": float(np.std(rates)),
        "heading_max_deg": float(np.max(np.abs(heading))),
        "heading_rmse_deg": float(np.sqrt(np.mean(heading**2))),
        "heading_epochs": int(len(heading)),
        "distance_m": float(aligned.distance_m[-1]),
        "final_error_m": float(aligned.horizontal_error_m[-1]),
        "max_error_m": float(np.max(aligned.horizontal_error_m)),
        "duration_s": float(aligned.t_s[-1] - aligned.t_s[0]),
        "epochs": len(aligned.t_s),
        "segment_m": float(segment_m),
        "points": [[float(m), float(r)] for m, r in zip(marks, rates, strict=True)],
        "early_m": float(early_m),
        "early_error_m": float(np.max(aligned.horizontal_error_m[aligned.distance_m <= early_m])),
        "truth_std_m": float(truth_std_m),
        "truth_offset_std_m": float(truth_offset_std_m),
        "truth_offset_fwd_std_m": float(truth_offset_fwd_std_m),
        **consistency(aligned, truth_std_m, truth_offset_std_m, truth_offset_fwd_std_m),
    }
