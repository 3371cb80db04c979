"""The paper's metrics on hand-built trajectories with known answers, and `wheelinsd eval`."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from wheelinsd.analysis.metrics import evaluate
from wheelinsd.cli import main
from wheelinsd.errors import UserError
from wheelinsd.io.trajectory_files import write_csv
from wheelinsd.trajectory import Trajectory, path_distance


def make_traj(t, north, east, heading_deg) -> Trajectory:
    t = np.asarray(t, dtype=float)
    north = np.asarray(north, dtype=float) * np.ones_like(t)
    east = np.asarray(east, dtype=float) * np.ones_like(t)
    zeros = np.zeros_like(t)
    dist = path_distance(north, east)
    speed = np.gradient(dist, t) if len(t) > 1 else zeros
    heading = np.asarray(heading_deg, dtype=float) * np.ones_like(t)
    return Trajectory(t, north, east, zeros, zeros, zeros, heading, speed, dist)


def straight(length_m=300.0, speed=2.0, rate=10.0) -> Trajectory:
    t = np.arange(0.0, length_m / speed + 1e-9, 1.0 / rate)
    return make_traj(t, speed * t, 0.0, 0.0)


def test_constant_offset_gives_one_over_distance():
    truth = straight()
    est = make_traj(truth.t_s, truth.north_m, 1.0, 0.0)
    m = evaluate(truth, est)
    assert [p[0] for p in m["points"]] == [100.0, 200.0, 300.0]
    assert [p[1] for p in m["points"]] == pytest.approx([1.0, 0.5, 1 / 3], rel=1e-9)
    assert m["drift_mean_pct"] == pytest.approx(np.mean([1.0, 0.5, 1 / 3]))
    assert m["drift_std_pct"] == pytest.approx(np.std([1.0, 0.5, 1 / 3]))
    assert m["distance_m"] == pytest.approx(300.0)
    assert m["final_error_m"] == pytest.approx(1.0)


def test_drift_uses_largest_error_so_far():
    # Error grows to 3 m at 150 m then returns to zero: the 200 m and 300 m points keep 3 m.
    truth = straight()
    d = truth.distance_m
    err = np.where(d <= 150, d / 50.0, np.maximum(0.0, 3.0 - (d - 150) / 10.0))
    est = make_traj(truth.t_s, truth.north_m, err, 0.0)
    m = evaluate(truth, est)
    assert [p[1] for p in m["points"]] == pytest.approx([2.0, 1.5, 1.0], rel=1e-6)
    assert m["final_error_m"] == pytest.approx(0.0, abs=1e-9)
    assert m["max_error_m"] == pytest.approx(3.0)


def test_heading_error_wraps_across_north():
    truth = straight()
    truth.heading_deg[:] = 359.0
    est = make_traj(truth.t_s, truth.north_m, 0.0, 2.0)  # 3 deg to the right, not -357
    m = evaluate(truth, est)
    assert m["heading_max_deg"] == pytest.approx(3.0)
    assert m["heading_rmse_deg"] == pytest.approx(3.0)


def test_heading_rmse_and_max_of_a_known_series():
    truth = straight()
    n = len(truth)
    err = np.where(np.arange(n) % 2 == 0, 1.0, -3.0)
    est = make_traj(truth.t_s, truth.north_m, 0.0, err)
    m = evaluate(truth, est)
    assert m["heading_max_deg"] == pytest.approx(3.0)
    assert m["heading_rmse_deg"] == pytest.approx(np.sqrt(np.mean(err**2)))


def test_truth_interpolated_at_estimate_times():
    # Truth at 1 Hz, estimate at 7 Hz and offset in time: exact on a straight constant-speed line.
    truth = straight(rate=1.0)
    t = np.arange(0.05, 150.0, 1 / 7)
    est = make_traj(t, 2.0 * t, 0.0, 0.0)
    m = evaluate(truth, est)
    assert m["max_error_m"] == pytest.approx(0.0, abs=1e-9)
    assert m["epochs"] == len(t)


def test_truth_heading_interpolated_across_wrap():
    t = np.array([0.0, 1.0, 2.0, 3.0])
    truth = make_traj(t, [0, 0, 0, 0], [0, 100, 200, 300], [358.0, 2.0, 6.0, 10.0])
    est = make_traj([0.5, 1.5, 2.5], [0, 0, 0], [50, 150, 250], [0.0, 4.0, 8.0])
    m = evaluate(truth, est, segment_m=100)
    assert m["heading_max_deg"] == pytest.approx(0.0, abs=1e-9)


def test_no_time_overlap_is_a_user_error():
    truth = straight()
    est = make_traj(truth.t_s + 1000.0, truth.north_m, 0.0, 0.0)
    with pytest.raises(UserError, match="do not overlap"):
        evaluate(truth, est)


def test_drive_shorter_than_a_segment_is_a_user_error():
    truth = straight(length_m=80.0)
    with pytest.raises(UserError, match=r"80\.0 m long.*shorter than one 100 m segment"):
        evaluate(truth, truth)


def test_non_increasing_truth_time_names_the_row():
    truth = straight()
    truth.t_s[5] = truth.t_s[4]
    with pytest.raises(UserError, match="data row 6 "):
        evaluate(truth, straight())


def test_cli_eval_json_and_plot(tmp_path, capsys):
    truth = straight()
    est = make_traj(truth.t_s, truth.north_m, 1.0, 0.0)
    write_csv(tmp_path / "truth.csv", truth)
    write_csv(tmp_path / "est.csv", est)
    png = tmp_path / "out.png"
    rc = main(["eval", "--truth", str(tmp_path / "truth.csv"), str(tmp_path / "est.csv"),
               "--json", "--plot", str(png), "--segment", "150"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert [p[1] for p in out["points"]] == pytest.approx([1 / 1.5, 1 / 3])
    assert png.stat().st_size > 10_000
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_cli_eval_human_summary(tmp_path, capsys):
    truth = straight()
    write_csv(tmp_path / "truth.csv", truth)
    assert main(["eval", "--truth", str(tmp_path / "truth.csv"), str(tmp_path / "truth.csv")]) == 0
    out = capsys.readouterr().out
    assert "MEAN 0.000 %" in out and "300.0 m" in out


def test_cli_eval_missing_file_exits_2(tmp_path, capsys):
    write_csv(tmp_path / "truth.csv", straight())
    rc = main(["eval", "--truth", str(tmp_path / "truth.csv"), str(tmp_path / "nope.csv")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "nope.csv" in err and err.count("\n") == 1


def test_plot_without_matplotlib_is_a_clear_user_error(tmp_path, monkeypatch):
    import sys

    from wheelinsd.analysis.plots import pyplot

    monkeypatch.setitem(sys.modules, "matplotlib", None)
    with pytest.raises(UserError, match=r"wheelinsd\[plot\]"):
        pyplot()


def test_heading_min_speed_leaves_out_the_slow_epochs():
    truth = straight()
    truth.speed_mps[:50] = 0.0  # "at rest": a GNSS truth has no heading there
    heading = np.where(np.arange(len(truth)) < 50, 20.0, 1.0)
    est = make_traj(truth.t_s, truth.north_m, 0.0, heading)
    every = evaluate(truth, est)
    moving = evaluate(truth, est, heading_min_speed_mps=0.5)
    assert every["heading_max_deg"] == pytest.approx(20.0)
    assert moving["heading_max_deg"] == pytest.approx(1.0)
    assert moving["heading_rmse_deg"] == pytest.approx(1.0)
    assert moving["heading_epochs"] == len(truth) - 50
    assert moving["drift_mean_pct"] == every["drift_mean_pct"]
    with pytest.raises(UserError, match="never moves at 9 m/s"):
        evaluate(truth, est, heading_min_speed_mps=9.0)


def test_heading_panel_plots_the_wrapped_vehicle_heading_error_and_its_mean():
    from wheelinsd.analysis.metrics import align
    from wheelinsd.analysis.plots import evaluation_figure, pyplot

    truth = straight()
    truth.heading_deg[:] = 179.5
    # an estimate that wobbles by 0.2 deg at 2.3 Hz (a wheel turning) across the wrap at 180
    wobble = 0.2 * np.sin(2 * np.pi * 2.3 * truth.t_s)
    est = make_traj(truth.t_s, truth.north_m, 0.0, ((179.5 + 1.0 + wobble) + 180) % 360 - 180)
    a = align(truth, est)
    fig = evaluation_figure({"est": a}, "title", {"est": evaluate(truth, est)})
    try:
        per_epoch, mean = fig.axes[2].get_lines()
        assert "per epoch" in per_epoch.get_label() and "1 s mean" in mean.get_label()
        assert np.allclose(per_epoch.get_ydata(), 1.0 + wobble, atol=1e-9)  # not 359 deg
        inner = (a.t_s > 1) & (a.t_s < a.t_s[-1] - 1)
        assert np.max(np.abs(mean.get_ydata()[inner] - 1.0)) < 0.05  # the wobble averaged out
        legend = [t.get_text() for t in fig.legends[0].get_texts()]
        assert legend[1].startswith("est: drift MEAN 0.00 % STD 0.00 %, heading RMSE 1.0")
    finally:
        pyplot().close(fig)


def test_cli_eval_says_std_is_undefined_for_one_point(tmp_path, capsys):
    truth = straight(length_m=150.0)
    write_csv(tmp_path / "truth.csv", truth)
    assert main(["eval", "--truth", str(tmp_path / "truth.csv"), str(tmp_path / "truth.csv")]) == 0
    assert "STD n/a  (1 point every 100 m)" in capsys.readouterr().out


def _with_std(traj: Trajectory, sn, se) -> Trajectory:
    n = len(traj)
    traj.std = {"std_north_m": np.full(n, sn, float) if np.isscalar(sn) else np.asarray(sn),
                "std_east_m": np.full(n, se, float) if np.isscalar(se) else np.asarray(se),
                "std_down_m": np.ones(n), "std_heading_deg": np.ones(n)}
    return traj


def test_coverage_and_nees_of_a_hand_computed_case():
    """Four epochs, sigma 1 m north and 2 m east; north errors 0, 1, 3.5, 0 and east errors
    0, 2, 0, 8 m: normalised |e|/sigma north (0, 1, 3.5, 0), east (0, 1, 0, 4); inside 3 sigma
    on both axes: epochs 0 and 1, so 50 %; NEES north (0 + 1 + 12.25 + 0) / 4 = 3.3125, east
    (0 + 1 + 0 + 16) / 4 = 4.25; the worst ratio 4; none above 10 sigma."""
    t = np.array([0.0, 1.0, 2.0, 3.0])
    truth = make_traj(t, 10.0 * t, 0.0, 0.0)
    est = _with_std(make_traj(t, 10.0 * t + np.array([0.0, 1.0, 3.5, 0.0]),
                              np.array([0.0, 2.0, 0.0, 8.0]), 0.0), 1.0, 2.0)
    m = evaluate(truth, est, segment_m=10.0)
    assert m["coverage_3sigma_pct"] == pytest.approx(50.0)
    assert m["nees_north"] == pytest.approx(3.3125)
    assert m["nees_east"] == pytest.approx(4.25)
    assert m["max_sigma_ratio"] == pytest.approx(4.0)
    assert m["epochs_above_10sigma"] == 0
    # A truth noise of sqrt(3) m per axis makes sigma north 2 m: 3.5 m is then inside.
    m = evaluate(truth, est, segment_m=10.0, truth_std_m=math.sqrt(3.0))
    assert m["nees_north"] == pytest.approx((0 + 0.25 + 3.0625 + 0) / 4)
    assert m["coverage_3sigma_pct"] == pytest.approx(75.0)


def test_truth_offset_uncertainty_grows_with_the_heading_change():
    """An unknown offset a (std s per axis) enters as 2 s |sin(dpsi / 2)|: nothing on a straight
    start, 2 s after a U-turn; checked against rotating a known offset."""
    from wheelinsd.analysis.metrics import align, truth_variance

    t = np.linspace(0.0, 10.0, 11)
    heading = np.linspace(0.0, 180.0, 11)
    truth = make_traj(t, t, 0.0, heading)
    aligned = align(truth, truth)
    var_n, var_e = truth_variance(aligned, 0.0, 1.5)
    assert np.array_equal(var_n, var_e)
    var = var_n
    assert var[0] == pytest.approx(0.0)
    assert var[-1] == pytest.approx((2 * 1.5) ** 2)
    # Independent check: the mean squared per-axis size of (R0 - R) a over many a ~ N(0, s^2 I).
    rng = np.random.default_rng(1)
    a = rng.normal(0.0, 1.5, (200_000, 2))
    psi = np.radians(heading[4])
    rot = np.array([[np.cos(psi), -np.sin(psi)], [np.sin(psi), np.cos(psi)]])
    d = a - a @ rot.T
    assert var[4] == pytest.approx(float(np.mean(d[:, 0] ** 2)), rel=0.02)


@pytest.mark.parametrize("start_deg", [0.0, -62.0, 135.0])
def test_a_forward_offset_spread_enters_along_the_start_and_current_heading(start_deg):
    """An offset a with covariance diag(s^2 + f^2, s^2) in the vehicle frame (forward, right):
    the per-axis variance of (R(psi_0) - R(psi)) a, against sampling such offsets and rotating
    them with the truth's heading (an independent Monte Carlo, not the closed form)."""
    from wheelinsd.analysis.metrics import align, truth_variance

    t = np.linspace(0.0, 10.0, 11)
    heading = start_deg + np.linspace(0.0, 175.0, 11)
    truth = make_traj(t, t, 0.0, heading)
    var_n, var_e = truth_variance(align(truth, truth), 0.05, 1.0, 1.3)
    rng = np.random.default_rng(2)
    a = rng.normal(0.0, 1.0, (200_000, 2)) * [math.hypot(1.0, 1.3), 1.0]
    noise = rng.normal(0.0, 0.05, (200_000, 2))

    def rot(deg):
        c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
        return np.array([[c, -s], [s, c]])

    assert var_n[0] == pytest.approx(0.05**2) and var_e[0] == pytest.approx(0.05**2)
    for k in (3, 7, 10):
        d = a @ (rot(heading[0]) - rot(heading[k])).T + noise
        assert var_n[k] == pytest.approx(float(np.mean(d[:, 0] ** 2)), rel=0.02)
        assert var_e[k] == pytest.approx(float(np.mean(d[:, 1] ** 2)), rel=0.02)


def test_no_sigma_columns_give_no_coverage_and_the_summary_says_so(tmp_path, capsys):
    truth = straight(200.0)
    write_csv(tmp_path / "truth.csv", truth)
    write_csv(tmp_path / "est.csv", straight(200.0))
    assert main(["eval", str(tmp_path / "est.csv"), "--truth", str(tmp_path / "truth.csv")]) == 0
    assert "no coverage" in capsys.readouterr().out
    assert main(["eval", str(tmp_path / "est.csv"), "--truth", str(tmp_path / "truth.csv"),
                 "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["coverage_3sigma_pct"] is None
    assert main(["eval", str(tmp_path / "est.csv"), "--truth", str(tmp_path / "truth.csv"),
                 "--truth-std", "-1"]) == 2
    assert "--truth-std" in capsys.readouterr().err


def test_a_truth_whose_time_repeats_is_refused_naming_the_file_and_row(tmp_path, capsys):
    from wheelinsd.cli import main

    path = tmp_path / "truth.csv"
    path.write_text("t_s,north_m,east_m,down_m,roll_deg,pitch_deg,heading_deg,speed_mps,"
                    "distance_m\n0,0,0,0,0,0,0,0,0\n1,1,0,0,0,0,0,1,1\n1,1,0,0,0,0,0,1,1\n"
                    "2,2,0,0,0,0,0,1,2\n")
    assert main(["eval", "--truth", str(path), str(path)]) == 2
    err = capsys.readouterr().err
    assert f"{path}: truth times must increase strictly: data row 3" in err
