"""The vehicle pose at the rear-axle centre from the two-wheel fusion (the live daemon's pose).

Position, its covariance, heading and its variance are `DualCore.centre_estimate`: the
variance-weighted mean of the centres the navigating wheels imply, from the joint covariance.
The rest comes from each navigating wheel's own pose moved to the axle centre with the same
weights: velocity (minus the axle's rotation, v_c = v_w - d psi_dot dlat/dpsi, d the wheel's
lateral offset -/+ track / 2), forward speed and wheel speed (v_w + d psi_dot), roll, yaw rate.
The centre's travelled distance is accumulated from the wheels' increments between calls (a
rejoining wheel's fresh core starts its distance at 0, so its total cannot be used), each
wheel's odometer taken at the pose time (`FilterCore.odometer_m`): a core's `distance_m` moves
only at its own update epochs, and increments of the two wheels that fall into different calls,
weighted there by different weights, lost a quarter of the distance on one live run. The
increments are averaged with equal weights, not the position's: a rigid axle's centre moves
by exactly the mean of its wheels' arcs, while the position weights swing with whichever
wheel's covariance was propagated last (at its own epoch).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from wheelinsd.core.dual import SIDES, DualCore, centre_step
from wheelinsd.core.pose import VehiclePose
from wheelinsd.schema.status import FilterStatus

DEG = math.pi / 180.0
BEHIND_S = 0.05
"""A wheel whose newest sample is this much older than the other's (10 samples at 200 Hz; the
merger feeds both up to the same time, so only a silent module falls behind) is left out of
the pose until the fusion declares it lost (after `max_gap_s`): its frozen state would pull the
centre back by its speed times its silence."""


@dataclasses.dataclass
class AxlePose:
    """Builds `VehiclePose`s of the axle centre; keeps the distance between calls."""

    core: DualCore
    distance_m: float = 0.0
    _last: dict[str, tuple[int, float, float]] = dataclasses.field(default_factory=dict)

    def pose(self) -> VehiclePose:
        """The current pose of the axle centre (see the module docstring)."""
        dual = self.core
        half = 0.5 * dual.axle.track_width_m
        poses = {s: w.core.pose() for s, w in dual.wheels.items()}
        t = max(p.t_s for p in poses.values())
        model = poses["right"].model
        est = dual.centre_estimate()
        if est is None:
            p = poses["right"]
            n, e, d = (0.5 * (getattr(poses["left"], k) + getattr(p, k))
                       for k in ("north_m", "east_m", "down_m"))
            return VehiclePose(t, n, e, d, 0.0, 0.0, 0.0, 0.0, math.nan, p.heading_deg, 0.0,
                               self.distance_m, p.std_north_m, p.std_east_m, p.std_down_m, 0.0,
                               p.std_heading_deg, dual.status, model, dual.status_reason)
        centre, cov, heading, var_h, wl = est
        weights = {"left": wl, "right": 1.0 - wl}
        behind = [s for s in SIDES if weights[s] > 0.0 and t - poses[s].t_s > BEHIND_S]
        if behind and len(behind) < len(SIDES):  # a silent wheel, not yet declared lost
            s = next(x for x in SIDES if x not in behind)
            centre, cov, heading, var_h = _alone(poses[s], dual.wheels[s].sign, half)
            weights = {x: float(x == s) for x in SIDES}
        used = {s: poses[s] for s in SIDES if weights[s] > 0.0
                and dual.wheels[s].core.nav is not None}
        total = sum(weights[s] for s in used) or 1.0
        w = {s: weights[s] / total for s in used}
        vel = [0.0, 0.0, 0.0]
        speed = forward = roll = yaw = var_yaw = var_fwd = std_vel = 0.0
        arcs = []
        odometer = {s: dual.wheels[s].core.odometer_m(t) for s in SIDES}
        for s, p in used.items():
            offset = dual.wheels[s].sign * half
            rate = p.yaw_rate_dps * DEG if math.isfinite(p.yaw_rate_dps) else 0.0
            psi = p.heading_deg * DEG
            vel[0] += w[s] * (p.vn + offset * rate * math.cos(psi))
            vel[1] += w[s] * (p.ve + offset * rate * math.sin(psi))
            vel[2] += w[s] * p.vd
            speed += w[s] * (p.speed_mps + offset * rate)
            forward += w[s] * (p.forward_mps + offset * rate)
            roll += w[s] * p.roll_deg
            yaw += w[s] * p.yaw_rate_dps
            var_yaw += w[s] * p.var_yaw_rate_deg2s2
            var_fwd += w[s] * p.var_forward_m2s2
            std_vel += w[s] * p.std_vel_mps
            key = id(dual.wheels[s].core)
            last = self._last.get(s)
            if last is not None and last[0] == key:
                arcs.append((odometer[s] - last[1], p.speed_mps, _wrap(psi - last[2]), offset))
        for s, p in poses.items():
            self._last[s] = (id(dual.wheels[s].core), odometer[s], p.heading_deg * DEG)
        self.distance_m += centre_step(arcs)
        status = dual.status
        return VehiclePose(
            t, float(centre[0]), float(centre[1]), float(centre[2]), vel[0], vel[1], vel[2],
            roll, math.nan, _wrap(heading) / DEG, speed, self.distance_m,
            math.sqrt(max(float(cov[0, 0]), 0.0)), math.sqrt(max(float(cov[1, 1]), 0.0)),
            math.sqrt(max(float(cov[2, 2]), 0.0)), std_vel,
            math.sqrt(max(var_h, 0.0)) / DEG, status, model,
            dual.status_reason if status != FilterStatus.NAVIGATING else "",
            (float(cov[0, 0]), float(cov[0, 1]), float(cov[1, 1])), float(cov[2, 2]),
            var_h / DEG ** 2, forward, var_fwd, yaw, var_yaw)


def _alone(p: VehiclePose, sign: float, half: float
           ) -> tuple[np.ndarray, np.ndarray, float, float]:
    """The axle centre one wheel's pose implies (its centre -/+ half a track across its
    heading), the covariance (the heading's uncertainty swings the centre by half a track) and
    the heading with its variance: `centre_estimate`'s terms for that wheel alone."""
    psi = p.heading_deg * DEG
    lat = np.array([-math.sin(psi), math.cos(psi)])
    centre = np.array([p.north_m - sign * half * lat[0], p.east_m - sign * half * lat[1],
                       p.down_m])
    var_h = p.var_heading_deg2 * DEG ** 2 if math.isfinite(p.var_heading_deg2) else \
        (p.std_heading_deg * DEG) ** 2
    nn, ne, ee = p.cov_ne_m2 if all(map(math.isfinite, p.cov_ne_m2)) else (
        p.std_north_m ** 2, 0.0, p.std_east_m ** 2)
    swing = (half ** 2) * var_h * np.outer(lat, lat)
    cov = np.zeros((3, 3))
    cov[:2, :2] = np.array([[nn, ne], [ne, ee]]) + swing
    cov[2, 2] = p.var_down_m2 if math.isfinite(p.var_down_m2) else p.std_down_m ** 2
    return centre, cov, psi, var_h


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi
