"""The rear-axle fusion of two wheel cores (wheelinsd/core/dual.py), on the two-wheel simulator."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from wheelinsd.analysis.metrics import evaluate
from wheelinsd.core import FilterConfig
from wheelinsd.core.dual import NA, AxleConfig, DualCore, _correct, wheel_centre
from wheelinsd.core.layout import N_MISALIGNED, N_STATES
from wheelinsd.sim.two_wheels import SIDES, simulate_pair


def _config(run, model="velocity", **extra) -> FilterConfig:
    c, t = run.config, run.truth
    return FilterConfig.from_mapping({
        "model": model, "wheel_radius_m": c.radius, "lever_arm_m": list(c.lever_arm),
        "mounting_deg": list(c.mounting_deg), "initial_heading_deg": float(t.heading_deg[0]),
        "initial_position_m": [float(t.north_m[0]), float(t.east_m[0]), float(t.down_m[0])],
        **extra})


def _dual(pair, model="velocity", samples=None) -> DualCore:
    core = DualCore({s: _config(pair.runs[s], model) for s in SIDES},
                    AxleConfig(pair.track_width_m), record=True)
    core.run(samples or {s: pair.runs[s].samples() for s in SIDES})
    core.finish()
    return core


@pytest.fixture(scope="module")
def pair():
    return simulate_pair("loops", seed=1, duration=50.0)


@pytest.mark.parametrize("misalignment_deg", [0.0, 0.5])
def test_constraint_jacobian_matches_central_differences(pair, misalignment_deg):
    """H of the rigid-axle constraint against central differences of the measurement function,
    each error-state component fed back into one core as the filter does; with the gyro
    misalignment estimated each wheel's block is 23 + 1 wide (the misalignment moves only the
    rates: its columns are zero)."""
    core = DualCore({s: _config(pair.runs[s], gyro_misalignment_std_deg=misalignment_deg)
                     for s in SIDES}, AxleConfig(pair.track_width_m))
    core.run({s: pair.runs[s].samples() for s in SIDES})
    n = core.wheels["left"].core.ekf.n
    assert n == (N_STATES if misalignment_deg == 0.0 else N_MISALIGNED)
    width = NA if misalignment_deg == 0.0 else N_MISALIGNED + 1
    z0, H, _ = core.measurement()
    assert H.shape == (len(z0), 2 * width)
    h = 1e-6
    for i, side in enumerate(SIDES):
        for k in (0, 1, 2, 6, 7, 8, *range(N_STATES, n)):
            z = []
            for step in (h, -h):
                trial = copy.deepcopy(core)
                dx = np.zeros(n)
                dx[k] = step
                _correct(trial.wheels[side].core, dx)
                z.append(trial.measurement()[0])
            numeric = -(z[0] - z[1]) / (2 * h)  # dx is subtracted: z(x - dx) = z - H dx
            np.testing.assert_allclose(numeric, H[:, i * width + k], atol=1e-7)


def test_both_wheels_estimate_the_misalignment_or_neither(pair):
    with pytest.raises(ValueError, match="gyro_misalignment_std_deg"):
        DualCore({"left": _config(pair.runs["left"], gyro_misalignment_std_deg=0.5),
                  "right": _config(pair.runs["right"])}, AxleConfig(pair.track_width_m))


def test_the_fused_axle_centre_follows_the_truth_within_its_sigma(pair):
    core = _dual(pair)
    assert core.counters["constraint_updates"] > 50
    assert core.counters["constraint_rejected"] <= 1
    traj = core.trajectory()
    m = evaluate(pair.truth, traj, segment_m=10.0)
    assert m["coverage_3sigma_pct"] >= 95.0
    assert m["final_error_m"] < 0.5
    assert core.status.value == "navigating"


def test_both_wheels_must_run_the_same_model(pair):
    with pytest.raises(ValueError, match="same model"):
        DualCore({"left": _config(pair.runs["left"], "contact"),
                  "right": _config(pair.runs["right"])}, AxleConfig(pair.track_width_m))


def test_compare_json_on_a_pair_keeps_the_fused_figures_and_adds_each_wheel(tmp_path, capsys):
    """The contract: per model the fused run's figures under the single-wheel keys, and
    ``wheels: {MODULE: {same keys}}`` with each wheel processed alone."""
    import json

    from wheelinsd.cli import main
    from wheelinsd.io.trajectory_files import write_csv
    from wheelinsd.sim.two_wheels import write_pair_capture

    pair = simulate_pair("loops", seed=2, duration=45.0)
    cap, truth = tmp_path / "pair.wcap", tmp_path / "truth.csv"
    write_pair_capture(pair, cap)
    write_csv(truth, pair.truth)
    assert main(["compare", str(cap), "--truth", str(truth), "--models", "velocity",
                 "--segment", "10", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    fused = out["velocity"]
    assert set(fused["wheels"]) == {"left", "right"}
    for wheel in fused["wheels"].values():
        assert set(wheel) == set(fused) - {"wheels"}
        assert wheel["distance_m"] == pytest.approx(fused["distance_m"], rel=0.05)
    assert fused["counters"]["fusion"]["constraint_updates"] > 0
    assert fused["final_error_m"] < 0.5


def test_a_module_silent_for_30_s_leaves_the_pose_to_the_other_and_rejoins_without_a_jump():
    """The left module stops sending for 30 s mid-run: the fused pose goes on from the right
    wheel (status degraded, module_lost:left); back, the left core aligns again at the next
    standstill and rejoins (navigating). No position step beyond the speed over the sample
    interval plus the published sigma, and the run within its sigma of the truth."""
    pair = simulate_pair("stop-and-go", seed=0, duration=110.0)
    samples = {s: pair.runs[s].samples() for s in SIDES}
    t = samples["left"][:, 0]
    samples["left"] = samples["left"][(t < 40.0) | (t >= 70.0)]
    core = DualCore({s: _config(pair.runs[s]) for s in SIDES}, AxleConfig(pair.track_width_m),
                    record=True)
    first = {s: a[a[:, 0] < 60.0] for s, a in samples.items()}
    core.run(first)
    assert core.status.value == "degraded" and "module_lost:left" in core.status_reason
    core.run({s: a[a[:, 0] >= 60.0] for s, a in samples.items()})
    core.finish()
    assert core.counters["module_lost"] == 1 and core.counters["module_rejoined"] == 1
    assert core.status.value == "navigating"
    traj = core.trajectory()
    _no_jump(traj, 30.0)  # from before the loss to after the rejoin (74.5 s)
    _travelled(traj, pair.truth)
    m = evaluate(pair.truth, traj, segment_m=10.0)
    assert m["coverage_3sigma_pct"] >= 95.0 and m["final_error_m"] < 0.5


def _travelled(traj, truth) -> None:
    """The trajectory's distance is the axle centre's: it never runs back, and it ends within
    0.2 % of the truth's over the same time (it had been the weighted mean of the two cores'
    odometers, and a core that starts late or again starts its own at 0: 49.3 m of 71.1 after
    a 30 s loss, 61.4 m after a late start)."""
    assert np.all(np.diff(traj.distance_m) >= 0.0)
    span = np.interp(traj.t_s[[0, -1]], truth.t_s, truth.distance_m)
    assert traj.distance_m[-1] - traj.distance_m[0] == pytest.approx(span[1] - span[0], rel=2e-3)


def _no_jump(traj, after_s: float) -> None:
    step = np.hypot(np.diff(traj.north_m), np.diff(traj.east_m))
    allowed = np.abs(traj.speed_mps[1:]) * np.diff(traj.t_s) + traj.std["std_north_m"][1:]
    after = traj.t_s[1:] > after_s
    assert np.all(step[after] <= allowed[after])


def test_a_module_that_starts_after_the_vehicle_moved_takes_its_state_from_the_other():
    """The left module's first sample comes 40 s into the drive (a link that connects late):
    its core aligns at the next standstill from the configured start pose, stale by then, and
    takes position and heading over from the right wheel through the axle. (Before, the axle
    rows pulled the two together: 6 rejected and 3 forced updates, 18.6 m off at the end, 37 %
    of the epochs within 3 sigma.)"""
    pair = simulate_pair("stop-and-go", seed=0, duration=110.0)
    samples = {s: pair.runs[s].samples() for s in SIDES}
    samples["left"] = samples["left"][samples["left"][:, 0] >= 40.0]
    core = DualCore({s: _config(pair.runs[s]) for s in SIDES}, AxleConfig(pair.track_width_m),
                    record=True)
    core.run(samples)
    core.finish()
    assert core.counters["constraint_updates"] > 100
    assert core.counters["constraint_rejected"] == core.counters["constraint_forced"] == 0
    assert core.status.value == "navigating"
    traj = core.trajectory()
    _no_jump(traj, 30.0)  # from before its first sample to after it joined (41 s)
    _travelled(traj, pair.truth)
    m = evaluate(pair.truth, traj, segment_m=10.0)
    assert m["coverage_3sigma_pct"] >= 95.0 and m["final_error_m"] < 0.5


def test_both_wheels_start_with_one_heading_error_which_the_axle_does_not_average_away():
    """Both cores start from one configured vehicle heading (each wheel centre placed a half
    track across it), here 5 deg off with a 5 deg sigma: one error, not two. At rest nothing
    observes it: the heading error is the same as from the true heading plus the 5 deg, and
    the fused sigma stays above 4 deg (a single wheel's falls to 4.6 deg in 20 s, its gyro
    seeing the earth's rate). With the cores' start errors taken as independent it was 2.4 deg
    from the first fusion on: the axle rows averaged two copies of one error (and on WID
    trial02, run from its truth's first moving stretch, 36 % of the epochs were within 3
    sigma). On the move the error stays within 3 sigma."""
    pair = simulate_pair("stop-and-go", seed=0, duration=60.0)
    centre = [float(c[0]) for c in (pair.truth.north_m, pair.truth.east_m, pair.truth.down_m)]
    truth = np.unwrap(np.radians(pair.truth.heading_deg))
    runs = {}
    for offset in (0.0, 5.0):
        heading = float(pair.truth.heading_deg[0]) + offset
        configs = {s: _config(pair.runs[s]).replace(
            initial_heading_deg=heading, initial_heading_std_deg=5.0,
            initial_position_m=tuple(wheel_centre(centre, heading, s, pair.track_width_m)))
            for s in SIDES}
        core = DualCore(configs, AxleConfig(pair.track_width_m), record=True)
        core.run({s: pair.runs[s].samples() for s in SIDES})
        core.finish()
        traj = core.trajectory()
        error = (traj.heading_deg - np.degrees(np.interp(traj.t_s, pair.truth.t_s, truth))
                 + 180.0) % 360.0 - 180.0
        runs[offset] = (traj.t_s, error, traj.std["std_heading_deg"])
    t, error, sigma = runs[5.0]
    moves = float(pair.truth.t_s[np.argmax(np.abs(pair.truth.speed_mps) > 0.01)])
    rest = (t > 1.5) & (t < moves)
    assert moves > 10.0 and rest.sum() > 1000
    assert np.all(np.abs(error[rest] - runs[0.0][1][rest] - 5.0) < 0.05)
    assert np.all(sigma[rest] > 4.0)
    assert np.all(np.abs(error[t > 1.5]) < 3.0 * sigma[t > 1.5])


def test_replay_and_batch_run_the_pair_as_compare_does(tmp_path, capsys):
    """`replay` writes the fused axle centre; `batch` records per model the fused figures and
    each wheel alone, as `compare --json` does."""
    import json

    from wheelinsd.cli import main
    from wheelinsd.io.trajectory_files import read_csv, write_csv
    from wheelinsd.sim.two_wheels import write_pair_capture

    pair = simulate_pair("loops", seed=2, duration=45.0)
    cap, truth = tmp_path / "pair.wcap", tmp_path / "truth.csv"
    write_pair_capture(pair, cap)
    write_csv(truth, pair.truth)
    out = tmp_path / "est.csv"
    assert main(["replay", str(cap), "--init-from", str(truth), "--out", str(out)]) == 0
    est = read_csv(out)
    m = evaluate(pair.truth, est, segment_m=10.0)
    assert m["final_error_m"] < 0.5 and m["coverage_3sigma_pct"] >= 95.0
    assert "constraint_updates=" in capsys.readouterr().out
    manifest = tmp_path / "m.csv"
    manifest.write_text(f"path,truth\n{cap},{truth}\n")
    assert main(["batch", str(manifest), "--out", str(tmp_path / "b"), "--model", "velocity",
                 "--segment", "10"]) == 0
    record = json.loads(next((tmp_path / "b" / "items").glob("*.json")).read_text())
    assert record["status"] == "ok"
    result = record["models"]["velocity"]
    assert set(result["wheels"]) == {"left", "right"}
    assert result["final_error_m"] == pytest.approx(m["final_error_m"], abs=0.05)


def test_a_correction_from_outside_moves_the_displacement_interval_start_with_the_state(pair):
    """`_correct` feeds a constraint's estimate back through `NavState.correct`; the
    displacement model's interval start moves with the wheel centre, so the next interval's
    measured displacement is not changed by the correction itself."""
    core = DualCore({s: _config(pair.runs[s], "displacement") for s in SIDES},
                    AxleConfig(pair.track_width_m))
    core.run({s: pair.runs[s].samples()[: 200 * 20] for s in SIDES})
    wheel = core.wheels["left"].core
    assert wheel.nav is not None
    model = wheel.model
    start = model._prev_wc.copy()
    centre = np.array(wheel.nav.wheel_centre(wheel.wheel.lever_f))
    dx = np.zeros(NA - 1)
    dx[0:3] = [0.3, -0.2, 0.1]  # a position error only: the centre moves by -dx
    _correct(wheel, dx)
    moved = np.array(wheel.nav.wheel_centre(wheel.wheel.lever_f))
    assert moved == pytest.approx(centre - dx[0:3], abs=1e-12)
    assert model._prev_wc == pytest.approx(start - dx[0:3], abs=1e-12)


def _odometric_changes(pair, samples):
    """Run the pair; per heading-change row the common time t* and the odometric heading change
    (D_L - D_R) / track since the last fusion (rad), and the fusion's counters."""
    seen = []

    class Recording(DualCore):
        def heading_change(self):  # type: ignore[no-untyped-def]
            if self._clone is not None:
                t, _ = self._odometer()
                _, _, dist = self._epoch_heading()
                seen.append((t, (dist["left"] - dist["right"]) / self.axle.track_width_m))
            return super().heading_change()

    core = Recording({s: _config(pair.runs[s]) for s in SIDES}, AxleConfig(pair.track_width_m))
    core.run(samples)
    t, odo = np.array(seen).T
    return t, odo, core.counters


def test_the_odometric_heading_change_sees_no_turn_where_the_vehicle_stops():
    """At a stop the wheel speed is noise about zero: the distance since the last fusion keeps
    the sign of the motion it came from, so the two wheels' distances do not turn into opposite
    signs (which made 0.78 deg of heading change at every stop of the simulated stop-and-go,
    against a true change of 0)."""
    pair = simulate_pair("stop-and-go", seed=0, duration=80.0)
    t, odo, counters = _odometric_changes(pair, {s: pair.runs[s].samples() for s in SIDES})
    speed = np.interp(t, pair.truth.t_s, pair.truth.speed_mps)
    before = np.interp(t - 0.5, pair.truth.t_s, pair.truth.speed_mps)
    stopping = (speed < 0.05) & (before > 0.0)  # the intervals that end at a stop
    assert stopping.sum() >= 2  # the two stops of the first 80 s
    assert np.max(np.abs(np.degrees(odo[stopping]))) < 0.01
    assert counters["constraint_rejected"] == 0


def test_the_odometers_are_compared_at_one_time_when_the_epochs_are_a_sample_apart():
    """The right module's stream starts one sample later, so its epochs close 5 ms after the
    left's; each odometer is carried to the common time, and the odometric heading change
    follows the true one (without: 0.07 deg rms, 0.22 deg at most, wherever the speed
    changes)."""
    pair = simulate_pair("stop-and-go", seed=0, duration=80.0)
    samples = {s: pair.runs[s].samples() for s in SIDES}
    samples["right"] = samples["right"][1:]
    t, odo, _ = _odometric_changes(pair, samples)
    heading = np.unwrap(np.radians(pair.truth.heading_deg))
    error = np.degrees(odo[1:] - np.diff(np.interp(t, pair.truth.t_s, heading)))
    settled = t[1:] > 30.0  # after the first start, where the axle gyro scales converge
    assert settled.sum() > 50
    assert np.max(np.abs(error[settled])) < 0.05


def test_the_published_centre_is_the_least_variance_combination_of_the_two_wheels(pair):
    """The left wheel's weight minimises the horizontal variance of the combined centre under
    the joint covariance (checked against a grid of weights), and the published covariance is
    that of the combination."""
    core = DualCore({s: _config(pair.runs[s]) for s in SIDES}, AxleConfig(pair.track_width_m))
    core.run({s: pair.runs[s].samples()[: 200 * 30] for s in SIDES})
    centre, cov, _, _, wl = core.centre_estimate()
    c = core._centres()
    P = core._joint()

    def trace(w: float) -> float:
        j = w * c["left"][1] + (1.0 - w) * c["right"][1]
        return float(np.trace((j @ P @ j.T)[:2, :2]))

    grid = np.linspace(0.0, 1.0, 1001)
    best = grid[int(np.argmin([trace(w) for w in grid]))]
    assert wl == pytest.approx(best, abs=2e-3)
    assert np.trace(cov[:2, :2]) == pytest.approx(trace(wl), rel=1e-9)
    assert centre == pytest.approx(wl * c["left"][0] + (1.0 - wl) * c["right"][0], abs=1e-12)


def test_the_axle_centre_distance_is_its_own_path_through_pivots_and_reversing():
    """The centre's distance from its wheels' odometers (which count |speed|), checked against
    plain geometry: a centre path driven forward, round a 1 m bend, pivoted on the spot,
    reversed while turning and swung about a stopped wheel; each wheel placed a half track
    across the heading and its odometer the length of its polyline, signed by its motion along
    the heading. The centre's distance is its own polyline's, from both wheels and from either
    alone; the mean of the two odometers would have counted the pivot's arcs."""
    from wheelinsd.core.dual import centre_distance, centre_step

    half, n = 0.6, 200
    legs = [(2.0, 0.0), (0.5 * np.pi, 0.5 * np.pi), (0.0, 0.5 * np.pi), (-1.0, -0.3),
            (half * 0.4, 0.4)]  # (centre arc m, heading change rad); the last about the right
    ds = np.concatenate([np.full(n, a / n) for a, _ in legs])
    dpsi = np.concatenate([np.full(n, b / n) for _, b in legs])
    psi = np.concatenate([[0.3], 0.3 + np.cumsum(dpsi)])
    c = np.zeros((len(psi), 2))
    for k in range(len(ds)):  # the centre moves along the mean heading of the step
        mid = psi[k] + 0.5 * dpsi[k]
        c[k + 1] = c[k] + ds[k] * np.array([np.cos(mid), np.sin(mid)])
    lat = np.column_stack([-np.sin(psi), np.cos(psi)])
    fwd = np.column_stack([np.cos(psi), np.sin(psi)])
    wheels = []
    for offset in (-half, half):
        pos = c + offset * lat
        step = np.diff(pos, axis=0)
        odo = np.concatenate([[0.0], np.cumsum(np.hypot(step[:, 0], step[:, 1]))])
        speed = np.concatenate([[0.0], np.einsum("ij,ij->i", step, fwd[1:])])
        wheels.append((odo, speed, psi, np.ones(len(psi), dtype=bool), np.zeros(len(psi)),
                       offset))
    want = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(c, axis=0).T))])
    assert want[-1] == pytest.approx(2.0 + 0.5 * np.pi + 1.0 + half * 0.4, rel=1e-4)
    assert centre_distance(wheels) == pytest.approx(want, abs=1e-6)
    for alone in (0, 1):
        other = wheels[1 - alone]
        lost = (*other[:3], np.zeros(len(psi), dtype=bool), *other[4:])
        assert centre_distance([wheels[alone], lost]) == pytest.approx(want, abs=1e-3)
    assert np.mean([w[0][-1] for w in wheels]) > want[-1] + 0.9 * half * 0.5 * np.pi
    # the pivot itself: the wheels' arcs opposite, the centre still
    assert centre_step([(0.01, -1.0, 0.0167, -half), (0.01, 1.0, 0.0167, half)]) == 0.0


def test_modules_on_the_other_sides_are_found_in_the_first_turn_and_the_axle_lets_go():
    """A vehicle configured with its modules' sides the wrong way round: in every turn the
    wheels' distance difference turns the vehicle the other way from the gyros. Wald's test on
    the heading-change row decides at the first turn (false alarm 1e-6 over a run), the status
    turns "fault" with reason sides_swapped and the axle constraint stops (before, it kept
    forcing the wrong geometry in: 24 rejected and 79 forced updates on this run, 0.68 m off at
    the end, 69 % of the epochs within 3 sigma, and the status "navigating"; now 0.16 m, 100 %).
    The centre stays the combination of the two wheels; the right sides on the same run are
    "configured"."""
    pair = simulate_pair("loops", seed=0)
    swap = {"left": "right", "right": "left"}
    for swapped in (False, True):
        side_of = swap if swapped else {s: s for s in SIDES}
        configs = {}
        for s in SIDES:
            run = pair.runs[side_of[s]]
            configs[s] = _config(run).replace(initial_position_m=_config(
                pair.runs[s]).initial_position_m)
        core = DualCore(configs, AxleConfig(pair.track_width_m), record=True)
        core.run({s: pair.runs[side_of[s]].samples() for s in SIDES})
        core.finish()
        m = evaluate(pair.truth, core.trajectory(), segment_m=25.0)
        if not swapped:
            assert core.sides_verdict == "configured" and core.sides_problem() is None
            assert core.status.value == "navigating" and core.counters["sides_swapped"] == 0
            continue
        assert core.sides_verdict == "swapped" and core.counters["sides_swapped"] == 1
        assert core.status.value == "fault" and core.status_reason == "sides_swapped"
        assert "check which module is on the left wheel" in core.sides_problem()
        first_turn = pair.truth.t_s[np.argmax(np.abs(np.diff(pair.truth.heading_deg)) > 1e-3)]
        assert core._sides_at < first_turn + 5.0
        updates = core.counters["constraint_updates"]
        assert updates < 0.5 * 500  # the configured run's 500; none after the verdict
        assert m["coverage_3sigma_pct"] >= 95.0


def test_a_track_width_measured_3_percent_off_does_not_steer_the_heading():
    """The track width enters the heading-change row as the scale of every odometric turn: a
    constant error, which white row noise averages away and the row then pulls the heading by.
    Configured 3 % wide (1.2 cm on the simulated robot's 0.4 m) over the 15 min T-track with
    `track_width_std_m` 0 (taken as exact) the heading error is 0.63 deg rms and the end 0.86 m
    off; with the default 1 cm considered, 0.15 deg and 0.27 m (the true track: 0.12 deg,
    0.19 m). Coverage stays 100 % either way: the loss was accuracy, not honesty."""
    pair = simulate_pair("t-track", seed=0)
    got = {}
    for std in (0.0, 0.01):
        core = DualCore({s: _config(pair.runs[s]) for s in SIDES},
                        AxleConfig(pair.track_width_m * 1.03, track_width_std_m=std),
                        record=True)
        core.run({s: pair.runs[s].samples() for s in SIDES})
        core.finish()
        got[std] = evaluate(pair.truth, core.trajectory(), segment_m=100.0)
        assert got[std]["coverage_3sigma_pct"] >= 99.0
    assert got[0.01]["heading_rmse_deg"] < 0.2 < 0.5 < got[0.0]["heading_rmse_deg"]
    assert got[0.01]["final_error_m"] < 0.5 * got[0.0]["final_error_m"]


def test_the_track_width_std_is_refused_out_of_range():
    with pytest.raises(ValueError, match="track_width_std_m"):
        AxleConfig(1.5, track_width_std_m=-0.01)
    with pytest.raises(ValueError, match="track_width_std_m"):
        AxleConfig(1.5, track_width_std_m=2.0)


def test_the_heading_change_rows_jacobian_on_the_track_error_matches_a_difference():
    """If the true track were track (1 + tau), the innovation computed with the configured
    track would exceed the one computed with the true track by h_tau tau: checked by central
    differences of the row itself (configured track moved by -/+ tau) at every turning fusion
    of a simulated drive."""
    import dataclasses

    seen = []

    class Probe(DualCore):
        def heading_change(self):  # type: ignore[no-untyped-def]
            row = super().heading_change()
            if row is not None and abs(row.odometric) > 0.01 and len(seen) < 20:
                axle, eps = self.axle, 1e-5
                z = {}
                for sign in (-1.0, 1.0):
                    self.axle = dataclasses.replace(
                        axle, track_width_m=axle.track_width_m * (1.0 + sign * eps))
                    z[sign] = super().heading_change().z
                self.axle = axle
                # z(configured) - z(true) for a true track of track (1 + tau), per unit tau
                seen.append((row.h_tau, -(z[1.0] - z[-1.0]) / (2 * eps)))
            return row

    pair = simulate_pair("loops", seed=1, duration=60.0)
    core = Probe({s: _config(pair.runs[s]) for s in SIDES}, AxleConfig(pair.track_width_m))
    core.run({s: pair.runs[s].samples() for s in SIDES})
    assert len(seen) >= 5
    for analytic, numeric in seen:
        assert analytic == pytest.approx(numeric, rel=1e-4, abs=1e-9)


def test_the_sides_test_weighs_turns_and_takes_no_evidence_from_an_outlier():
    """A row of a 0.01 rad turn that the gyros and the odometry both see adds
    ((z + 2 odo)^2 - z^2) / 2 S = 2 for the configured sides. A row the gate would reject
    under both hypotheses adds nothing. Such a row is a wheel slipping: 0.2 rad of innovation,
    20 sigma, and 10 sigma were the sides swapped. Counted, it would have added -150, past the
    bound of -13.8, so one slip would have swapped the sides."""
    from wheelinsd.core.dual import HeadingChange

    pair = simulate_pair("loops", seed=0, duration=12.0)
    core = DualCore({s: _config(pair.runs[s]) for s in SIDES}, AxleConfig(pair.track_width_m))
    s_yaw = 0.01 ** 2
    core._test_sides(HeadingChange(0.0, np.zeros(1), s_yaw, 0.01, -0.01), s_yaw)
    assert core.sides_llr == pytest.approx(2.0) and core.sides_verdict == ""
    core._test_sides(HeadingChange(0.2, np.zeros(1), s_yaw, -0.15, 0.15), s_yaw)
    assert core.sides_llr == pytest.approx(2.0) and core.sides_verdict == ""
    core._test_sides(HeadingChange(0.0, np.zeros(1), s_yaw, -0.05, 0.05), s_yaw)
    assert core.sides_llr == pytest.approx(52.0) and core.sides_verdict == "configured"
