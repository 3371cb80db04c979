"""What a new user trips over in the first hour: refusals that come before any other output,
name what is wrong (the file, not an option that does not apply to a file that is not there),
and exit with status 2 (docs: README "Commands")."""

from __future__ import annotations

import pytest

from wheelinsd.cli import main


@pytest.fixture(scope="module")
def captures(tmp_path_factory):
    """A 5 s single-module capture and a 5 s simulated pair (neither carries a truth)."""
    d = tmp_path_factory.mktemp("newuser")
    single, pair = d / "s.wcap", d / "pair.wcap"
    assert main(["sim", "straight", "--duration", "5", "--out", str(single),
                 "--truth", str(d / "s.csv")]) == 0
    assert main(["sim", "straight", "--pair", "--duration", "5", "--out", str(pair),
                 "--truth", str(d / "pair.csv")]) == 0
    return single, pair


@pytest.mark.parametrize("which", ["single", "pair"])
def test_calibrate_radius_without_truth_refuses_before_printing(captures, capsys, which):
    path = captures[0] if which == "single" else captures[1]
    capsys.readouterr()
    assert main(["calibrate", "radius", str(path)]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err  # no installation (or track width) line before the refusal
    assert lines[0].startswith("wheelinsd calibrate: error: --truth: required: ")
    assert str(path) in lines[0] and "carries no reference trajectory" in lines[0]


def test_calibrate_mounting_of_a_pair_needs_no_truth(captures, capsys):
    capsys.readouterr()
    status = main(["calibrate", "mounting", str(captures[1])])
    out, err = capsys.readouterr()
    assert "--truth" not in err
    # a 5 s standstill has no rolling: refused for that, not for a missing truth
    assert status == 2 and "too little rolling" in err


@pytest.mark.parametrize("command", [["replay"], ["compare"], ["inspect"],
                                     ["calibrate", "mounting"]])
def test_a_missing_input_is_named_before_its_options_are_judged(tmp_path, capsys, command):
    missing = tmp_path / "TRIAL"
    assert main([*command, str(missing), "--imu", "IMU2"]) == 2
    err = capsys.readouterr().err
    assert err.strip() == (f"wheelinsd {command[0]}: error: {missing}: no such file or "
                           "directory")


def test_import_wid_of_a_missing_trial_says_it_is_missing(tmp_path, capsys):
    missing = tmp_path / "TRIAL"
    assert main(["import", "wid", str(missing), "--imu", "IMU2", "--out",
                 str(tmp_path / "w.wcap")]) == 2
    err = capsys.readouterr().err
    assert f"{missing}: no such file or directory" in err
    assert not (tmp_path / "w.wcap").exists()


@pytest.mark.parametrize("option, says", [
    (["--models", "velocity,contakt"], "--models: unknown 'contakt'; choose from velocity"),
    (["--speed", "0.001"], "argument --speed: 0.001 is out of range"),
])
def test_demo_refuses_a_bad_option_before_it_simulates(tmp_path, capsys, option, says):
    """Not a minute of simulation and then "the daemon exited with status 2" (exit 1)."""
    assert main(["demo", "--dir", str(tmp_path / "demo"), *option]) == 2
    out, err = capsys.readouterr()
    assert out == "" and says in err
    assert not (tmp_path / "demo").exists()

