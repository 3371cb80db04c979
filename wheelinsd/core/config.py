"""FilterConfig: every tunable of the filter core, with documented defaults and validation.

Defaults follow the public C++ Wheel-INS robot configuration (i2Nav-WHU/Wheel-INS, see
/work/shared/DESIGN.md): noise arw 1.2 deg/sqrt(h), vrw 6 m/s/sqrt(h), gyro bias std 50 deg/h,
accel bias std 2000 mGal, scale std 50 ppm (gyro) / 500 ppm (accel), correlation time 1 h,
measurement std (0.035, 0.02, 0.02) m/s, update interval 0.5 s (2 Hz as in the paper), wheel
radius 0.097 m, lever arm (-0.015, 0.005, 0.005) m. Tuned here on the simulator: the scale-factor
stds are 1000 ppm (gyro) and 5000 ppm (accel) (the ICM-20602's sensitivity tolerance is +-1 %
per its datasheet); with the reference's 50/500 ppm the filter cannot follow the axle gyro's
scale error, whose roll error grows with the wheel angle, and rejects its updates
(docs/filter.md, which also lists every key).
"""

from __future__ import annotations

import typing
from collections.abc import Mapping
from typing import Annotated, Literal

from wheelinsd.bounds import Bound
from wheelinsd.core.measurements import MODELS as MODELS
from wheelinsd.errors import ConfigError
from wheelinsd.schema.tables import Table, bounds, load, ranged

ImuSampleKind = Literal["point", "mean"]
IMU_SAMPLES: tuple[str, ...] = typing.get_args(ImuSampleKind)
"""What an IMU sample means: the value at its timestamp, or the mean over the preceding
interval (an increment divided by dt); see docs/filter.md "What a sample means"."""

# Every numeric key's accepted range and the reason for it (docs/filter.md shows the ranges);
# each is the msgspec constraint of its field below (`wheelinsd.schema.ranged`).
_LEVER = ranged(Bound(-1.0, 1.0, "m: the wheel centre is within a metre of an IMU on its hub"))
_MOUNT = ranged(Bound(-45.0, 45.0, "deg: beyond 45 deg the axes are mislabelled, not "
                      "misaligned"))
_MEAS = ranged(Bound(1e-6, 10.0, "m/s: above 0 (a singular update); above 10 m/s the wheel "
                     "says nothing"))
_POS = ranged(Bound(-1e7, 1e7, "m: within 10,000 km of the local origin"))
_SCALE = Bound(0.0, 1e5, "ppm: up to 10 %, ten times the ICM-20602's sensitivity tolerance")


class FilterConfig(Table, frozen=True):
    """Filter parameters; units are in the names (deg, s, m, ppm, mGal)."""

    model: str = "velocity"
    """Measurement model: velocity (eq. 10-14), displacement (eq. 15-18), contact (eq. 19-21)."""
    update_interval_s: Annotated[float, ranged(Bound(
        0.005, 10.0, "s: no shorter than a sample at 200 Hz; beyond 10 s without a wheel update "
        "the INS alone drifts metres"))] = 0.5
    """Measurement update period on the device clock (2 Hz as in the paper)."""
    propagation_samples: Annotated[int, ranged(Bound(
        1, 1000, "samples per transition matrix: beyond 1000 (5 s at 200 Hz) its first-order "
        "form no longer holds", integer=True))] = 10
    """Samples per covariance transition matrix (chained at each update epoch)."""
    wheel_radius_m: Annotated[float, ranged(Bound(
        0.01, 2.0, "m: from a 1 cm robot wheel to a 2 m mining-truck tyre"))] = 0.097
    wheel_radius_std_m: Annotated[float, ranged(Bound(
        0.0, 0.5, "m: from a known radius to one known within 0.5 m"))] = 0.0
    """Uncertainty of `wheel_radius_m` (e.g. the standard error `calibrate radius` prints): a
    consider parameter, so the published sigma grows along the track; 0 takes it as exact."""
    lever_arm_m: tuple[Annotated[float, _LEVER], Annotated[float, _LEVER],
                       Annotated[float, _LEVER]] = (-0.015, 0.005, 0.005)
    """l_wheel^b: the wheel centre relative to the IMU, in the IMU frame b (paper eq. 13)."""
    mounting_deg: tuple[Annotated[float, _MOUNT], Annotated[float, _MOUNT]] = (0.0, 0.0)
    """Mounting angles (pitch dtheta, heading dpsi) of b relative to the wheel frame (eq. 3)."""
    gravity: Annotated[float, ranged(Bound(
        9.7, 9.9, "m/s^2: surface gravity spans 9.78 (equator) to 9.83 (poles)"))] = 9.80665
    arw_deg_sqrt_h: Annotated[float, ranged(Bound(
        0.0, 100.0, "from an ideal gyro to 100x a consumer MEMS gyro"))] = 1.2
    vrw_m_s_sqrt_h: Annotated[float, ranged(Bound(
        0.0, 100.0, "from an ideal accelerometer to 15x the default, which already includes "
        "hub vibration"))] = 6.0
    gyro_bias_std_deg_h: Annotated[float, ranged(Bound(
        0.0, 1e5, "deg/h: up to 28 deg/s, beyond any MEMS gyro's bias"))] = 50.0
    accel_bias_std_mgal: Annotated[float, ranged(Bound(
        0.0, 1e6, "mGal: up to 1 g, beyond any MEMS accelerometer's bias"))] = 2000.0
    gyro_scale_std_ppm: Annotated[float, ranged(_SCALE)] = 1000.0
    axle_gyro_scale_std_ppm: Annotated[float, ranged(_SCALE)] = 10000.0
    """Prior of the gyro scale factor about the axle: the datasheet's sensitivity tolerance
    (ICM-20602 +-1 %), not a residual; gravity turning with the wheel shows it within seconds."""
    gyro_cross_axis_ppm: Annotated[float, ranged(Bound(
        0.0, 1e5, "ppm: from a calibrated module to 5x the ICM-20602's +-2 % cross-axis "
        "sensitivity"))] = 20000.0
    """Gyro cross-axis sensitivity (axis misalignment), which the filter does not estimate:
    the wheel's spin leaks through it into the published yaw rate, whose variance includes it
    (ICM-20602 datasheet: +-2 %; lower it for a module calibrated for misalignment)."""
    gyro_misalignment_std_deg: Annotated[float, ranged(Bound(
        0.0, 10.0, "deg: from not estimated (0) to 10 deg, beyond which the axes are "
        "mislabelled, not misaligned"))] = 0.0
    """Prior (std per term) of the gyro's axis misalignment that couples the spin about the
    axle into the two other axes, estimated as two random-constant error states when above 0
    (docs/filter.md "Gyro misalignment"); 0: not estimated (21 states, as before). The ICM-20602
    datasheet's cross-axis sensitivity +-2 % is 1.15 deg."""
    accel_scale_std_ppm: Annotated[float, ranged(Bound(
        0.0, 1e5, "ppm: up to 10 %, beyond any MEMS datasheet"))] = 5000.0
    correlation_time_s: Annotated[float, ranged(Bound(
        1.0, 1e7, "s: from nearly white noise to a constant over months"))] = 3600.0
    meas_std_mps: tuple[Annotated[float, _MEAS], Annotated[float, _MEAS],
                        Annotated[float, _MEAS]] = (0.035, 0.02, 0.02)
    """Wheel-speed and NHC noise (forward, lateral, vertical) in the vehicle frame."""
    initial_heading_deg: Annotated[float, ranged(Bound(
        -360.0, 360.0, "deg: one turn either way"))] = 0.0
    """Vehicle heading at the start (IMU heading - 90 deg, eq. 1)."""
    initial_position_m: tuple[Annotated[float, _POS], Annotated[float, _POS],
                              Annotated[float, _POS]] = (0.0, 0.0, 0.0)
    """Wheel-centre position at the start, n frame."""
    initial_heading_std_deg: Annotated[float, ranged(Bound(
        0.0, 180.0, "deg: from known to unknown"))] = 0.1
    initial_tilt_std_deg: Annotated[float, ranged(Bound(
        0.0, 90.0, "deg: from known to unknown"))] = 0.1
    initial_position_std_m: Annotated[float, ranged(Bound(
        0.0, 1e4, "m: a start known within 10 km at worst"))] = 0.01
    initial_velocity_std_mps: Annotated[float, ranged(Bound(
        0.0, 100.0, "m/s: the start is a standstill"))] = 0.01
    gate_probability: Annotated[float, ranged(Bound(
        0.5, 1.0, "below 0.5 the gate rejects most good updates; 1 gates nothing"))] = 0.9999
    """Chi-square gate: an update whose innovation is less likely than 1 - this is rejected."""
    max_rejections_in_row: Annotated[int, ranged(Bound(
        0, 10_000, "updates: 0 gates every update; 10000 is 80 min at 2 Hz, longer than any "
        "lock-out should last", integer=True))] = 6
    """After this many wheel updates rejected in a row (3 s at 2 Hz) the filter, not the wheel,
    is taken to be wrong: updates are applied ungated until one passes the gate again (counted
    as `forced_updates`, status "degraded"). 0 gates every update."""
    max_gap_s: Annotated[float, ranged(Bound(
        0.0, 60.0, "s: bridging a longer gap integrates a minute of nothing"))] = 0.5
    """A time step longer than this is a gap: counted, status "degraded", covariance inflated."""
    alignment_s: Annotated[float, ranged(Bound(
        0.0, 600.0, "s: longer static data than 10 min adds nothing to roll, pitch and gyro "
        "bias"))] = 1.0
    """Static data needed for the initial roll, pitch and gyro bias (paper IV-A)."""
    static_gyro_dps: Annotated[float, ranged(Bound(
        0.0, 100.0, "deg/s: 0 never detects a standstill; 100 deg/s is a slowly turning "
        "wheel"))] = 1.0
    """Standstill: the gyro's spread (and, once aligned, its bias-corrected mean) below this."""
    static_accel_mps2: Annotated[float, ranged(Bound(
        0.0, 100.0, "m/s^2: 0 never detects a standstill; 10 g of spread is driving"))] = 1.5
    """Standstill: the accelerometer's per-axis standard deviation below this."""
    zupt_std_mps: Annotated[float, ranged(Bound(
        1e-6, 10.0, "m/s: above 0 (a zero std is a singular update); above 10 m/s a standstill "
        "says nothing"))] = 0.005
    zaru_std_dps: Annotated[float, ranged(Bound(
        1e-6, 100.0, "deg/s: above 0 (a singular update); above 100 deg/s it says "
        "nothing"))] = 0.01
    imu_sample: ImuSampleKind = "point"
    """Sample convention (`IMU_SAMPLES`): "point" (the ICM-20602 module's firmware, SPEC.md) or
    "mean" over the preceding interval (converted to point values, one sample of delay)."""

    def check(self) -> None:
        """The measurement model is one the core knows."""
        if self.model not in MODELS:
            raise ConfigError("model", f"{self.model!r} is not one of {', '.join(MODELS)}")

    @classmethod
    def from_mapping(cls, table: Mapping[str, object]) -> FilterConfig:
        """Build from a TOML table such as ``[filter]``; unknown keys and bad values raise
        ConfigError naming the key."""
        if not isinstance(table, Mapping):
            raise ConfigError("filter", f"expected a table, got {type(table).__name__}")
        return load(cls, dict(table))

    def replace(self, **changes: object) -> FilterConfig:
        """A copy with some fields changed (validated)."""
        return load(type(self), {**self.to_dict(), **changes})


INSTALLATION_KEYS: tuple[str, ...] = (
    # the vehicle: wheel geometry, mounting, wheel-speed/NHC noise, vibration at rest
    "wheel_radius_m", "wheel_radius_std_m", "lever_arm_m", "mounting_deg", "meas_std_mps",
    "static_gyro_dps", "static_accel_mps2",
    # the module: sensor-noise profile and what a sample means
    "arw_deg_sqrt_h", "vrw_m_s_sqrt_h", "gyro_bias_std_deg_h", "accel_bias_std_mgal",
    "gyro_scale_std_ppm", "axle_gyro_scale_std_ppm", "accel_scale_std_ppm", "correlation_time_s",
    "gyro_cross_axis_ppm", "gyro_misalignment_std_deg",
    "imu_sample",
)
"""The FilterConfig keys that describe the installation (vehicle and module) rather than the
run: a capture's installation record holds these (`wheelinsd.io.installation`; SPEC.md, capture
metadata). Names not (yet) fields of FilterConfig are skipped by `installation.keys()`."""

_BOUNDS = bounds(FilterConfig)
_RANGES: dict[str, Bound] = {k: b for k, (n, b) in _BOUNDS.items() if n == 0}
"""Scalar keys' ranges, read from the fields' constraints (docs/filter.md shows them)."""
_VECTORS: dict[str, tuple[int, Bound]] = {k: (n, b) for k, (n, b) in _BOUNDS.items() if n}
"""Vector keys: (length, range of each element)."""
