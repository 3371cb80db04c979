"""`wheelinsd inspect` and `wheelinsd export` of a capture of two wheel modules (format
version 2): the report per module, and every export format read back with readers we did not
write (mcap, rosbags, an evo-style TUM parse), the trajectory checked against `replay`'s."""

from __future__ import annotations

import json

import pytest

from firmware_protocol import CaptureReader, CaptureWriter
from wheelinsd.cli import main
from wheelinsd.io import timeline
from wheelinsd.io.capture_files import open_capture
from wheelinsd.io.trajectory_files import write_csv
from wheelinsd.sim.transport import HOST_T0_NS
from wheelinsd.sim.two_wheels import SIDES, capture_metadata, simulate_pair, write_pair_capture

CLOCK = {"realtime_ns": 1_765_876_543_210_987_654, "monotonic_ns": 81_234_567_890_123,
         "uncertainty_ns": 120}
"""The wall-clock/monotonic pair of a 'live' copy (what the daemon's recorder writes)."""


@pytest.fixture(scope="module")
def pair_files(tmp_path_factory):
    """A 30 s simulated pair: its capture, truth, and replay's fused estimate."""
    folder = tmp_path_factory.mktemp("pair")
    pair = simulate_pair("loops", seed=2, duration=30.0)
    cap, truth, est = folder / "pair.wcap", folder / "truth.csv", folder / "est.csv"
    write_pair_capture(pair, cap)
    write_csv(truth, pair.truth)
    assert main(["replay", str(cap), "--init-from", str(truth), "--out", str(est)]) == 0
    return pair, cap, truth, est


def records(path):
    with open_capture(path) as reader:
        assert isinstance(reader, CaptureReader)
        return dict(reader.metadata), list(reader.device_records())


def rewrite(path, out, metadata, shift_ns=0, edit=None):
    """The capture's records under other metadata (host stamps + ``shift_ns``); ``edit(i,
    device, data)`` may change a record's bytes."""
    _, recs = records(path)
    with open(out, "wb") as fh:
        writer = CaptureWriter(fh, metadata=metadata, devices=len(SIDES))
        for i, (device, host_ns, data) in enumerate(recs):
            writer.write(host_ns + shift_ns, edit(i, device, data) if edit else data, device)
    return out


def as_recorded(path, out):
    """The pair as the two-module daemon records it: its host-receive timeline, the host clock
    pair, each device's source (stamps on the monotonic clock)."""
    meta, _ = records(path)
    meta = {**meta, "timeline": {**timeline.describe(),
                                 "epoch_ns": HOST_T0_NS + CLOCK["monotonic_ns"]},
            "host_clock": CLOCK,
            "devices": [{**d, "source": f"serial:///dev/tty{d['side']}"}
                        for d in meta["devices"]]}
    return rewrite(path, out, meta, shift_ns=CLOCK["monotonic_ns"])


# -- inspect ------------------------------------------------------------------------------


def test_inspect_reports_each_module_of_a_pair(pair_files, tmp_path, capsys):
    pair, cap, _, _ = pair_files
    right = SIDES.index("right")

    def corrupt(i, device, data):  # one byte of one of the right module's chunks
        if device == right and i == 401:
            return data[:10] + bytes([data[10] ^ 0xFF]) + data[11:]
        return data

    bad = rewrite(cap, tmp_path / "bad.wcap", capture_metadata(pair), edit=corrupt)
    assert main(["inspect", str(bad), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["path"] == str(bad) and s["format_version"] == 2
    assert s["track_width_m"] == pair.track_width_m and s["timeline"] is None
    assert [(m["name"], m["side"]) for m in s["modules"]] == [(x, x) for x in SIDES]
    expected = capture_metadata(pair)["devices"]
    for m, dev in zip(s["modules"], expected, strict=True):
        run = pair.runs[m["side"]]
        assert m["installation"] == dev["installation"]
        assert m["rate_hz"] == pytest.approx(run.config.rate_hz, rel=1e-3)
        assert m["t_first_s"] == 0.0 and m["t_last_s"] == pytest.approx(30.0, abs=0.01)
        if m["side"] == "left":  # the sample count the simulator made
            assert m["crc_errors"] == 0 and m["samples"] == len(run.samples())
        else:  # the corrupted chunk's frame is lost with its samples, counted as a gap
            assert m["crc_errors"] == 1 and m["missed_samples"] > 0
            assert m["samples"] + m["missed_samples"] == len(run.samples())
    assert main(["inspect", str(bad)]) == 0
    text = capsys.readouterr().out
    assert "track width   0.4 m (sim)" in text
    assert "module left (left)" in text and "module right (right)" in text
    assert text.count("CRC errors    1") == 1 and text.count("CRC errors    0") == 1


def test_inspect_shows_a_recorded_pairs_timeline_and_sources(pair_files, tmp_path, capsys):
    _, cap, _, _ = pair_files
    live = as_recorded(cap, tmp_path / "live.wcap")
    assert main(["inspect", str(live), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["timeline"]["method"] == "host_receive"
    assert [m["source"] for m in s["modules"]] == [f"serial:///dev/tty{x}" for x in SIDES]
    assert s["metadata"]["host_clock"] == CLOCK
    for m in s["modules"]:  # on the host timeline: a sample is received after it is taken
        assert m["t_first_s"] >= 0.0 and m["host_span_s"] == pytest.approx(30.0, abs=0.1)


def test_inspect_of_a_pair_with_a_bad_device_entry_names_the_file(pair_files, tmp_path,
                                                                   capsys):
    pair, cap, _, _ = pair_files
    meta = capture_metadata(pair)
    meta["devices"][1]["side"] = "front"
    bad = rewrite(cap, tmp_path / "side.wcap", meta)
    assert main(["inspect", str(bad)]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "devices[1]" in err and "'front'" in err
