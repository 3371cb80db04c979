"""FilterCore: the synchronous, deterministic filter (no I/O): one step per IMU sample.

Per sample only the scalar mechanization runs (`mechanization.propagate`), logging the attitude,
position and velocity. Every ``update_interval_s`` of device time (an *epoch*) the logs are turned
into numpy arrays once: the covariance is propagated over the interval (chained sub-interval
transition matrices), standstill is tested, one measurement update (the configured model with
NHC, or zero velocity + zero rate at standstill) is gated and fed back. `run` cuts its input at
the same epochs as N calls of `step`, so both give the same bits.

The parts (docs/filter.md, "Code map"): `Aligner` (alignment.py) until navigation starts, then a
`NavState` (navstate.py); the measurement model from the registry (measurements/) by the
`model` key, the standstill update at rest; `ErrorStateEKF` (ekf.py) with its `UpdateGate`
(gate.py); layouts named in layout.py. This class schedules the epochs, bridges gaps, keeps the
status and the output.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from wheelinsd.core import kernels
from wheelinsd.core.alignment import Aligner, Alignment
from wheelinsd.core.attitude import cross, mat_vec
from wheelinsd.core.config import FilterConfig
from wheelinsd.core.ekf import ErrorStateEKF, interval_sums, spin_terms
from wheelinsd.core.epocharrays import (
    EpochArrays,
    epoch_arrays,
    epoch_arrays_compiled,
)
from wheelinsd.core.interval import MeanToPoint
from wheelinsd.core.layout import (
    ATT,
    BG,
    CORRECTED_GYRO,
    GYRO_MISALIGNMENT,
    LOG_LEN,
    LOG_POS,
    LOG_POS_VEL_TAIL,
    N_STATES,
    OUT_LEN,
    OUT_POSE,
    OUT_STD,
    POS,
    POSITION,
    SAMPLE_LEN,
    SAMPLE_T,
    SENSOR_GYRO_BIAS,
    SG,
    VEL,
    VELOCITY,
)
from wheelinsd.core.measurements import (
    Epoch,
    MeasurementModel,
    Update,
    misalignment_columns,
    model_class,
)
from wheelinsd.core.mechanization import prefers_arrays, propagate
from wheelinsd.core.models import Wheel, spin_axis, vehicle_frame, wheel_speed
from wheelinsd.core.navstate import NavState
from wheelinsd.core.pose import VehiclePose
from wheelinsd.schema.counters import CoreCounters, zeroed
from wheelinsd.schema.status import FilterStatus
from wheelinsd.trajectory import Trajectory
from wheelinsd.units import DEG

_BG_SG = np.r_[BG : BG + 3, SG : SG + 3]  # the gyro bias and scale error states
_PoseTerms = tuple[float, float, float, float, tuple[float, float, float], float, float, float]
DEGRADED_S = 2.0  # "degraded" lasts at least this long after a gap or a forced update
ALIGN_MIN_ROWS = 10
"""While aligning, an epoch of fewer samples is not judged but joined to the next: the
standstill test and the batch-means standard error of the gyro bias (`alignment.py`) need a
window of several samples (at `update_interval_s` 0.005 s one sample an epoch had aligned on two
samples with an infinite bias sigma, and the covariance turned NaN)."""
SUSPECT_REJECTIONS = 2  # this many rejections in a row: the covariance may no longer hold


class FilterCore:
    """Wheel-INS filter core; see the module docstring and docs/filter.md."""

    def __init__(self, config: FilterConfig | None = None, record: bool = False,
                 kernel: str | None = None) -> None:
        cfg = config or FilterConfig()
        self.config = cfg
        self.kernel = None if kernel is None else kernels.choice(kernel)
        """This core's strapdown kernel (`kernels.choice`); None: ``WHEELINSD_KERNEL``'s."""
        self.wheel = Wheel.from_config(cfg)
        self._axle = self.wheel.axle
        self.ekf = ErrorStateEKF(cfg, self._axle)
        self._spin = spin_axis(self._axle)
        self._misaligned = self.ekf.n != N_STATES  # the gyro misalignment is estimated
        self._lever = self.wheel.lever
        self._axle_f = self.wheel.axle_f
        self._lever_f = self.wheel.lever_f
        self.model: MeasurementModel = model_class(cfg.model)(cfg, self.wheel)
        self.standstill: MeasurementModel = model_class("standstill")(cfg, self.wheel)
        self._moments = bool(getattr(self.model, "wants_moments", False))
        self.aligner = Aligner(cfg, self._axle)
        self.nav: NavState | None = None  # from the alignment on
        self._rows: list[np.ndarray | list[float]] = []  # raw rows since the last epoch
        self._odometer: _PendingOdometer | None = None  # `odometer_m`'s sums of those rows
        self._log: list[np.ndarray | list[float]] = []  # the strapdown's log since the epoch
        self._next_epoch = math.inf
        self._last_t: float | None = None
        self._sample_dt = math.nan  # interval before the newest sample (its gyro noise)
        self._epoch_t = 0.0
        self._distance = 0.0
        self._speed = 0.0
        self._degraded: dict[str, float] = {}  # reason -> earliest device time it may clear
        self._fault = False
        self.status = FilterStatus.ALIGNING
        self.counters: CoreCounters = zeroed(CoreCounters)
        self.record = record
        self._means = MeanToPoint(cfg.max_gap_s) if cfg.imu_sample == "mean" else None
        self._out: list[np.ndarray] = []
        self._emitted = 0
        self._fast = False  # inside `run` with the compiled kernels: epochs use them too
        self._pose_p = self.ekf.P  # the P that `_pose_terms` were read from
        self._pose_terms = self._covariance_terms(self._pose_p)

    # -- input -------------------------------------------------------------------------------

    def step(self, t_s: float, gx: float, gy: float, gz: float,
             ax: float, ay: float, az: float) -> None:
        """One IMU sample: board frame b, SI units, device clock (s)."""
        row = [float(t_s), float(gx), float(gy), float(gz), float(ax), float(ay), float(az)]
        last = self._last_t if self._means is None else self._means.last_t
        # a sum of the values is finite only if all of them are (nan and inf propagate); one
        # that overflows to inf from finite values is decided by the test of each value
        if ((not math.isfinite(sum(row)) and not all(math.isfinite(v) for v in row))
                or (last is not None and not row[0] > last)):
            self.counters["invalid_samples"] += 1
            return
        if self._means is not None:
            point = self._means.push(row)
            if point is None:
                return
            row = point
        self._point(row)

    def finish(self) -> None:
        """End of the input (a file's end): process what the interval-mean converter still
        holds (`imu_sample = "mean"` runs two samples late), its last point values from
        one-sided stencils. Nothing to do for point samples; more samples may follow."""
        if self._means is not None:
            for row in self._means.flush():
                self._point(row)

    def _point(self, row: list[float]) -> None:
        """One checked point sample: bridged after a gap, else integrated; the epoch when due."""
        if self._last_t is not None and row[0] - self._last_t > self.config.max_gap_s:
            self._bridge(row)
        else:
            self._ingest([row])
        if row[0] >= self._next_epoch:
            self._epoch()

    def run(self, samples: np.ndarray) -> None:
        """Process an (N, 7) array [t, gyro xyz, accel xyz]; identical to N calls of `step`."""
        arr = np.asarray(samples, dtype=float)
        if arr.ndim != 2 or arr.shape[1] != SAMPLE_LEN:
            raise ValueError(f"samples must be an (N, {SAMPLE_LEN}) array, got shape {arr.shape}")
        finite = np.all(np.isfinite(arr), axis=1)
        t = np.where(finite, arr[:, SAMPLE_T], -np.inf)
        last = self._last_t if self._means is None else self._means.last_t
        start = -np.inf if last is None else last
        before = np.maximum.accumulate(np.concatenate([[start], t[:-1]]))
        valid = finite & (t > before)
        self.counters["invalid_samples"] += int(len(arr) - valid.sum())
        good = arr[valid]
        if self._means is not None:
            good = self._means.run(good)
        # With the kernel the blocks stay arrays: no Python list per row (0.35 us a sample,
        # and full garbage collections set off by the many small lists).
        fast = prefers_arrays(self.kernel)
        rows = None if fast else good.tolist()
        self._fast = fast
        try:
            self._run(good, rows)
        finally:
            self._fast = False

    def _run(self, good: np.ndarray, rows: list[list[float]] | None) -> None:
        """`run`'s loop over the valid rows (``rows``: the same as lists, or None)."""
        ts = good[:, SAMPLE_T]
        n = len(good)
        i = 0
        if n and self._last_t is None:
            self._ingest(None if rows is None else rows[:1], good[:1])
            i = 1
        gaps = (np.flatnonzero(np.diff(ts) > self.config.max_gap_s) + 1).tolist() + [n]
        g = 0
        while i < n:
            while gaps[g] < i:
                g += 1
            if gaps[g] == i:
                row = good[i].tolist() if rows is None else rows[i]
                self._bridge(row)
                if row[0] >= self._next_epoch:
                    self._epoch()
                i += 1
                continue
            j = max(int(np.searchsorted(ts, self._next_epoch, side="left")), i)
            end = gaps[g] if j >= gaps[g] else j + 1
            self._ingest(None if rows is None else rows[i:end], good[i:end])
            if end == j + 1:
                self._epoch()
            i = end

    def _bridge(self, row: list[float]) -> None:
        """Integrate the first sample after a gap: the attitude by the same rule (exact for a
        steady spin about the axle), then the wheel centre moved at its last velocity (the
        rotating lever-arm acceleration cannot be integrated from two samples so far apart)."""
        nav = self.nav
        if nav is None:
            self._ingest([row])
            return
        dt = row[SAMPLE_T] - nav.t
        lever = self._lever_f
        c_old = nav.dcm_rows()
        rot = mat_vec(c_old, cross(nav.rate, lever))
        arm = mat_vec(c_old, lever)
        v, r = nav.velocity, nav.position
        v_wc = [v[i] + rot[i] for i in range(3)]
        wc = [r[i] + arm[i] + v_wc[i] * dt for i in range(3)]
        self._ingest([row])
        c_new = nav.dcm_rows()
        rot = mat_vec(c_new, cross(nav.rate, lever))
        arm = mat_vec(c_new, lever)
        nav.set_position_velocity([wc[i] - arm[i] for i in range(3)],
                                  [v_wc[i] - rot[i] for i in range(3)])
        last = self._log[-1]
        assert isinstance(last, list)  # one row through the Python loop
        last[LOG_POS_VEL_TAIL:] = nav.position + nav.velocity

    def _ingest(self, block: list[list[float]] | None, array: np.ndarray | None = None) -> None:
        """Keep the raw rows for the epoch (``array``: the same rows as an array, kept as it
        is; ``block`` None: only the array, as `run` gives it with the kernel) and integrate
        them."""
        if block is None:
            assert array is not None
            count = len(array)
            t = array[:, SAMPLE_T]
            first, last_t = float(t[0]), float(t[-1])
            before = float(t[-2]) if count > 1 else self._last_t
        else:
            first, last_t = block[0][SAMPLE_T], block[-1][SAMPLE_T]
            before = block[-2][SAMPLE_T] if len(block) > 1 else self._last_t
            count = len(block)
        nav = self.nav
        if nav is not None and self._misaligned and nav.misalignment.any():
            if array is not None:  # the rows are kept unmixed: every later use sees them so
                array = nav.unmix(array)
            if block is not None:
                block = nav.unmix(np.array(block)).tolist()
        if self._last_t is None:
            self._next_epoch = first + self.config.update_interval_s
            self._epoch_t = first
        self._sample_dt = last_t - before if before is not None else math.nan
        self._last_t = last_t
        self.counters["samples"] += count
        parts = self._rows
        if array is not None:
            parts.append(array)
        else:
            assert block is not None
            flat = parts[-1] if parts else None
            if not isinstance(flat, list):
                flat = []
                parts.append(flat)
            for row in block:
                flat.extend(row)
        if self.nav is not None:
            self._integrate(block, array)

    def _integrate(self, block: list[list[float]] | None, array: np.ndarray | None) -> None:
        """The strapdown over these rows, its log kept: an array the compiled kernel writes
        for a long enough array block (`kernels.MIN_ROWS`), else the Python loop's floats."""
        nav = self.nav
        assert nav is not None
        logs = self._log
        if array is not None and len(array) >= kernels.MIN_ROWS and prefers_arrays(self.kernel):
            log = np.empty((len(array), LOG_LEN))
            propagate(nav.state, array, nav.correction, self.config.gravity, log, self.kernel)
            logs.append(log)
            return
        flat = logs[-1] if logs else None
        if not isinstance(flat, list):
            flat = []
            logs.append(flat)
        if block is None:
            assert array is not None
            block = array.tolist()
        propagate(nav.state, block, nav.correction, self.config.gravity, flat)

    def _pending_rows(self) -> np.ndarray:
        """The raw rows since the last epoch as one (k, 7) array."""
        arrays = [p if not isinstance(p, list)
                  else np.fromiter(p, float, len(p)).reshape(-1, SAMPLE_LEN) for p in self._rows]
        return arrays[0] if len(arrays) == 1 else np.concatenate(arrays)

    def _pending_count(self) -> int:
        """The number of raw rows since the last epoch."""
        return sum(len(p) // SAMPLE_LEN if isinstance(p, list) else len(p) for p in self._rows)

    def _pending_log(self) -> np.ndarray:
        """The strapdown's log since the last epoch as one (k, LOG_LEN) array."""
        arrays = [p if not isinstance(p, list)
                  else np.fromiter(p, float, len(p)).reshape(-1, LOG_LEN) for p in self._log]
        if not arrays:
            return np.empty((0, LOG_LEN))
        return arrays[0] if len(arrays) == 1 else np.concatenate(arrays)

    # -- epochs ------------------------------------------------------------------------------

    def _epoch(self) -> None:
        t = self._last_t
        assert t is not None  # an epoch follows a sample
        if self.nav is None:
            if self._pending_count() >= ALIGN_MIN_ROWS:
                self._align_epoch()
        else:
            self._nav_epoch()
        self._next_epoch += self.config.update_interval_s
        if self._next_epoch <= t:
            self._next_epoch = t + self.config.update_interval_s

    def _align_epoch(self) -> None:
        rows = self._pending_rows()
        self._rows = []
        alignment = self.aligner.window(rows)
        if alignment is None or not len(alignment.after):
            self._emit_aligning(rows)
            self._epoch_t = rows[-1, SAMPLE_T]
        if alignment is not None:
            self._align(alignment)

    def alignment_problem(self) -> str | None:
        """Why the core is still aligning, when no window so far was static; else None."""
        return self.aligner.problem() if self.status == FilterStatus.ALIGNING else None

    def _align(self, alignment: Alignment) -> None:
        """Roll, pitch and gyro bias from the static data; heading and position configured."""
        cfg = self.config
        c_bn = alignment.c_bn
        last = alignment.last
        wc = np.array(cfg.initial_position_m, dtype=float)
        self.nav = NavState.aligned(last, alignment.gyro_bias, c_bn, wc - c_bn @ self._lever,
                                    self._spin)
        # What the static data determined: roll/pitch from the standard error of its mean
        # specific force, the gyro bias from that of its mean rate.
        self.ekf.start(alignment.tilt_std(), alignment.gyro_bias_std())
        self.model.start(wc, c_bn @ self._lever)
        self._epoch_t = last[SAMPLE_T]
        self.status = FilterStatus.NAVIGATING
        after = alignment.after
        if len(after):
            self._rows = [after]
            self._integrate(None, after)
            self._nav_epoch()

    def _nav_epoch(self) -> None:
        cfg = self.config
        nav = self.nav
        assert nav is not None  # navigating
        rows = self._pending_rows()
        log = self._pending_log()
        self._rows = []
        self._log = []
        t = rows[:, SAMPLE_T]
        kernel = kernels.epoch_kernel(self.kernel) if self._fast else None
        args = (rows, log, self._epoch_t, nav.bias6, nav.scale6, self._axle,
                cfg.wheel_radius_m, cfg.propagation_samples, self._speed, self._distance)
        # the model's moments: from the kernel with the rest, or from numpy by the model
        # itself when it measures (not at a standstill); the same bits either way
        arrays = (epoch_arrays(*args) if kernel is None
                  else epoch_arrays_compiled(kernel, *args, moments=self._moments))
        dt, c_all, speed, sums = arrays.dt, arrays.c_all, arrays.speed, arrays.sums
        gyro = arrays.sensors[:, CORRECTED_GYRO]
        self._epoch_t = float(t[-1])
        self._emit(t, log, arrays)
        spin_sums = None
        if self._misaligned:
            spin_sums = interval_sums(spin_terms(c_all, gyro, self._spin), dt,
                                      cfg.propagation_samples)[0]
        self.ekf.propagate(sums, arrays.span, spin_sums)
        if float(dt.max()) > cfg.max_gap_s:
            self._bridge_gaps(dt[dt > cfg.max_gap_s], speed)
        c_bn = c_all[-1]
        epoch = Epoch(t, dt, gyro, c_all, speed, sums, c_bn, vehicle_frame(c_bn, self._axle),
                      np.array(nav.velocity), np.array(nav.position), arrays.moments,
                      arrays.wheel_path)
        model = self.model
        if self.aligner.is_static(rows, nav.sensor[SENSOR_GYRO_BIAS]):
            model = self.standstill
            self.counters["standstill_updates"] += 1
        update = model.measure(epoch)
        if self._misaligned:
            update = self._with_misalignment(model, epoch, update)
        gate = self.ekf.gate
        dx = self.ekf.update(update.z, update.H, update.R, h_k=update.h_k)
        if dx is None:
            self.counters["rejected_updates"] = gate.rejected
            if gate.in_row >= SUSPECT_REJECTIONS:
                self._hold("rejected_updates", 0.0)
        else:
            self.counters["updates"] += 1
            if gate.forced:
                self.counters["forced_updates"] += 1
                self._hold("forced_update", DEGRADED_S)
            else:
                self._release()
            nav.correct(dx, rows)
        if not self.ekf.healthy():
            self.counters["covariance_resets"] = self.ekf.resets
            self._fault = True
        else:
            self._fault = False
        self.model.settle(nav, float(speed[-1]))
        if self._degraded:
            self.counters["degraded_epochs"] += 1
        self.status = (FilterStatus.FAULT if self._fault else
                       FilterStatus.DEGRADED if self._degraded else FilterStatus.NAVIGATING)

    def _with_misalignment(self, model: MeasurementModel, epoch: Epoch,
                           update: Update) -> Update:
        """The update's H widened by the misalignment states' columns (the model's
        `misalignment_columns`; a model without one reads the rate at the last sample)."""
        H = np.zeros((len(update.z), self.ekf.n))
        H[:, :N_STATES] = update.H
        columns = getattr(model, "misalignment_columns", None)
        H[:, GYRO_MISALIGNMENT] = (misalignment_columns(update.H, epoch.w, self._spin)
                                   if columns is None else columns(epoch, update, self._spin))
        return update._replace(H=H)

    def _hold(self, reason: str, minimum_s: float) -> None:
        """Status "degraded" for `reason` until a later update passes the gate, and at least
        `minimum_s` of device time from now: the covariance does not describe the error
        while updates are refused, after one was forced in, or after a bridged gap."""
        self._degraded[reason] = max(self._degraded.get(reason, -math.inf),
                                     self._epoch_t + minimum_s)

    def _release(self) -> None:
        """An update passed the gate: clear every reason whose minimum time is over."""
        self._degraded = {r: t for r, t in self._degraded.items() if t > self._epoch_t}

    # -- read by a fusion of several cores (core.dual) ------------------------------------------

    @property
    def next_epoch_t(self) -> float:
        """Device time at which the next epoch closes (inf before the first sample)."""
        return self._next_epoch

    @property
    def epoch_t(self) -> float:
        """Device time of the last closed epoch's last sample."""
        return self._epoch_t

    @property
    def distance_m(self) -> float:
        """Distance travelled up to the last emitted sample."""
        return self._distance

    @property
    def speed_mps(self) -> float:
        """Wheel speed of the last emitted sample (signed)."""
        return self._speed

    def odometer_m(self, t: float) -> float:
        """The distance travelled at time ``t``: `distance_m` (at the last epoch) plus the
        samples since, by the epoch's own trapezoid of |wheel speed| (`travelled`'s; the same
        bits the next epoch's trajectory gives them), the newest speed carried on to ``t``.
        A pose between epochs, or two cores whose epochs lie samples apart, at one time."""
        if not self._rows or self.nav is None:
            return self._distance + abs(self._speed) * (t - self._epoch_t)
        odo, nav = self._odometer, self.nav
        bias, scale = nav.bias6[:3].tolist(), nav.scale6[:3].tolist()
        if odo is None or (odo.epoch_t, odo.bias, odo.scale) != (self._epoch_t, bias, scale):
            # a new epoch, or a correction from outside (`core.dual`): the next epoch sums
            # all these rows with the gyro correction of then, so do they here
            odo = self._odometer = _PendingOdometer(self._epoch_t, abs(self._speed), bias,
                                                    scale, self._axle.tolist(),
                                                    self.config.wheel_radius_m)
        odo.take(self._rows)
        return (self._distance + odo.total) + odo.speed * (t - odo.last_t)

    def set_wheel_radius(self, radius_m: float) -> None:
        """Take a new wheel radius (an estimate from outside, `core.dual`) from now on."""
        self.config = self.config.replace(wheel_radius_m=radius_m)
        self.wheel = dataclasses.replace(self.wheel, radius=radius_m)
        self.model.use_wheel(self.config, self.wheel)
        self.standstill.use_wheel(self.config, self.wheel)

    @property
    def status_reason(self) -> str:
        """Why the status is "degraded" (comma-separated: ``rejected_updates``,
        ``forced_update``, ``gap``), or "fault" ``covariance_reset``; "" otherwise."""
        if self._fault:
            return "covariance_reset"
        return ",".join(sorted(self._degraded)) if self.status == FilterStatus.DEGRADED else ""

    def _bridge_gaps(self, gap_dt: np.ndarray, speed: np.ndarray) -> None:
        """Count gaps and widen the covariance for what the constant-rate bridge may miss."""
        self.counters["gaps"] += len(gap_dt)
        self._hold("gap", DEGRADED_S)
        total = float(np.sum(gap_dt))
        v = abs(float(speed[-1]))
        turn = v / self.config.wheel_radius_m * total
        var = np.zeros(self.ekf.n)
        var[POSITION] = (0.1 * v * total) ** 2
        var[VELOCITY] = 0.25
        var[ATT : ATT + 2] = min(0.002 * turn + 0.005, 0.1) ** 2
        self.ekf.inflate(var)

    # -- output ------------------------------------------------------------------------------

    def _stds(self) -> tuple[float, float, float, float]:
        P = self.ekf.P
        sd = [math.sqrt(max(float(P[i, i]), 0.0)) for i in (POS, POS + 1, POS + 2, ATT + 2)]
        return sd[0], sd[1], sd[2], sd[3] / DEG

    def _covariance_terms(self, P: np.ndarray) -> _PoseTerms:
        """What `pose` takes from P alone (kept until P is replaced): position and heading
        sigmas, the north-east covariance, the down and heading variances, the velocity
        sigma."""
        sn, se, sd, sh = self._stds()
        cov_ne = (float(P[POS, POS]), float(P[POS, POS + 1]), float(P[POS + 1, POS + 1]))
        var_d, var_h = float(P[POS + 2, POS + 2]), float(P[ATT + 2, ATT + 2]) / DEG**2
        sv = math.sqrt((float(P[VEL, VEL]) + float(P[VEL + 1, VEL + 1])
                        + float(P[VEL + 2, VEL + 2])) / 3.0)
        return sn, se, sd, sh, cov_ne, var_d, var_h, sv

    def _emit(self, t: np.ndarray, log: np.ndarray, arrays: EpochArrays) -> None:
        """Record the per-sample trajectory of an interval (before its update)."""
        speed, dist, c_all = arrays.speed, arrays.distance, arrays.c_all
        k = len(t)
        self._distance = float(dist[-1])
        self._speed = float(speed[-1])
        if not self.record:
            return
        y = c_all @ self._axle
        heading = np.degrees(np.arctan2(y[:, 1], y[:, 0])) - 90.0
        heading = (heading + 180.0) % 360.0 - 180.0
        roll = np.degrees(np.arcsin(np.clip(y[:, 2], -1.0, 1.0)))
        wc = log[:, LOG_POS] + c_all @ self._lever
        stds = np.tile(self._stds(), (k, 1))
        self._out.append(np.column_stack([
            t, wc, roll, np.full(k, np.nan), heading, speed, dist, stds,  # pitch: not estimated
        ]))

    def _emit_aligning(self, rows: np.ndarray) -> None:
        if not self.record:
            return
        cfg = self.config
        k = len(rows)
        base = [*cfg.initial_position_m, 0.0, math.nan, cfg.initial_heading_deg, 0.0,
                self._distance]
        stds = self._stds()
        self._out.append(np.column_stack([rows[:, SAMPLE_T],
                                          np.tile(base + list(stds), (k, 1))]))

    def trajectory(self) -> Trajectory:
        """The recorded vehicle trajectory (``record=True``), one row per processed sample.

        Samples after the last epoch are emitted from the current state first.
        """
        if self._rows:
            rows = self._pending_rows()
            if self.nav is None:
                self._emit_aligning(rows)
                self._rows = []
            else:
                log = self._pending_log()
                nav = self.nav
                saved = (self._distance, self._speed)
                self._emit(rows[:, SAMPLE_T], log, epoch_arrays(
                    rows, log, self._epoch_t, nav.bias6, nav.scale6, self._axle,
                    self.config.wheel_radius_m, self.config.propagation_samples, self._speed,
                    self._distance))
                out = self._out.pop()
                self._distance, self._speed = saved
                table = np.vstack(self._out + [out]) if self._out else out
                return _to_trajectory(table)
        if not self._out:
            return _to_trajectory(np.empty((0, OUT_LEN)))
        return _to_trajectory(np.vstack(self._out))

    def pose(self) -> VehiclePose:
        """The latest vehicle pose at the wheel centre, with its covariances and body twist.

        The vehicle pitch is not estimated (NaN). Position and heading (co)variances come from
        the EKF covariance at the IMU (the lever arm to the wheel centre adds a second-order
        term, |lever| x attitude sigma, well below a millimetre). The body twist comes from the
        newest corrected gyro sample: the forward speed is the wheel speed `speed_mps`, the yaw
        rate the heading's rate; their variances from the gyro bias and scale-factor covariance,
        that sample's white noise (ARW^2 / dt) and, for the speed, the wheel radius' sigma. The
        INS velocity is not used: its covariance is propagated only at update epochs, so
        between them it would understate the error (docs/stream.md). The distance is that at
        the newest sample (`odometer_m`), not at the last epoch.
        """
        cfg = self.config
        P = self.ekf.P
        if self._pose_p is not P:  # P is replaced, never changed in place (ekf.py)
            self._pose_p, self._pose_terms = P, self._covariance_terms(P)
        sn, se, sd, sh, cov_ne, var_d, var_h, sv = self._pose_terms
        t = self._last_t if self._last_t is not None else 0.0
        if self.nav is None:
            n, e, d = cfg.initial_position_m
            return VehiclePose(t, n, e, d, 0.0, 0.0, 0.0, 0.0, math.nan,
                               cfg.initial_heading_deg, 0.0, self._distance, sn, se, sd, 0.0, sh,
                               self.status, cfg.model, self.status_reason, cov_ne, var_d, var_h)
        nav = self.nav
        c_bn = nav.dcm_rows()
        w = nav.rate
        wc = nav.wheel_centre(self._lever_f, c_bn)
        rot = mat_vec(c_bn, cross(w, self._lever_f))
        v = [vi + ri for vi, ri in zip(nav.velocity, rot, strict=True)]
        y = mat_vec(c_bn, self._axle_f)
        heading = (math.degrees(math.atan2(y[1], y[0])) - 90.0 + 180.0) % 360.0 - 180.0
        roll = math.degrees(math.asin(max(-1.0, min(1.0, y[2]))))
        ax = self._axle_f
        speed = float(wheel_speed(np.array(w), self._axle, cfg.wheel_radius_m))
        # forward speed = -r (axle . w): its variance from the gyro bias and scale covariance
        # along the axle, the sample's white noise and the wheel radius' uncertainty
        jac = np.zeros(P.shape[0])
        jac[_BG_SG] = (ax[0], ax[1], ax[2], ax[0] * w[0], ax[1] * w[1], ax[2] * w[2])
        arw = cfg.arw_deg_sqrt_h * DEG / 60.0  # rad / sqrt(s)
        spin = speed / cfg.wheel_radius_m
        var_fwd = (cfg.wheel_radius_m**2 * (float(jac @ P @ jac) + arw * arw / self._sample_dt)
                   + spin * spin * cfg.wheel_radius_std_m**2)
        # heading rate = c . omega^n with c = (-y2 y0 / h2, -y2 y1 / h2, 1): the spin about
        # the axle y drops out (c . y = 0); g = C_bn' c maps the body rate
        w_n = mat_vec(c_bn, w)
        h2 = y[0] * y[0] + y[1] * y[1]
        c = (-y[2] * y[0] / h2, -y[2] * y[1] / h2, 1.0)
        yaw_rate = c[0] * w_n[0] + c[1] * w_n[1] + c[2] * w_n[2]
        g = [c_bn[0][i] * c[0] + c_bn[1][i] * c[1] + c_bn[2][i] * c[2] for i in range(3)]
        # d(omega) = -(d b_g + w * d s_g) (ekf F); the sign drops out
        jac[_BG_SG] = (g[0], g[1], g[2], g[0] * w[0], g[1] * w[1], g[2] * w[2])
        g2 = g[0] ** 2 + g[1] ** 2 + g[2] ** 2
        white = arw * arw * g2 / self._sample_dt
        # the unestimated cross-axis sensitivity: the spin leaks through it, |g| |w| its bound
        cross_axis = cfg.gyro_cross_axis_ppm * 1e-6
        leak = cross_axis * cross_axis * g2 * (w[0] ** 2 + w[1] ** 2 + w[2] ** 2)
        var_yaw = (float(jac @ P @ jac) + white + leak) / DEG**2
        return VehiclePose(
            t, wc[0], wc[1], wc[2], v[0], v[1], v[2],
            roll, math.nan, heading, speed, self.odometer_m(t), sn, se, sd, sv, sh,
            self.status, cfg.model, self.status_reason, cov_ne, var_d, var_h,
            speed, var_fwd, math.degrees(yaw_rate), var_yaw,
        )


def _to_trajectory(table: np.ndarray) -> Trajectory:
    return Trajectory.from_array(table[:, OUT_POSE], table[:, OUT_STD])


class _PendingOdometer:
    """The trapezoid of |wheel speed| over the rows since an epoch, kept from one
    `FilterCore.odometer_m` call to the next: only the rows new since the last call are
    summed (a pose at 50 Hz: four rows, not up to a hundred through numpy, which cost the
    daemon 0.5 % of a core with cold caches). Python floats in the order of `travelled`'s numpy
    operations: the same bits as the next epoch's trajectory gives these rows."""

    def __init__(self, epoch_t: float, speed0: float, bias: list[float], scale: list[float],
                 axle: list[float], radius: float) -> None:
        self.epoch_t = epoch_t
        self.bias, self.scale, self.axle, self.neg_r = bias, scale, axle, -radius
        self.count = 0
        self.total = 0.0
        """Sum of the steps' distances so far (`travelled`'s cumulative sum)."""
        self.speed = speed0
        """|speed| of the newest row taken (the epoch's before any)."""
        self.last_t = epoch_t
        self._speed0 = speed0
        self._first: tuple[float, float] = (0.0, 0.0)  # |speed| and step of the first row

    def take(self, parts: list[np.ndarray | list[float]]) -> None:
        """Sum the rows of ``parts`` (the core's pending rows) beyond those taken."""
        skip = self.count
        for part in parts:
            n = len(part) // SAMPLE_LEN if isinstance(part, list) else len(part)
            if skip >= n:
                skip -= n
                continue
            if isinstance(part, list):
                for i in range(skip, n):
                    self._row(part[i * SAMPLE_LEN:i * SAMPLE_LEN + 4])
            else:
                for row in part[skip:, :4].tolist():
                    self._row(row)
            skip = 0

    def _row(self, row: list[float]) -> None:
        b, s, a = self.bias, self.scale, self.axle
        cur = abs(self.neg_r * ((row[1] - b[0]) / s[0] * a[0] + (row[2] - b[1]) / s[1] * a[1]
                                + (row[3] - b[2]) / s[2] * a[2]))
        dt = row[0] - self.last_t
        if self.count == 0:  # its step is its own while it is alone, the second's after
            self._first = (cur, dt)
            self.total = ((self._speed0 + cur) * 0.5) * dt
        elif self.count == 1:
            self.total = ((self._speed0 + self._first[0]) * 0.5) * dt
            self.total += ((self._first[0] + cur) * 0.5) * dt
        else:
            self.total += ((self.speed + cur) * 0.5) * dt
        self.count += 1
        self.speed, self.last_t = cur, row[0]

