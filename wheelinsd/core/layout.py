"""Every positional layout of the filter core, named once.

Error state (paper eq. 5): 21 states in seven 3-blocks. As in FilterPy and robot_localization
the names are offsets of each block (``POS`` ... ``SA``, for ``x[POS + i]`` and fancy indices)
and slices of the same blocks (``POSITION`` ... ``ACCEL_SCALE``, for ``x[POSITION]``).
`ERROR_STATE` lists the blocks in order; a test checks they cover 0..20 exactly once.

Optional (`gyro_misalignment_std_deg` > 0): two more states after them, the gyro's axis
misalignment that couples the spin about the axle into the two other gyro axes
(``MIS``/`GYRO_MISALIGNMENT`, `N_MISALIGNED` in all; docs/filter.md "Gyro misalignment"). A
core without them keeps the 21 states and their bits.

The other rows the core keeps: an IMU sample ``[t, gyro xyz, accel xyz]`` (`SAMPLE_*`), the
mechanization's log of each sample (`LOG_*`: quaternion, position, velocity; written by
`mechanization.propagate`), the estimated sensor errors ``[b_g, b_a, s_g, s_a]`` (`SENSOR_*`:
the error state's last 12 entries), and the per-sample terms of the covariance propagation
``[C, C diag(w), C diag(f)]`` (`TERM_*`: `ekf.sample_terms`, `ekf.interval_sums`). The
mechanization's own flat state list is laid out beside its loop (``mechanization.STATE_*``).
"""

from __future__ import annotations

# -- error state (21) -------------------------------------------------------------------------
N_STATES = 21
POS, VEL, ATT, BG, BA, SG, SA = 0, 3, 6, 9, 12, 15, 18
POSITION = slice(POS, POS + 3)  # dr^n, m
VELOCITY = slice(VEL, VEL + 3)  # dv^n, m/s
ATTITUDE = slice(ATT, ATT + 3)  # phi (n), rad
GYRO_BIAS = slice(BG, BG + 3)  # b_g, rad/s
ACCEL_BIAS = slice(BA, BA + 3)  # b_a, m/s^2
GYRO_SCALE = slice(SG, SG + 3)  # s_g, relative
ACCEL_SCALE = slice(SA, SA + 3)  # s_a, relative
SENSOR_ERRORS = slice(BG, N_STATES)  # [b_g, b_a, s_g, s_a]
ERROR_STATE: tuple[tuple[str, slice], ...] = (
    ("position", POSITION),
    ("velocity", VELOCITY),
    ("attitude", ATTITUDE),
    ("gyro_bias", GYRO_BIAS),
    ("accel_bias", ACCEL_BIAS),
    ("gyro_scale", GYRO_SCALE),
    ("accel_scale", ACCEL_SCALE),
)

# -- optional: the gyro misalignment of the two axes across the spin axis (2) ---------------
MIS = N_STATES
GYRO_MISALIGNMENT = slice(MIS, MIS + 2)  # M[j, a] of the two axes j != a (the spin axis a), rad
N_MISALIGNED = MIS + 2  # the error state with them


def across(axis: int) -> list[int]:
    """The two board axes other than the spin ``axis`` (`models.spin_axis`), in order: the
    axes j of the misalignment states M[j, axis]."""
    return [j for j in range(3) if j != axis]


# -- estimated sensor errors (12): the error state's SENSOR_ERRORS, offset by BG ---------------
SENSOR_LEN = N_STATES - BG
SENSOR_GYRO_BIAS = slice(BG - BG, BG - BG + 3)
SENSOR_ACCEL_BIAS = slice(BA - BG, BA - BG + 3)
SENSOR_GYRO_SCALE = slice(SG - BG, SG - BG + 3)
SENSOR_ACCEL_SCALE = slice(SA - BG, SA - BG + 3)
SENSOR_BIASES = [0, 1, 2, 3, 4, 5]  # b_g, b_a: as a fancy index (a copy, in sample order)
SENSOR_SCALES = [6, 7, 8, 9, 10, 11]  # s_g, s_a

# -- an IMU sample row [t, gyro xyz, accel xyz] ------------------------------------------------
SAMPLE_LEN = 7
SAMPLE_T = 0
SAMPLE_GYRO = slice(1, 4)  # rad/s, b
SAMPLE_ACCEL = slice(4, 7)  # m/s^2, b
SAMPLE_IMU = slice(1, 7)  # gyro and accel
CORRECTED_GYRO = slice(0, 3)  # of a corrected [gyro, accel] row (NavState.corrected)
CORRECTED_ACCEL = slice(3, 6)

# -- the mechanization's log row per sample (mechanization.propagate's ``qlog``) -------------
LOG_LEN = 10
LOG_QUAT = slice(0, 4)  # C_b^n, scalar first
LOG_POS = slice(4, 7)  # IMU position, n, m
LOG_VEL = slice(7, 10)  # IMU velocity, n, m/s
LOG_POS_VEL_TAIL = -6  # the last row's position and velocity: log[LOG_POS_VEL_TAIL:]

# -- the core's recorded output row (FilterCore.trajectory) -----------------------------------
OUT_LEN = 13
OUT_POSE = slice(0, 9)  # t, wheel centre NED, roll, pitch, heading, speed, distance
OUT_STD = slice(9, 13)  # std north, east, down, heading

# -- the covariance propagation's per-sample terms (ekf.sample_terms), each a row-major 3x3 ---
TERM_LEN = 27
TERM_C = slice(0, 9)  # C_b^n
TERM_CW = slice(9, 18)  # C_b^n diag(w)
TERM_CF = slice(18, 27)  # C_b^n diag(f)
