"""Every measurement model's Jacobian H (the registry of `wheelinsd.core.measurements`) against
central finite differences of its measurement function over a perturbed state.

The measurement functions h are written here from the paper's equations
(../shared/reference/three-measurement-models.md, eq. 10-21) with scipy's Rotation for the
attitude, not taken from the code. The error-state convention is the one the core's feedback
(`NavState.correct`) applies, pinned by `test_error_convention_is_the_cores_feedback`:
the true state is the nominal one corrected by dx,

    r = r^ - dr,  v = v^ - dv,  C_b^n = exp((phi x)) C^_b^n,  b = b^ + db,  s = s^ + ds,

the corrected sensor is (raw - b) / (1 + s), and the innovation is z = h(nominal) - measured,
so H = -dh(true(dx))/d(dx) at dx = 0.

Where the paper linearises less than exactly (the vehicle frame's attitude error is the heading
alone, eq. 13; the road normal is fixed, eq. 20; the errors are constant over the displacement
interval, eq. 17) the measurement function here makes the same modelling choice, and a separate
test measures what the choice costs against the fully nonlinear function.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wheelinsd.core import FilterConfig, FilterCore, measurements, models
from wheelinsd.core.layout import ATT, BA, BG, N_STATES, POS, SA, SG, TERM_LEN, VEL
from wheelinsd.core.measurements import displacement as displacement_module
from wheelinsd.core.mechanization import (
    STATE_Q,
    STATE_R,
    STATE_V,
    STATE_W,
    STATE_W2,
    propagate,
    refresh_fn,
)

Rotation = pytest.importorskip("scipy.spatial.transform").Rotation

EPS = 1e-6  # finite-difference step for every error state (rad, m, m/s, rad/s, relative)
A_BV = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # wheel axes in v at 0


@dataclass(frozen=True)
class Nominal:
    """The filter's nominal state and the raw sensor sample it is linearised at."""

    r: np.ndarray
    v: np.ndarray
    c_bn: np.ndarray
    bg: np.ndarray
    ba: np.ndarray
    sg: np.ndarray
    sa: np.ndarray
    raw_gyro: np.ndarray
    lever: np.ndarray
    axle: np.ndarray
    radius: float

    @property
    def w(self) -> np.ndarray:
        return (self.raw_gyro - self.bg) / (1.0 + self.sg)


def corrected(x: Nominal, dx: np.ndarray) -> Nominal:
    """The true state of the error dx (the feedback's convention, module docstring)."""
    rot = Rotation.from_rotvec(dx[ATT : ATT + 3]).as_matrix()
    return replace(
        x, r=x.r - dx[POS : POS + 3], v=x.v - dx[VEL : VEL + 3], c_bn=rot @ x.c_bn,
        bg=x.bg + dx[BG : BG + 3], ba=x.ba + dx[BA : BA + 3],
        sg=x.sg + dx[SG : SG + 3], sa=x.sa + dx[SA : SA + 3],
    )


def vehicle_heading_roll(c_bn: np.ndarray, axle: np.ndarray) -> tuple[float, float]:
    """Eq. (1), (12) with the axle carrying the vehicle roll: heading = heading of the axle in
    n - 90 deg, roll = its elevation, pitch zero."""
    y = c_bn @ axle
    return math.atan2(y[1], y[0]) - 0.5 * math.pi, math.asin(y[2] / np.linalg.norm(y))


def c_nv_of(heading: float, roll: float) -> np.ndarray:
    """C_n^v of a vehicle at (roll, 0, heading): eq. (4) with the vehicle's roll."""
    return Rotation.from_euler("ZYX", [heading, 0.0, roll]).as_matrix().T


def jacobian(h, n_rows: int) -> np.ndarray:
    """H = -dh/d(dx) by central differences."""
    out = np.zeros((n_rows, N_STATES))
    for i in range(N_STATES):
        e = np.zeros(N_STATES)
        e[i] = EPS
        out[:, i] = -(h(e) - h(-e)) / (2.0 * EPS)
    return out


def assert_jacobian(h_code: np.ndarray, h_fd: np.ndarray, rtol_sensor: float = 0.0) -> None:
    """Column by column, to 1e-7 of the column's size (central differences reach ~1e-10);
    the sensor columns also to ``rtol_sensor`` (see `test_sensor_scale_linearisation`)."""
    for i in range(N_STATES):
        size = max(1.0, float(np.abs(h_fd[:, i]).max()))
        tol = 1e-7 * size + (rtol_sensor * size if i >= BG else 0.0)
        err = float(np.abs(h_code[:, i] - h_fd[:, i]).max())
        assert err <= tol, f"column {i}: code {h_code[:, i]} vs finite differences {h_fd[:, i]}"


def test_error_convention_is_the_cores_feedback():
    """`corrected` is what FilterCore does with an estimated error dx: position and velocity
    minus dx, attitude exp((phi x)) C, biases and scale factors plus dx (the rate then
    (raw - b) / (1 + s))."""
    core = FilterCore(FilterConfig())
    f = np.array([0.3, -0.2, -9.79])
    for i in range(300):  # 1.5 s at rest: aligned
        core.step(i * 0.005, 0.001, -0.002, 0.0005, *f)
    assert core.status == "navigating"
    s0 = list(core.nav.state)
    sensor0 = core.nav.sensor.copy()
    dx = np.linspace(-0.02, 0.03, N_STATES)
    raw = np.array([[1.5, 0.1, -0.2, 0.05, 0.3, -0.2, -9.79],
                    [1.505, 0.12, -0.21, 0.04, 0.31, -0.2, -9.78]])
    core.nav.correct(dx, raw)
    s1 = core.nav.state
    c0 = Rotation.from_quat([*s0[STATE_Q + 1 : STATE_Q + 4], s0[STATE_Q]]).as_matrix()
    c1 = Rotation.from_quat([*s1[STATE_Q + 1 : STATE_Q + 4], s1[STATE_Q]]).as_matrix()
    nominal = Nominal(r=np.array(s0[STATE_R : STATE_R + 3]), v=np.array(s0[STATE_V : STATE_V + 3]),
                      c_bn=c0, bg=sensor0[0:3], ba=sensor0[3:6], sg=sensor0[6:9],
                      sa=sensor0[9:12], raw_gyro=raw[-1, 1:4], lever=np.zeros(3),
                      axle=np.array([1.0, 0.0, 0.0]), radius=0.1)
    want = corrected(nominal, dx)
    np.testing.assert_allclose(s1[STATE_R : STATE_R + 3], want.r, atol=1e-15)
    np.testing.assert_allclose(s1[STATE_V : STATE_V + 3], want.v, atol=1e-15)
    np.testing.assert_allclose(c1, want.c_bn, atol=1e-14)
    np.testing.assert_allclose(core.nav.sensor,
                               np.concatenate([want.bg, want.ba, want.sg, want.sa]), atol=1e-15)
    np.testing.assert_allclose(s1[STATE_W : STATE_W + 3], want.w, atol=1e-15)


# -- a rotating wheel --------------------------------------------------------------------------

def angles(lo: float, hi: float):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


@st.composite
def wheel_states(draw, bank_deg: float = 0.0, sensor_scale: float = 0.0, speed_max: float = 3.0,
                 errors: bool = True):
    """A wheel rolling at up to ``speed_max`` m/s and turning, at any heading and wheel angle,
    with small mounting angles, a road banked up to ``bank_deg``, and a nominal state a little
    off the truth (velocity, attitude, sensor biases; scale factors up to ``sensor_scale``);
    ``errors=False``: the nominal state is the truth (sensor biases and scales still drawn)."""
    deg = math.pi / 180.0
    heading = draw(angles(-math.pi, math.pi))
    bank = draw(angles(-bank_deg, bank_deg)) * deg
    wheel_angle = draw(angles(-math.pi, math.pi))
    mount = (draw(angles(-3.0, 3.0)) * deg, draw(angles(-3.0, 3.0)) * deg)
    speed = draw(angles(0.2, speed_max)) * draw(st.sampled_from([1.0, -1.0]))
    yaw_rate = draw(angles(-0.8, 0.8))
    radius = draw(st.sampled_from([0.097, 0.3]))
    lever = np.array([draw(angles(-0.03, 0.03)) for _ in range(3)])
    c_vn = Rotation.from_euler("ZYX", [heading, 0.0, bank]).as_matrix()
    c_bw = Rotation.from_euler("ZY", [mount[1], mount[0]]).as_matrix()  # eq. (3)
    c_wv = A_BV @ Rotation.from_rotvec([wheel_angle, 0.0, 0.0]).as_matrix()
    c_true = c_vn @ c_wv @ c_bw
    axle = models.axle_in_body(*mount)
    assert np.allclose(c_true @ axle, c_vn[:, 1])  # the axle is the vehicle's right axis
    w_true = -speed / radius * axle + c_true.T @ (c_vn @ np.array([0.0, 0.0, yaw_rate]))
    v_true = c_vn @ np.array([speed, 0.0, 0.0]) - c_true @ np.cross(w_true, lever)

    def small(scale: float) -> np.ndarray:
        return np.array([draw(angles(-scale, scale)) for _ in range(3)])

    def error(scale: float) -> np.ndarray:
        return small(scale) if errors else np.zeros(3)

    sg = small(sensor_scale)
    bg = small(0.02)
    w_nominal = w_true + error(0.01)
    return Nominal(
        r=small(100.0), v=v_true + error(0.03),
        c_bn=Rotation.from_rotvec(error(0.01)).as_matrix() @ c_true,
        bg=bg, ba=small(0.05), sg=sg, sa=small(sensor_scale),
        raw_gyro=w_nominal * (1.0 + sg) + bg, lever=lever, axle=axle, radius=radius,
    )


# -- velocity model, eq. (10)-(14) ---------------------------------------------------------------

def h_velocity(x: Nominal, full_frame: bool = False):
    """Eq. (13) minus eq. (11): the INS wheel-centre velocity in v minus (wheel speed, 0, 0),
    the speed -r (axle . w) from the corrected gyro (eq. 10). The vehicle frame follows the
    heading error alone (eq. 13: dpsi = [0, 0, phi_z]), or with ``full_frame`` the whole
    perturbed attitude (the exact nonlinear function)."""
    heading, roll = vehicle_heading_roll(x.c_bn, x.axle)

    def h(dx: np.ndarray) -> np.ndarray:
        t = corrected(x, dx)
        w = t.w
        if full_frame:
            c_nv = c_nv_of(*vehicle_heading_roll(t.c_bn, t.axle))
        else:
            c_nv = c_nv_of(heading + dx[ATT + 2], roll)
        v_wc = t.v + t.c_bn @ np.cross(w, t.lever)
        return c_nv @ v_wc - np.array([-t.radius * float(t.axle @ w), 0.0, 0.0])

    return h


def nominal_model(name: str, x: Nominal, k: int = 1
                  ) -> tuple[measurements.MeasurementModel, measurements.Epoch]:
    """The model registered as ``name`` for the nominal state's wheel, and an epoch of ``k``
    equal samples at the nominal state (the instantaneous models read its end)."""
    wheel = models.Wheel.make(x.axle, x.lever, x.radius, np.full(3, 0.05))
    config = FilterConfig(wheel_radius_m=x.radius, zupt_std_mps=0.005)
    gyro = np.tile(x.w, (k, 1))
    epoch = measurements.Epoch(
        t=np.arange(k) * 0.005, dt=np.full(k, 0.5 / k), gyro=gyro,
        c_all=np.tile(x.c_bn, (k, 1, 1)), speed=models.wheel_speed(gyro, x.axle, x.radius),
        sums=np.zeros((1, TERM_LEN)), c_bn=x.c_bn,
        c_nv=models.vehicle_frame(x.c_bn, x.axle), v_n=x.v, r_n=x.r)
    return measurements.model_class(name)(config, wheel), epoch


def registered(name: str, x: Nominal, k: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """z and H of the model registered as ``name`` at the nominal state (`nominal_model`)."""
    model, epoch = nominal_model(name, x, k)
    update = model.measure(epoch)
    return update.z, update.H


def code_velocity(x: Nominal) -> tuple[np.ndarray, np.ndarray]:
    return registered("velocity", x)


@settings(max_examples=60, deadline=None)
@given(wheel_states(bank_deg=5.0))
def test_velocity_model_jacobian(x):
    h = h_velocity(x)
    z, H = code_velocity(x)
    np.testing.assert_allclose(z, h(np.zeros(N_STATES)), atol=1e-12)
    assert_jacobian(H, jacobian(h, 3))


@settings(max_examples=60, deadline=None)
@given(wheel_states(bank_deg=5.0), st.booleans())
def test_velocity_model_heading_only_frame_costs_at_most_the_bank_and_the_nhc_residual(x, level):
    """Against the fully nonlinear function (the vehicle frame from the whole perturbed
    attitude) the code's H differs only in the attitude columns, by at most
    |v_x| |tan(bank)| + |(v_y, v_z)| per rad (v the INS wheel-centre velocity in v): a tilt
    error turns the axle's heading on a banked road, and a roll error turns the NHC rows into
    the residual lateral/vertical velocity. Measured: the bound is reached within 0.1 %; at
    1.5 m/s on a 5 deg bank it is 0.13 m/s per rad. On a level road with the NHC holding at the
    nominal state the heading-only frame is exact."""
    if level:  # level the road: undo the nominal bank about the vehicle's forward axis
        heading, tilt = vehicle_heading_roll(x.c_bn, x.axle)
        fwd = c_nv_of(heading, tilt)[0]
        x = replace(x, c_bn=Rotation.from_rotvec(-tilt * fwd).as_matrix() @ x.c_bn)
    _, H = code_velocity(x)
    full = jacobian(h_velocity(x, full_frame=True), 3)
    att = np.zeros(N_STATES, dtype=bool)
    att[ATT : ATT + 3] = True
    assert_jacobian(np.where(att, full, H), full)
    c_nv = models.vehicle_frame(x.c_bn, x.axle)
    v = c_nv @ (x.v + x.c_bn @ np.cross(x.w, x.lever))
    _, roll = vehicle_heading_roll(x.c_bn, x.axle)
    bound = abs(v[0]) * abs(math.tan(roll)) + math.hypot(v[1], v[2])
    assert float(np.abs(H - full)[:, att].max()) <= bound * (1.0 + 1e-6) + 1e-7


@settings(max_examples=30, deadline=None)
@given(wheel_states(errors=False))
def test_velocity_model_is_exact_on_a_level_road_when_the_nhc_holds(x):
    """The nominal state is the truth of a wheel rolling on a level road: the heading-only
    vehicle frame of eq. (13) is then the exact linearisation in every column."""
    assert abs(vehicle_heading_roll(x.c_bn, x.axle)[1]) < 1e-12
    _, H = code_velocity(x)
    assert_jacobian(H, jacobian(h_velocity(x, full_frame=True), 3))


@settings(max_examples=40, deadline=None)
@given(wheel_states(bank_deg=5.0, sensor_scale=0.01))
def test_sensor_scale_linearisation(x):
    """With estimated scale factors s the corrected rate is (raw - b) / (1 + s), so an error
    db moves it by -db / (1 + s); the code's H takes 1 + s as 1 (eq. 6-7's additive error
    model), which costs at most |s| of a sensor column and nothing elsewhere."""
    s_max = float(np.abs(x.sg).max())
    for h, code in ((h_velocity(x), code_velocity), (h_contact(x), code_contact)):
        assert_jacobian(code(x)[1], jacobian(h, 3), rtol_sensor=1.01 * s_max)


# -- contact point zero velocity, eq. (19)-(21) --------------------------------------------------

def h_contact(x: Nominal, full_frame: bool = False):
    """Eq. (19): the contact point's velocity in n, v + C (w x l_p), with l_p = l + r C_n^b d
    (eq. 20: the point a radius below the wheel centre along the road normal d, here the
    vehicle's down axis, fixed; with ``full_frame`` taken from the perturbed attitude)."""
    heading, roll = vehicle_heading_roll(x.c_bn, x.axle)
    down = c_nv_of(heading, roll)[2]

    def h(dx: np.ndarray) -> np.ndarray:
        t = corrected(x, dx)
        d = c_nv_of(*vehicle_heading_roll(t.c_bn, t.axle))[2] if full_frame else down
        lp = t.lever + t.radius * (t.c_bn.T @ d)
        return t.v + t.c_bn @ np.cross(t.w, lp)

    return h


def code_contact(x: Nominal) -> tuple[np.ndarray, np.ndarray]:
    return registered("contact", x)


@settings(max_examples=60, deadline=None)
@given(wheel_states(bank_deg=5.0))
def test_contact_model_jacobian(x):
    h = h_contact(x)
    z, H = code_contact(x)
    np.testing.assert_allclose(z, h(np.zeros(N_STATES)), atol=1e-12)
    assert_jacobian(H, jacobian(h, 3))


# -- standstill: zero velocity and zero angular rate ---------------------------------------------

def h_standstill(x: Nominal):
    """The wheel centre's velocity v + C (w x l) and the corrected rate w, both zero at rest."""

    def h(dx: np.ndarray) -> np.ndarray:
        t = corrected(x, dx)
        return np.concatenate([t.v + t.c_bn @ np.cross(t.w, t.lever), t.w])

    return h


def code_standstill(x: Nominal) -> tuple[np.ndarray, np.ndarray]:
    # a window of 10 samples: its zero-rate rows need batch means (of one sample, zero
    # velocity alone is measured)
    return registered("standstill", x, k=10)


@settings(max_examples=60, deadline=None)
@given(wheel_states(speed_max=0.2))
def test_standstill_model_jacobian(x):
    x = replace(x, v=x.v * 0.01, raw_gyro=x.raw_gyro * 0.01 + x.bg * 0.99)  # all but at rest
    h = h_standstill(x)
    z, H = code_standstill(x)
    np.testing.assert_allclose(z, h(np.zeros(N_STATES)), atol=1e-12)
    assert_jacobian(H, jacobian(h, 6))


@settings(max_examples=20, deadline=None)
@given(wheel_states(speed_max=0.2))
def test_a_standstill_window_too_short_for_its_rate_sigma_measures_zero_velocity_alone(x):
    """One or two samples (update_interval_s near a sample) give no batch-means sigma of the
    mean rate: the update keeps the zero-velocity rows, finite, and drops the zero-rate ones
    (whose infinite noise had turned P to NaN)."""
    x = replace(x, v=x.v * 0.01, raw_gyro=x.raw_gyro * 0.01 + x.bg * 0.99)
    for k in (1, 2, 3):
        z, H = registered("standstill", x, k=k)
        full, _ = code_standstill(x)
        assert z.shape == (3,) and H.shape == (3, N_STATES) and np.isfinite(H).all()
        np.testing.assert_array_equal(z, full[:3])


# -- displacement increment, eq. (15)-(18) -------------------------------------------------------

@dataclass
class Interval:
    """One displacement epoch of a FilterCore run: the nominal state after the previous epoch
    (its feedback applied), the raw rows of the interval, and what the model returned."""

    start: list[float]
    sensor: np.ndarray
    rows_before: np.ndarray  # the last two raw rows of the previous interval
    rows: np.ndarray
    z: np.ndarray
    H: np.ndarray
    span: float
    f_n_mean: np.ndarray
    c_mean: np.ndarray


@pytest.fixture(scope="module")
def displacement_epochs():
    """A simulated robot wheel (ICM-20602 errors) with the displacement model: the epochs
    once it rolls at 1.2-1.4 m/s (15 rad/s), caught at the model's call."""
    from wheelinsd import sim

    run = sim.simulate("loops", seed=1, grade="icm20602", duration=27.0)
    samples = np.column_stack([run.t_s, run.gyro[0], run.accel[0]])
    config = FilterConfig(model="displacement", wheel_radius_m=run.config.radius,
                          lever_arm_m=run.config.lever_arm)
    core = FilterCore(config)
    after_epoch: dict[float, tuple[list[float], np.ndarray]] = {}
    calls = []
    nav_epoch, model = FilterCore._nav_epoch, displacement_module.displacement_model

    def recording_epoch(self):
        nav_epoch(self)
        after_epoch[self._epoch_t] = (list(self.nav.state), self.nav.sensor.copy())

    def recording_model(*args, **kwargs):
        out = model(*args, **kwargs)
        calls.append((core._epoch_t, args, out))
        return out

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(FilterCore, "_nav_epoch", recording_epoch)
        mp.setattr(displacement_module, "displacement_model", recording_model)
        core.run(samples)
    epochs = []
    for t_end, args, (z, H, _) in calls[-3:]:
        t_start = max(t for t in after_epoch if t < t_end)
        start, sensor = after_epoch[t_start]
        t = samples[:, 0]
        epochs.append(Interval(start, sensor, samples[t <= t_start][-2:],
                               samples[(t > t_start) & (t <= t_end)], z, H, args[2], args[3],
                               args[4]))
    assert len(epochs) == 3 and all(abs(float(e.rows[:, 1].mean())) > 12.0 for e in epochs)
    return epochs, config


def _interval_outcome(ep: Interval, config: FilterConfig, dx: np.ndarray):
    """Re-run the interval's mechanization from the start state corrected by dx (the same
    error-state convention): returns the displacement innovation and the end state.

    The innovation is the INS wheel-centre displacement (r + C l at the end minus at the
    start) minus the wheel's: the trapezoid over the IMU epochs of -r (axle . w) times the
    level forward axis of each epoch's attitude (eq. 15), from the start sample on."""
    lever = np.array(config.lever_arm_m)
    axle = models.axle_in_body(0.0, 0.0)
    sensor = ep.sensor + dx[BG:]
    bg, ba, sg, sa = sensor[0:3], sensor[3:6], sensor[6:9], sensor[9:12]
    s = list(ep.start)
    c0 = Rotation.from_rotvec(dx[ATT : ATT + 3]).as_matrix() @ _c_of(s[STATE_Q : STATE_Q + 4])
    x, y, z, w = Rotation.from_matrix(c0).as_quat()
    s[STATE_Q : STATE_Q + 4] = [w, x, y, z]
    r0 = np.array(s[STATE_R : STATE_R + 3]) - dx[POS : POS + 3]
    s[STATE_R : STATE_R + 3] = r0.tolist()
    s[STATE_V : STATE_V + 3] = (np.array(s[STATE_V : STATE_V + 3]) - dx[VEL : VEL + 3]).tolist()
    gyro_before = (ep.rows_before[:, 1:4] - bg) / (1.0 + sg)
    s[STATE_W : STATE_W + 3] = gyro_before[-1].tolist()
    s[STATE_W2 : STATE_W2 + 3] = gyro_before[-2].tolist()
    refresh_fn(s, ((ep.rows_before[-1, 4:7] - ba) / (1.0 + sa)).tolist())
    correction = (*bg, *(1.0 / (1.0 + sg)), *ba, *(1.0 / (1.0 + sa)))
    log: list[float] = []
    propagate(s, ep.rows.tolist(), correction, config.gravity, log)
    states = np.array(log).reshape(-1, 10)
    c_all = np.array([_c_of(q) for q in states[:, :4]])

    def forward(c: np.ndarray) -> np.ndarray:
        yv = c @ axle
        return np.array([yv[1], -yv[0], 0.0]) / math.hypot(yv[0], yv[1])

    speed = -config.wheel_radius_m * (np.vstack([gyro_before[-1:],
                                                 (ep.rows[:, 1:4] - bg) / (1.0 + sg)]) @ axle)
    sx = speed[:, None] * np.array([forward(c) for c in [c0, *c_all]])
    dt = np.diff(np.concatenate([[ep.start[0]], ep.rows[:, 0]]))
    wheel = 0.5 * (dt[:, None] * (sx[1:] + sx[:-1])).sum(axis=0)
    ins = (states[-1, 4:7] + c_all[-1] @ lever) - (r0 + c0 @ lever)
    return ins - wheel, (states[-1, 4:7], states[-1, 7:10], c_all[-1], sensor)


def _c_of(q) -> np.ndarray:
    return Rotation.from_quat([q[1], q[2], q[3], q[0]]).as_matrix()


def _end_error(nominal, true) -> np.ndarray:
    """The error state at the end of the interval (convention of `corrected`)."""
    r0, v0, c0, s0 = nominal
    r1, v1, c1, s1 = true
    return np.concatenate([r0 - r1, v0 - v1, Rotation.from_matrix(c1 @ c0.T).as_rotvec(),
                           s1 - s0])


def _exact_displacement_jacobian(ep: Interval, config: FilterConfig):
    """H of the error state at the update epoch, exactly: the innovation's derivative by
    the error at the interval's start (finite differences over the re-run mechanization)
    times the inverse of the interval's transition of the error state (also by differences):
    no assumption that the errors stay constant over the interval."""
    z0, d_start, phi = interval_differences(_interval_outcome, ep, config, N_STATES)
    return z0, -d_start @ np.linalg.inv(phi)


def interval_differences(outcome, ep: Interval, config: FilterConfig, n: int
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """By central differences over ``outcome(ep, config, dx)`` (the innovation and the end
    state with an error ``dx`` (n,) at the interval's start): the innovation, its derivative
    (3, n) by the start error and the 21 error states' at the end (21, n)."""
    zero = np.zeros(n)
    z0, end0 = outcome(ep, config, zero)
    d_start = np.zeros((3, n))
    phi = np.zeros((N_STATES, n))
    for i in range(n):
        e = zero.copy()
        e[i] = EPS
        zp, endp = outcome(ep, config, e)
        zm, endm = outcome(ep, config, -e)
        d_start[:, i] = (zp - zm) / (2.0 * EPS)
        phi[:, i] = (_end_error(end0, endp) - _end_error(end0, endm)) / (2.0 * EPS)
    return z0, d_start, phi


def test_displacement_model_jacobian(displacement_epochs):
    """The displacement model against the exact linearisation of the displacement over the
    interval (0.5 s, 1.2 wheel turns at 15 rad/s).

    Exact: the innovation, the position columns (zero: the start and end positions share
    their error) and the velocity columns (T I, eq. 18). The rest follows eq. (17)-(18)'s
    errors held constant over the interval and interval means of C and f^n, which the wheel's
    rotation within the interval makes approximate; measured on these epochs: attitude within
    3.8 % of its block, accelerometer bias 0.027 and scale 0.069 (block sizes 0.125, 0.7),
    the axle gyro's bias and scale within 4.2 % (the T^3/6 tilt term included), the cross-axle
    gyro biases 0.08 m per rad/s (their exact columns are 0.01-0.09: approximated as ~0).
    Before the T^3/6 term the axle gyro columns had the wrong sign (bias +0.049 against an
    exact -0.158, scale -0.70 against +2.28)."""
    epochs, config = displacement_epochs
    axle = BG + int(np.argmax(np.abs(models.axle_in_body(*config.mounting_deg))))
    for ep in epochs:
        z, exact = _exact_displacement_jacobian(ep, config)
        # (1e-6 m: the core's first trapezoid half-step takes the previous epoch's last wheel
        # speed before that epoch's feedback, this function after it)
        np.testing.assert_allclose(ep.z, z, atol=1e-6)
        H = ep.H
        diff = np.abs(H - exact)
        np.testing.assert_allclose(H[:, POS : VEL + 3], exact[:, POS : VEL + 3], atol=1e-7)
        assert diff[:, ATT : ATT + 3].max() < 0.05 * np.abs(exact[:, ATT : ATT + 3]).max()
        assert diff[:, BA : BA + 3].max() < 0.04
        assert diff[:, SA : SA + 3].max() < 0.1
        for col in (axle, axle + SG - BG):  # bias and scale of the axle gyro
            assert diff[:, col].max() < 0.06 * np.abs(exact[:, col]).max()
        cross = [c for c in range(BG, BG + 3) if c != axle]
        assert diff[:, cross].max() < 0.1
        assert diff[:, [c + SG - BG for c in cross]].max() < 0.01


CHECKED = {
    "velocity": test_velocity_model_jacobian,
    "contact": test_contact_model_jacobian,
    "standstill": test_standstill_model_jacobian,
    "displacement": test_displacement_model_jacobian,
}


def test_every_registered_model_has_its_jacobian_checked_here():
    """The registry (selectable models and the standstill update) is what this file covers:
    a model added to `measurements.BUILTIN` without a finite-difference check fails here."""
    assert set(measurements.names(selectable_only=False)) == set(CHECKED)
