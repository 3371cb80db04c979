"""The compiled strapdown kernel (`wheelinsd.core.kernels`, the `[fast]` extra) against the
Python loop, its switch, and the covariance propagation's closed form against the plain chain."""

import importlib.util
import os
import subprocess
import sys

import numpy as np
import pytest

from wheelinsd.core import ekf, kernels
from wheelinsd.core.attitude import dcm_from_quat
from wheelinsd.core.config import FilterConfig
from wheelinsd.core.core import FilterCore
from wheelinsd.core.epocharrays import epoch_arrays, epoch_arrays_compiled, forward_moments
from wheelinsd.core.mechanization import STATE_LEN, new_state, propagate
from wheelinsd.errors import ConfigError
from wheelinsd.sim import simulate

needs_numba = pytest.mark.skipif(importlib.util.find_spec("numba") is None,
                                 reason="numba is not installed (the [fast] extra)")


def _capture(duration: float = 40.0, seed: int = 2) -> tuple[np.ndarray, float]:
    """A simulated drive with dropped samples (irregular steps: the trapezoid branch) and a
    gap longer than `max_gap_s` (the bridge)."""
    run = simulate("loops", seed=seed, duration=duration, grade="icm20602")
    rows = np.column_stack([run.t_s, run.gyro[0], run.accel[0]])
    keep = np.random.default_rng(seed).random(len(rows)) > 0.02
    keep[(rows[:, 0] > 25.0) & (rows[:, 0] < 25.8)] = False
    return rows[keep], float(run.truth.heading_deg[0])


def _replay(samples: np.ndarray, heading: float, model: str, mode: str,
            monkeypatch: pytest.MonkeyPatch, misalignment_deg: float = 0.0) -> FilterCore:
    monkeypatch.setenv(kernels.ENV, mode)
    core = FilterCore(FilterConfig(model=model, initial_heading_deg=heading,
                                   gyro_misalignment_std_deg=misalignment_deg), record=True)
    core.run(samples[:3001])
    core.run(samples[3001:])
    return core


@needs_numba
@pytest.mark.parametrize(("model", "misalignment_deg"), [
    ("velocity", 0.0), ("displacement", 0.0), ("contact", 0.0), ("displacement", 0.1)])
def test_the_kernel_and_the_python_loop_give_the_same_trajectory(model, misalignment_deg,
                                                                  monkeypatch):
    samples, heading = _capture()
    fast = _replay(samples, heading, model, "numba", monkeypatch, misalignment_deg)
    slow = _replay(samples, heading, model, "python", monkeypatch, misalignment_deg)
    a, b = fast.trajectory().as_array(), slow.trajectory().as_array()
    assert a.shape == b.shape and len(a) == len(samples)
    assert fast.counters == slow.counters and fast.counters["gaps"] >= 1
    assert np.nanmax(np.abs(a[:, 1:4] - b[:, 1:4])) <= 1e-9  # metres, the bound
    assert np.array_equal(a, b, equal_nan=True)  # in fact the same bits
    assert np.array_equal(fast.ekf.P, slow.ekf.P)


@needs_numba
def test_the_kernel_matches_the_loop_bit_for_bit_on_fast_spins_and_irregular_steps(
        monkeypatch):
    """Rates up to 60 rad/s (rotation steps beyond 0.1 rad: the cos/sin branch), steps that
    jump (trapezoid) and steady runs (three-point rule), with a sensor correction applied."""
    rng = np.random.default_rng(7)
    n = 400
    steps = np.where(rng.random(n) < 0.2, rng.uniform(0.001, 0.02, n), 0.005)
    rows = np.column_stack([np.cumsum(steps), rng.normal(0.0, 20.0, (n, 3)),
                            rng.normal(0.0, 15.0, (n, 3))])
    correction = (0.01, -0.02, 0.005, 1.001, 0.999, 1.0, 0.1, -0.1, 0.05, 1.002, 0.998, 1.0)
    start = new_state(0.0, (0.1, 0.2, -0.3), (0.0, 0.0, -9.8), (0.9, 0.1, -0.3, 0.3),
                      (1.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    results = {}
    for mode in ("python", "numba"):
        monkeypatch.setenv(kernels.ENV, mode)
        state, log = list(start), []
        last = propagate(state, rows, correction, 9.79, log)
        results[mode] = (state, log, last)
    assert results["python"] == results["numba"]
    assert len(results["numba"][1]) == 10 * n and len(results["numba"][0]) == STATE_LEN


@pytest.mark.parametrize("mode", [
    "python", pytest.param("numba", marks=needs_numba)])
def test_a_log_array_holds_the_same_bits_as_the_log_list(mode, monkeypatch):
    """`FilterCore.run` has the kernel write its log into an array; the Python loop fills one
    too. Either way it holds what the flat log list gets, row by row, and a log array of the
    wrong shape is refused before the state moves."""
    monkeypatch.setenv(kernels.ENV, mode)
    rng = np.random.default_rng(3)
    n = 50
    rows = np.column_stack([np.arange(1, n + 1) * 0.005, rng.normal(0.0, 5.0, (n, 3)),
                            rng.normal(0.0, 9.0, (n, 3))])
    start = new_state(0.0, (0.1, 0.2, -0.3), (0.0, 0.0, -9.8), (0.9, 0.1, -0.3, 0.3),
                      (1.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    listed, flat = list(start), []
    last_listed = propagate(listed, rows, qlog=flat)
    arrayed, log = list(start), np.full((n, 10), np.nan)
    last_arrayed = propagate(arrayed, rows, qlog=log)
    assert arrayed == listed and last_arrayed == last_listed
    assert log.ravel().tolist() == flat
    state = list(start)
    with pytest.raises(ValueError, match=r"\(50, 10\)"):
        propagate(state, rows, qlog=np.empty((n - 1, 10)))
    assert state == start


@pytest.mark.parametrize("mode", [
    "python", pytest.param("numba", marks=needs_numba)])
def test_an_array_of_the_wrong_shape_is_refused(mode, monkeypatch):
    monkeypatch.setenv(kernels.ENV, mode)
    state = new_state(0.0, (0, 0, 0), (0, 0, -9.8), (1, 0, 0, 0), (0, 0, 0), (0, 0, 0))
    before = list(state)
    with pytest.raises(ValueError, match=r"\(k, 7\) array, got shape \(16, 6\)"):
        propagate(state, np.zeros((kernels.MIN_ROWS, 6)))
    assert state == before


def test_the_switch_refuses_an_unknown_value_naming_the_variable(monkeypatch):
    monkeypatch.setenv(kernels.ENV, "fortran")
    with pytest.raises(ConfigError, match="WHEELINSD_KERNEL"):
        kernels.enabled()


def test_python_turns_the_kernel_off_and_numba_requires_it(monkeypatch):
    monkeypatch.setenv(kernels.ENV, "python")
    assert not kernels.enabled() and kernels.warm() == 0.0
    monkeypatch.setenv(kernels.ENV, "numba")
    monkeypatch.setattr(kernels, "_compiled", {})
    monkeypatch.setitem(sys.modules, "numba", None)  # as if not installed
    with pytest.raises(ConfigError, match=r"numba is not installed.*\[fast\]"):
        kernels.enabled()
    monkeypatch.setenv(kernels.ENV, "auto")
    assert not kernels.enabled()  # auto falls back to the Python loop


def test_step_never_imports_numba():
    """The daemon feeds the core one sample at a time: it must not pay numba's memory."""
    code = (
        "import sys, numpy as np\n"
        "from wheelinsd.core.core import FilterCore\n"
        "from wheelinsd.core.config import FilterConfig\n"
        "from wheelinsd.sim import simulate\n"
        "run = simulate('loops', seed=0, duration=12.0)\n"
        "rows = np.column_stack([run.t_s, run.gyro[0], run.accel[0]])\n"
        "core = FilterCore(FilterConfig())\n"
        "for row in rows.tolist():\n"
        "    core.step(*row)\n"
        "assert core.counters['updates'] > 5, core.counters\n"
        "print('numba' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, env={**os.environ, kernels.ENV: "auto"})
    assert out.stdout.strip() == "False"


def test_covariance_propagation_equals_the_step_by_step_chain():
    """`ErrorStateEKF.propagate` (closed form over suffix products) against the chain
    P <- Phi P Phi^T + Q T written out here, Phi from F built entry by entry (eq. 6-9)."""
    rng = np.random.default_rng(3)
    cfg = FilterConfig(correlation_time_s=50.0, wheel_radius_std_m=0.002)
    filt = ekf.ErrorStateEKF(cfg)
    a = rng.normal(size=(ekf.N_STATES, ekf.N_STATES))
    filt.P = a @ a.T * 1e-4 + np.diag(filt.P0.diagonal())
    filt.P_xk = rng.normal(size=ekf.N_STATES) * 1e-3
    nsub = 7
    span = rng.uniform(0.02, 0.06, nsub)
    sums = rng.normal(size=(nsub, 27)) * span[:, None]
    P, P_xk = filt.P.copy(), filt.P_xk.copy()
    for j in range(nsub):
        c, cw, cf = (sums[j, i : i + 9].reshape(3, 3) for i in (0, 9, 18))
        fn = cf.sum(axis=1)
        F = np.zeros((21, 21))
        F[0:3, 3:6] = np.eye(3) * span[j]
        F[3:6, 6:9] = [[0, -fn[2], fn[1]], [fn[2], 0, -fn[0]], [-fn[1], fn[0], 0]]
        F[3:6, 12:15], F[3:6, 18:21] = c, cf
        F[6:9, 9:12], F[6:9, 15:18] = -c, -cw
        F[9:, 9:] = -np.eye(12) * span[j] / cfg.correlation_time_s
        phi = np.eye(21) + F + F @ F / 2
        P = phi @ P @ phi.T + np.diag(filt.qc * span[j])
        P_xk = phi @ P_xk
    filt.propagate(sums, span)
    scale = np.sqrt(np.outer(P.diagonal(), P.diagonal()))
    assert np.max(np.abs(filt.P - P) / scale) < 1e-12
    assert np.allclose(filt.P_xk, P_xk, rtol=1e-12, atol=1e-18)
    assert np.array_equal(filt.P, filt.P.T)


def test_sample_terms_are_c_c_diag_w_c_diag_f_row_major():
    rng = np.random.default_rng(5)
    q = rng.normal(size=(9, 4))
    c = np.array([dcm_from_quat(*(x / np.linalg.norm(x))) for x in q])
    w, f = rng.normal(size=(9, 3)), rng.normal(size=(9, 3))
    terms = ekf.sample_terms(c, w, f)
    assert terms.shape == (9, 27)
    for i in range(9):
        assert np.array_equal(terms[i, 0:9], c[i].ravel())
        assert np.array_equal(terms[i, 9:18], (c[i] @ np.diag(w[i])).ravel())
        assert np.array_equal(terms[i, 18:27], (c[i] @ np.diag(f[i])).ravel())


def _epoch_inputs(k: int, seed: int) -> tuple:
    rng = np.random.default_rng(seed)
    steps = np.where(rng.random(k) < 0.2, rng.uniform(0.001, 0.02, k), 0.005)
    rows = np.column_stack([10.0 + np.cumsum(steps), rng.normal(0.0, 8.0, (k, 3)),
                            rng.normal(0.0, 9.0, (k, 3))])
    q = rng.normal(size=(k, 4))
    log = np.column_stack([q / np.linalg.norm(q, axis=1)[:, None], rng.normal(size=(k, 6))])
    axle = rng.normal(size=3)
    return (rows, log, 9.995, rng.normal(0.0, 0.01, 6), 1.0 + rng.normal(0.0, 1e-3, 6),
            axle / np.linalg.norm(axle), 0.31, 10, -0.8, 42.0)


@needs_numba
@pytest.mark.parametrize("k", [1, 2, 10, 37, 100])
@pytest.mark.parametrize("moments", [False, True])
def test_the_epoch_kernel_gives_the_bits_and_layout_of_the_numpy_arrays(k, moments,
                                                                         monkeypatch):
    """`FilterCore.run` takes an epoch's per-sample arrays from the compiled kernel, `step`
    from numpy: the same values and the same memory layout (numpy's matrix products that use
    them choose their loop by the layout), including a short last sub-interval, and the
    displacement model's moments when asked for."""
    monkeypatch.setenv(kernels.ENV, "numba")
    args = _epoch_inputs(k, seed=k)
    want = epoch_arrays(*args, moments=moments)
    got = epoch_arrays_compiled(kernels.epoch_kernel(), *args, moments=moments)
    for name, a, b in zip(want._fields, want, got, strict=True):
        if not moments and name in ("moments", "wheel_path"):
            assert a is None and b is None
            continue
        assert a.shape == b.shape and a.strides == b.strides, name
        assert np.array_equal(a, b), name


def test_the_epoch_arrays_are_what_they_name():
    """The numpy epoch arrays against their definitions written out sample by sample."""
    rows, log, t0, bias6, scale6, axle, radius, m, speed0, distance0 = _epoch_inputs(23, 5)
    got = epoch_arrays(rows, log, t0, bias6, scale6, axle, radius, m, speed0, distance0)
    t = rows[:, 0]
    assert np.array_equal(got.dt, np.diff(t, prepend=t0))
    np.testing.assert_allclose(got.sensors, (rows[:, 1:] - bias6) / scale6, rtol=1e-15)
    c = np.array([dcm_from_quat(*x) for x in log[:, :4]])
    np.testing.assert_allclose(got.c_all, c, atol=1e-15)
    speed = -radius * got.sensors[:, :3] @ axle
    np.testing.assert_allclose(got.speed, speed, rtol=1e-14)
    steps = np.diff(t, prepend=2 * t[0] - t[1])
    both = np.abs(np.concatenate([[speed0], speed]))
    np.testing.assert_allclose(got.distance,
                               distance0 + np.cumsum((both[:-1] + both[1:]) / 2 * steps),
                               rtol=1e-14)
    terms = ekf.sample_terms(c, got.sensors[:, :3], got.sensors[:, 3:]) * got.dt[:, None]
    for j, start in enumerate(range(0, 23, m)):
        np.testing.assert_allclose(got.sums[j], terms[start : start + m].sum(axis=0),
                                   rtol=1e-13, atol=1e-16)
        assert got.span[j] == pytest.approx(got.dt[start : start + m].sum(), rel=1e-15)
    assert got.sums.shape == (3, 27) and len(got.span) == 3
    # the displacement model's moments: sums of dt [C, x_v] [w, 1]^T and the wheel path
    y = c @ axle
    fwd = np.column_stack([y[:, 1], -y[:, 0]]) / np.hypot(y[:, 0], y[:, 1])[:, None]
    moments, path = forward_moments(c.reshape(-1, 9), got.sensors[:, :3], got.dt, got.speed,
                                    axle)
    x = np.column_stack([c.reshape(-1, 9), fwd]) * got.dt[:, None]
    np.testing.assert_allclose(moments, x.T @ np.column_stack([got.sensors[:, :3],
                                                               np.ones(23)]),
                               rtol=1e-12, atol=1e-15)
    both = got.dt + np.append(got.dt[1:], 0.0)
    np.testing.assert_allclose(path, (both * got.speed) @ fwd, rtol=1e-12, atol=1e-15)


def test_interval_sums_add_in_sample_order():
    """Each sub-interval is summed sample after sample (what the compiled kernel does), not
    pairwise: bit for bit the plain loop."""
    rng = np.random.default_rng(11)
    terms, dt = rng.normal(size=(95, 27)), rng.uniform(0.004, 0.006, 95)
    sums, span = ekf.interval_sums(terms, dt, 10)
    for j, start in enumerate(range(0, 95, 10)):
        acc, total = terms[start] * dt[start], dt[start]
        for i in range(start + 1, min(start + 10, 95)):
            acc, total = acc + terms[i] * dt[i], total + dt[i]
        assert np.array_equal(sums[j], acc) and span[j] == total


def test_transition_matrices_are_i_plus_a_plus_a_squared_over_two():
    """The closed form of Phi (one gather, one scatter) against I + A + A^2 / 2 with A = F T
    built entry by entry (eq. 6-9) and squared by a matrix product."""
    rng = np.random.default_rng(4)
    nsub, tau = 6, 40.0
    span = rng.uniform(0.02, 0.06, nsub)
    sums = rng.normal(size=(nsub, 27)) * span[:, None]
    phi = ekf.transition_matrices(sums, span, 1.0 / tau)
    for j in range(nsub):
        c, cw, cf = (sums[j, i : i + 9].reshape(3, 3) for i in (0, 9, 18))
        fn = cf.sum(axis=1)
        a = np.zeros((21, 21))
        a[0:3, 3:6] = np.eye(3) * span[j]
        a[3:6, 6:9] = [[0, -fn[2], fn[1]], [fn[2], 0, -fn[0]], [-fn[1], fn[0], 0]]
        a[3:6, 12:15], a[3:6, 18:21] = c, cf
        a[6:9, 9:12], a[6:9, 15:18] = -c, -cw
        a[9:, 9:] = -np.eye(12) * span[j] / tau
        want = np.eye(21) + a + a @ a / 2
        assert np.array_equal(phi[j] != 0, want != 0)
        np.testing.assert_allclose(phi[j], want, rtol=1e-14, atol=1e-16)
