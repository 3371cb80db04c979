"""The two-wheel simulator (sim/two_wheels.py) and the multi-device capture (SPEC.md 9.2)."""

from __future__ import annotations

import io
import struct

import numpy as np
import pytest

from firmware_protocol import CaptureError, CaptureReader, CaptureWriter
from wheelinsd.core.models import axle_in_body
from wheelinsd.errors import UserError
from wheelinsd.io.modules import load_modules
from wheelinsd.sim.two_wheels import simulate_pair, write_pair_capture


@pytest.fixture(scope="module")
def pair():
    return simulate_pair("loops", seed=3, duration=45.0)


def _wheel_speed(run, module) -> np.ndarray:
    axle = axle_in_body(np.radians(module.mounting_deg[0]), np.radians(module.mounting_deg[1]))
    return -module.radius * (run.board_gyro @ axle)


def test_wheel_speeds_follow_the_rigid_axle(pair):
    """Independent derivation: the wheel centres' speeds (each from its own axle gyro and
    radius) are v -/+ yaw_rate * track / 2 (yaw rate counter-clockwise), their mean is the axle
    centre's speed and their difference over the track is the yaw rate of the truth's heading."""
    left, right = pair.runs["left"], pair.runs["right"]
    v_l = _wheel_speed(left, pair.modules["left"])
    v_r = _wheel_speed(right, pair.modules["right"])
    truth = pair.truth
    heading = np.unwrap(np.radians(truth.heading_deg))
    yaw_ccw = -np.gradient(heading, truth.t_s)  # NED heading grows clockwise
    half = pair.track_width_m / 2.0
    inner = slice(5, -5)
    assert np.abs(yaw_ccw).max() > 0.3  # the excerpt turns both ways
    np.testing.assert_allclose(v_l[inner], (truth.speed_mps - yaw_ccw * half)[inner], atol=2e-5)
    np.testing.assert_allclose(v_r[inner], (truth.speed_mps + yaw_ccw * half)[inner], atol=2e-5)


def test_wheel_centres_sit_a_track_apart_across_the_vehicle(pair):
    left, right = pair.runs["left"].truth, pair.runs["right"].truth
    psi = np.radians(pair.truth.heading_deg)
    d = np.column_stack([right.north_m - left.north_m, right.east_m - left.east_m])
    np.testing.assert_allclose(d, pair.track_width_m * np.column_stack([-np.sin(psi),
                                                                      np.cos(psi)]), atol=1e-9)
    mid = 0.5 * np.column_stack([right.north_m + left.north_m, right.east_m + left.east_m])
    np.testing.assert_allclose(mid, np.column_stack([pair.truth.north_m, pair.truth.east_m]),
                               atol=1e-9)


def test_modules_differ_and_the_left_one_is_turned_round(pair):
    left, right = pair.runs["left"], pair.runs["right"]
    assert left.device_info.chips[0].rotation == (-1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, -1.0)
    assert right.device_info.chips[0].rotation == (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    # the left chip's own x axis points outwards: driving forward it reads +v/r about it
    moving = pair.truth.speed_mps > 1.0
    assert np.median(left.gyro[0, moving, 0]) > 5.0 > -5.0 > np.median(right.gyro[0, moving, 0])
    # independent chip errors: the noise of the two modules at rest is uncorrelated
    rest = pair.truth.t_s < 15.0
    a = left.samples()[rest, 3] - left.board_gyro[rest, 2]
    b = right.samples()[rest, 3] - right.board_gyro[rest, 2]
    assert abs(np.corrcoef(a, b)[0, 1]) < 0.1
    assert pair.modules["left"].radius != pair.modules["right"].radius


def test_the_capture_holds_both_streams_with_their_installations(pair, tmp_path):
    out = tmp_path / "pair.wcap"
    write_pair_capture(pair, out)
    multi = load_modules(out)
    assert multi.track_width_m == pair.track_width_m and multi.track_from == "sim"
    for module in multi.modules:
        run = pair.runs[module.side]
        s = module.data.kept_samples()
        np.testing.assert_allclose(s, run.samples(), atol=1e-12)
        keys = module.data.metadata["installation"]["keys"]
        assert keys["wheel_radius_m"]["value"] == pair.modules[module.side].radius
        assert keys["lever_arm_m"]["value"] == list(pair.modules[module.side].lever_arm)


def _two_device_capture(records: list[tuple[int, int, bytes]]) -> io.BytesIO:
    buf = io.BytesIO()
    writer = CaptureWriter(buf, metadata={"devices": [{"name": "a"}, {"name": "b"}]},
                           created_ns=0, devices=2)
    for t, dev, data in records:
        writer.write(t, data, dev)
    buf.seek(0)
    return buf


def test_multi_device_records_round_trip_and_plain_iteration_is_refused():
    records = [(5, 1, b"xy"), (7, 0, b"abc"), (9, 1, b"")]
    reader = CaptureReader(_two_device_capture(records), "two.wcap")
    assert reader.format_version == 2 and reader.devices == 2
    assert [(t, d, x) for d, t, x in reader.device_records()] == records
    with pytest.raises(CaptureError, match="two.wcap: at offset 8: holds 2 devices"):
        list(CaptureReader(_two_device_capture(records), "two.wcap"))


def test_a_record_of_an_unlisted_device_is_a_corrupt_file():
    buf = _two_device_capture([(1, 0, b"ok")])
    data = buf.getvalue() + struct.pack("<QIH", 2, 1, 7) + b"z"
    reader = CaptureReader(io.BytesIO(data), "bad.wcap")
    with pytest.raises(CaptureError, match="device 7, but the metadata lists 2"):
        list(reader.device_records())


def test_writer_refuses_devices_it_has_not_listed():
    with pytest.raises(ValueError, match="'devices' list of 2"):
        CaptureWriter(io.BytesIO(), metadata={}, devices=2)
    writer = CaptureWriter(io.BytesIO(), metadata={"devices": [{}, {}]}, devices=2)
    with pytest.raises(ValueError, match="device 2 not in 0..1"):
        writer.write(0, b"", 2)


def test_a_single_device_capture_is_not_a_pair(tmp_path, pair):
    from wheelinsd.sim.files import write_capture

    out = tmp_path / "one.wcap"
    write_capture(pair.runs["left"], out)
    with pytest.raises(UserError, match="not a capture of several modules"):
        load_modules(out)


def test_single_stream_readers_refuse_a_pair_naming_the_file(pair, tmp_path, capsys):
    """The daemon's replay source replays one module: it refuses a capture of two modules
    with exit 2 and a line naming the file (inspect reports one per module:
    tests/test_export_dual.py; calibrate one per module: tests/test_calibrate_dual.py)."""
    from wheelinsd.cli import main

    cap = tmp_path / "pair.wcap"
    write_pair_capture(pair, cap)
    assert main(["run", "--source", f"replay://{cap}"]) == 2
    assert "holds 2 modules' streams" in capsys.readouterr().err


def test_read_pair_tells_a_pair_from_every_other_input(pair, tmp_path, capsys):
    """`read_pair` (beside `read_input`) reads a capture of two modules per module and leaves
    anything else (a one-module capture, a folder, a missing file) to `read_input`; the
    options of one recording are refused on a pair, naming them, with exit 2."""
    import argparse

    from wheelinsd.cli import main
    from wheelinsd.commands._inputs import read_pair
    from wheelinsd.sim.files import write_capture

    cap, one = tmp_path / "pair.wcap", tmp_path / "one.wcap"
    write_pair_capture(pair, cap)
    write_capture(pair.runs["left"], one)
    multi = read_pair(None, str(cap))
    assert multi is not None and sorted(m.side for m in multi.modules) == ["left", "right"]
    for other in (one, tmp_path, tmp_path / "absent.wcap"):
        assert read_pair(None, str(other)) is None
    raw = argparse.Namespace(input_format="raw", imu=None)
    assert read_pair(raw, str(cap)) is None  # a forced format reads the file as that format
    assert main(["replay", str(cap), "--imu", "IMU2"]) == 2
    assert "--imu: not an option of a capture of several modules" in capsys.readouterr().err


def test_sim_pair_writes_the_two_module_capture_and_the_axle_truth(tmp_path, capsys):
    """`wheelinsd sim SCENARIO --pair` is `simulate_pair` + `write_pair_capture` from the
    command line: the capture's modules and track width, the truth the axle centre (the same
    bits as the library's), and `compare` runs the fused axle beside each wheel on it."""
    import json

    from wheelinsd.cli import main
    from wheelinsd.io.trajectory_files import read_csv

    cap, truth = tmp_path / "pair.wcap", tmp_path / "truth.csv"
    assert main(["sim", "loops", "--pair", "--seed", "3", "--duration", "45", "--track-width",
                 "0.5", "--out", str(cap), "--truth", str(truth)]) == 0
    assert "loops pair:" in capsys.readouterr().err
    want = simulate_pair("loops", seed=3, duration=45.0, track_width_m=0.5)
    multi = load_modules(cap)
    assert [m.side for m in multi.modules] == ["left", "right"]
    assert multi.track_width_m == 0.5
    for m in multi.modules:  # through the wire codes and back: equal to the last bits
        assert np.allclose(m.data.kept_samples(), want.runs[m.side].samples(), rtol=0.0,
                           atol=1e-12)
    got = read_csv(truth)  # the CSV's 9 significant digits
    assert got.distance_m[-1] > 20.0
    for column in ("north_m", "east_m", "heading_deg", "distance_m"):
        assert np.allclose(getattr(got, column), getattr(want.truth, column), rtol=1e-8,
                           atol=1e-9), column
    capsys.readouterr()
    assert main(["compare", str(cap), "--truth", str(truth), "--model", "velocity",
                 "--segment", "5", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)["velocity"]
    assert sorted(result["wheels"]) == ["left", "right"]
    assert result["coverage_3sigma_pct"] >= 95.0


@pytest.mark.parametrize(("extra", "message"), [
    (["--chips", "2"], "--chips: not with --pair"),
    (["--radius", "0.1"], "--radius: not with --pair"),
    (["--format", "raw"], "--format: not with --pair (a raw dump holds one link)"),
    (["--track-width", "9"], "--track-width: 9.0 m is not valid"),
])
def test_sim_pair_refuses_what_a_pair_does_not_take(tmp_path, capsys, extra, message):
    from wheelinsd.cli import main

    args = ["sim", "loops", "--pair", "--out", str(tmp_path / "p.wcap"), "--truth",
            str(tmp_path / "t.csv"), *extra]
    assert main(args) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "p.wcap").exists()


def test_track_width_is_refused_without_pair(tmp_path, capsys):
    from wheelinsd.cli import main

    assert main(["sim", "loops", "--track-width", "1", "--out", str(tmp_path / "p.cap"),
                 "--truth", str(tmp_path / "t.csv")]) == 2
    assert "--track-width: only with --pair" in capsys.readouterr().err


def test_replay_of_a_pair_recorded_with_its_sides_swapped_says_so_naming_the_modules(
        tmp_path, capsys):
    """A capture whose modules are recorded on the other sides (each module's samples and
    installation under the other side): `replay` warns once, with the time, the test's figures
    and the modules as configured, and its fusion counters say sides_swapped=1; the same
    capture with the right sides says nothing of it."""
    import dataclasses

    from wheelinsd.cli import main

    pair = simulate_pair("loops", seed=0, duration=50.0)
    swapped = dataclasses.replace(pair, runs={"left": pair.runs["right"],
                                              "right": pair.runs["left"]},
                                  modules={"left": pair.modules["right"],
                                           "right": pair.modules["left"]})
    for run, expect in ((pair, 0), (swapped, 1)):
        cap = tmp_path / f"pair{expect}.wcap"
        write_pair_capture(run, cap)
        assert main(["replay", str(cap), "--out", str(tmp_path / "out.csv")]) == 0
        out, err = capsys.readouterr()
        assert f"sides_swapped={expect}" in out
        if expect:
            assert "warning: sides_swapped at t=" in err and "left left, right right" in err
        else:
            assert "sides_swapped" not in err
