"""Importer for the WID "Wheel Inertial Dataset" (Nemec, Versano, Simak, Gregor, Savin, Kekelak,
Klein; figshare doi 10.6084/m9.figshare.27129999): one wheel IMU of a trial to a capture, and the
GNSS-RTK log to a truth trajectory. The evidence behind every choice is in docs/data-wid.md.

- Xsens DOT CSV: a ``sep=,`` line, a header, rows ``PacketCounter, SampleTimeFine (us), Euler,
  Acc (m/s^2), Gyr (deg/s)[, Mag, Status]``. Every packet is validated (`validate.py`); the
  first carries zeros and is dropped as an empty packet.
- GNSS.csv: one row per 10 ms of the logger (the Timestamp column steps 0.1 per row, but the
  rows match 100 per IMU second; `GNSS_ROW_RATE_HZ`), positions repeated between 5 Hz fixes.
- Axes: Xsens Z is the wheel axle; its sign when rolling forward decides which way it points
  (a wheel rolling forward spins about the vehicle's *left*), and the chip rotation maps it to
  b x (pointing right). The wheel angle about the axle is arbitrary, so b y, b z are the chip's
  X and +-Y completing a right-handed frame.
- Clocks: the GNSS logger and each IMU start at different instants; the offset is found by
  cross-correlating the wheel speed (|gyro Z|) with the GNSS speed over 8 s (`clock.py`), with
  its confidence, and checked against the body IMU (CAR.csv) where that shares the clock.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from firmware_protocol import ChipLayout, DeviceInfo
from wheelinsd.errors import UserError
from wheelinsd.geodesy import ned_from_first
from wheelinsd.io import clock
from wheelinsd.io.samples_to_capture import fitting_ranges
from wheelinsd.io.textfile import read_text
from wheelinsd.io.validate import SensorBounds, Validation, validate
from wheelinsd.trajectory import Trajectory, wrap_deg

GNSS_ROW_RATE_HZ = 100.0
GNSS_MAX_HEIGHT_M = 1e5
"""A ground vehicle's GNSS height beyond +-100 km is a corrupted row."""
MOVING_MPS = 0.5
"""Speed above which the course over ground is taken as the vehicle heading."""
STILL_MPS = 0.2
"""GNSS speed below which position noise is not counted as distance travelled."""
COURSE_HALF_WINDOW_S = 1.0
"""Course over ground = direction of the chord between the fixes this long before and after
(symmetric, so no lag; exact on a circular arc). Adjacent 5 Hz fixes span 1-2 m, and trial04's
position jumps of 0.2-0.4 m swing their course by up to 10 deg; a 2 s chord (10 m at 5 m/s)
cuts that to ~2 deg."""


@dataclass
class XsensLog:
    """One Xsens DOT recording, SI units; t_s from the first kept sample."""

    path: Path
    counter: np.ndarray
    t_s: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray
    start_us: float = 0.0
    """SampleTimeFine of the first kept sample (us, 0..2**32): the sensor's own clock."""
    validation: Validation | None = None

    @property
    def rate_hz(self) -> float:
        return 1.0 / float(np.median(np.diff(self.t_s)))


@dataclass
class GnssLog:
    """GNSS fixes (rows where the position changed), on the logger clock (s from its first row)."""

    path: Path
    t_s: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    height_m: np.ndarray
    bad_rows: int = 0
    """Rows with a non-finite or impossible position (|lat| > 90, |lon| > 180, |height| >
    GNSS_MAX_HEIGHT_M): they hold the previous position, i.e. are no fix."""


def _numbers(path: Path, lineno: int, line: str, width: int, fields: int | None = None
             ) -> list[float]:
    """The first ``width`` numbers of a row; ``fields``: the row must have that many (the
    header's), so that a row cut short (a file truncated mid-row) is not read as numbers."""
    parts = [p.strip() for p in line.rstrip().rstrip(",").split(",")]
    if fields is not None and len(parts) != fields:
        raise UserError(f"{path}: line {lineno}: {len(parts)} fields, the header has {fields}"
                        + (" (the file cut off in this row?)" if len(parts) < fields else ""))
    if len(parts) < width:
        raise UserError(f"{path}: line {lineno}: expected {width} values, found {len(parts)}")
    try:
        return [float(p) for p in parts[:width]]
    except ValueError:
        bad = next(p for p in parts[:width] if not _is_number(p))
        raise UserError(f"{path}: line {lineno}: {bad!r} is not a number") from None


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _open_lines(path: Path) -> list[str]:
    return read_text(path).splitlines()


XSENS_DOT_BOUNDS = SensorBounds(
    gyro_rad_s=np.radians(2000.0) * 1.1,
    accel_m_s2=16.0 * 9.80665 * 1.1,
    tiny=float(np.finfo(np.float32).tiny),
    source="Xsens DOT User Manual XD0502P, sensor specifications: gyroscope +-2000 deg/s, "
    "accelerometer +-16 g; 10 % allowance for the factory calibration's scaling; subnormal "
    "below the float32 minimum (the export prints float32 values)",
)
"""Ranges of the Xsens DOT; a value beyond them is not a measurement (docs/data-wid.md)."""

XSENS_COLUMNS = ("PacketCounter", "SampleTimeFine", "Acc_X", "Acc_Y", "Acc_Z",
                 "Gyr_X", "Gyr_Y", "Gyr_Z")


def read_xsens(path: str | Path) -> XsensLog:
    """Parse an Xsens DOT CSV export and validate every packet (`validate.validate` with
    `XSENS_DOT_BOUNDS`); errors name the file, the line and the value."""
    path = Path(path)
    lines = _open_lines(path)
    start = 1 if lines and lines[0].strip().lower().startswith("sep=") else 0
    if len(lines) <= start:
        raise UserError(f"{path}: no header line")
    header = [h.strip() for h in lines[start].rstrip().rstrip(",").split(",")]
    missing = [c for c in XSENS_COLUMNS if c not in header]
    if missing:
        raise UserError(f"{path}: line {start + 1}: missing column(s) {', '.join(missing)}")
    cols = [header.index(c) for c in XSENS_COLUMNS]
    width = max(cols) + 1
    numbered = [(i + 1, line) for i, line in enumerate(lines[start + 1 :], start=start + 1)
                if line.strip()]
    rows = [_numbers(path, no, line, width) for no, line in numbered]
    data = np.array(rows, dtype=float).reshape(-1, width)[:, cols]
    if len(data) < 2:
        raise UserError(f"{path}: fewer than 2 samples with data")
    t_us = data[:, 1].copy()
    finite_t = np.isfinite(t_us)
    if finite_t.any():
        t_us[finite_t] = np.unwrap(t_us[finite_t], period=2.0**32)
    checked = validate(t_us * 1e-6, np.radians(data[:, 5:8]), data[:, 2:5], XSENS_DOT_BOUNDS,
                       str(path), label="packet")
    checked.examples = [_with_line(e, numbered) for e in checked.examples]
    counter = data[checked.index, 0]
    counter = np.where(np.isfinite(counter), counter, 0).astype(np.int64)
    t_s = checked.t_s
    return XsensLog(
        path=path,
        counter=counter,
        t_s=t_s - t_s[0],
        gyro=checked.gyro,
        accel=checked.accel,
        start_us=float(t_s[0] * 1e6 % 2.0**32),
        validation=checked,
    )


def _with_line(example: str, numbered: list[tuple[int, str]]) -> str:
    """'packet 7: ...' -> 'packet 7 (line 10): ...' (the line number in the file)."""
    head, _, rest = example.partition(":")
    k = int(head.split()[-1])
    return f"{head} (line {numbered[k][0]}):{rest}"


GNSS_COLUMNS = ("Timestamp", "Lat_GNSS", "Long_GNSS", "Height_GNSS")


def read_gnss(path: str | Path, row_rate_hz: float = GNSS_ROW_RATE_HZ) -> GnssLog:
    """Parse GNSS.csv and keep the rows where the position changes (the fixes); rows with an
    invalid position are counted (`bad_rows`) and hold the previous one.

    Time of a row is its index / `row_rate_hz`. Where the position stays unchanged for more than
    1.5 fix periods (standing still), the held position is kept one fix period before the next
    change too, so interpolation does not spread the start of motion over the pause.
    """
    path = Path(path)
    lines = _open_lines(path)
    if not lines:
        raise UserError(f"{path}: empty file, expected a header line")
    header = [h.strip() for h in lines[0].split(",")]
    missing = [c for c in GNSS_COLUMNS if c not in header]
    if missing:
        raise UserError(f"{path}: line 1: missing column(s) {', '.join(missing)}")
    cols = [header.index(c) for c in GNSS_COLUMNS]
    width = max(cols) + 1
    fields = len(lines[0].rstrip().rstrip(",").split(","))
    rows = [_numbers(path, i + 1, line, width, fields)
            for i, line in enumerate(lines[1:], start=1) if line.strip()]
    data = np.array(rows, dtype=float).reshape(-1, width)[:, cols]
    if len(data) < 2:
        raise UserError(f"{path}: fewer than 2 GNSS rows")
    pos = data[:, 1:4].copy()
    with np.errstate(invalid="ignore"):
        good = (np.isfinite(pos).all(axis=1) & (np.abs(pos[:, 0]) <= 90.0)
                & (np.abs(pos[:, 1]) <= 180.0) & (np.abs(pos[:, 2]) <= GNSS_MAX_HEIGHT_M))
    if good.sum() < 2:
        raise UserError(f"{path}: fewer than 2 GNSS rows with a valid position")
    # A bad row holds the last good position (the first good one before it): it is no fix.
    src = np.maximum.accumulate(np.where(good, np.arange(len(pos)), -1))
    src[src < 0] = np.flatnonzero(good)[0]
    pos = pos[src]
    changed = np.concatenate([[True], np.any(np.diff(pos, axis=0) != 0, axis=1)])
    idx = np.flatnonzero(changed)
    if len(idx) < 3:
        raise UserError(f"{path}: the position changes only {len(idx)} time(s): no trajectory")
    period = int(np.median(np.diff(idx)))
    extra = [j - period for i, j in zip(idx[:-1], idx[1:], strict=True) if j - i > 1.5 * period]
    rows_kept = np.union1d(idx, np.asarray(extra, dtype=int))
    held = pos[np.maximum.accumulate(np.where(changed, np.arange(len(pos)), 0))]
    return GnssLog(path=path, t_s=rows_kept / row_rate_hz, lat_deg=held[rows_kept, 0],
                   lon_deg=held[rows_kept, 1], height_m=held[rows_kept, 2],
                   bad_rows=int(len(pos) - good.sum()))


def geodetic_to_ned(lat_deg: np.ndarray, lon_deg: np.ndarray, h_m: np.ndarray) -> np.ndarray:
    """(N, 3) north, east, down from the first point (`wheelinsd.geodesy`, exact)."""
    return ned_from_first(lat_deg, lon_deg, h_m)


def truth_from_gnss(gnss: GnssLog, offset_s: float) -> Trajectory:
    """Truth trajectory on the IMU clock (t_imu = t_gnss + offset_s) from the GNSS fixes.

    Speed from central differences of the fixes, course over ground from the chord over
    +-COURSE_HALF_WINDOW_S; heading held (and back-filled at the start) unless faster than
    MOVING_MPS for 5 fixes in a row; pitch from
    the slope while moving; roll 0 (not observable from one antenna). Distance is the 3-D path
    length, counting only steps faster than STILL_MPS so that position noise at rest adds
    nothing.
    """
    ned = geodetic_to_ned(gnss.lat_deg, gnss.lon_deg, gnss.height_m)
    t = gnss.t_s + offset_s
    step = np.diff(ned, axis=0)
    dt = np.diff(t)
    horiz = np.hypot(step[:, 0], step[:, 1])
    step_speed = horiz / dt
    moving_step = step_speed > STILL_MPS
    seg = np.where(moving_step, np.linalg.norm(step, axis=1), 0.0)
    distance = np.concatenate([[0.0], np.cumsum(seg)])
    vel = np.gradient(ned, t, axis=0)
    speed = np.hypot(vel[:, 0], vel[:, 1])
    j0 = np.searchsorted(t, t - COURSE_HALF_WINDOW_S, side="left")
    j1 = np.searchsorted(t, t + COURSE_HALF_WINDOW_S, side="right") - 1
    chord = ned[j1] - ned[j0]
    course = np.degrees(np.arctan2(chord[:, 1], chord[:, 0]))
    slope = np.degrees(np.arctan2(-vel[:, 2], np.maximum(speed, 1e-9)))
    fast = speed > MOVING_MPS
    # Sustained motion only: a fix counts if it and its 2 neighbours each side are all fast, so
    # an isolated GNSS jump at rest does not set the heading.
    padded = np.concatenate([[False] * 2, fast, [False] * 2])
    moving = np.all([padded[k : k + len(fast)] for k in range(5)], axis=0)
    if not np.any(moving):
        raise UserError(f"{gnss.path}: the vehicle never moves faster than {MOVING_MPS} m/s")
    last = np.maximum.accumulate(np.where(moving, np.arange(len(t)), -1))
    last[last < 0] = np.flatnonzero(moving)[0]
    heading = np.degrees(np.unwrap(np.radians(course[last])))
    pitch = np.where(moving, slope, 0.0)
    return Trajectory(t, ned[:, 0], ned[:, 1], ned[:, 2], np.zeros_like(t), pitch,
                      wrap_deg(heading), np.where(fast, speed, 0.0), distance)


SPEED_HALF_WINDOW_S = 4.0
"""GNSS speed for the clock alignment = chord between the fixes this long before and after,
over 8 s; the wheel's spin rate is averaged over the same 8 s. Fix-to-fix speed (0.2 s) turns
1-3 m of position jitter into 7-20 m/s of speed noise (the offset came out up to 40 s wrong);
over 8 s it is 0.2-0.5 m/s (offset within 0.22 s of the clean one; docs/data-wid.md)."""
BODY_TOLERANCE_S = 0.5
"""The body-IMU check (CAR yaw rate vs GNSS course rate) must agree with the wheel's offset
within this (5 m along the track at the trials' 10 m/s; clean trials agree within 0.07-0.2 s)."""
BODY_MIN_SPEED_MPS = 2.0
"""Below this GNSS speed the course rate is noise: set to 0 for the body-IMU check."""
SEARCH_S = 60.0


@dataclass
class Alignment:
    """Clock offset (t_imu = t_gnss + offset_s) and its confidence."""

    offset_s: float
    correlation: float
    fit: clock.Correlation


def gnss_speed(gnss: GnssLog, half_window_s: float | None = None) -> np.ndarray:
    """Horizontal speed at each fix: the chord between the track's positions half_window_s
    (default SPEED_HALF_WINDOW_S) before and after, over the full window (the track is
    interpolated between fixes and held before the first and after the last)."""
    h = SPEED_HALF_WINDOW_S if half_window_s is None else half_window_s
    ned = geodetic_to_ned(gnss.lat_deg, gnss.lon_deg, gnss.height_m)
    t = gnss.t_s
    d = [np.interp(t + h, t, ned[:, k]) - np.interp(t - h, t, ned[:, k]) for k in (0, 1)]
    return np.hypot(d[0], d[1]) / (2.0 * h)


def align_clocks(imu: XsensLog, gnss: GnssLog, search_s: float = SEARCH_S) -> Alignment:
    """Offset between the GNSS logger clock and an IMU clock: normalised cross-correlation of
    the wheel spin rate |gyro Z| (averaged over 2 SPEED_HALF_WINDOW_S) with the GNSS chord
    speed over the same window (scale-free: the wheel radius does not matter)."""
    sg = clock.grid(gnss.t_s, gnss_speed(gnss))
    si = clock.box(clock.grid(imu.t_s, np.abs(imu.gyro[:, 2])), 2 * SPEED_HALF_WINDOW_S)
    lags, r = clock.correlate(sg, float(gnss.t_s[0]), si, float(imu.t_s[0]), search_s)
    fit = clock.best(lags, r, clock.lobe_s(si, search_s))
    if fit is None:
        raise UserError(f"{gnss.path} and {imu.path}: recordings overlap too little to align")
    return Alignment(offset_s=fit.offset_s, correlation=fit.peak, fit=fit)


def require_confident(alignment: Alignment, imu: XsensLog, gnss: GnssLog) -> None:
    """UserError (exit 2) naming the files and the figures when the peak is not trustworthy."""
    fit = alignment.fit
    if not fit.confident:
        raise UserError(
            f"{imu.path}: clock alignment with {gnss.path} is not trustworthy: offset "
            f"{fit.offset_s:+.3f} s, {fit.describe()}; needs correlation >= {clock.MIN_PEAK}"
            f" and margin >= {clock.MIN_MARGIN}; give the offset with --clock-offset S")


@dataclass
class BodyCheck:
    """The independent check: the body IMU's clock offset from its yaw rate against the GNSS
    course rate, mapped onto the wheel IMU's clock (valid when they share a time base)."""

    applicable: bool
    reason: str
    offset_s: float = float("nan")
    difference_s: float = float("nan")
    fit: clock.Correlation | None = None

    @property
    def disagrees(self) -> bool:
        return bool(self.applicable and self.fit is not None and self.fit.confident
                    and abs(self.difference_s) > BODY_TOLERANCE_S)


def shares_clock(a: XsensLog, b: XsensLog) -> bool:
    """Synchronised Xsens DOTs count SampleTimeFine on one time base; unsynchronised ones from
    their own power-on. Two recordings of one trial are on one base when their SampleTimeFine
    spans overlap by at least half of the shorter."""
    a0, a1 = a.start_us, a.start_us + a.t_s[-1] * 1e6
    b0, b1 = b.start_us, b.start_us + b.t_s[-1] * 1e6
    return bool(min(a1, b1) - max(a0, b0) >= 0.5 * min(a1 - a0, b1 - b0))


def body_check(imu: XsensLog, body: XsensLog, gnss: GnssLog, offset_s: float,
               search_s: float = SEARCH_S) -> BodyCheck:
    """Body yaw rate (gyro about the mean specific-force direction, i.e. up) against the GNSS
    course rate (derivative of the 2 s chord course, 0 below BODY_MIN_SPEED_MPS), both averaged
    over 2 s; the body's offset is moved onto the wheel's clock through SampleTimeFine."""
    if not shares_clock(imu, body):
        return BodyCheck(False, f"{body.path.name} is on another clock (SampleTimeFine from "
                         f"{body.start_us * 1e-6:.1f} s, {imu.path.name} from "
                         f"{imu.start_us * 1e-6:.1f} s)")
    truth = truth_from_gnss(gnss, 0.0)
    course = np.radians(np.unwrap(truth.heading_deg, period=360.0))
    rate = np.where(truth.speed_mps > BODY_MIN_SPEED_MPS, np.gradient(course, truth.t_s), 0.0)
    up = body.accel.mean(axis=0)
    up /= np.linalg.norm(up)
    yaw_right = -(body.gyro @ up)  # about down: positive turning right, as the course rate
    sg = clock.box(clock.grid(truth.t_s, rate), 2.0)
    sb = clock.box(clock.grid(body.t_s, yaw_right), 2.0)
    lags, r = clock.correlate(sg, float(truth.t_s[0]), sb, float(body.t_s[0]), search_s)
    fit = clock.best(lags, r, clock.lobe_s(sb, search_s))
    if fit is None:
        return BodyCheck(False, f"{body.path.name} overlaps the GNSS too little")
    on_wheel = fit.offset_s + (body.start_us - imu.start_us) * 1e-6
    return BodyCheck(True, "", offset_s=on_wheel, difference_s=on_wheel - offset_s, fit=fit)


AXLE_MIN_RATE_DPS = 90.0
"""Samples where |gyro Z| exceeds this (the wheel clearly turns, 1.6 km/h on a 0.3 m wheel)
and the GNSS says the car moves faster than 2 m/s vote on the axle direction."""
AXLE_MIN_AGREEMENT = 0.9


@dataclass
class AxleSign:
    """+1 if the Xsens Z axis points to the vehicle's right, -1 if left, with the evidence."""

    sign: int
    median_forward_rate_dps: float
    agreement: float
    votes: int


def axle_sign(imu: XsensLog, truth: Trajectory) -> AxleSign:
    """Median gyro Z over moving samples where the wheel clearly turns (rolling forward spins
    the wheel about the vehicle's left, so Z reads negative when it points right); the share of
    those samples with the median's sign must be at least AXLE_MIN_AGREEMENT."""
    moving = np.interp(imu.t_s, truth.t_s, truth.speed_mps) > 2.0
    z = np.degrees(imu.gyro[:, 2])
    votes = moving & (np.abs(z) > AXLE_MIN_RATE_DPS)
    if votes.sum() < 100:
        raise UserError(f"{imu.path}: too little motion (> 2 m/s with |gyro Z| > "
                        f"{AXLE_MIN_RATE_DPS:g} deg/s) to tell the axle direction")
    median = float(np.median(z[votes]))
    agree = float(np.mean(np.sign(z[votes]) == np.sign(median)))
    if agree < AXLE_MIN_AGREEMENT:
        raise UserError(f"{imu.path}: axle direction ambiguous: only {agree:.0%} of "
                        f"{int(votes.sum())} moving samples turn the same way")
    return AxleSign(sign=-1 if median > 0 else 1, median_forward_rate_dps=median,
                    agreement=agree, votes=int(votes.sum()))


WHEEL_SIDES = {"IMU1": "right", "IMU1_radial": "right", "IMU2": "right", "IMU3": "left",
               "IMU4": "left"}
"""The side of each WID wheel file, measured from the turns (docs/data-wid.md, "Which wheel is
which"); on every WID hub the Xsens Z axis points outwards."""


def check_side(imu: XsensLog, axle: AxleSign, side: str | None) -> str:
    """The wheel's side (given, or the WID file's documented one); UserError when the measured
    axle direction is not outwards on it. Returns a line for the output."""
    side = side or WHEEL_SIDES.get(imu.path.stem)
    points = "right" if axle.sign > 0 else "left"
    if side is None:
        return f"side: not known for {imu.path.stem} (give --side): axle not checked"
    if points != side:
        raise UserError(f"{imu.path}: the axle (Xsens Z) points to the vehicle's {points} "
                        f"(median Z rate {axle.median_forward_rate_dps:+.0f} deg/s over "
                        f"{axle.votes} moving samples) but the wheel is on the {side}, where "
                        "the WID mounts point outwards: refused")
    return f"side: {side}, Z points outwards as the WID mounts do"


def chip_rotation(sign: int) -> tuple[float, ...]:
    """Row-major chip-to-b rotation: b x = sign * Z, b y = X, b z = sign * Y (right-handed)."""
    s = float(sign)
    return (0.0, 0.0, s, 1.0, 0.0, 0.0, 0.0, s, 0.0)


def static_start_s(imu: XsensLog, threshold_dps: float = 10.0) -> float:
    """Length of the static start: time until |gyro| first exceeds `threshold_dps`."""
    rate = np.degrees(np.linalg.norm(imu.gyro, axis=1))
    moving = np.flatnonzero(rate > threshold_dps)
    return float(imu.t_s[moving[0]]) if len(moving) else float(imu.t_s[-1])


SAMPLE_CONVENTION = "mean"
"""Xsens DOT rate of turn and acceleration are strapdown-integration increments converted back
to rates (interval means), per its user manual (docs/data-wid.md)."""


def device_info(imu: XsensLog, sign: int, name: str) -> DeviceInfo:
    """One chip at the real rate, at the smallest ICM-20602 ranges that hold the data."""
    gyro_range, accel_range = fitting_ranges(imu.gyro, imu.accel)
    return DeviceInfo(
        firmware_version="wid-import-1",
        serial=name[:64],
        chip_count=1,
        gyro_range_dps=gyro_range,
        accel_range_g=accel_range,
        output_rate_hz=round(imu.rate_hz, 3),
        chips=(ChipLayout((0.0, 0.0, 0.0), chip_rotation(sign)),),
        imu_sample=SAMPLE_CONVENTION,
    )


def trial_file(trial_dir: Path, name: str) -> Path:
    """`name`.csv inside the trial, or a UserError listing what is there."""
    path = trial_dir / (name if name.endswith(".csv") else f"{name}.csv")
    if not path.is_file():
        have = ", ".join(sorted(p.stem for p in trial_dir.glob("*.csv"))) or "no CSV files"
        raise UserError(f"{path}: not found (the trial has {have})")
    return path



PAIR_SEARCH_S = 10.0
PAIR_SMOOTH_S = 0.5


def align_pair(ref: XsensLog, other: XsensLog, search_s: float = PAIR_SEARCH_S) -> Alignment:
    """Offset between two hub IMUs' clocks (t_other = t_ref + offset): normalised
    cross-correlation of their spin rates |gyro Z| (averaged over 0.5 s). Two wheels of one
    car turn at nearly the same rate, so this is far sharper than either's alignment to the
    GNSS speed (8 s windows): the constraint between the two wheels needs their relative time
    to a few milliseconds (at 9 m/s, 10 ms is 9 cm along the track)."""
    fit = clock.align_rates(ref.t_s, np.abs(ref.gyro[:, 2]), other.t_s,
                            np.abs(other.gyro[:, 2]), search_s, PAIR_SMOOTH_S)
    if fit is None:
        raise UserError(f"{ref.path} and {other.path}: recordings overlap too little to align")
    return Alignment(offset_s=fit.offset_s, correlation=fit.peak, fit=fit)
