"""`wheelinsd calibrate radius|mounting` on a capture of two wheel modules (format version 2).

Each module is calibrated on its own samples against its own installation record; the radius
against its own wheel centre's path, the truth (the axle centre) moved a half track to its
side. The simulator's pair knows each wheel's radius and path (`sim.two_wheels.WheelPath`), so
the estimate and the geometry are checked against it; the WID rear pair against the per-hub
configs when ../shared is present.
"""

from __future__ import annotations

import json
import math
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

from wheelinsd.analysis import calibration
from wheelinsd.cli import main
from wheelinsd.core.models import axle_in_body
from wheelinsd.io.modules import load_modules
from wheelinsd.io.trajectory_files import read_csv, write_csv
from wheelinsd.sim.files import write_capture
from wheelinsd.sim.sensor_errors import GRADES
from wheelinsd.sim.two_wheels import simulate_pair, write_pair_capture

SEGMENT = "25"
SHARED = Path(__file__).resolve().parents[2] / "shared"
TRIAL = SHARED / "data" / "wid" / "trial02"
CONFIGS = Path(__file__).resolve().parents[1] / "configs"
needs_wid = pytest.mark.skipif(not (TRIAL / "IMU4.csv").is_file(),
                               reason="WID trial02 not present in ../shared/data/wid")


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    """One lap of the T track (200 s, 249 m; it turns 720 deg, all to the right) by the
    two-module robot (track 0.4 m, the left wheel 0.3 % larger), its capture and truth."""
    d = tmp_path_factory.mktemp("calibrate-dual")
    run = simulate_pair("t-track", seed=1, duration=200.0)
    cap, truth = d / "pair.wcap", d / "truth.csv"
    write_pair_capture(run, cap)
    write_csv(truth, run.truth)
    return run, cap, truth


def _json(capsys, *argv: str) -> dict:
    assert main([*argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def _seen_radius(run, side: str) -> float:
    """The radius the module's x gyro sees: the true radius over the gyro's gain on the spin
    (its chip's scale and misalignment matrix, in b, applied to the axle direction of its
    mounting, eq. 3): what a calibration against distance finds, and what the filter needs."""
    rotation = run.runs[side].layout[0][1]
    gain = rotation @ run.runs[side].chip_errors[0].gyro_matrix @ rotation.T
    axle = axle_in_body(*np.radians(run.modules[side].mounting_deg))
    return run.modules[side].radius / float((gain @ axle)[0])


def _bias_sigma(run, side: str, est: dict) -> float:
    """The radius error the static start's bias estimate leaves (common to every piece, so
    not in the pieces' spread): the gyro's white noise averaged over the static start (less
    its 1 s margin), over the mean spin rate."""
    samples = run.runs[side].samples()
    rest_s = calibration.static_start(samples) - 1.0
    mean_bias = GRADES["icm20602"].gyro_arw / math.sqrt(rest_s)
    moving_s = samples[-1, 0] - samples[0, 0] - rest_s - 1.0
    return est["radius_m"] * mean_bias / (est["rotation_rad"] / moving_s)


def test_each_wheel_is_calibrated_on_its_own_path(pair, capsys):
    run, cap, truth = pair
    got = _json(capsys, "calibrate", "radius", str(cap), "--truth", str(truth),
                "--segment", SEGMENT)
    assert got["track_width_m"] == 0.4
    assert sorted(got["modules"]) == ["left", "right"]
    for side, est in got["modules"].items():
        assert est["side"] == side
        # its own installation record, and its own path's length (the simulator's own)
        assert est["installation"]["wheel_radius_m"] == run.modules[side].radius
        assert est["installation_from"]["wheel_radius_m"] == f"{cap}[{side}]: sim"
        assert est["distance_m"] == pytest.approx(run.runs[side].truth.distance_m[-1] -
                                                  run.runs[side].truth.distance_m[0], abs=0.01)
        sigma = math.hypot(est["std_error_m"], _bias_sigma(run, side, est))
        assert abs(est["radius_m"] - _seen_radius(run, side)) < 3.0 * sigma
        # against the true radius: within the gyro's scale error (0.05 %, 3 sigma)
        assert est["radius_m"] == pytest.approx(run.modules[side].radius, rel=1.5e-3)
    # the wheels' 0.3 % difference shows, the right way round
    left, right = (got["modules"][s]["radius_m"] for s in ("left", "right"))
    assert left / right - 1.0 == pytest.approx(0.003, abs=1e-3)


def test_the_axle_centre_distance_would_be_wrong_by_the_geometry(pair):
    """On a turning path each wheel rolls s_w = s - d (psi - psi0), d = +-track / 2: the
    truth's own distance (the axle centre's) instead puts d (psi - psi0) / rotation on the
    radius, here ~1 %: the inner (right) wheel reads larger, the outer smaller, more than
    three times the wheels' real 0.3 % difference and the other way round."""
    run, cap, _ = pair
    multi = load_modules(cap)
    psi = np.unwrap(np.radians(run.truth.heading_deg))
    turned = psi[-1] - psi[0]
    assert math.degrees(turned) == pytest.approx(720.0, abs=0.1)
    seg = float(SEGMENT)
    own, axle = {}, {}
    for m in multi.modules:
        d = (-0.2 if m.side == "left" else 0.2)
        # the wheel's path as the simulator drives it (`WheelPath`), not derived here
        np.testing.assert_allclose(calibration.wheel_distance(run.truth, d),
                                   run.runs[m.side].truth.distance_m, atol=1e-9)
        samples = m.data.kept_samples()
        own[m.side] = calibration.wheel_radius(samples, run.truth, seg, offset_m=d)
        axle[m.side] = calibration.wheel_radius(samples, run.truth, seg)
        shift = axle[m.side].radius_m - own[m.side].radius_m
        assert shift == pytest.approx(d * turned / own[m.side].rotation_rad, rel=1e-6)
        assert np.sign(shift) == np.sign(d)  # turning right: the right wheel rolls less
        assert abs(shift) > 0.009 * own[m.side].radius_m
        assert abs(shift) > 30 * own[m.side].std_error_m
        assert abs(axle[m.side].radius_m - _seen_radius(run, m.side)) > \
            3 * axle[m.side].std_error_m
    assert own["left"].radius_m > own["right"].radius_m
    assert axle["left"].radius_m < axle["right"].radius_m


def test_the_text_has_one_block_per_module_saying_where_its_figures_go(pair, capsys):
    run, cap, truth = pair
    assert main(["calibrate", "radius", str(cap), "--truth", str(truth), "--segment",
                 SEGMENT]) == 0
    captured = capsys.readouterr()
    out = captured.out
    blocks = out.split("right (right wheel):\n")
    assert blocks[0].startswith("left (left wheel):\n") and len(blocks) == 2
    for side, block in zip(("left", "right"), blocks, strict=True):
        radius = re.search(r"wheel radius (\d\.\d{4}) m \+- ", block)
        assert radius is not None
        assert f"to the {side} across its heading" in block
        assert f"installation wheel_radius_m {run.modules[side].radius:g} m ({cap}[{side}]: sim)" \
            in block
        assert (f"wheel_radius_m = {radius[1]} in [modules.{side}] or {side}'s --module-config "
                f"file (here: --module {side} --set wheel_radius_m={radius[1]})") in block
        assert f"installation mounting_deg [{run.modules[side].mounting_deg[0]:g}" in block
    assert "--module-config NAME=FILE" in out and "[modules.SIDE]" in out
    # each module's installation goes to stderr under its name, then the track width
    assert "left (left): installation:" in captured.err
    assert "right (right): installation:" in captured.err
    assert "track width 0.4 m (sim)" in captured.err


def test_module_picks_one_and_an_unknown_name_lists_them(pair, capsys):
    _, cap, truth = pair
    got = _json(capsys, "calibrate", "radius", str(cap), "--truth", str(truth), "--segment",
                SEGMENT, "--module", "right")
    assert list(got["modules"]) == ["right"]
    both = _json(capsys, "calibrate", "radius", str(cap), "--truth", str(truth), "--segment",
                 SEGMENT)
    assert got["modules"]["right"] == both["modules"]["right"]
    assert main(["calibrate", "mounting", str(cap), "--module", "IMU9"]) == 2
    err = capsys.readouterr().err
    assert f"--module IMU9: {cap} holds no such module; its modules are left (left), " \
        "right (right)" in err
    assert "Traceback" not in err


def test_mounting_is_each_modules_own(pair, capsys):
    run, cap, _ = pair
    got = _json(capsys, "calibrate", "mounting", str(cap))
    single_keys = None
    for side, m in got["modules"].items():
        pitch, heading = run.modules[side].mounting_deg
        # the chip's misalignment (0.1 deg a term) is in the rotation axis too
        assert m["mounting_pitch_deg"] == pytest.approx(pitch, abs=0.25)
        assert m["mounting_heading_deg"] == pytest.approx(heading, abs=0.25)
        assert m["installation"] == {"mounting_deg": [pitch, heading]}
        single_keys = set(m) - {"side"}
    # a one-module capture of the same wheel: the same keys, as today, at the top level
    one = cap.parent / "left.wcap"
    write_capture(run.runs["left"], one)
    alone = _json(capsys, "calibrate", "mounting", str(one))
    assert set(alone) == single_keys
    assert alone["mounting_pitch_deg"] == pytest.approx(
        got["modules"]["left"]["mounting_pitch_deg"], abs=1e-9)


@pytest.mark.parametrize(("argv", "message"), [
    (["radius", "{cap}"], "--truth: required: {cap} (a capture of two modules) carries no "
     "reference trajectory"),
    (["radius", "{cap}", "--truth", "{truth}", "--segment", "500"],
     "{cap}[left]: the drive is 251.7 m, shorter than one 500 m segment"),
    (["radius", "{one}", "--truth", "{truth}", "--module", "left"],
     "--module left: {one} is not a capture of several modules"),
    (["mounting", "{cap}", "--imu", "IMU2"],
     "--imu: not an option of a capture of several modules ({cap})"),
])
def test_refusals_name_the_file_or_module(pair, capsys, argv, message):
    run, cap, truth = pair
    one = cap.parent / "one.wcap"
    write_capture(run.runs["right"], one)
    names = {"cap": cap, "truth": truth, "one": one}
    assert main(["calibrate", *(a.format(**names) for a in argv)]) == 2
    err = capsys.readouterr().err
    assert message.format(**names) in err
    assert "Traceback" not in err


@needs_wid
def test_wid_rear_pair_against_the_per_hub_configs(tmp_path, capsys):
    """The configs' radii were calibrated per hub against the GNSS distance (the axle
    centre's); trial02 turns +174 deg net (to the right), so on its own path the right hub
    (IMU2) rolls less and the left (IMU4) more: each config radius is the pair's own-path
    estimate moved by d (psi - psi0) / rotation, within the config's stated uncertainty, and
    the own path's pieces agree better than the axle centre's did (the turns' spread is gone)."""
    cap, truth = tmp_path / "pair.wcap", tmp_path / "truth.csv"
    assert main(["import", "wid", str(TRIAL), "--imu", "IMU4,IMU2", "--track-width", "1.49",
                 "--out", str(cap), "--truth", str(truth),
                 "--config", str(CONFIGS / "wid-xsens-dot.toml"),
                 "--module-config", f"IMU4={CONFIGS / 'wid-imu4.toml'}",
                 "--module-config", f"IMU2={CONFIGS / 'wid-imu2.toml'}"]) == 0
    capsys.readouterr()
    got = _json(capsys, "calibrate", "radius", str(cap), "--truth", str(truth))
    assert {n: m["side"] for n, m in got["modules"].items()} == {"IMU4": "left",
                                                                 "IMU2": "right"}
    t = read_csv(truth)
    psi = np.unwrap(np.radians(t.heading_deg))
    turned = psi[-1] - psi[0]
    assert math.degrees(turned) > 90.0
    for name, m in got["modules"].items():
        table = tomllib.loads((CONFIGS / f"wid-{name.lower()}.toml").read_text())["filter"]
        assert m["installation"]["wheel_radius_m"] == table["wheel_radius_m"]
        d = (-0.745 if m["side"] == "left" else 0.745)
        shift = d * turned / m["rotation_rad"]
        assert np.sign(table["wheel_radius_m"] - m["radius_m"]) == np.sign(shift)
        assert abs(m["radius_m"] + shift - table["wheel_radius_m"]) < table["wheel_radius_std_m"]
        assert m["std_error_m"] < table["wheel_radius_std_m"]

