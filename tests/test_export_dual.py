"""`wheelinsd inspect` and `wheelinsd export` of a capture of two wheel modules (format
version 2): the report per module, and every export format read back with readers we did not
write (mcap, rosbags, an evo-style TUM parse), the trajectory checked against `replay`'s."""

from __future__ import annotations

import asyncio
import base64
import json
from pathlib import Path

import numpy as np
import pytest

from firmware_protocol import CaptureReader, CaptureWriter
from wheelinsd.cli import main
from wheelinsd.io import timeline
from wheelinsd.io.capture_files import open_capture
from wheelinsd.io.modules import load_modules
from wheelinsd.io.trajectory_files import read_csv, write_csv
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
    assert "track width   0.4 m (sim), +- 0.01 m (the fusion's default" in text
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


# -- export -------------------------------------------------------------------------------


def mcap_file(path):
    """{topic: [(log_time, JSON)]}, {topic: channel metadata}, every message in file order as
    (topic, log_time, JSON), and the file's metadata; each message validated against its
    channel's schema (`jsonschema`), read with the `mcap` package's reader."""
    mcap_reader = pytest.importorskip("mcap.reader", reason="the [mcap] extra is not installed")
    jsonschema = pytest.importorskip("jsonschema", reason="jsonschema (test extra)")
    by_topic: dict[str, list] = {}
    order, validators = [], {}
    with open(path, "rb") as fh:
        reader = mcap_reader.make_reader(fh)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
            obj = json.loads(message.data)
            if channel.topic not in validators:
                validators[channel.topic] = jsonschema.Draft7Validator(json.loads(schema.data))
            validators[channel.topic].validate(obj)
            by_topic.setdefault(channel.topic, []).append((message.log_time, obj))
            order.append((channel.topic, message.log_time, obj))
        summary = reader.get_summary()
        channels = {c.topic: dict(c.metadata) for c in summary.channels.values()}
        schemas = {c.topic: summary.schemas[c.schema_id].name
                   for c in summary.channels.values()}
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert summary.statistics.message_count == len(order)
    meta["schemas"] = schemas
    return by_topic, channels, order, meta


def enu(traj):
    """ENU positions of a NED trajectory (x east, y north, z up), by hand."""
    return np.column_stack([traj.east_m, traj.north_m, -traj.down_m])


def test_mcap_export_of_a_pair_holds_each_modules_link_and_the_fused_poses(pair_files,
                                                                           tmp_path):
    _, cap, truth, est_path = pair_files
    out = tmp_path / "pair.mcap"
    assert main(["export", str(cap), "--init-from", str(truth), "--format", "mcap",
                 "--out", str(out)]) == 0
    topics, channels, order, meta = mcap_file(out)
    # the live two-module daemon's channels: per module raw and imu, no single-link ones
    assert set(topics) == {"/wheelinsd/left/raw", "/wheelinsd/right/raw",
                           "/wheelinsd/left/imu", "/wheelinsd/right/imu", "/wheelinsd/pose",
                           "/tf", "/wheelinsd/state", "/wheelinsd/health"}
    _, recs = records(cap)
    multi = load_modules(cap)
    offsets = set()
    for index, side in enumerate(SIDES):
        assert channels[f"/wheelinsd/{side}/raw"] == {"device": side}
        assert channels[f"/wheelinsd/{side}/imu"] == {"device": side}
        raw = topics[f"/wheelinsd/{side}/raw"]
        mine = [(h, d) for dev, h, d in recs if dev == index]
        assert [(m["host_ns"], base64.b64decode(m["data"])) for _, m in raw] == mine
        assert [t for t, _ in raw] == [h for h, _ in mine]  # a simulated capture's own clock
        imu = topics[f"/wheelinsd/{side}/imu"]
        assert {m["frame_id"] for _, m in imu} == {f"imu_{side}"}
        got = np.array([[m["t_dev_s"], *(m["angular_velocity"][k] for k in "xyz"),
                         *(m["linear_acceleration"][k] for k in "xyz")] for _, m in imu])
        samples = multi.by_side(side).data.kept_samples()
        np.testing.assert_array_equal(got, samples)
        offsets |= set((np.array([t for t, _ in imu])
                        - np.round(samples[:, 0] * 1e9).astype(np.int64)).tolist())
    assert len(offsets) == 1  # both modules' samples on the host clock by one offset
    assert meta["wheelinsd"]["time_base"] == "capture_host_ns"
    assert meta["wheelinsd"]["time_offset_ns"] == str(offsets.pop())
    est = read_csv(est_path)
    state = [m for _, m in topics["/wheelinsd/state"]]
    assert len(state) == len(est) == len(topics["/wheelinsd/pose"]) == len(topics["/tf"])
    for name in ("t_s", "north_m", "east_m", "heading_deg", "std_north_m", "std_heading_deg"):
        column = est.std[name] if name.startswith("std_") else getattr(est, name)
        np.testing.assert_allclose([m[name] for m in state], column, rtol=1e-8, atol=1e-9)
    pos = np.array([[m["pose"]["position"][k] for k in "xyz"] for _, m in
                    topics["/wheelinsd/pose"]])
    np.testing.assert_allclose(pos, enu(est), atol=1e-8)
    # file order: each chunk before its samples (none stamped after its chunk arrived), and a
    # pose once both modules' samples reach its time (or a module has no more to come), not a
    # chunk (4 samples, 20 ms) later: the order in which the live daemon publishes
    left = {s: len(topics[f"/wheelinsd/{s}/imu"]) for s in SIDES}
    latest = dict.fromkeys(SIDES, -np.inf)
    chunk_ns = {}
    for topic, log_time, obj in order:
        side = topic.split("/")[2] if topic.count("/") == 3 else None
        if topic.endswith("/raw"):
            chunk_ns[side] = log_time
        elif topic.endswith("/imu"):
            assert log_time <= chunk_ns[side]
            latest[side] = obj["t_dev_s"]
            left[side] -= 1
        elif topic == "/wheelinsd/state":
            assert all(latest[s] >= obj["t_s"] or left[s] == 0 for s in SIDES)
            waiting = [latest[s] for s in SIDES if left[s]]
            assert not waiting or min(waiting) <= obj["t_s"] + 0.025
    last_chunk = max(i for i, (topic, *_) in enumerate(order) if topic.endswith("/raw"))
    end = min(latest.values())
    assert all(obj["t_s"] > end - 0.025 for topic, _, obj in order[last_chunk:]
               if topic == "/wheelinsd/state")
    health = [m for _, m in topics["/wheelinsd/health"]]
    assert len(health) == 1 and health[0]["kind"] == "export"
    assert health[0]["samples"] == sum(len(topics[f"/wheelinsd/{s}/imu"]) for s in SIDES)
    assert set(health[0]["ingest_counters"]) == set(SIDES)
    assert health[0]["filter_counters"]["fusion"]["constraint_updates"] > 0


def test_a_recorded_pair_exports_on_utc_as_replay_runs_it(pair_files, tmp_path):
    """The daemon's recording (host-receive timeline, host clock pair): raw chunks on UTC
    through the pair, the samples on the timeline as `replay` reads them, and the csv export
    is replay's trajectory byte for byte."""
    _, cap, truth, _ = pair_files
    live = as_recorded(cap, tmp_path / "live.wcap")
    out, est = tmp_path / "live.mcap", tmp_path / "est.csv"
    assert main(["export", str(live), "--init-from", str(truth), "--format", "mcap",
                 "--out", str(out)]) == 0
    topics, _, _, meta = mcap_file(out)
    assert meta["wheelinsd"]["time_base"] == "host_utc_ns"
    _, recs = records(live)
    utc = CLOCK["realtime_ns"] - CLOCK["monotonic_ns"]
    multi = load_modules(live)
    for index, side in enumerate(SIDES):
        raw = topics[f"/wheelinsd/{side}/raw"]
        assert [t for t, _ in raw] == [h + utc for dev, h, _ in recs if dev == index]
        t_dev = [m["t_dev_s"] for _, m in topics[f"/wheelinsd/{side}/imu"]]
        assert t_dev == multi.by_side(side).data.kept_samples()[:, 0].tolist()
    assert main(["replay", str(live), "--init-from", str(truth), "--out", str(est)]) == 0
    csv = tmp_path / "e.csv"
    assert main(["export", str(live), "--init-from", str(truth), "--format", "csv",
                 "--out", str(csv)]) == 0
    assert csv.read_bytes() == est.read_bytes()


def test_rosbag2_of_a_pair_is_the_fused_axle_centre(pair_files, tmp_path):
    rosbag2 = pytest.importorskip("rosbags.rosbag2", reason="the [ros] extra is not installed")
    from rosbags.typesys import Stores, get_typestore

    _, cap, truth, est_path = pair_files
    out = tmp_path / "bag"
    assert main(["export", str(cap), "--init-from", str(truth), "--format", "rosbag2",
                 "--out", str(out)]) == 0
    store = get_typestore(Stores.ROS2_HUMBLE)
    with rosbag2.Reader(out) as reader:
        assert {c.topic for c in reader.connections} == {"/odom", "/tf"}  # docs: no IMU
        odom = [store.deserialize_cdr(d, c.msgtype) for c, _, d in reader.messages()
                if c.topic == "/odom"]
    est = read_csv(est_path)
    assert len(odom) == len(est)
    pos = np.array([[getattr(m.pose.pose.position, k) for k in "xyz"] for m in odom])
    np.testing.assert_allclose(pos, enu(est), atol=1e-8)
    cov = np.array([m.pose.covariance for m in odom]).reshape(-1, 6, 6)
    np.testing.assert_allclose(cov[:, 1, 1], est.std["std_north_m"] ** 2, rtol=1e-7)
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in odom]
    assert stamps == sorted(stamps)


def test_tum_and_csv_of_a_pair_are_replays_trajectory(pair_files, tmp_path):
    pair, cap, truth, est_path = pair_files
    csv, tum, truth_tum = tmp_path / "e.csv", tmp_path / "e.tum", tmp_path / "t.tum"
    for fmt, out in (("csv", csv), ("tum", tum)):
        assert main(["export", str(cap), "--init-from", str(truth), "--format", fmt,
                     "--out", str(out)]) == 0
    assert csv.read_bytes() == est_path.read_bytes()
    assert main(["export", str(truth), "--format", "tum", "--out", str(truth_tum)]) == 0
    # evo's TUM parse (whitespace columns t x y z qx qy qz qw) and its association by stamp
    est, ref = np.loadtxt(tum), np.loadtxt(truth_tum)
    assert est.shape[1] == 8 and ref.shape[1] == 8
    j = np.clip(np.searchsorted(ref[:, 0], est[:, 0]), 0, len(ref) - 1)
    assert np.abs(ref[j, 0] - est[:, 0]).max() <= 0.01  # every estimate pairs with a truth
    # the fused axle centre follows the axle centre's truth
    assert np.hypot(*(est[:, 1:3] - ref[j, 1:3]).T).max() < 0.5
    np.testing.assert_allclose(est[:, 1:4], np.column_stack(
        [read_csv(est_path).north_m, read_csv(est_path).east_m, read_csv(est_path).down_m]),
        atol=1e-8)
    assert np.linalg.norm(est[:, 4:], axis=1) == pytest.approx(1.0, abs=1e-8)


def test_export_of_a_pair_with_a_bad_track_width_names_the_file_and_key(pair_files, tmp_path,
                                                                       capsys):
    pair, cap, _, _ = pair_files
    meta = capture_metadata(pair)
    meta["vehicle"]["track_width_m"] = 9.0
    bad = rewrite(cap, tmp_path / "wide.wcap", meta)
    assert main(["export", str(bad), "--format", "tum", "--out", str(tmp_path / "x.tum")]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "track_width_m" in err
    assert not (tmp_path / "x.tum").exists()
    meta["vehicle"].update(track_width_m=pair.track_width_m, track_width_std_m=1.0)
    bad = rewrite(cap, tmp_path / "std.wcap", meta)
    assert main(["export", str(bad), "--format", "tum", "--out", str(tmp_path / "x.tum")]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "vehicle.track_width_std_m: 1.0" in err


def test_a_pair_capture_that_states_its_track_widths_uncertainty_is_run_with_it(pair_files,
                                                                               tmp_path):
    """`[vehicle] track_width_std_m`, recorded in the capture's vehicle metadata by the daemon,
    is what the offline fusion considers; a capture without it gets `AxleConfig`'s default."""
    from wheelinsd.commands._pair import fused_core, module_tables
    from wheelinsd.io.modules import load_modules

    pair, cap, _, _ = pair_files
    meta = capture_metadata(pair)
    meta["vehicle"]["track_width_std_m"] = 0.0
    exact = rewrite(cap, tmp_path / "exact.wcap", meta)
    for path, std in ((cap, 0.01), (exact, 0.0)):
        multi = load_modules(path)
        core = fused_core(multi, module_tables(multi, [], []))
        assert core.axle.track_width_std_m == std


def test_inspect_refuses_a_pair_whose_module_holds_no_valid_frame(pair_files, tmp_path,
                                                                 capsys):
    """The right module's link replaced by bytes of no frame: the report is printed, then
    exit 2 naming the file and the module."""
    pair, cap, _, _ = pair_files
    right = SIDES.index("right")
    rng = np.random.default_rng(3)
    noise = rewrite(cap, tmp_path / "noise.wcap", capture_metadata(pair),
                    edit=lambda i, d, data: (rng.integers(0, 256, len(data), dtype=np.uint8)
                                             .tobytes() if d == right else data))
    assert main(["inspect", str(noise)]) == 2
    out, err = capsys.readouterr()
    assert "module left (left)" in out and "module right (right)" in out
    assert f"{noise} (module right): nothing decodable" in err


def test_the_export_of_a_daemon_recording_looks_like_the_daemons_own_mcap(tmp_path):
    """The two-module daemon records a capture and an `[mcap]` file of the same run; the
    capture's export has the same channels (topics, schemas, channel metadata), the same raw
    chunks and the same samples on the same timeline, module by module."""
    pytest.importorskip("mcap.writer", reason="the [mcap] extra is not installed")
    from wheelinsd.daemon import config as daemon_config
    from wheelinsd.daemon.vehicle import VehiclePipeline

    src = "simpair://stop-and-go/{side}?seed=0&speed=8&duration=20"
    config = daemon_config.from_mapping({
        "vehicle": {"track_width_m": 0.4},
        "publish": {"address": "udp://127.0.0.1:0", "stale_timeout_s": 3600},
        "record": {"dir": str(tmp_path / "caps")},
        "mcap": {"directory": str(tmp_path / "mcap")},
        "modules": {s: {"source": src.format(side=s), "name": f"rear-{s}"} for s in SIDES}})
    assert asyncio.run(VehiclePipeline(config).run()) == 0
    (capture,) = sorted((tmp_path / "caps").glob("*.wcap"))
    (live,) = sorted((tmp_path / "mcap").glob("*.mcap"))
    out = tmp_path / "export.mcap"
    assert main(["export", str(capture), "--format", "mcap", "--out", str(out)]) == 0
    live_topics, live_channels, _, live_meta = mcap_file(live)
    topics, channels, _, meta = mcap_file(out)
    assert channels == live_channels and meta["schemas"] == live_meta["schemas"]
    assert meta["wheelinsd"]["time_base"] == live_meta["wheelinsd"]["time_base"]
    for side in SIDES:
        raw, live_raw = (t[f"/wheelinsd/{side}/raw"] for t in (topics, live_topics))
        assert len(raw) > 100 and [m for _, m in raw] == [m for _, m in live_raw]
        # both on UTC, each through its own reading of the clock pair (the recorder's
        # host_clock, the sink's at its start): one constant apart, within a millisecond
        apart = {t - u for (t, _), (u, _) in zip(raw, live_raw, strict=True)}
        assert len(apart) == 1 and abs(apart.pop()) < 1_000_000
        imu, live_imu = ([m for _, m in t[f"/wheelinsd/{side}/imu"]] for t in (topics,
                                                                                live_topics))
        assert len(imu) > 1000
        assert [{k: v for k, v in m.items() if k != "timestamp"} for m in imu] == [
            {k: v for k, v in m.items() if k != "timestamp"} for m in live_imu]


def test_captures_stamped_from_zero_export_with_every_log_time_shifted_alike(pair_files,
                                                                             tmp_path):
    """The importers' SI captures count their records from 0, each stamped at its first
    sample: placing the samples before their chunk's stamp would log them before 0 (MCAP and
    rosbag2 times are unsigned). One module (an imported Wheel-INS binary) and two (the pair's
    records moved to start at 0) both export; every log time moves by the same shift, stated
    in the metadata, and the chunks keep their own stamps in ``host_ns``."""
    pytest.importorskip("rosbags.rosbag2", reason="the [ros] extra is not installed")
    pair, cap, _, _ = pair_files
    _, recs = records(cap)
    zero = rewrite(cap, tmp_path / "zero.wcap", capture_metadata(pair), shift_ns=-recs[0][1])
    binary = tmp_path / "one.bin"
    binary.write_bytes(pair.runs["left"].samples().astype("<f8").tobytes())
    one = tmp_path / "one.wcap"
    assert main(["import", "wheelins-bin", str(binary), "--out", str(one)]) == 0
    for capture, raw_topics in ((zero, [f"/wheelinsd/{s}/raw" for s in SIDES]),
                                (one, ["/wheelinsd/raw"])):
        out = tmp_path / f"{capture.stem}.mcap"
        assert main(["export", str(capture), "--format", "mcap", "--out", str(out)]) == 0
        topics, _, order, meta = mcap_file(out)
        shift = int(meta["wheelinsd"]["time_shift_ns"])
        assert shift > 0 and min(t for _, t, _ in order) == 0
        for topic in raw_topics:
            assert all(t == m["host_ns"] + shift for t, m in topics[topic])
    assert main(["export", str(one), "--format", "rosbag2", "--out", str(tmp_path / "bag")]) == 0


WID_TRIAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "wid" / "trial02"


@pytest.mark.skipif(not (WID_TRIAL / "IMU4.csv").is_file(),
                    reason="WID trial02 not present in ../shared/data/wid")
def test_an_imported_wid_pair_exports_as_replay_runs_it(tmp_path):
    """Real data: both rear hubs of WID trial02 (40 s), the second on the first's clock by
    its time origin: csv is replay's file, and the MCAP holds each hub's samples."""
    cap, truth = tmp_path / "pair.wcap", tmp_path / "truth.csv"
    assert main(["import", "wid", str(WID_TRIAL), "--imu", "IMU4,IMU2", "--duration", "40",
                 "--track-width", "1.49", "--out", str(cap), "--truth", str(truth)]) == 0
    est, csv, out = tmp_path / "est.csv", tmp_path / "e.csv", tmp_path / "pair.mcap"
    assert main(["replay", str(cap), "--init-from", str(truth), "--out", str(est)]) == 0
    assert main(["export", str(cap), "--init-from", str(truth), "--format", "csv",
                 "--out", str(csv)]) == 0
    assert csv.read_bytes() == est.read_bytes()
    assert main(["export", str(cap), "--format", "mcap", "--out", str(out)]) == 0
    topics, _, _, _ = mcap_file(out)
    multi = load_modules(cap)
    for m in multi.modules:
        got = [r["t_dev_s"] for _, r in topics[f"/wheelinsd/{m.side}/imu"]]
        assert got == m.data.kept_samples()[:, 0].tolist()
