"""`wheelinsd import pair LEFT RIGHT`: two modules' own recordings into one capture of both."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from firmware_protocol import CaptureWriter
from wheelinsd.cli import main
from wheelinsd.io.formats import ReadOptions, read_recording
from wheelinsd.io.modules import load_modules
from wheelinsd.io.trajectory_files import write_csv
from wheelinsd.sim.files import write_capture
from wheelinsd.sim.two_wheels import SIDES, simulate_pair, write_pair_capture

LATE_S = 2.3  # the left module's recording starts this much after the right's


@pytest.fixture(scope="module")
def pair():
    return simulate_pair("slope", seed=2, duration=90.0)


def _own_recordings(pair, tmp_path, raw_left=False):
    """Each module's own recording, as its SD card or its own capture would hold it: the right
    one from the start, the left one from LATE_S later (so its device time from its first
    sample runs LATE_S behind), the left as the raw link bytes if ``raw_left``."""
    paths = {}
    for side in SIDES:
        chunks = list(pair.runs[side].chunks(batch=4))
        if side == "left":  # the DeviceInfo frame first, then from LATE_S on
            t0 = chunks[0][0]
            chunks = chunks[:1] + [c for c in chunks[1:] if c[0] >= t0 + LATE_S * 1e9]
        path = tmp_path / f"{side}-module.{'bin' if raw_left and side == 'left' else 'wcap'}"
        if raw_left and side == "left":
            path.write_bytes(b"".join(data for _, data in chunks))
        else:
            with open(path, "wb") as fh:
                writer = CaptureWriter(fh, metadata={"source": "test"}, created_ns=0)
                for host_ns, data in chunks:
                    writer.write(host_ns, data)
        paths[side] = path
    return paths


@pytest.mark.parametrize("raw_left", [False, True])
def test_two_modules_recordings_are_put_on_one_clock_by_their_rotation_rates(
        pair, tmp_path, capsys, raw_left):
    """The clocks are found from the wheels' rotation rates to within 10 ms of the true
    LATE_S, each module's link bytes are kept as they were (the same samples as the module's
    own recording), and the fused run on the result follows the truth as on the pair the
    simulator writes itself."""
    paths = _own_recordings(pair, tmp_path, raw_left)
    out = tmp_path / "pair.wcap"
    assert main(["import", "pair", str(paths["left"]), str(paths["right"]), "--track-width",
                 str(pair.track_width_m), "--names", "rear-left,rear-right",
                 "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "rear-left left, rear-right right" in printed and "from the rotation rates" in printed
    multi = load_modules(out)
    assert multi.track_width_m == pair.track_width_m
    offset = multi.metadata["pair_clock"]["offset_s"]
    # t_right = t_left + offset; found to 1 ms here (stop-and-go 8 ms, loops 3.5 ms: the inner
    # wheel of a turn rolls slower, the 0.5 s smoothing widens the peak), 1 cm at 1.3 m/s
    assert offset == pytest.approx(LATE_S, abs=0.01)
    for side in SIDES:
        got = multi.by_side(side).data.kept_samples()
        own = read_recording(paths[side]).kept_samples()
        # the same samples (ingest of the same bytes), on the common clock: the right's,
        # which started first
        np.testing.assert_array_equal(got[:, 1:], own[:, 1:])
        np.testing.assert_allclose(got[:, 0], own[:, 0] + (offset if side == "left" else 0.0),
                                   atol=1e-9)
        assert got[0, 0] == pytest.approx(LATE_S if side == "left" else 0.0, abs=0.01)
    truth = tmp_path / "truth.csv"
    write_csv(truth, pair.truth)
    ref = tmp_path / "ref.wcap"
    write_pair_capture(pair, ref)
    figures = {}
    for cap in (out, ref):
        assert main(["compare", str(cap), "--truth", str(truth), "--models", "velocity",
                     "--segment", "25", "--json"]) == 0
        figures[cap] = json.loads(capsys.readouterr().out)["velocity"]
    assert figures[out]["coverage_3sigma_pct"] >= 99.0
    assert figures[out]["final_error_m"] < 0.5
    assert figures[out]["drift_mean_pct"] == pytest.approx(figures[ref]["drift_mean_pct"],
                                                           abs=0.1)


def test_a_given_clock_offset_is_used_and_recordings_that_do_not_turn_are_refused(
        pair, tmp_path, capsys):
    """--clock-offset replaces the alignment; two recordings of a standing vehicle have no
    rotation to align on, and the import refuses naming the files and the option."""
    paths = _own_recordings(pair, tmp_path)
    out = tmp_path / "given.wcap"
    assert main(["import", "pair", str(paths["left"]), str(paths["right"]), "--track-width",
                 "0.4", "--track-width-std", "0.005", "--clock-offset", "2.3",
                 "--out", str(out)]) == 0
    capsys.readouterr()
    multi = load_modules(out)
    assert multi.metadata["pair_clock"] == {"offset_s": 2.3, "from": "--clock-offset",
                                            "describe": "given"}
    assert multi.track_width_std_m == 0.005
    assert main(["inspect", str(out)]) == 0
    assert "track width   0.4 m (--track-width), +- 0.005 m\n" in capsys.readouterr().out
    still = simulate_pair("slope", seed=2, duration=8.0)  # it stands still at the start
    for side in SIDES:
        write_capture(still.runs[side], tmp_path / f"still-{side}.wcap")
    assert main(["import", "pair", str(tmp_path / "still-left.wcap"),
                 str(tmp_path / "still-right.wcap"), "--track-width", "0.4",
                 "--out", str(tmp_path / "x.wcap")]) == 2
    err = capsys.readouterr().err
    assert "still-right.wcap" in err and "--clock-offset" in err and "Traceback" not in err
    assert not (tmp_path / "x.wcap").exists()


@pytest.mark.parametrize(("args", "says"), [
    (["--track-width", "9"], "--track-width"),
    (["--track-width", "0.4", "--track-width-std", "0.5"], "--track-width-std"),
    (["--track-width", "0.4", "--names", "a,a"], "--names"),
    (["--track-width", "0.4", "--module-config", "front=x.toml"], "--module-config"),
])
def test_bad_options_are_refused_naming_them(pair, tmp_path, capsys, args, says):
    paths = _own_recordings(pair, tmp_path)
    code = main(["import", "pair", str(paths["left"]), str(paths["right"]), *args,
                 "--out", str(tmp_path / "x.wcap")])
    assert code == 2
    assert says in capsys.readouterr().err
    assert not (tmp_path / "x.wcap").exists()


def test_inputs_that_are_not_one_modules_recording_are_refused(pair, tmp_path, capsys):
    """A capture of two modules, a file of no frames and a missing file: each named; --rate
    without a Wheel-INS binary input is refused too."""
    paths = _own_recordings(pair, tmp_path)
    two = tmp_path / "two.wcap"
    write_pair_capture(pair, two)
    notes = tmp_path / "notes.txt"
    notes.write_text("left wheel, mounted 2026-12-01\n")
    for bad, says in ((two, "already a capture of several modules"),
                      (notes, "no IMU samples"), (tmp_path / "absent.wcap", "absent.wcap")):
        code = main(["import", "pair", str(bad), str(paths["right"]), "--track-width", "0.4",
                     "--out", str(tmp_path / "x.wcap")])
        err = capsys.readouterr().err
        assert code == 2 and says in err and "Traceback" not in err, err
    code = main(["import", "pair", str(paths["left"]), str(paths["right"]), "--track-width",
                 "0.4", "--rate", "200", "--out", str(tmp_path / "x.wcap")])
    assert code == 2 and "--rate" in capsys.readouterr().err


def test_wheel_ins_binaries_of_the_two_wheels_become_a_pair(pair, tmp_path, capsys):
    """Two Wheel-INS binaries (float64 rows t, gyro, accel in b: the public Wheel-INS format),
    the left one starting LATE_S later: written as SI frames (the same float64 samples back)
    and aligned."""
    short = pair  # (60 s of it hold one broad correlation lobe: no margin, refused)
    files = {}
    for side in SIDES:
        rows = short.runs[side].samples()
        if side == "left":
            rows = rows[rows[:, 0] >= LATE_S - 1e-9]
        rows = rows.copy()
        rows[:, 0] -= rows[0, 0]
        files[side] = tmp_path / f"{side}.bin"
        files[side].write_bytes(rows.astype("<f8").tobytes())
    out = tmp_path / "bins.wcap"
    assert main(["import", "pair", str(files["left"]), str(files["right"]), "--track-width",
                 str(short.track_width_m), "--rate", "200", "--out", str(out)]) == 0
    capsys.readouterr()
    multi = load_modules(out)
    assert multi.metadata["pair_clock"]["offset_s"] == pytest.approx(LATE_S, abs=0.01)
    for side in SIDES:
        got = multi.by_side(side).data.kept_samples()
        own = read_recording(files[side], ReadOptions(rate_hz=200.0)).kept_samples()
        np.testing.assert_array_equal(got[:, 1:], own[:, 1:])


SHARED = Path(__file__).resolve().parents[2] / "shared"
TRIAL = SHARED / "data" / "wid" / "trial02"
CONFIGS = Path(__file__).resolve().parents[1] / "configs"


@pytest.mark.skipif(not (TRIAL / "IMU4.csv").is_file(),
                    reason="WID trial02 not present in ../shared/data/wid")
def test_wid_hubs_paired_one_by_one_align_as_import_wid_and_a_wrong_pairing_is_found(
        tmp_path, capsys):
    """Real data: WID trial02's rear hubs imported one by one, then paired. The rotation
    rates give the clock offset that `import wid --imu IMU4,IMU2` finds on the spin axis
    alone (-0.0159 s), and paired the wrong way round, the sides test finds it in the first
    turns (at 21 s; the car moves from 14.6 s)."""
    from wheelinsd.commands._pair import fused_core, module_tables

    for hub in ("IMU4", "IMU2"):
        assert main(["import", "wid", str(TRIAL), "--imu", hub, "--config",
                     str(CONFIGS / "wid-xsens-dot.toml"), "--config",
                     str(CONFIGS / f"wid-{hub.lower()}.toml"),
                     "--out", str(tmp_path / f"{hub}.wcap")]) == 0
    capsys.readouterr()
    verdict = {}
    for name, (left, right) in {"right": ("IMU4", "IMU2"), "wrong": ("IMU2", "IMU4")}.items():
        out = tmp_path / f"{name}.wcap"
        assert main(["import", "pair", str(tmp_path / f"{left}.wcap"),
                     str(tmp_path / f"{right}.wcap"), "--track-width", "1.49",
                     "--out", str(out)]) == 0
        multi = load_modules(out)
        offset = multi.metadata["pair_clock"]["offset_s"]  # t_right = t_left + offset
        assert offset == pytest.approx(-0.0159 if left == "IMU4" else 0.0159, abs=0.001)
        core = fused_core(multi, module_tables(multi, [str(CONFIGS / "wid-xsens-dot.toml")],
                                               []))
        verdict[name] = core.sides_verdict
        assert core.counters["sides_swapped"] == (name == "wrong")
    assert verdict == {"right": "configured", "wrong": "swapped"}
    assert "sides_swapped at t=21." in capsys.readouterr().err
