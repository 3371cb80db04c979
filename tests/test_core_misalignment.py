"""The gyro misalignment states (`gyro_misalignment_std_deg`, `layout.GYRO_MISALIGNMENT`):
their transition blocks and measurement columns against finite differences of the
mechanization and of the measurement functions of tests/test_core_jacobians.py (written there
from the paper's equations, not from the code), their feedback, and that a core without them
keeps its 21 states.

The misalignment m_j (j the two board axes across the spin axis a) adds m_j w_a to gyro axis
j; the filter's estimate is taken out of the raw rows (raw_j - m_j raw_a, `NavState.unmix`);
the true state is the estimate plus the error dm, as for the biases (the convention of
`test_core_jacobians.corrected`)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from test_core_jacobians import (
    EPS,
    Interval,
    Nominal,
    _interval_outcome,
    h_contact,
    h_standstill,
    h_velocity,
    interval_differences,
    nominal_model,
    wheel_states,
)

from wheelinsd import sim
from wheelinsd.core import FilterConfig, FilterCore, models
from wheelinsd.core.ekf import (
    interval_sums,
    spin_terms,
    transition_matrices,
    with_misalignment,
)
from wheelinsd.core.epocharrays import epoch_arrays
from wheelinsd.core.layout import (
    ATT,
    BG,
    GYRO_MISALIGNMENT,
    MIS,
    N_MISALIGNED,
    N_STATES,
    TERM_LEN,
    VEL,
    across,
)
from wheelinsd.core.measurements import displacement as displacement_module
from wheelinsd.core.mechanization import STATE_Q, STATE_V, STATE_W, STATE_W2, propagate
from wheelinsd.units import DEG

Rotation = pytest.importorskip("scipy.spatial.transform").Rotation


def unmixed(raw: np.ndarray, dm: np.ndarray, spin: int) -> np.ndarray:
    """Raw gyro values (..., 3) with a misalignment dm taken out, as the core does."""
    out = np.array(raw, dtype=float)
    for m_j, j in zip(dm, across(spin), strict=True):
        out[..., j] -= m_j * raw[..., spin]
    return out


# -- measurement columns of the instant models -------------------------------------------------

def code_columns(name: str, x: Nominal) -> np.ndarray:
    """The registered model's misalignment columns at the nominal state (an epoch of one
    sample; ten for the standstill update, whose zero-rate rows need batch means)."""
    model, epoch = nominal_model(name, x, 10 if name == "standstill" else 1)
    update = model.measure(epoch)
    return np.asarray(model.misalignment_columns(epoch, update, models.spin_axis(x.axle)))


def fd_columns(h_of, x: Nominal, n_rows: int) -> tuple[np.ndarray, np.ndarray]:
    """-dh/d(dm) by central differences (the raw rate unmixed by the true misalignment), and
    the relative size of what the code's first-order column leaves out: it takes the spin
    rate w_a for raw_a / (1 + s_j), as the bias and scale columns take 1 + s as 1."""
    a = models.spin_axis(x.axle)
    out = np.zeros((n_rows, 2))
    for c in range(2):
        e = np.zeros(2)
        e[c] = EPS
        hp = h_of(replace(x, raw_gyro=unmixed(x.raw_gyro, e, a)))(np.zeros(N_STATES))
        hm = h_of(replace(x, raw_gyro=unmixed(x.raw_gyro, -e, a)))(np.zeros(N_STATES))
        out[:, c] = -(hp - hm) / (2.0 * EPS)
    ratio = max(abs(x.raw_gyro[a] / ((1.0 + x.sg[j]) * x.w[a]) - 1.0) for j in across(a))
    return out, np.full(2, ratio)


def assert_columns(code: np.ndarray, fd: np.ndarray, rel: np.ndarray) -> None:
    for c in range(2):
        size = max(1.0, float(np.abs(fd[:, c]).max()))
        err = float(np.abs(code[:, c] - fd[:, c]).max())
        column = max(float(np.abs(fd[:, c]).max()), float(np.abs(code[:, c]).max()))
        assert err <= 1e-7 * size + 1.01 * rel[c] * column, (
            f"column {c}: code {code[:, c]} vs finite differences {fd[:, c]}")


@settings(max_examples=40, deadline=None)
@given(wheel_states(bank_deg=5.0, sensor_scale=0.01))
def test_velocity_and_contact_misalignment_columns_match_finite_differences(x):
    for name, h_of in (("velocity", h_velocity), ("contact", h_contact)):
        fd, rel = fd_columns(h_of, x, 3)
        assert_columns(code_columns(name, x), fd, rel)


@settings(max_examples=40, deadline=None)
@given(wheel_states(speed_max=0.2))
def test_standstill_misalignment_columns_match_finite_differences(x):
    x = replace(x, v=x.v * 0.01, raw_gyro=x.raw_gyro * 0.01 + x.bg * 0.99)  # all but at rest
    fd, rel = fd_columns(h_standstill, x, 6)
    assert_columns(code_columns("standstill", x), fd, rel)


# -- the displacement model's columns ------------------------------------------------------------

@pytest.fixture(scope="module")
def displacement_columns():
    """A simulated robot wheel (ICM-20602 errors) with the displacement model: the last three
    epochs once it rolls at 15 rad/s, each with the model's misalignment columns, asked at the
    model's call (test_core_jacobians.displacement_epochs, the columns added)."""
    run = sim.simulate("loops", seed=1, grade="icm20602", duration=27.0)
    samples = np.column_stack([run.t_s, run.gyro[0], run.accel[0]])
    config = FilterConfig(model="displacement", wheel_radius_m=run.config.radius,
                          lever_arm_m=run.config.lever_arm)
    core = FilterCore(config)
    after_epoch: dict[float, tuple[list[float], np.ndarray]] = {}
    calls = []
    nav_epoch = FilterCore._nav_epoch
    measure = displacement_module.DisplacementModel.measure

    def recording_epoch(self):
        nav_epoch(self)
        after_epoch[self._epoch_t] = (list(self.nav.state), self.nav.sensor.copy())

    def recording_measure(self, epoch):
        update = measure(self, epoch)
        calls.append((core._epoch_t, update, self.misalignment_columns(epoch, update, 0)))
        return update

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(FilterCore, "_nav_epoch", recording_epoch)
        mp.setattr(displacement_module.DisplacementModel, "measure", recording_measure)
        core.run(samples)
    epochs = []
    t = samples[:, 0]
    for t_end, update, columns in calls[-3:]:
        t_start = max(s for s in after_epoch if s < t_end)
        start, sensor = after_epoch[t_start]
        epochs.append((Interval(start, sensor, samples[t <= t_start][-2:],
                                samples[(t > t_start) & (t <= t_end)], update.z, update.H, 0.0,
                                np.zeros(3), np.zeros((3, 3))), columns))
    assert core._spin == 0 and all(abs(float(e.rows[:, 1].mean())) > 12.0 for e, _ in epochs)
    return epochs, config


def _outcome(ep: Interval, config: FilterConfig, dx: np.ndarray):
    """`test_core_jacobians._interval_outcome` of the 23-state error: the rows (and the two
    before, whose rates start the attitude rule) unmixed by its misalignment error."""
    dm = dx[GYRO_MISALIGNMENT]
    moved = replace(ep, rows=np.column_stack([ep.rows[:, :1], unmixed(ep.rows[:, 1:4], dm, 0),
                                              ep.rows[:, 4:]]),
                    rows_before=np.column_stack([ep.rows_before[:, :1],
                                                 unmixed(ep.rows_before[:, 1:4], dm, 0),
                                                 ep.rows_before[:, 4:]]))
    return _interval_outcome(moved, config, dx[:N_STATES])


def test_displacement_misalignment_columns_against_the_exact_linearisation(
        displacement_columns):
    """The displacement model's columns (its gyro-bias columns' interval means weighted by
    the spin rate) against the exact linearisation over the interval, as
    test_core_jacobians.test_displacement_model_jacobian does for the 21 states: the
    innovation's derivative by the error at the start times the inverse of the interval's
    transition, both by central differences over the re-run mechanization. The model holds
    the errors constant over the interval and takes interval means while the wheel turns 1.2
    times, which leaves its cross-axle gyro-bias columns 0.06-0.08 m per rad/s off (exact
    0.06-0.08; test_core_jacobians); the misalignment adds m_j w_a where a bias adds b_j, so
    its columns are off by the spin rate times that, and no more (measured: 0.89-1.16 m/rad,
    exact columns up to 0.88-1.12, spin 14.4 rad/s; ratio 1.0000)."""
    epochs, config = displacement_columns
    for ep, columns in epochs:
        _, d_start, phi21 = interval_differences(_outcome, ep, config, N_MISALIGNED)
        phi = np.zeros((N_MISALIGNED, N_MISALIGNED))
        phi[:N_STATES] = phi21
        phi[MIS:, MIS:] = np.eye(2)
        exact = -d_start @ np.linalg.inv(phi)
        cross = [BG + j for j in across(0)]
        err_bg = np.abs(ep.H[:, cross] - exact[:, cross]).max()
        spin = abs(float(np.mean(ep.rows[:, 1])))
        err_m = np.abs(columns - exact[:, GYRO_MISALIGNMENT]).max()
        assert err_m <= 1.01 * spin * err_bg


# -- transition blocks -------------------------------------------------------------------------

@pytest.fixture(scope="module")
def spinning_interval():
    """A simulated robot wheel (ideal sensors) rolling at ~15 rad/s through a loop: the
    mechanization state at an epoch and the next 0.5 s of rows."""
    run = sim.simulate("loops", seed=1, grade="ideal", duration=27.0)
    rows = np.column_stack([run.t_s, run.gyro[0], run.accel[0]])
    config = FilterConfig(wheel_radius_m=run.config.radius, lever_arm_m=run.config.lever_arm,
                          gyro_misalignment_std_deg=0.1)
    core = FilterCore(config)
    t = rows[:, 0]
    split = int(np.searchsorted(t, 25.0))
    core.run(rows[:split])
    start = list(core.nav.state)
    after = rows[(t > core.nav.t)][:100]
    assert abs(float(after[:, 1].mean())) > 12.0  # rolling
    return core, start, after


def _end(core: FilterCore, start: list[float], rows: np.ndarray, dm: np.ndarray):
    """Re-run the interval's mechanization with the rows unmixed by dm (and the start's
    previous rates, which the attitude rule uses): end velocity, attitude, log."""
    a = core._spin
    s = list(start)
    for j, m_j in zip(across(a), dm, strict=True):
        s[STATE_W + j] -= m_j * s[STATE_W + a]
        s[STATE_W2 + j] -= m_j * s[STATE_W2 + a]
    log: list[float] = []
    true_rows = np.column_stack([rows[:, :1], unmixed(rows[:, 1:4], dm, a), rows[:, 4:]])
    propagate(s, true_rows.tolist(), core.nav.correction, core.config.gravity, log)
    q = s[STATE_Q:STATE_Q + 4]
    c = Rotation.from_quat([q[1], q[2], q[3], q[0]]).as_matrix()
    return np.array(s[STATE_V:STATE_V + 3]), c, np.array(log).reshape(-1, 10)


def test_misalignment_transition_blocks_match_the_mechanization(spinning_interval):
    """Phi[phi, m] and Phi[v, m] chained over an interval (0.5 s, 1.2 wheel turns) against
    central differences of the re-run mechanization: the attitude error an error dm leaves
    at the end (C_true = exp(phi x) C), and the velocity error (v^ - v_true). Measured: the
    attitude block within 3.6 % of its size, the velocity block within 4.0 %. The gyro-bias
    columns of the two axes across the axle, which turn with the wheel in the same way, are
    off by 3.6 % and 2.7 % against the same differences: the covariance integrals take C at
    each sample's end (a phase lag of w dt / 2 = 0.04 rad at 15 rad/s and 200 Hz)."""
    core, start, rows = spinning_interval
    v0, c0, log = _end(core, start, rows, np.zeros(2))
    fd = np.zeros((6, 2))
    for col in range(2):
        e = np.zeros(2)
        e[col] = EPS
        vp, cp, _ = _end(core, start, rows, e)
        vm, cm, _ = _end(core, start, rows, -e)
        fd[:3, col] = -(vp - vm) / (2.0 * EPS)  # dv = v^ - v_true
        fd[3:, col] = (Rotation.from_matrix(cp @ c0.T).as_rotvec()
                       - Rotation.from_matrix(cm @ c0.T).as_rotvec()) / (2.0 * EPS)
    nav, cfg = core.nav, core.config
    arrays = epoch_arrays(rows, log, start[0], nav.bias6, nav.scale6, core._axle,
                          cfg.wheel_radius_m, cfg.propagation_samples, 0.0, 0.0)
    gyro = arrays.sensors[:, 0:3]
    spin_sums = interval_sums(spin_terms(arrays.c_all, gyro, core._spin), arrays.dt,
                              cfg.propagation_samples)[0]
    phis = with_misalignment(transition_matrices(arrays.sums, arrays.span,
                                                 1.0 / cfg.correlation_time_s),
                             arrays.sums, spin_sums)
    total = np.eye(N_MISALIGNED)
    for phi in phis:
        total = phi @ total
    att = total[ATT:ATT + 3, GYRO_MISALIGNMENT]
    vel = total[VEL:VEL + 3, GYRO_MISALIGNMENT]
    assert np.abs(att - fd[3:]).max() < 0.045 * np.abs(fd[3:]).max()
    assert np.abs(vel - fd[:3]).max() < 0.05 * np.abs(fd[:3]).max()
    # the misalignment stays what it was (a random constant), nothing else feeds it
    np.testing.assert_array_equal(total[MIS:, MIS:], np.eye(2))
    np.testing.assert_array_equal(total[MIS:, :MIS], 0.0)


def test_the_misalignment_blocks_leave_the_21_state_transition_as_it_was():
    rng = np.random.default_rng(5)
    span = rng.uniform(0.02, 0.06, 4)
    sums = rng.normal(size=(4, TERM_LEN)) * span[:, None]
    phi = transition_matrices(sums, span, 1.0 / 40.0)
    wide = with_misalignment(phi, sums, rng.normal(size=(4, 6)))
    np.testing.assert_array_equal(wide[:, :N_STATES, :N_STATES], phi)


# -- the state layout, the feedback and the default --------------------------------------------

def test_without_the_key_the_core_keeps_21_states_and_with_it_23():
    assert FilterCore(FilterConfig()).ekf.n == N_STATES
    core = FilterCore(FilterConfig(gyro_misalignment_std_deg=0.5))
    assert core.ekf.n == N_MISALIGNED == MIS + 2
    np.testing.assert_allclose(np.sqrt(np.diag(core.ekf.P0)[GYRO_MISALIGNMENT]), 0.5 * DEG)
    assert np.all(core.ekf.qc[GYRO_MISALIGNMENT] == 0.0)  # random constants


def test_the_feedback_unmixes_the_rows_and_the_latest_rates():
    """An update's dm is added to the estimate, the latest corrected rates are unmixed by it,
    and the rows that arrive after it are unmixed by the whole estimate."""
    core = FilterCore(FilterConfig(gyro_misalignment_std_deg=0.5))
    f = np.array([0.3, -0.2, -9.79])
    for i in range(300):  # 1.5 s at rest: aligned
        core.step(i * 0.005, 0.001, -0.002, 0.0005, *f)
    nav = core.nav
    assert nav is not None and nav.spin_axis == 0
    raw = np.array([[1.5, 10.0, -0.2, 0.05, 0.3, -0.2, -9.79],
                    [1.505, 10.2, -0.21, 0.04, 0.31, -0.2, -9.78]])
    dx = np.zeros(N_MISALIGNED)
    dx[GYRO_MISALIGNMENT] = (0.01, -0.02)
    nav.correct(dx, raw)
    np.testing.assert_allclose(nav.misalignment, (0.01, -0.02))
    bg = nav.sensor[0:3]
    want = raw[-1, 1:4] - bg - np.array([0.0, 0.01, -0.02]) * raw[-1, 1]
    np.testing.assert_allclose(nav.rate, want, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(nav.unmix(raw)[:, 2:4],
                               raw[:, 2:4] - np.outer(raw[:, 1], (0.01, -0.02)), atol=1e-15)
    kept = len(core._pending_rows()) if core._rows else 0
    core.step(1.497, 10.0, 1.0, 2.0, *f)  # before the next epoch (1.5 s)
    row = core._pending_rows()[kept]
    np.testing.assert_allclose(row[1:4], (10.0, 1.0 - 0.1, 2.0 + 0.2), atol=1e-12)


def _truth(run, core: FilterCore) -> np.ndarray:
    """The chip's own misalignment M[j, a] in board axes (the terms the states estimate)."""
    rot = run.layout[0][1]
    m = rot @ run.chip_errors[0].gyro_matrix @ rot.T
    return np.array([m[j, core._spin] for j in across(core._spin)])


def test_two_wheels_observe_each_wheels_misalignment_and_one_wheel_barely():
    """The simulated chips' own misalignment (0.1 deg per term), prior 0.1 deg: on one axle
    (50 s of loops) both wheels' estimates come within 3 sigma of their chip's, sigma below
    0.04 deg (measured 0.027-0.033; errors up to 0.025 deg); one wheel alone leaves sigma
    above 0.08 deg (its NHC sees mm/s of the wobble; docs/filter.md "Gyro misalignment")."""
    from wheelinsd.core.dual import AxleConfig, DualCore
    from wheelinsd.sim.two_wheels import SIDES, simulate_pair

    pair = simulate_pair("loops", seed=2, duration=50.0)
    configs = {}
    for side in SIDES:
        c, t = pair.runs[side].config, pair.runs[side].truth
        configs[side] = FilterConfig.from_mapping({
            "wheel_radius_m": c.radius, "lever_arm_m": list(c.lever_arm),
            "mounting_deg": list(c.mounting_deg), "initial_heading_deg": float(t.heading_deg[0]),
            "initial_position_m": [float(t.north_m[0]), float(t.east_m[0]),
                                   float(t.down_m[0])],
            "gyro_misalignment_std_deg": 0.1})
    dual = DualCore(configs, AxleConfig(pair.track_width_m))
    dual.run({s: pair.runs[s].samples() for s in SIDES})
    for side in SIDES:
        core = dual.wheels[side].core
        sd = np.sqrt(np.diag(core.ekf.P)[GYRO_MISALIGNMENT])
        truth = _truth(pair.runs[side], core)
        assert np.all(np.abs(core.nav.misalignment - truth) < 3.0 * sd), side
        assert np.all(sd < 0.04 * DEG), side
    alone = FilterCore(configs["left"])
    alone.run(pair.runs["left"].samples())
    sd = np.sqrt(np.diag(alone.ekf.P)[GYRO_MISALIGNMENT])
    assert np.all(sd > 0.08 * DEG)
    assert np.all(np.abs(alone.nav.misalignment - _truth(pair.runs["left"], alone)) < 3.0 * sd)
