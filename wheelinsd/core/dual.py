"""Two wheel modules on one rigid axle, one vehicle pose: a central EKF over both error states.

Each wheel keeps its own single-wheel `FilterCore` (mechanization, its measurement model with the
NHC, standstill updates, gate, gap bridging): nothing of it is repeated here. What this module
adds is the joint covariance of the two 21-state errors (and of the two wheel-radius consider
parameters): each core's EKF records the linear maps its propagation and updates apply to its
error state (`ErrorStateEKF.track_cross`), which carry the cross-covariance along, and after
both wheels' update epochs one **rigid-axle constraint** is applied to the stacked 2 x 21 state:

- the two wheel centres' relative position, in the horizontal frame of the mean vehicle heading,
  is (0, track, 0): forward 0 (the axle is perpendicular to the heading), lateral the track
  width, vertical 0 (`axle_std_m`, `height_std_m`);
- the two vehicle headings are equal (`heading_std_deg`: toe and the mounting calibration);
- the mean heading's change since the last fusion (a cloned state) equals the wheels' travelled
  distance difference over the track (`odometry_scale_std`, the radius consider parameters and
  the axle gyro errors in its Jacobian).

The rows that compare headings also carry the headings' wobble through the gyros' cross-axis
sensitivity (`_wobble_var`), which no core's covariance holds unless the cores estimate their
gyro misalignment (`gyro_misalignment_std_deg`; then each wheel's error state has 23 entries,
the stacked one 2 x 23). The constraint is gated like
every update (the vertical row on its own); the corrections are fed back into both cores. The
published pose is the axle centre: the combination of the centres each wheel implies (its own
centre -/+ track / 2 along its lateral axis) with the least horizontal variance under the joint
covariance, which gives the published sigma. Both cores start from one configured vehicle
pose, so their initial position and heading errors are one error: the joint covariance starts
with that correlation (`_join`); a wheel that aligns after the other has moved takes its state
over from it through the axle instead. A module without samples for longer than
`max_gap_s` leaves the pose to the other (status "degraded", reason ``module_lost:SIDE``); when
it sends again a fresh core aligns at the next standstill and takes its state over from the
other wheel through the axle (`_adopt`).
docs/filter.md, "Two wheels".
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from wheelinsd.core.attitude import skew
from wheelinsd.core.config import FilterConfig
from wheelinsd.core.core import FilterCore
from wheelinsd.core.gate import chi2_threshold
from wheelinsd.core.layout import ATT, BG, N_STATES, POS, SG
from wheelinsd.core.mechanization import STATE_FN, STATE_W2
from wheelinsd.schema.status import FilterStatus
from wheelinsd.trajectory import STD_COLUMNS, Trajectory

SIDES = ("left", "right")
DEG = math.pi / 180.0
SIDES_FALSE_ALARM = 1e-6
"""The sides test's false-alarm probability over a whole run (`DualCore._test_sides`): by
Ville's inequality a likelihood ratio of the swapped sides against the configured ones, a
martingale of mean 1 while the configured ones are right, ever reaches 1 / this with at most
this probability; Wald's test stops at either bound."""
NA = N_STATES + 1  # a wheel's error state with its radius consider parameter k; the joint
# sizes below (44, 45) are for it: with the misalignment states a wheel has `DualCore._na` = 24


def side_sign(side: str) -> float:
    """-1 for the left wheel, +1 for the right: its centre lies sign * track / 2 along the
    vehicle's lateral (right) axis from the axle centre."""
    return -1.0 if side == "left" else 1.0


def wheel_centre(axle_ned: Sequence[float], heading_deg: float, side: str,
                 track_width_m: float) -> list[float]:
    """The centre of the ``side`` wheel of an axle centred at ``axle_ned`` (NED, m) heading
    ``heading_deg``: a half track to its side, across the heading."""
    psi = math.radians(heading_deg)
    offset = side_sign(side) * 0.5 * track_width_m
    n, e, d = axle_ned
    return [n - offset * math.sin(psi), e + offset * math.cos(psi), d]


@dataclass(frozen=True)
class AxleConfig:
    """The rigid axle between the two wheel centres and how well it holds."""

    track_width_m: float
    """Distance between the two wheel centres (m)."""
    axle_std_m: float = 0.02
    """Forward and lateral spread of the wheel centres' relative position (m): tyre compliance
    and the wheel centres' lever-arm errors along the axle."""
    height_std_m: float = 0.05
    """Vertical spread (m): road crossfall and body roll over the track."""
    heading_std_deg: float = 0.3
    """Spread of the two wheels' vehicle headings (deg): toe angles, mounting calibration."""
    estimate_radius: bool = False
    """Estimate the wheels' radius errors k (which a single wheel only considers): two wheels
    on one axle and their gyros see the difference of the two, as a heading change the gyros
    do not show; the common part stays as uncertain as configured."""
    odometry_scale_std: float = 1e-3
    """Epoch-to-epoch change of the two wheels' relative rolling radius (load transfer, tyre
    pressure and temperature), white per epoch: the heading change the wheels' difference
    gives is uncertain by this times the distance over the track, on top of the constant radius
    errors the wheels' `wheel_radius_std_m` consider."""
    track_width_std_m: float = 0.01
    """How well `track_width_m` is known (m): a tape measure between the tyres' centre lines,
    and where in its contact patch a tyre rolls. A constant error, considered (not estimated)
    in the heading-change row, where it scales the odometric turn: every turn is off by the
    same fraction, which white noise would average away and the row would pull the heading
    by (docs/filter.md "Two wheels", *The track width*). 0: taken as exact."""

    def __post_init__(self) -> None:
        if not 0.1 <= self.track_width_m <= 5.0:
            raise ValueError(f"track_width_m {self.track_width_m!r}: expected 0.1..5 m")
        for name in ("axle_std_m", "height_std_m", "heading_std_deg", "odometry_scale_std"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name}: expected a positive number")
        if not 0.0 <= self.track_width_std_m < self.track_width_m:
            raise ValueError(f"track_width_std_m {self.track_width_std_m!r}: expected 0 or more "
                             "and less than the track width")


@dataclass
class _Wheel:
    side: str
    core: FilterCore
    sign: float  # lateral position of the wheel centre from the axle centre: -1 left, +1 right
    last_t: float | None = None
    epochs: int = 0


class HeadingChange(NamedTuple):
    """The heading-change row (`DualCore.heading_change`)."""

    z: float
    """Innovation, rad: the mean heading's INS change since the last fusion minus `odometric`."""
    h: np.ndarray
    """Its Jacobian on [joint state, cloned heading] (45)."""
    var: float
    """Its noise variance, rad^2."""
    odometric: float
    """The odometric change (D_L - D_R) / track, rad."""
    h_tau: float
    """The innovation's Jacobian on the track width's relative error tau: with the true track
    track (1 + tau) the odometric change is (D_L - D_R) / (track (1 + tau)), so the innovation
    computed with the configured track holds -odometric tau."""


class DualCore:
    """Both rear wheels' cores and their rigid-axle fusion; see the module docstring."""

    def __init__(self, configs: dict[str, FilterConfig], axle: AxleConfig,
                 record: bool = False, kernel: str | None = None) -> None:
        if sorted(configs) != sorted(SIDES):
            raise ValueError(f"configs for {sorted(configs)}; expected left and right")
        models = {c.model for c in configs.values()}
        if len(models) != 1:
            raise ValueError(f"both wheels must use the same model, got {sorted(models)}")
        self.axle = axle
        self.record = record
        self.kernel = kernel  # every wheel core's strapdown kernel (`FilterCore`'s `kernel`)
        self.wheels = {s: _Wheel(s, FilterCore(configs[s], record=record, kernel=kernel),
                                 side_sign(s)) for s in SIDES}
        lengths = {w.core.ekf.n for w in self.wheels.values()}
        if len(lengths) != 1:
            raise ValueError("gyro_misalignment_std_deg: both wheels must estimate the gyro "
                             "misalignment, or neither")
        self._n = lengths.pop()  # a wheel's error state: N_STATES, or N_MISALIGNED
        self._na = self._n + 1  # with its radius consider parameter k
        for w in self.wheels.values():
            w.core.ekf.track_cross()
        self.cross = np.zeros((self._na, self._na))  # Cov([x_L, k_L], [x_R, k_R])
        self.counters = {"constraint_updates": 0, "constraint_rejected": 0,
                         "constraint_forced": 0, "module_lost": 0, "module_rejoined": 0,
                         "sides_swapped": 0}
        # The sides test (`_test_sides`): log likelihood ratio of the configured sides against
        # swapped ones, and its verdict once it reaches a bound ("configured" or "swapped").
        self.sides_llr = 0.0
        self.sides_verdict = ""
        self._sides_at = math.nan  # the time of the verdict "swapped"
        self._rejected_in_row = 0
        self._lost: set[str] = set()
        self._dropped: dict[str, float] = {}  # side -> its last sample time before it was lost
        self._rejoining: set[str] = set()  # dropped sides whose fresh core is aligning
        self._retired: dict[str, FilterCore] = {}  # side -> its core before it was lost
        self._rejoined: dict[str, float] = {}  # side -> the time it rejoined
        self._lost_at: dict[str, float] = {}  # side -> its last sample before its last loss
        self._epochs_fused = {s: 0 for s in SIDES}
        # Before both cores have started (aligned): each started one's map since its start and
        # its update attempts and standstill updates then (did the vehicle move since?).
        self._started: dict[str, FilterCore] = {}  # side -> the core whose start was seen
        self._since: dict[str, np.ndarray] = {}
        self._marks: dict[str, tuple[int, int]] = {}
        self._valid_from: dict[str, float] = {}  # side -> its track's first valid time
        self._fused: list[tuple[float, ...]] = []  # (t, w_left, std n, e, d, heading deg)
        # The mean vehicle heading at the last fusion, cloned: value (rad), its covariance with
        # the joint state (44) carried by the same maps, its variance; and each wheel's travelled
        # distance then (the heading change between two fusions is measured against the
        # wheels' distance difference over the track).
        self._clone: tuple[float, np.ndarray, float] | None = None
        # The track width's relative error tau (a consider parameter): its variance, its
        # covariance with the joint state (carried by the same maps) and with the clone.
        self._tau_var = (axle.track_width_std_m / axle.track_width_m) ** 2
        self._tau = np.zeros(2 * self._na)
        self._clone_tau = 0.0
        self._dist_prev = {s: 0.0 for s in SIDES}
        self._epoch_prev = {s: 0.0 for s in SIDES}
        self._speed_prev: dict[str, float] = {}
        self._standstill = {s: 0 for s in SIDES}
        self.status = FilterStatus.ALIGNING
        self.status_reason = ""

    # -- input -------------------------------------------------------------------------------

    def run(self, samples: dict[str, np.ndarray]) -> None:
        """Process both wheels' (N, 7) samples [t, gyro, accel] on one timeline, in time order:
        each core is fed up to the next epoch of either, so the constraint sees both states at
        (within a sample of) the same time."""
        arrays = {s: np.asarray(samples[s], dtype=float) for s in SIDES}
        pos = {s: 0 for s in SIDES}
        cfg_gap = max(w.core.config.max_gap_s for w in self.wheels.values())
        while any(pos[s] < len(arrays[s]) for s in SIDES):
            # the next event: the first sample at or past a core's next epoch, or its first one
            trigger: dict[str, float] = {}
            for s in SIDES:
                a, i = arrays[s], pos[s]
                if i >= len(a):
                    continue
                nxt = self.wheels[s].core.next_epoch_t
                if not math.isfinite(nxt):
                    trigger[s] = float(a[i, 0])
                    continue
                j = i + int(np.searchsorted(a[i:, 0], nxt, side="left"))
                trigger[s] = float(a[min(j, len(a) - 1), 0])
            t_event = min(trigger.values())
            for s in SIDES:
                a, i = arrays[s], pos[s]
                j = i + int(np.searchsorted(a[i:, 0], t_event, side="right"))
                if j > i:
                    self._feed(s, a[i:j])
                    pos[s] = j
            self._after_feed(t_event, cfg_gap)

    def finish(self) -> None:
        """End of input (see `FilterCore.finish`)."""
        for w in self.wheels.values():
            w.core.finish()

    def _feed(self, side: str, rows: np.ndarray) -> None:
        w = self.wheels[side]
        if side in self._dropped and side not in self._rejoining:
            # The module is back after its silence: a fresh core aligns at the next standstill
            # and then takes its position and heading over from the other wheel (`_adopt`).
            self._retired[side] = w.core
            w.core = FilterCore(w.core.config, record=self.record, kernel=self.kernel)
            w.core.ekf.track_cross()
            self._rejoining.add(side)
            self.cross = np.zeros((self._na, self._na))
            self._tau[self._half(side)] = 0.0
            self._clone = None
        before = w.core.next_epoch_t
        w.core.run(rows)
        w.last_t = float(rows[-1, 0])
        if w.core.next_epoch_t != before:
            w.epochs += 1

    def _after_feed(self, t: float, gap_s: float) -> None:
        """Watch for lost modules; apply the constraint once both navigating wheels have had an
        epoch since the last one."""
        lost = {s for s, w in self.wheels.items() if w.last_t is None or t - w.last_t > gap_s}
        for s in lost - self._lost:
            if self.wheels[s].last_t is not None and s not in self._dropped:
                # A module silent for longer than a gap leaves the fusion: its core's state
                # after the silence (bridged at constant rates, its wheel angle unknown) is no
                # witness; it re-enters with a fresh alignment (`_feed`, `_adopt`).
                self.counters["module_lost"] += 1
                self._dropped[s] = float(self.wheels[s].last_t)  # type: ignore[arg-type]
                self._lost_at[s] = self._dropped[s]
        self._join(lost)
        for s in sorted(self._rejoining):
            other = self.wheels["right" if s == "left" else "left"]
            if (self.wheels[s].core.nav is not None and other.core.nav is not None
                    and other.side not in lost and other.side not in self._dropped):
                self._adopt(s, other)
        self._lost = lost | set(self._dropped)
        nav = [w for w in self.wheels.values()
               if w.core.nav is not None and w.side not in self._dropped]
        if len(nav) == 2 and not lost:
            # both navigating: fuse once each has had an epoch since the last fusion (their
            # epochs fall within a sample of each other, or apart after one was lost)
            span = 0.5 * min(w.core.config.update_interval_s for w in nav)
            if all(w.epochs > self._epochs_fused[w.side] for w in nav) and \
                    abs(nav[0].core.epoch_t - nav[1].core.epoch_t) < span:
                self._constrain()
                for w in nav:
                    self._epochs_fused[w.side] = w.epochs
                self._note(t)
        elif nav and any(w.epochs > self._epochs_fused[w.side] for w in nav):
            for w in nav:
                self._epochs_fused[w.side] = w.epochs
            self._absorb_cross()
            self._clone = None  # the heading-change chain restarts with both wheels
            self._note(t)
        self._set_status()

    def _adopt(self, side: str, other: _Wheel) -> None:
        """A returned module's fresh core has aligned (at rest): take its state over from the
        other wheel (`_take_over`) and let it rejoin the fusion."""
        w = self.wheels[side]
        self._rejoined[side] = self._take_over(side, other)
        self._rejoining.discard(side)
        del self._dropped[side]
        self._epochs_fused[side] = w.epochs
        self.counters["module_rejoined"] += 1

    def _join(self, lost: set[str]) -> None:
        """The joint covariance from the cores' starts. Both cores start (align) from one
        configured vehicle pose, so their initial position and heading errors are the same
        error: when the second core starts while the first has not moved since its own start
        (every epoch in between a standstill), the cross-covariance is that shared part,
        Cov(x_L, x_R) = A_L C0 A_R^T with C0 the product of the two P0 standard deviations on
        the position and heading entries (correlation 1) and A each core's map since its start
        (`ErrorStateEKF.cross`). Left at zero, the axle rows would average two copies of one
        heading error as if independent: a configured heading 5 deg off with a 5 deg sigma ran
        with a fused heading sigma of half the single wheel's. When the first has moved, the
        second's configured pose is stale (a module that connects after the drive began): its
        state is taken over from the first through the axle (`_take_over`)."""
        new = [s for s, w in self.wheels.items() if w.core.nav is not None
               and self._started.get(s) is not w.core and s not in self._dropped]
        for s in new:
            core = self.wheels[s].core
            self._started[s] = core
            self._since[s] = np.eye(self._na)
            self._marks[s] = _attempts(core)
        if not new or len(self._since) < 2 or any(s in lost for s in self._since):
            return
        first = SIDES[1 - SIDES.index(new[0])]  # with one new: the one that started before
        if len(new) == 1 and self._moved(first):
            self._valid_from[new[0]] = self._take_over(new[0], self.wheels[first])
        else:
            self._start_jointly()
        self._since.clear()
        self._clone = None

    def _start_jointly(self) -> None:
        """Both cores started from one configured vehicle pose: the axle centre c and heading
        psi, each wheel centre c -/+ track / 2 across psi. So both cores' start errors are one
        error [dc, dpsi] seen through J_s: the position dc + s (track / 2) dlat/dpsi dpsi, the
        heading dpsi (phi_D, as P0 takes it), each with the standard deviations of the core's
        own P0, correlation 1 between the wheels. Each core's covariance gets the position-
        heading coupling this implies, and the pair their cross-covariance, carried from the
        starts to now by each core's map A since its start: P_s += A_s (J_s S_s J_s^T - P0_s)
        A_s^T on the position and heading rows, C = A_L J_L S_LR J_R^T A_R^T. Without the
        coupling the wheels' relative position would look known to the axle rows (both placed
        from the same heading) and they would take the heading from it: trial02 from its
        truth's first moving stretch (4.1 deg sigma) ran at 0.85 deg sigma with 3.4 deg of
        error."""
        half = 0.5 * self.axle.track_width_m
        rows = [POS, POS + 1, POS + 2, ATT + 2]
        maps, lifts, sigma = {}, {}, {}
        for s, w in self.wheels.items():
            ekf = w.core.ekf
            maps[s] = ekf.take_cross() @ self._since[s]
            g = _geometry(w.core)
            J = np.zeros((self._na, 4))  # [x, k] from [dc (3), dpsi]
            J[POS:POS + 3, :3] = np.eye(3)
            J[POS:POS + 3, 3] = w.sign * half * np.array([-math.cos(g.heading),
                                                           -math.sin(g.heading), 0.0])
            J[ATT + 2, 3] = 1.0 / g.heading_row[2]  # dpsi = heading_row . phi
            lifts[s] = J
            sigma[s] = np.sqrt(np.diag(ekf.P0)[rows])
        self.cross = maps["left"] @ (lifts["left"] * (sigma["left"] * sigma["right"])
                                     ) @ lifts["right"].T @ maps["right"].T
        joint = self._joint()
        for i, s in enumerate(SIDES):
            J = lifts[s]
            delta = (J * sigma[s] ** 2) @ J.T
            delta[np.ix_(rows, rows)] -= np.diag(sigma[s] ** 2)
            block = slice(i * self._na, (i + 1) * self._na)
            joint[block, block] += maps[s] @ delta @ maps[s].T
        self._store(joint)

    def _moved(self, side: str) -> bool:
        """Whether ``side``'s core had an epoch other than a standstill since its start."""
        attempts, standstills = _attempts(self.wheels[side].core)
        a0, s0 = self._marks[side]
        return attempts - a0 > standstills - s0

    def _take_over(self, side: str, other: _Wheel) -> float:
        """Move ``side``'s freshly aligned core to where the axle puts it from the other wheel
        (its centre a track across the other's heading, the same heading), with the other's
        position and heading variances plus the axle's; returns its time."""
        w = self.wheels[side]
        g_o, g_n = _geometry(other.core), _geometry(w.core)
        dx = np.zeros(self._n)
        dx[ATT + 2] = _wrap(g_o.heading - g_n.heading)  # a turn about down raises the heading
        _correct(w.core, dx)
        lat = np.array([-math.sin(g_o.heading), math.cos(g_o.heading), 0.0])
        wanted = g_o.centre + w.sign * self.axle.track_width_m * lat
        dx = np.zeros(self._n)
        dx[POS:POS + 3] = _geometry(w.core).centre - wanted  # the position is reduced by dx
        _correct(w.core, dx)
        # The adopted position and heading errors are the other wheel's, carried through the
        # axle, plus the axle's own spread: J maps the other's [x, k] error onto them.
        w.core.ekf.take_cross()
        other.core.ekf.take_cross()
        i_n, i_o = SIDES.index(side), SIDES.index(other.side)
        block = slice(i_o * self._na, (i_o + 1) * self._na)
        Po = self._joint()[block, block]
        dlat = np.array([-math.cos(g_o.heading), -math.sin(g_o.heading), 0.0])
        J = np.zeros((4, self._na))  # rows: wheel centre (3), phi_z of the adopted core
        J[:3, POS:POS + 3] = np.eye(3)
        J[:3, ATT:ATT + 3] = skew(g_o.arm) + w.sign * self.axle.track_width_m * np.outer(
            dlat, g_o.heading_row)
        row_n = _geometry(w.core).heading_row
        J[3, ATT:ATT + 3] = g_o.heading_row / row_n[2]  # phi_z of the new core from its heading
        noise = np.diag(np.array([self.axle.axle_std_m ** 2] * 3
                                 + [(self.axle.heading_std_deg * DEG / row_n[2]) ** 2]))
        rows = [POS, POS + 1, POS + 2, ATT + 2]
        P = w.core.ekf.P.copy()  # replaced, never changed in place (ekf.py; pose() caches)
        P[rows, :] = 0.0
        P[:, rows] = 0.0
        P[np.ix_(rows, rows)] = J @ Po @ J.T + noise
        w.core.ekf.P = P
        w.core.ekf.P_xk[rows] = 0.0
        cross_n = np.zeros((self._na, self._na))  # Cov([x_n, k_n], [x_o, k_o])
        cross_n[rows, :] = J @ Po
        self.cross = cross_n if i_n == 0 else cross_n.T
        self._tau[self._half(side)] = 0.0  # (what it took over held some; left out)
        self._clone = None
        self._started[side] = w.core
        self._since.clear()
        return float(g_n.t)

    # -- the constraint ----------------------------------------------------------------------

    def _absorb_cross(self) -> None:
        """Carry the cross-covariance (and the heading clone's covariance with the state)
        through what each core did since the last call."""
        ml = self.wheels["left"].core.ekf.take_cross()
        mr = self.wheels["right"].core.ekf.take_cross()
        self.cross = ml @ self.cross @ mr.T
        for s, m in (("left", ml), ("right", mr)):
            if s in self._since:
                self._since[s] = m @ self._since[s]
        if self._clone is not None:
            value, c, var = self._clone
            self._clone = (value, np.concatenate([ml @ c[:self._na], mr @ c[self._na:]]), var)
        self._tau = np.concatenate([ml @ self._tau[:self._na], mr @ self._tau[self._na:]])

    def _half(self, side: str) -> slice:
        """The joint state's entries of one wheel ([x, k])."""
        i = SIDES.index(side)
        return slice(i * self._na, (i + 1) * self._na)

    def _joint(self) -> np.ndarray:
        """The joint covariance of [x_L, k_L, x_R, k_R] (44 x 44; 48 x 48 with the
        misalignment states)."""
        blocks = []
        for s in SIDES:
            ekf = self.wheels[s].core.ekf
            a = np.empty((self._na, self._na))
            a[:self._n, :self._n] = ekf.P
            a[:self._n, self._n] = a[self._n, :self._n] = ekf.P_xk
            a[self._n, self._n] = ekf.k_var
            blocks.append(a)
        return np.block([[blocks[0], self.cross], [self.cross.T, blocks[1]]])

    def _store(self, joint: np.ndarray) -> None:
        for i, s in enumerate(SIDES):
            ekf = self.wheels[s].core.ekf
            a = joint[i * self._na:(i + 1) * self._na, i * self._na:(i + 1) * self._na]
            ekf.P = a[:self._n, :self._n].copy()
            ekf.P_xk = a[:self._n, self._n].copy()
            ekf.k_var = float(a[self._n, self._n])
        self.cross = joint[:self._na, self._na:].copy()

    def _odometer(self) -> tuple[float, dict[str, float]]:
        """The wheels' odometers at one common time t* (the later of the two cores' last
        epochs): t* and each wheel's travelled distance then (m). A core's `distance_m` is at
        its own last epoch, carried to t* with its wheel speed: the cores' epochs may lie a
        sample apart, and at 1 m/s one sample of 5 ms is 5 mm of distance, 0.7 deg over a 0.4 m
        track."""
        t_star = max(self.wheels[s].core.epoch_t for s in SIDES)
        return t_star, {s: self.wheels[s].core.odometer_m(t_star) for s in SIDES}

    def _epoch_heading(self) -> tuple[float, np.ndarray, dict[str, float]]:
        """The mean vehicle heading at the common time t* of `_odometer` (rad), its Jacobian on
        the joint state (44), and each wheel's signed distance since the last fusion. A wheel
        fed a sample past t* has its heading taken back by the odometric heading rate over
        that time. The odometer counts |speed|; a distance's sign is that of the wheel speed at
        whichever end of the interval (the last fusion, now) it is larger: the speed at one
        instant is noise at rest, and its sign at the end alone (as before) flipped a whole
        interval's distance at every stop (on the simulated stop-and-go 2.7 mm one way for one
        wheel, the other way for the other: 0.78 deg of heading change that was not there)."""
        t_star, travelled = self._odometer()
        dist = {}
        for s in SIDES:
            speed = self.wheels[s].core.speed_mps
            prev = self._speed_prev.get(s, speed)
            dist[s] = math.copysign(travelled[s] - self._dist_prev[s],
                                    speed if abs(speed) >= abs(prev) else prev)
        span = max(self.wheels[s].core.config.update_interval_s for s in SIDES)
        rate = (dist["left"] - dist["right"]) / self.axle.track_width_m / span
        heading = {}
        row = np.zeros(2 * self._na)
        for i, s in enumerate(SIDES):
            g = _geometry(self.wheels[s].core)
            heading[s] = g.heading - rate * (g.t - t_star)
            row[i * self._na + ATT:i * self._na + ATT + 3] = 0.5 * g.heading_row
        mean = heading["right"] + 0.5 * _wrap(heading["left"] - heading["right"])
        return _wrap(mean), row, dist

    def measurement(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The rigid-axle constraint at the current states: innovation z (predicted -
        measured: forward, lateral, vertical relative position in m, heading difference in
        rad), its Jacobian H on [x_L, k_L, x_R, k_R] (4 x 44) and noise R."""
        geo = {s: _geometry(self.wheels[s].core) for s in SIDES}
        t_star = max(g.t for g in geo.values())
        p = {s: g.centre + g.velocity * (t_star - g.t) for s, g in geo.items()}
        d = p["right"] - p["left"]
        dpsi = _wrap(geo["left"].heading - geo["right"].heading)
        psi = geo["right"].heading + 0.5 * dpsi
        f = np.array([math.cos(psi), math.sin(psi), 0.0])
        lat = np.array([-math.sin(psi), math.cos(psi), 0.0])
        down = np.array([0.0, 0.0, 1.0])
        z = np.array([f @ d, lat @ d - self.axle.track_width_m, d[2], dpsi])
        H = np.zeros((4, 2 * self._na))
        for i, s in enumerate(SIDES):
            g = geo[s]
            sign = 1.0 if s == "right" else -1.0  # d = p_R - p_L
            dp = np.zeros((3, self._n))  # wheel centre error: dr + (C l) x phi
            dp[:, POS:POS + 3] = np.eye(3)
            dp[:, ATT:ATT + 3] = skew(g.arm)
            dh = np.zeros(self._n)
            dh[ATT:ATT + 3] = g.heading_row
            o = i * self._na
            H[0, o:o + self._n] = sign * (f @ dp) + 0.5 * (lat @ d) * dh
            H[1, o:o + self._n] = sign * (lat @ dp) - 0.5 * (f @ d) * dh
            H[2, o:o + self._n] = sign * (down @ dp)
            H[3, o:o + self._n] = -sign * dh
        a = self.axle
        # the headings' wobble: the difference carries both wheels', the mean heading (which
        # turns the relative position into the forward and lateral rows) a quarter of that
        wobble = self._wobble_var()
        R = np.diag([a.axle_std_m ** 2 + 0.25 * wobble * float(lat @ d) ** 2,
                     a.axle_std_m ** 2 + 0.25 * wobble * float(f @ d) ** 2,
                     a.height_std_m ** 2, (a.heading_std_deg * DEG) ** 2 + wobble])
        return z, H, R

    def _wobble_var(self) -> float:
        """The sum of both wheels' heading wobble variances (rad^2), which no core's covariance
        holds: a gyro's axis misalignment (cross-axis sensitivity c, `gyro_cross_axis_ppm`,
        not estimated) makes the board frame turn about an axis a little off the configured
        axle, so the vehicle heading a core derives from the axle circles the true one once
        per revolution, variance c^2 at an unknown wheel angle (docs/filter.md "Two wheels":
        measured 0.02-0.11 deg rms on the simulator's 0.1 deg chips). The two wheels' phases
        are independent. A wheel that estimates its misalignment (`gyro_misalignment_std_deg`)
        adds none: its covariance holds the wobble (docs/filter.md "Gyro misalignment")."""
        return sum((self.wheels[s].core.config.gyro_cross_axis_ppm * 1e-6) ** 2 for s in SIDES
                   if self.wheels[s].core.ekf.n == N_STATES)

    def heading_change(self) -> HeadingChange | None:
        """The heading change since the last fusion against the wheels' distance difference:
        innovation (rad; INS change - odometric change (D_L - D_R) / track, NED heading
        clockwise, so the outer wheel of a right turn, the left, rolls farther), its Jacobian on
        [joint state, cloned heading] (45), its variance and the odometric change; None without
        a clone."""
        if self._clone is None:
            return None
        value, _, _ = self._clone
        mean, row, dist = self._epoch_heading()
        if all(self.wheels[s].core.counters["standstill_updates"] > self._standstill[s]
               for s in SIDES):
            return None  # both at rest: the zero-rate updates hold the heading already
        track = self.axle.track_width_m
        odometric = (dist["left"] - dist["right"]) / track
        z = _wrap(mean - value - odometric)
        h = np.zeros(2 * self._na + 1)
        h[:2 * self._na] = row
        h[2 * self._na] = -1.0
        # The odometric change is computed with the configured radii and the estimated axle
        # gyro errors; the true one has r (1 + k) and the true errors: dz/dk = D / track, and
        # along the axle a gyro bias b moves D by r * axle.b * span, a scale s_i by -D axle_i^2
        # (the sensor errors' sign: the filter adds their estimate to its correction).
        for i, side in enumerate(SIDES):
            core = self.wheels[side].core
            sign = 1.0 if side == "left" else -1.0
            o = i * self._na
            span_i = self._odometer()[0] - self._epoch_prev[side]
            h[o + self._n] = sign * dist[side] / track
            axle = core.wheel.axle
            h[o + BG:o + BG + 3] = sign * core.config.wheel_radius_m * span_i * axle / track
            h[o + SG:o + SG + 3] = -sign * dist[side] * axle ** 2 / track
        cfg = self.wheels["right"].core.config
        arw = cfg.arw_deg_sqrt_h * DEG / 60.0
        span = max(self.wheels[s].core.config.update_interval_s for s in SIDES)
        wheel_angle = arw * math.sqrt(span) * math.hypot(
            *(self.wheels[s].core.config.wheel_radius_m for s in SIDES)) / track
        scale = self.axle.odometry_scale_std * 0.5 * (abs(dist["left"]) + abs(dist["right"]))
        # the mean heading's wobble at either end of the interval (independent phases)
        return HeadingChange(z, h, wheel_angle ** 2 + (scale / track) ** 2
                             + 0.5 * self._wobble_var(), odometric, -odometric)

    def _test_sides(self, yaw: HeadingChange, s_yaw: float) -> None:
        """Are the modules on the sides configured? Wald's sequential probability ratio test on
        the heading-change row: with the sides swapped the odometric change has the other sign,
        so its innovation would be z + 2 odometric. Each row adds log N(z; 0, S) - log N(z +
        2 odometric; 0, S), S the row's innovation variance; the test decides at +-log(1 /
        `SIDES_FALSE_ALARM`). Only turns carry evidence (on a straight road both hypotheses
        predict no change); a row the gate would reject under both (a wheel slipping) carries
        none. Swapped: status "fault", reason ``sides_swapped``, and no more axle
        updates (with the wrong geometry they pull both wheels off); the centre is still the
        combination of the two wheels, whose implied centres then lie a track off either way."""
        if self.sides_verdict or not s_yaw > 0.0:
            return
        other = _wrap(yaw.z + 2.0 * yaw.odometric)
        gate = chi2_threshold(1, self.wheels["right"].core.config.gate_probability)
        if min(yaw.z, other, key=abs) ** 2 > gate * s_yaw:
            return  # an outlier either way (a wheel slipping in the turn): no evidence
        self.sides_llr += (other * other - yaw.z * yaw.z) / (2.0 * s_yaw)
        bound = math.log(1.0 / SIDES_FALSE_ALARM)
        if self.sides_llr >= bound:
            self.sides_verdict = "configured"
        elif self.sides_llr <= -bound:
            self.sides_verdict = "swapped"
            self.counters["sides_swapped"] = 1
            self._sides_at = self._odometer()[0]

    def sides_problem(self) -> str | None:
        """Why the fusion stopped at the sides test (`_test_sides`); None while it has not."""
        if self.sides_verdict != "swapped":
            return None
        return (f"sides_swapped at t={self._sides_at:.1f} s: in the turns the wheels' distance "
                f"difference turned the vehicle the other way from the gyros (log likelihood "
                f"ratio {self.sides_llr:.1f}, bound -{math.log(1.0 / SIDES_FALSE_ALARM):.1f}); "
                "the axle constraint stopped there: check which module is on the left wheel "
                "and which on the right")

    def _constrain(self) -> None:
        """The vertical row on its own (gated, never forced: the cores' heights are their least
        certain and most often overconfident states, docs/filter.md), then the horizontal rows,
        the heading equality and the heading change together (gated; forced in after
        `max_rejections_in_row` rejections, as a core's own updates)."""
        self._absorb_cross()
        if self.sides_verdict == "swapped":
            return
        z, H, R = self.measurement()
        self._update(z[2:3], H[2:3], R[2:3, 2:3], None, force_after=False)
        z, H, R = self.measurement()
        rows = [0, 1, 3]
        if self._update(z[rows], H[rows], R[np.ix_(rows, rows)], self.heading_change(),
                        force_after=True):
            mean, row, _ = self._epoch_heading()  # the next heading change starts here
            joint = self._joint()
            self._clone = (mean, joint @ row, float(row @ joint @ row))
            self._clone_tau = float(row @ self._tau)
            t_star, travelled = self._odometer()
            for s in SIDES:
                self._dist_prev[s] = travelled[s]
                self._epoch_prev[s] = t_star
                self._speed_prev[s] = self.wheels[s].core.speed_mps
        for s in SIDES:
            self._standstill[s] = self.wheels[s].core.counters["standstill_updates"]

    def _update(self, z: np.ndarray, H: np.ndarray, R: np.ndarray,
                yaw: HeadingChange | None, force_after: bool) -> bool:
        """One gated update of the joint state (augmented by the cloned heading while there is
        one, with the heading-change row ``yaw`` if given); True if applied."""
        n = 2 * self._na
        P = self._joint()
        if self._clone is not None:
            _, c, var = self._clone
            Pa = np.empty((n + 1, n + 1))
            Pa[:n, :n] = P
            Pa[:n, n] = Pa[n, :n] = c
            Pa[n, n] = var
            P = Pa
            H = np.column_stack([H, np.zeros(len(z))])
            if yaw is not None:
                H = np.vstack([H, yaw.h])
                z = np.append(z, yaw.z)
                R = np.diag(np.append(np.diag(R), yaw.var))
        t = len(P)  # the track error tau, last: only the heading-change row sees it
        if self._tau_var > 0.0:
            Pa = np.empty((t + 1, t + 1))
            Pa[:t, :t] = P
            Pa[:n, t] = Pa[t, :n] = self._tau
            if t > n:
                Pa[n, t] = Pa[t, n] = self._clone_tau
            Pa[t, t] = self._tau_var
            P = Pa
            col = np.zeros(len(z))
            if yaw is not None:
                col[-1] = yaw.h_tau
            H = np.column_stack([H, col])
        PHt = P @ H.T
        S = H @ PHt + R
        if yaw is not None:
            self._test_sides(yaw, float(S[-1, -1]))
            if self.sides_verdict == "swapped":
                return False
        cfg = self.wheels["right"].core.config
        try:
            s_inv = np.linalg.inv(S)
        except np.linalg.LinAlgError:
            self.counters["constraint_rejected"] += 1
            return False
        d2 = float(z @ s_inv @ z)
        limit = cfg.max_rejections_in_row
        if not d2 <= chi2_threshold(len(z), cfg.gate_probability):
            if not (force_after and limit and self._rejected_in_row >= limit
                    and math.isfinite(d2)):
                self.counters["constraint_rejected"] += 1
                if force_after:
                    self._rejected_in_row += 1
                return False
            self.counters["constraint_forced"] += 1
        elif force_after:
            self._rejected_in_row = 0
        K = PHt @ s_inv
        if not self.axle.estimate_radius:  # the radius errors only considered, as by one wheel
            K[self._n] = 0.0
            K[self._na + self._n] = 0.0
        if self._tau_var > 0.0:
            K[t] = 0.0  # considered: its uncertainty enters the gain, it is never corrected
        dx = K @ z
        ikh = np.eye(len(P)) - K @ H
        P = ikh @ P @ ikh.T + K @ R @ K.T
        P = 0.5 * (P + P.T)
        self._store(P[:n, :n])
        if self._clone is not None:
            self._clone = (self._clone[0], P[:n, n].copy(), float(P[n, n]))
        if self._tau_var > 0.0:
            self._tau = P[:n, t].copy()
            if t > n:
                self._clone_tau = float(P[n, t])
        for i, s in enumerate(SIDES):
            core = self.wheels[s].core
            _correct(core, dx[i * self._na:i * self._na + self._n])
            k = float(dx[i * self._na + self._n])
            if k and core.ekf.k_var:  # the true radius is r (1 + k); its error starts anew
                core.set_wheel_radius(core.config.wheel_radius_m * (1.0 + k))
        self.counters["constraint_updates"] += 1
        return True

    # -- output ------------------------------------------------------------------------------

    def _centres(self) -> dict[str, tuple[np.ndarray, np.ndarray, float, np.ndarray]]:
        """Per navigating wheel: the axle centre it implies (n), the Jacobian of that on its
        error state (3 x 44), its vehicle heading (rad) and the heading's Jacobian (44)."""
        out = {}
        half = 0.5 * self.axle.track_width_m
        for i, (s, w) in enumerate(self.wheels.items()):
            if w.core.nav is None or s in self._lost:
                continue
            g = _geometry(w.core)
            lat = np.array([-math.sin(g.heading), math.cos(g.heading), 0.0])
            dlat = np.array([-math.cos(g.heading), -math.sin(g.heading), 0.0])
            centre = g.centre - w.sign * half * lat
            J = np.zeros((3, 2 * self._na))
            o = i * self._na
            J[:, o + POS:o + POS + 3] = np.eye(3)
            J[:, o + ATT:o + ATT + 3] = skew(g.arm)
            J[:, o + ATT:o + ATT + 3] -= w.sign * half * np.outer(dlat, g.heading_row)
            jh = np.zeros(2 * self._na)
            jh[o + ATT:o + ATT + 3] = g.heading_row
            out[s] = (centre, J, g.heading, jh)
        return out

    def centre_estimate(self) -> tuple[np.ndarray, np.ndarray, float, float, float] | None:
        """The axle centre (n), its 3 x 3 covariance, the vehicle heading (rad), its variance
        and the left wheel's weight; None before a wheel navigates.

        The two wheels' implied centres are one quantity seen twice with correlated errors
        (after the axle update strongly so): the weight w of the left minimises the horizontal
        variance of w c_L + (1 - w) c_R under the joint covariance, w = tr(B - C) / tr(A + B -
        2 C) with A, B their horizontal covariances and C the cross-covariance (the scalar best
        linear unbiased combination; with C = 0 the inverse-variance weights), kept within
        [0, 1] so that the published centre never lies beyond either wheel's."""
        c = self._centres()
        if not c:
            return None
        P = self._joint()
        if len(c) == 2:
            ja, jb = c["left"][1][:2], c["right"][1][:2]
            pa, pb = ja @ P, jb @ P
            tr_a = float(np.einsum("ij,ij->", pa, ja))
            tr_b = float(np.einsum("ij,ij->", pb, jb))
            tr_c = float(np.einsum("ij,ij->", pa, jb))
            den = tr_a + tr_b - 2.0 * tr_c
            wl = min(max((tr_b - tr_c) / den, 0.0), 1.0) if den > 1e-12 else 0.5
        else:
            wl = 1.0 if "left" in c else 0.0
        w = {"left": wl, "right": 1.0 - wl}
        centre = np.sum([w[s] * v[0] for s, v in c.items()], axis=0)
        jc = np.sum([w[s] * v[1] for s, v in c.items()], axis=0)
        jh = np.sum([w[s] * v[3] for s, v in c.items()], axis=0)
        h = {s: v[2] for s, v in c.items()}
        if len(h) == 2:
            heading = h["right"] + wl * _wrap(h["left"] - h["right"])
        else:
            heading = next(iter(h.values()))
        return centre, jc @ P @ jc.T, heading, float(jh @ P @ jh), wl

    def _note(self, t: float) -> None:
        est = self.centre_estimate()
        if est is None or not self.record:
            return
        _, cov, _, var_h, wl = est
        sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
        self._fused.append((t, wl, float(sd[0]), float(sd[1]), float(sd[2]),
                            math.sqrt(max(var_h, 0.0)) / DEG))

    def _set_status(self) -> None:
        states = {s: w.core.status for s, w in self.wheels.items()}
        if all(v == FilterStatus.ALIGNING for v in states.values()):
            self.status, self.status_reason = FilterStatus.ALIGNING, ""
            return
        if self.sides_verdict == "swapped":
            self.status, self.status_reason = FilterStatus.FAULT, "sides_swapped"
            return
        reasons = sorted(f"module_lost:{s}" for s in self._lost)
        reasons += sorted(f"{s}:{w.core.status_reason or w.core.status.value}"
                          for s, w in self.wheels.items()
                          if s not in self._lost and w.core.status != FilterStatus.NAVIGATING)
        if self._rejected_in_row >= 2:
            reasons.append("constraint_rejected")
        if any(v == FilterStatus.FAULT for v in states.values()) and len(self._lost) == 0 \
                and all(v == FilterStatus.FAULT for v in states.values()):
            self.status = FilterStatus.FAULT
        else:
            self.status = FilterStatus.DEGRADED if reasons else FilterStatus.NAVIGATING
        self.status_reason = ",".join(reasons) if self.status != FilterStatus.NAVIGATING else ""

    def trajectory(self) -> Trajectory:
        """The axle centre's trajectory (``record=True``) on the union of both wheels' sample
        times: each wheel's recorded centre track mapped to the axle centre, combined with the
        weights and sigma of the latest fusion epoch; where one wheel has no samples (lost, or
        not yet navigating) the other alone."""
        tracks = {s: w.core.trajectory() for s, w in self.wheels.items()}
        before = {s: c.trajectory() for s, c in self._retired.items()}
        gap = max(w.core.config.max_gap_s for w in self.wheels.values())
        t = np.unique(np.concatenate([tr.t_s for tr in [*tracks.values(), *before.values()]]))
        half = 0.5 * self.axle.track_width_m
        est = {}
        for s, tr in tracks.items():
            est[s] = axle_centre_track(tr, t, self.wheels[s].sign * half, gap)
            if s in self._valid_from:  # started late: its own track from where it took over
                est[s]["ok"] &= t >= self._valid_from[s]
            if s in before:  # lost and back: the old core until the loss, the new one after
                old = axle_centre_track(before[s], t, self.wheels[s].sign * half, gap)
                old["ok"] &= t <= self._lost_at[s]
                since = self._rejoined.get(s, math.inf)
                est[s]["ok"] &= t >= since
                use_old = ~est[s]["ok"] & old["ok"]
                est[s]["core"] = use_old.astype(float)  # which core's odometer (1: the old)
                for key, value in old.items():
                    if key == "std":
                        est[s][key] = np.where(use_old[:, None], value, est[s][key])
                    elif key != "ok":
                        est[s][key] = np.where(use_old, value, est[s][key])
                est[s]["ok"] = est[s]["ok"] | use_old
        fused = np.array(self._fused) if self._fused else np.empty((0, 6))
        k = np.searchsorted(fused[:, 0], t, side="right") - 1 if len(fused) else None
        wl = np.full(len(t), 0.5) if k is None else np.where(k >= 0, fused[np.maximum(k, 0), 1],
                                                             0.5)
        for s, since in self._lost_at.items():
            est[s]["ok"] &= (t <= since) | (t >= self._rejoined.get(s, math.inf))
        ok_l, ok_r = est["left"]["ok"], est["right"]["ok"]
        wl = np.where(ok_l & ~ok_r, 1.0, np.where(ok_r & ~ok_l, 0.0, wl))
        cols = {}
        for key in ("north", "east", "down", "speed", "roll"):
            a, b = np.nan_to_num(est["left"][key]), np.nan_to_num(est["right"][key])
            cols[key] = wl * a + (1.0 - wl) * b
        cols["distance"] = centre_distance(
            [(e["distance"], e["speed"], np.radians(e["heading"]), e["ok"],
              e.get("core", np.zeros(len(t))), self.wheels[s].sign * half)
             for s, e in est.items()])
        hl, hr = np.nan_to_num(est["left"]["heading"]), np.nan_to_num(est["right"]["heading"])
        heading = _wrap_deg(hr + wl * _wrap_deg(hl - hr))
        std = np.empty((len(t), 4))
        for i in range(4):
            own = np.where(wl >= 0.5, est["left"]["std"][:, i], est["right"]["std"][:, i])
            std[:, i] = own if k is None else np.where(
                (k >= 0) & ok_l & ok_r, fused[np.maximum(k, 0), 2 + i], own)
        keep = ok_l | ok_r
        return Trajectory.from_array(
            np.column_stack([t, cols["north"], cols["east"], cols["down"], cols["roll"],
                             np.zeros(len(t)), heading, cols["speed"], cols["distance"]])[keep],
            std[keep])

    # -- incremental input (the live daemon: wheelinsd.daemon.vehicle) -------------------------

    def advance(self, side: str, rows: np.ndarray) -> None:
        """Feed one wheel's (N, 7) samples, none later than the event being built; the event
        ends with `settle`. `run` is `advance` of both wheels up to each event time and `settle`
        at it, so feeding the same events incrementally gives the same bits."""
        if len(rows):
            self._feed(side, np.asarray(rows, dtype=float))

    def settle(self, t_event: float) -> None:
        """End the event at ``t_event``: loss and rejoin of modules, and the axle constraint once
        both wheels had an epoch (what `run` does after each event)."""
        self._after_feed(t_event, max(w.core.config.max_gap_s for w in self.wheels.values()))

    def configure(self, side: str, config: FilterConfig) -> None:
        """Build ``side``'s core anew with ``config`` (the daemon: what a module's DeviceInfo
        states, `imu_sample`); only before any of its samples was fed, so nothing is lost."""
        w = self.wheels[side]
        if w.last_t is not None or w.core.counters["samples"] or side in self._dropped:
            raise ValueError(f"the {side} wheel has been fed: its core cannot be rebuilt")
        if config.model != w.core.config.model:
            raise ValueError(f"both wheels must use the same model, got {config.model!r}")
        w.core = FilterCore(config, record=self.record, kernel=self.kernel)
        w.core.ekf.track_cross()


@dataclass
class _Geometry:
    t: float
    centre: np.ndarray  # wheel centre in n
    velocity: np.ndarray  # its velocity in n
    arm: np.ndarray  # C_b^n l (the lever arm in n)
    heading: float  # vehicle heading (rad)
    heading_row: np.ndarray  # d heading / d phi (3)


def _attempts(core: FilterCore) -> tuple[int, int]:
    """A core's update attempts (accepted and rejected, one per epoch) and standstill updates."""
    c = core.counters
    return c["updates"] + c["rejected_updates"], c["standstill_updates"]


def _geometry(core: FilterCore) -> _Geometry:
    nav = core.nav
    assert nav is not None  # navigating
    c = np.array(nav.dcm_rows())
    lever = core.wheel.lever
    w = np.array(nav.rate)
    arm = c @ lever
    y = c @ core.wheel.axle
    rho2 = float(y[0] ** 2 + y[1] ** 2)
    sy = skew(y)  # d y = y x phi
    row = (y[0] * sy[1] - y[1] * sy[0]) / rho2
    heading = math.atan2(float(y[1]), float(y[0])) - 0.5 * math.pi
    return _Geometry(nav.t, np.array(nav.position) + arm,
                     np.array(nav.velocity) + c @ np.cross(w, lever), arm,
                     _wrap(heading), row)


def _correct(core: FilterCore, dx: np.ndarray) -> None:
    """Feed a constraint's error estimate back into a core, as its own updates are (the
    latest corrected rates and specific force are refreshed from the raw values they came
    from), and shift its displacement model's reference by the same correction."""
    nav = core.nav
    assert nav is not None  # navigating
    s = nav.state
    bg, kg, ba, ka = (np.array(nav.correction[i:i + 3]) for i in (0, 3, 6, 9))
    c = np.array(nav.dcm_rows())
    f_b = c.T @ np.array(s[STATE_FN:STATE_FN + 3])
    raw_w = np.array(nav.rate) / kg + bg
    raw_w2 = np.array(s[STATE_W2:STATE_W2 + 3]) / kg + bg
    raw_f = f_b / ka + ba
    rows = np.array([[s[0], *raw_w2, *raw_f], [s[0], *raw_w, *raw_f]])
    before = np.array(nav.position) + c @ core.wheel.lever
    arm_before = c @ core.wheel.lever
    nav.correct(dx, rows)
    c_new = np.array(nav.dcm_rows())
    arm_after = c_new @ core.wheel.lever
    after = np.array(nav.position) + arm_after
    core.model.shift(after - before, arm_after - arm_before)


def axle_centre_track(tr: Trajectory, t: np.ndarray, offset: float, gap: float
                       ) -> dict[str, np.ndarray]:
    """A wheel's recorded track interpolated onto ``t`` and moved to the axle centre (its own
    centre minus ``offset`` along its lateral axis); ``ok`` where its samples bracket the time
    within ``gap``."""
    src = tr.t_s
    out: dict[str, np.ndarray] = {}
    if len(src) < 2:
        out["ok"] = np.zeros(len(t), dtype=bool)
        for key in ("north", "east", "down", "speed", "distance", "roll", "heading"):
            out[key] = np.full(len(t), np.nan)
        out["std"] = np.full((len(t), 4), np.nan)
        return out
    j = np.clip(np.searchsorted(src, t, side="left"), 1, len(src) - 1)
    ok = (t >= src[0]) & (t <= src[-1]) & ((src[j] - src[j - 1]) <= gap + 1e-9)
    ok |= np.isin(t, src)
    heading = np.radians(tr.heading_deg)
    hu = np.unwrap(heading)
    h = np.interp(t, src, hu)
    lat_n, lat_e = -np.sin(h), np.cos(h)
    out["ok"] = ok
    out["north"] = np.interp(t, src, tr.north_m) - offset * lat_n
    out["east"] = np.interp(t, src, tr.east_m) - offset * lat_e
    out["down"] = np.interp(t, src, tr.down_m)
    out["speed"] = np.interp(t, src, tr.speed_mps)
    out["distance"] = np.interp(t, src, tr.distance_m)
    out["roll"] = np.interp(t, src, tr.roll_deg)
    out["heading"] = _wrap_deg(np.degrees(h))
    out["std"] = np.column_stack([np.interp(t, src, tr.std[n]) if n in tr.std
                                  else np.full(len(t), np.nan) for n in STD_COLUMNS])
    return out


def centre_step(arcs: Sequence[tuple[float, float, float, float]]) -> float:
    """The axle centre's travelled distance over one step from the (odometer arc, speed,
    heading change, lateral offset + right) of each wheel that covers it: `_centre_steps` of
    one step (the live pose's)."""
    if not arcs:
        return 0.0
    return float(_centre_steps([
        (np.ones(1, dtype=bool), np.array([math.copysign(arc, speed)]), np.array([turn]),
         offset) for arc, speed, turn, offset in arcs])[0])


WheelTrack = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]
"""A wheel's (odometer m, speed m/s, heading rad, ok, core, lateral offset m) on a time grid."""


def centre_distance(wheels: Sequence[WheelTrack]) -> np.ndarray:
    """`_centre_steps` summed on a common time grid, from each wheel's (odometer, speed,
    heading rad, ok, core, offset) there; a wheel counts over a step where it is ``ok`` at both
    ends on the same ``core`` (a new core's odometer starts again at 0)."""
    steps = []
    for dist, speed, heading, ok, core, offset in wheels:
        valid = ok[1:] & ok[:-1] & (core[1:] == core[:-1])
        signed = np.copysign(np.diff(np.nan_to_num(dist)), np.nan_to_num(speed[1:]))
        steps.append((valid, signed, np.diff(heading), offset))
    if not steps:
        return np.zeros(0)
    return np.concatenate([[0.0], np.cumsum(_centre_steps(steps))])


def _centre_steps(wheels: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray, float]]
                  ) -> np.ndarray:
    """Per step, the axle centre's travelled distance from each wheel's (covers the step,
    its odometer's arc signed by its speed, heading change, lateral offset + right). A rigid
    axle's centre moves by the mean of its two wheels' signed arcs (a pivot, the wheels turning
    opposite ways, moves it by nothing, where the mean of the odometers would count each
    wheel's arc); with one wheel, by its arc plus its offset times the heading change, s_c =
    s_w + d dpsi (the inner wheel of a turn travels less). The heading change enters only then:
    with two wheels a correction of one wheel's heading (the axle taking a wheel over) would
    count as travel. A step no wheel covers adds nothing."""
    both = np.all([v for v, _, _, _ in wheels], axis=0)
    mean = np.abs(sum(np.where(v, a, 0.0) for v, a, _, _ in wheels)) / len(wheels)
    alone = np.abs(sum(np.where(v, a + d * _wrap(t), 0.0) for v, a, t, d in wheels))
    return np.where(both, mean, np.where(np.any([v for v, _, _, _ in wheels], axis=0), alone,
                                         0.0))


def _wrap(a: Any) -> Any:
    """An angle (rad; a float or an array) wrapped to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _wrap_deg(a: np.ndarray) -> np.ndarray:
    out: np.ndarray = (a + 180.0) % 360.0 - 180.0
    return out
