"""Hostile inputs a new user meets: a truth CSV with holes, config files that say nothing the
offline tools read, options given to the wrong command. Each is refused in one line naming the
file (and line, column or key), exit status 2, instead of a NaN result or a silent default."""

from __future__ import annotations

import pytest

from wheelinsd.cli import main
from wheelinsd.errors import UserError
from wheelinsd.io.trajectory_files import read_csv
from wheelinsd.trajectory import COLUMNS

ROW = {"t_s": "0", "north_m": "0", "east_m": "0", "down_m": "0", "roll_deg": "0",
       "pitch_deg": "0", "heading_deg": "30", "speed_mps": "0", "distance_m": "0"}


def _truth(tmp_path, changes: dict[str, str] | None = None, extra: str = "") -> str:
    """A three-row truth CSV, its second row (line 3) with ``changes`` and ``extra``."""
    rows = []
    for i in range(3):
        row = {**ROW, "t_s": str(i)}
        if i == 1:
            row.update(changes or {})
        rows.append(",".join(row[c] for c in COLUMNS) + (extra if i == 1 else ""))
    path = tmp_path / "t.csv"
    path.write_text(",".join(COLUMNS) + "\n" + "\n".join(rows) + "\n")
    return str(path)


@pytest.mark.parametrize("column, value", [("north_m", "nan"), ("east_m", "inf"),
                                           ("heading_deg", "nan"), ("distance_m", "-inf")])
def test_a_non_finite_value_is_refused_naming_line_and_column(tmp_path, column, value):
    path = _truth(tmp_path, {column: value})
    with pytest.raises(UserError, match=rf"t\.csv: line 3: {column} -?(nan|inf) is not finite"):
        read_csv(path)


def test_an_angle_not_estimated_may_be_nan(tmp_path):
    traj = read_csv(_truth(tmp_path, {"pitch_deg": "nan", "roll_deg": "nan"}))
    assert len(traj) == 3


@pytest.mark.parametrize("changes, extra, says", [
    ({"east_m": ""}, "", "line 3: east_m is blank"),
    ({"east_m": "abc"}, "", "line 3: east_m 'abc' is not a number"),
    ({}, ",1", "line 3: 10 fields, the header has 9"),
])
def test_a_bad_cell_or_row_is_named(tmp_path, changes, extra, says):
    with pytest.raises(UserError, match=says):
        read_csv(_truth(tmp_path, changes, extra))


def test_eval_refuses_a_truth_with_nan_instead_of_a_nan_drift(tmp_path, capsys):
    truth = _truth(tmp_path, {"north_m": "nan"})
    est = tmp_path / "est.csv"
    est.write_text(",".join(COLUMNS) + "\n0,0,0,0,0,0,30,0,0\n1,0,0,0,0,0,30,0,0\n")
    assert main(["eval", "--truth", truth, str(est), "--segment", "1"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and "line 3: north_m nan is not finite" in err


def test_export_of_a_csv_that_is_not_utf8_names_the_byte(tmp_path, capsys):
    path = tmp_path / "latin1.csv"
    path.write_bytes(",".join(COLUMNS).encode().replace(b"heading_deg", b"heading_d\xe9g") +
                     b"\n0,0,0,0,0,0,30,0,0\n")
    assert main(["export", str(path), "--format", "tum", "--out", str(tmp_path / "o.tum")]) == 2
    err = capsys.readouterr().err
    assert "line 1, byte offset" in err and "not UTF-8" in err
    assert not (tmp_path / "o.tum").exists()


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    d = tmp_path_factory.mktemp("newuser-inputs")
    cap, truth = d / "s.wcap", d / "s.csv"
    assert main(["sim", "straight", "--duration", "5", "--out", str(cap),
                 "--truth", str(truth)]) == 0
    return cap, truth


@pytest.mark.parametrize("text, says", [
    ("[filtr]\nwheel_radius_m = 0.3\n", "no [filter] table (it has [filtr])"),
    ("wheel_radius_m = 0.3\n", "no [filter] table (it has wheel_radius_m outside any table)"),
    ("", "no [filter] table (it has nothing)"),
])
def test_a_config_file_without_a_filter_table_is_refused(capture, tmp_path, capsys, text, says):
    config = tmp_path / "c.toml"
    config.write_text(text)
    for command in (["replay", str(capture[0])], ["batch", str(capture[0]), "--out",
                                                   str(tmp_path / "b")]):
        assert main([*command, "--config", str(config)]) == 2
        err = capsys.readouterr().err
        assert f"config file '{config}': {says}" in err, err
    assert not (tmp_path / "b").exists()


def test_batch_names_the_config_file_of_a_bad_key(capture, tmp_path, capsys):
    config = tmp_path / "typo.toml"
    config.write_text("[filter]\nwheel_radus_m = 0.3\n")
    assert main(["batch", str(capture[0]), "--out", str(tmp_path / "b"), "--config",
                 str(config)]) == 2
    assert f"'wheel_radus_m': {config}: [filter] unknown key" in capsys.readouterr().err


@pytest.mark.parametrize("command", ["replay", "export", "batch"])
def test_a_bad_set_value_is_said_to_come_from_set(capture, tmp_path, capsys, command):
    argv = {"replay": ["replay", str(capture[0])],
            "export": ["export", str(capture[0]), "--format", "csv", "--out",
                       str(tmp_path / "e.csv")],
            "batch": ["batch", str(capture[0]), "--out", str(tmp_path / "b")]}[command]
    assert main([*argv, "--set", "model='contakt'"]) == 2
    assert "config key 'model': --set 'contakt' is not one of" in capsys.readouterr().err


@pytest.mark.parametrize("argv, prog", [
    (["run", "--set", "filter.model='contact'"], "wheelinsd run"),
    (["calibrate", "radius", "x.wcap", "--bogus"], "wheelinsd calibrate radius"),
])
def test_an_unknown_option_is_named_by_its_command(argv, prog, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"{prog}: error: unrecognized arguments: ")
    assert err.rstrip().endswith(f"(see {prog} --help)")


def test_compare_names_the_truth_that_does_not_give_a_start_heading(capture, capsys):
    cap, truth = capture  # 5 s at rest: the truth never moves
    assert main(["compare", str(cap), "--truth", str(truth)]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert err.strip() == (f"wheelinsd compare: error: {truth}: the truth never moves 1 m "
                           "after t = 0.000 s: its positions do not determine the initial "
                           "heading")


def test_replay_says_what_a_damaged_capture_lost(capture, tmp_path, capsys):
    """The filter's counters do not show samples lost on the link or a tail cut off by a
    crash: replay and export say so on stderr (their results are those of what is left)."""
    cap, truth = tmp_path / "f.wcap", tmp_path / "f.csv"
    assert main(["sim", "straight", "--duration", "10", "--faults", "corrupt=0.05,drop=0.02",
                 "--out", str(cap), "--truth", str(truth)]) == 0
    cut = tmp_path / "cut.wcap"
    cut.write_bytes(cap.read_bytes()[:-7])
    capsys.readouterr()
    assert main(["inspect", str(cut), "--json"]) == 0
    import json

    report = json.loads(capsys.readouterr().out)
    assert report["crc_errors"] > 0 and report["missed_samples"] > 0
    for argv in (["replay", str(cut)], ["export", str(cut), "--format", "csv", "--out",
                                         str(tmp_path / "e.csv")]):
        assert main(argv) == 0
        notes = [line for line in capsys.readouterr().err.splitlines()
                 if line.startswith("note:")]
        assert notes == [f"note: {cut}: {report['crc_errors']} CRC errors, "
                         f"{report['bytes_skipped']} bytes skipped, "
                         f"{report['missed_samples']} samples missed in "
                         f"{report['sample_gaps']} gaps, {report['truncated_bytes']} bytes cut "
                         "off at the tail (wheelinsd inspect: the whole report)"]
    assert main(["replay", str(capture[0])]) == 0  # an intact capture: no note
    assert "note:" not in capsys.readouterr().err


GNSS_HEADER = ("Timestamp,Lat_GNSS,Long_GNSS,Height_GNSS,Acc_X,Acc_Y,Acc_Z,Gyro_X,Gyro_Y,Gyro_Z,"
               "Magn_X,Magn_Y,Magn_Z")


def test_a_gnss_log_cut_off_mid_row_is_refused_not_read_as_a_height(tmp_path):
    """WID's GNSS.csv has 13 fields a row; the reader uses the first four. A file cut off after
    the height's first digit must not give a fix at 4 m (a 440 m jump in the truth)."""
    from wheelinsd.io import wid

    rows = [f"{i / 10:.1f},32.7655346,{35.0136362 + 1e-5 * (i // 20):.7f},457.79,"
            "0,0,1,0,0,0,0,0,0" for i in range(200)]
    path = tmp_path / "GNSS.csv"
    path.write_text("\n".join([GNSS_HEADER, *rows]) + "\n")
    assert len(wid.read_gnss(path).t_s) > 3  # whole rows: read
    path.write_text("\n".join([GNSS_HEADER, *rows, "20.0,32.7663255,35.0122379,4"]))
    with pytest.raises(UserError, match=r"GNSS\.csv: line 202: 4 fields, the header has 13 "
                                        r"\(the file cut off in this row\?\)"):
        wid.read_gnss(path)


def test_a_trajectory_csv_given_as_the_recording_is_named(capture, capsys):
    """Not read as a raw dump of link bytes ("no IMU samples in the file")."""
    cap, truth = capture
    for argv in (["replay", str(truth)], ["inspect", str(truth)],
                 ["calibrate", "radius", str(truth), "--truth", str(truth)]):
        assert main(argv) == 2
        out, err = capsys.readouterr()
        assert err.strip().endswith(f"error: {truth}: a trajectory CSV (its header names t_s), "
                                    "not a recording; a truth goes to --truth or --init-from, "
                                    "an estimate to eval or export"), err
