"""FilterCore behaviour on simulated data: accuracy, determinism, robustness, configuration."""

import math

import numpy as np
import pytest

from wheelinsd import sim
from wheelinsd.core import FilterConfig, FilterCore
from wheelinsd.core.mechanization import STATE_V
from wheelinsd.errors import ConfigError


def _samples(scenario: str, grade: str, duration: float | None = None, seed: int = 0):
    run = sim.simulate(scenario, seed=seed, grade=grade, duration=duration)
    return np.column_stack([run.t_s, run.gyro[0], run.accel[0]]), run.truth


def _horizontal_error(truth, est) -> np.ndarray:
    n = min(len(truth), len(est))
    assert np.allclose(truth.t_s[:n], est.t_s[:n])
    return np.hypot(truth.north_m[:n] - est.north_m[:n], truth.east_m[:n] - est.east_m[:n])


@pytest.fixture(scope="module")
def loops_ideal():
    return _samples("loops", "ideal")


@pytest.fixture(scope="module")
def loops_icm():
    return _samples("loops", "icm20602")


@pytest.mark.parametrize("model", ["velocity", "displacement", "contact"])
def test_ideal_data_error_below_a_tenth_of_a_percent(loops_ideal, model):
    samples, truth = loops_ideal
    core = FilterCore(FilterConfig(model=model, initial_heading_deg=float(truth.heading_deg[0])),
                      record=True)
    core.run(samples)
    est = core.trajectory()
    assert len(est) == len(samples)
    err = _horizontal_error(truth, est)
    assert err.max() < 0.001 * truth.distance_m[-1]
    assert core.status == "navigating"
    assert core.counters["rejected_updates"] == 0


@pytest.mark.parametrize("model", ["velocity", "displacement", "contact"])
def test_icm20602_drift_below_one_percent_and_std_consistent(loops_icm, model):
    samples, truth = loops_icm
    core = FilterCore(FilterConfig(model=model, initial_heading_deg=float(truth.heading_deg[0])),
                      record=True)
    core.run(samples)
    est = core.trajectory()
    err = _horizontal_error(truth, est)
    moving = truth.distance_m[: len(err)] > 10.0
    drift = err[moving] / truth.distance_m[: len(err)][moving]
    assert drift.mean() < 0.01
    # Consistency: the normalised horizontal error stays within 3 sigma at >= 95 % of samples.
    sigma = np.hypot(est.std["std_north_m"], est.std["std_east_m"])[: len(err)]
    assert np.mean(err <= 3.0 * sigma) >= 0.95


@pytest.mark.parametrize("misalignment_deg", [0.0, 0.1])
def test_step_and_run_give_identical_bits(misalignment_deg):
    samples, truth = _samples("stop-and-go", "icm20602", duration=30.0)
    cfg = FilterConfig(model="displacement", initial_heading_deg=float(truth.heading_deg[0]),
                       gyro_misalignment_std_deg=misalignment_deg)
    a, b = FilterCore(cfg, record=True), FilterCore(cfg, record=True)
    a.run(samples[:1234])
    a.run(samples[1234:])
    for row in samples:
        b.step(*row)
    assert a.pose() == b.pose()
    assert np.array_equal(a.trajectory().as_array(), b.trajectory().as_array(), equal_nan=True)
    assert np.array_equal(a.ekf.P, b.ekf.P)
    assert np.array_equal(a.nav.misalignment, b.nav.misalignment)
    assert (a.ekf.n > 21) == (misalignment_deg > 0) and (
        misalignment_deg == 0 or np.any(a.nav.misalignment != 0))


def test_config_errors_name_the_key():
    with pytest.raises(ConfigError, match="wheel_radius_m"):
        FilterConfig.from_mapping({"wheel_radius_m": -0.1})
    with pytest.raises(ConfigError, match="no_such_key"):
        FilterConfig.from_mapping({"no_such_key": 1})
    with pytest.raises(ConfigError, match="lever_arm_m"):
        FilterConfig.from_mapping({"lever_arm_m": [0.0, "x", 0.0]})
    with pytest.raises(ConfigError, match="model"):
        FilterConfig.from_mapping({"model": "odometer"})
    assert FilterConfig.from_mapping({"model": "contact"}).model == "contact"


def test_gating_rejects_an_outlier(loops_ideal):
    samples, truth = loops_ideal
    core = FilterCore(FilterConfig(initial_heading_deg=float(truth.heading_deg[0])))
    n = len(samples) // 2
    core.run(samples[:n])
    before = core.counters["rejected_updates"]
    bad = samples[n : n + 100].copy()
    bad[:, 1] += 20.0  # the axle gyro jumps: a wheel speed of 2 m/s too much
    core.run(bad)
    assert core.counters["rejected_updates"] > before


@pytest.mark.parametrize("limit", [6, 0])
def test_a_filter_its_own_gate_locks_out_is_taken_back_by_the_wheel(loops_ideal, limit):
    """Knock the velocity off by 3 m/s while P still says 1 cm/s: every wheel update is now an
    "outlier". With the guard (default 6 in a row) the updates are forced in and the filter
    comes back; with the guard off (0) it stays locked out and the error grows without bound."""
    samples, truth = loops_ideal
    core = FilterCore(FilterConfig(initial_heading_deg=float(truth.heading_deg[0]),
                                   max_rejections_in_row=limit), record=True)
    n = len(samples) // 2
    core.run(samples[:n])
    core.nav.state[STATE_V] += 3.0
    core.nav.state[STATE_V + 1] -= 2.0
    core.run(samples[n:])
    err = _horizontal_error(truth, core.trajectory())
    if limit:  # 3 s of a ~3.6 m/s error before the guard acts: ~11 m that nothing observes
        assert core.counters["forced_updates"] >= 1
        assert core.counters["rejected_updates"] >= limit
        assert err.max() < 15.0 and err[-1] < 8.0 and core.status == "navigating"
    else:  # locked out until the next standstill; 50 m by then
        assert core.counters["forced_updates"] == 0
        assert core.counters["rejected_updates"] >= 4 * 6
        assert err.max() > 40.0


def test_a_device_that_never_rests_still_says_why_it_does_not_align(loops_ideal):
    samples, truth = loops_ideal
    shaken = samples.copy()
    shaken[:, 4:7] += np.random.default_rng(0).normal(0.0, 3.0, (len(samples), 3))
    core = FilterCore(FilterConfig())
    core.run(shaken)
    assert core.status == "aligning"
    problem = core.alignment_problem()
    assert "static_accel_mps2 1.5" in problem and "gyro spread of 0.00 deg/s" in problem
    assert 2.5 < float(problem.split("accelerometer std of ")[1].split()[0]) < 3.5
    calm = FilterCore(FilterConfig(static_accel_mps2=5.0))
    calm.run(shaken[: len(shaken) // 4])
    assert calm.status != "aligning" and calm.alignment_problem() is None


def test_non_positive_definite_covariance_is_reported_and_navigation_continues(loops_ideal):
    samples, truth = loops_ideal
    core = FilterCore(FilterConfig(initial_heading_deg=float(truth.heading_deg[0])), record=True)
    n = len(samples) // 2
    core.run(samples[:n])
    core.ekf.P[0, 0] = -1.0
    core.ekf.P[5, 5] = math.nan
    core.run(samples[n:])
    assert core.counters["covariance_resets"] >= 1
    assert np.all(np.isfinite(core.ekf.P))
    err = _horizontal_error(truth, core.trajectory())
    assert err[-1] < 0.01 * truth.distance_m[-1]


def test_a_state_known_exactly_is_healthy_but_a_zero_with_a_correlation_is_not(loops_ideal):
    """A configured sigma of 0 (the gyro scale known, say) leaves exact zeros in its rows of P:
    the filter drives on without faulting (it had reset P at every epoch); a zero variance
    with a non-zero covariance is no covariance and is reset."""
    samples, truth = loops_ideal
    cfg = FilterConfig(initial_heading_deg=float(truth.heading_deg[0]), gyro_scale_std_ppm=0.0)
    core = FilterCore(cfg, record=True)
    core.run(samples)
    assert core.counters["covariance_resets"] == 0 and core.pose().status == "navigating"
    err = _horizontal_error(truth, core.trajectory())
    assert err[-1] < 0.01 * truth.distance_m[-1]
    P = core.ekf.P.copy()
    P[0, 0] = 0.0  # position north: variance 0, its covariances with the rest kept
    core.ekf.P = P
    assert not core.ekf.healthy() and core.ekf.resets == 1


def test_the_pose_distance_is_the_trajectory_distance_at_its_newest_sample(loops_ideal):
    """Between two epochs the published distance moves with every sample (it had stood at the
    last epoch's, up to an update interval behind), and is the recorded trajectory's at the same
    sample to the bit, and never decreases."""
    samples, truth = loops_ideal
    core = FilterCore(FilterConfig(initial_heading_deg=float(truth.heading_deg[0])), record=True)
    start = int(np.searchsorted(samples[:, 0], 20.0))
    core.run(samples[:start])
    seen = []
    for row in samples[start:start + 150]:  # 0.75 s: one epoch and the samples after it
        core.step(*row)
        seen.append(core.pose().distance_m)
    assert np.all(np.diff(seen) > 0.0)  # rolling: every sample moves it
    assert core.pose().distance_m == core.trajectory().distance_m[-1]
    moved = np.interp(samples[start + 149, 0], truth.t_s, truth.distance_m)
    assert abs(core.pose().distance_m - moved) < 0.002 * moved


@pytest.mark.parametrize("interval", [0.005, 0.01])
def test_an_update_interval_of_one_or_two_samples_counts_the_distance(loops_ideal, interval):
    """Epochs of one sample (200 Hz updates) had counted none of its distance."""
    samples, truth = loops_ideal
    n = int(np.searchsorted(samples[:, 0], 30.0))
    core = FilterCore(FilterConfig(initial_heading_deg=float(truth.heading_deg[0]),
                                   update_interval_s=interval))
    core.run(samples[:n])
    moved = np.interp(samples[n - 1, 0], truth.t_s, truth.distance_m)
    assert moved > 10.0 and abs(core.pose().distance_m - moved) < 0.002 * moved


def test_gap_is_bridged_and_counted():
    samples, truth = _samples("straight", "ideal")
    core = FilterCore(FilterConfig(initial_heading_deg=float(truth.heading_deg[0])), record=True)
    moving = np.flatnonzero(truth.speed_mps > 1.0)
    keep = np.ones(len(samples), bool)
    keep[moving[200] : moving[200] + 160] = False  # 0.8 s missing while driving
    data = samples[keep]
    split = np.searchsorted(data[:, 0], samples[moving[200] + 160, 0] + 1.0)
    core.run(data[:split])
    assert core.counters["gaps"] == 1
    assert core.pose().status == "degraded"
    core.run(data[split:])
    est = core.trajectory()
    assert len(est) == keep.sum()
    err = np.hypot(truth.north_m[keep] - est.north_m, truth.east_m[keep] - est.east_m)
    assert np.all(np.isfinite(err))
    assert err[-1] < 0.01 * truth.distance_m[-1]
    assert core.pose().status == "navigating"


def test_invalid_samples_are_dropped_and_counted():
    core = FilterCore()
    core.step(0.0, 0, 0, 0, 0, 0, -9.8)
    core.step(0.0, 0, 0, 0, 0, 0, -9.8)
    core.step(0.005, math.nan, 0, 0, 0, 0, -9.8)
    assert core.counters["invalid_samples"] == 2
    assert core.pose().status == "aligning"


def test_a_sample_is_invalid_only_if_a_value_is_not_finite_in_step_and_run():
    """`step` tests the sum of the values first: finite values whose sum overflows to inf are
    still a valid sample, and an inf with a -inf (their sum nan) still an invalid one; `run`
    decides each value by itself, and both count the same."""
    rows = np.array([
        [0.000, 0.0, 0.0, 0.0, 0.0, 0.0, -9.8],
        [0.005, 1e308, 1e308, 0.0, 0.0, 0.0, -9.8],  # sum overflows: valid
        [0.010, math.inf, -math.inf, 0.0, 0.0, 0.0, -9.8],  # sum nan: invalid
        [0.015, 0.0, 0.0, 0.0, -math.inf, 0.0, -9.8],
        [math.nan, 0.0, 0.0, 0.0, 0.0, 0.0, -9.8],
        [0.020, 0.0, 0.0, 0.0, 0.0, 0.0, -9.8],
    ])
    stepped, ran = FilterCore(), FilterCore()
    for row in rows.tolist():
        stepped.step(*row)
    ran.run(rows)
    for core in (stepped, ran):
        assert core.counters["samples"] == 3
        assert core.counters["invalid_samples"] == 3


def test_every_filter_key_is_documented_with_its_default():
    """docs/filter.md's key table is what systemd/wheelinsd.toml points users to."""
    from pathlib import Path

    import msgspec

    doc = (Path(__file__).resolve().parents[1] / "docs" / "filter.md").read_text()
    table = {line.split("|")[1].strip().strip("`"): line.split("|")[2].strip()
             for line in doc.splitlines() if line.startswith("| `") and line.count("|") == 4}
    for field in msgspec.structs.fields(FilterConfig):
        assert field.name in table, field.name
        shown = table[field.name].strip('`"')
        default = field.default
        if isinstance(default, tuple):
            assert [float(v) for v in shown.strip("()").split(",")] == list(default), field.name
        elif isinstance(default, str):
            assert shown == default, field.name
        else:
            assert float(shown) == default, field.name


def test_status_stays_degraded_while_the_covariance_does_not_hold(loops_ideal):
    """Knock the velocity off (as above) and follow the status sample block by block: from the
    second rejection in a row, through the forced updates, until a wheel update passes the gate
    again (and at least 2 s after the last forced one) the pose says "degraded" with its
    reason; after that "navigating" with no reason. `degraded_epochs` counts those epochs."""
    samples, truth = loops_ideal
    core = FilterCore(FilterConfig(initial_heading_deg=float(truth.heading_deg[0])))
    n = len(samples) // 2
    core.run(samples[:n])
    assert core.pose().status == "navigating" and core.pose().status_reason == ""
    core.nav.state[STATE_V] += 3.0
    core.nav.state[STATE_V + 1] -= 2.0
    history = []
    for i in range(n, len(samples), 10):
        before = dict(core.counters)
        core.run(samples[i : i + 10])
        c = core.counters
        history.append((core.pose().t_s, core.pose().status, core.pose().status_reason,
                        c["rejected_updates"] - before["rejected_updates"],
                        c["forced_updates"] - before["forced_updates"],
                        c["updates"] - before["updates"] - (c["forced_updates"]
                                                            - before["forced_updates"])))
    rejected_in_row, last_forced, pending = 0, -math.inf, False
    degraded = 0
    for t, status, reason, rejected, forced, gated in history:
        if rejected:
            rejected_in_row += rejected
        if forced:
            last_forced, pending = t, True
        if gated:
            rejected_in_row = 0
            pending = pending and t - last_forced < 2.0 - 1e-9
        expect = rejected_in_row >= 2 or pending
        if expect:
            assert status == "degraded", (t, status, reason)
            assert reason in {"rejected_updates", "forced_update",
                              "forced_update,rejected_updates"}, (t, reason)
            degraded += bool(gated or forced or rejected)
        elif gated or forced or rejected:
            assert status == "navigating" and reason == "", (t, status, reason)
    assert degraded >= 6 and core.counters["forced_updates"] >= 1
    assert core.counters["degraded_epochs"] >= degraded
    assert history[-1][1] == "navigating"


def test_a_radius_uncertainty_widens_the_sigma_along_the_track_without_steering_it():
    """The filter's radius 1 % too large on a 120 m straight: taken as exact, the sigma does
    not cover the 1.2 m along-track error (44 % of the epochs outside 3 sigma, 4.4 at worst);
    with `wheel_radius_std_m` = that 1 % (a consider parameter, never estimated) every epoch is
    inside and the estimate itself is the same to a few centimetres."""
    from wheelinsd.analysis.metrics import evaluate

    samples, truth = _samples("straight", "icm20602")
    r = float(sim.simulate("straight", seed=0).config.wheel.radius)
    runs = {}
    for std in (0.0, 0.01 * r):
        core = FilterCore(FilterConfig(initial_heading_deg=float(truth.heading_deg[0]),
                                       wheel_radius_m=1.01 * r, wheel_radius_std_m=std),
                          record=True)
        core.run(samples)
        runs[std] = (evaluate(truth, core.trajectory(), segment_m=50.0), core.ekf)
    exact, widened = runs[0.0][0], runs[0.01 * r][0]
    assert exact["coverage_3sigma_pct"] < 80.0 and exact["max_sigma_ratio"] > 3.5
    assert widened["coverage_3sigma_pct"] == 100.0 and widened["max_sigma_ratio"] < 2.0
    assert abs(widened["final_error_m"] - exact["final_error_m"]) < 0.1
    assert runs[0.01 * r][1].k_var == pytest.approx(0.01**2 / 1.01**2)


def test_an_update_without_a_radius_term_still_updates_the_radius_cross_covariance():
    """Schmidt-Kalman consider parameter: a measurement that does not depend on the radius scale
    k (standstill) leaves k's variance but must carry the state's correlation with k through the
    gain: P_xk' = (I - K H) P_xk (it used to stay unchanged)."""
    from wheelinsd.core.ekf import N_STATES, ErrorStateEKF

    ekf = ErrorStateEKF(FilterConfig(wheel_radius_std_m=0.002))
    rng = np.random.default_rng(7)
    ekf.P_xk = rng.normal(0.0, 1e-4, N_STATES)
    before_p, before_xk = ekf.P.copy(), ekf.P_xk.copy()
    H = np.zeros((3, N_STATES))
    H[:, 3:6] = np.eye(3)  # a zero-velocity update
    R = np.eye(3) * 1e-4
    assert ekf.update(np.zeros(3), H, R) is not None
    K = before_p @ H.T @ np.linalg.inv(H @ before_p @ H.T + R)
    np.testing.assert_allclose(ekf.P_xk, (np.eye(N_STATES) - K @ H) @ before_xk, atol=1e-15)
