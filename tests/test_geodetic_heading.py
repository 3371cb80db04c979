"""Geodetic outputs need a known heading reference: without `[filter] initial_heading_deg` the
frame's north is the vehicle's start direction, so the NMEA sink sends nothing and Foxglove has
no `/fix` (each says why in health, the start logs a warning), the health message says which
frame the poses are in, and the poses themselves do not change. Read back with pynmea2 and a
Foxglove WebSocket client, as tests/test_nmea_sink.py and tests/test_outputs_foxglove.py do."""

from __future__ import annotations

import asyncio
import socket

import pytest
from structlog.testing import capture_logs

from wheelinsd.daemon import config as daemon_config
from wheelinsd.daemon.pipeline import Pipeline
from wheelinsd.geodesy import Origin
from wheelinsd.outputs import stream
from wheelinsd.schema.status import HeadingReference

ORIGIN = Origin(52.2297, 21.0122, 110.0)
KEY = "[filter] initial_heading_deg"
SIM = "sim://straight?seed=0&duration=6&speed=0"  # starts due north: 0.0 is its true heading


def udp_receiver() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    return sock


def received(sock: socket.socket) -> list[bytes]:
    got = []
    while True:
        try:
            got.append(sock.recv(65536))
        except BlockingIOError:
            return got


def nmea_run(filter_table: dict, source: str = SIM) -> tuple[Pipeline, list[bytes], list]:
    """One short daemon run with `[origin]` and `[nmea]` over UDP: the pipeline, the NMEA
    datagrams received and the log events."""
    sock = udp_receiver()
    config = daemon_config.from_mapping({
        "source": {"uri": source}, "publish": {"address": "udp://127.0.0.1:0"},
        "origin": {"lat_deg": ORIGIN.lat_deg, "lon_deg": ORIGIN.lon_deg,
                   "height_m": ORIGIN.height_m},
        "nmea": {"uri": f"udp://127.0.0.1:{sock.getsockname()[1]}", "rate_hz": 5.0},
        "filter": filter_table})
    with capture_logs() as logs:
        pipeline = Pipeline(config)
        assert asyncio.run(pipeline.run()) == 0
    try:
        return pipeline, received(sock), logs
    finally:
        sock.close()


@pytest.fixture(scope="module")
def runs():
    """The same drive without a start heading and with an explicit 0.0 (its true value)."""
    return {"start": nmea_run({}), "configured": nmea_run({"initial_heading_deg": 0.0})}


def test_without_a_heading_reference_the_nmea_sink_sends_nothing_and_says_why(runs):
    pipeline, datagrams, logs = runs["start"]
    assert datagrams == [] and pipeline.pose_seq > 100
    nmea = pipeline.last_health["outputs"]["nmea"]
    assert nmea["state"] == "no_heading" and KEY in nmea["reason"]
    assert "true north" in nmea["reason"]
    assert nmea["withheld_no_heading"] == pipeline.pose_seq and nmea["epochs"] == 0
    assert nmea["withheld_no_origin"] == 0  # the origin is there: the heading is what's missing
    warned = [e for e in logs if e["event"] == "nmea_no_heading"]
    assert len(warned) == 1 and warned[0]["log_level"] == "warning"
    assert KEY in warned[0]["problem"]


def test_an_explicit_zero_heading_is_a_reference_and_the_sentences_flow(runs):
    pynmea2 = pytest.importorskip("pynmea2", reason="pynmea2 (the test extra) is not installed")
    pipeline, datagrams, logs = runs["configured"]
    assert len(datagrams) > 10
    sentences = [pynmea2.parse(line, check=True) for d in datagrams
                 for line in d.decode("ascii").split("\r\n")[:-1]]
    fixes = [s for s in sentences if s.sentence_type == "GGA" and s.gps_qual == 6]
    assert len(fixes) > 10
    assert all(abs(g.latitude - ORIGIN.lat_deg) < 0.01 and abs(g.longitude - ORIGIN.lon_deg)
               < 0.01 for g in fixes)  # 6 s of driving stays within a kilometre
    assert any(s.sentence_type == "HDT" for s in sentences)
    nmea = pipeline.last_health["outputs"]["nmea"]
    assert nmea["state"] == "sending" and nmea["withheld_no_heading"] == 0
    assert not [e for e in logs if e["event"] == "nmea_no_heading"]


def test_the_health_message_says_which_north_and_the_poses_do_not_change(runs):
    (plain, _, plain_logs), (stated, _, stated_logs) = runs["start"], runs["configured"]
    for pipeline, reference in ((plain, "start"), (stated, "configured")):
        message = stream.health_message(pipeline.last_health, 0)
        stream.check(message)
        assert stream.decode(stream.encode(message))["heading_reference"] == reference
    started = [e["heading_reference"] for logs in (plain_logs, stated_logs) for e in logs
               if e["event"] == "daemon_started"]
    assert started == ["start", "configured"]
    (said,) = [e for e in plain_logs if e["event"] == "heading_reference"]
    assert said["log_level"] == "info" and KEY in said["problem"]  # the sink's line warns
    assert not [e for e in stated_logs if e["event"] == "heading_reference"]
    # 0.0 is the default value too: the statement changes what may be said, not the filter
    assert plain.pose_seq == stated.pose_seq
    a, b = plain.core.pose(), stated.core.pose()
    assert (a.north_m, a.east_m, a.heading_deg, a.std_north_m) == (
        b.north_m, b.east_m, b.heading_deg, b.std_north_m)


def test_without_origin_and_heading_the_origin_is_named_first_and_both_are_asked_for():
    from wheelinsd.outputs.nmea import NmeaSink

    sink = NmeaSink.from_config({"uri": "udp://127.0.0.1:9"})
    info = sink.describe()
    assert info["state"] == "no_origin"
    assert "[origin]" in info["reason"] and KEY in info["reason"]
    sink.set_origin(ORIGIN)
    assert sink.describe()["state"] == "no_heading"  # a sink not told has no reference
    sink.set_heading_reference(HeadingReference.CONFIGURED)
    assert sink.describe()["state"] == "no_fix"


def test_the_stream_schema_knows_the_heading_references():
    assert set(stream.HEADING_REFERENCES) == {r.value for r in HeadingReference}
    assert stream.SCHEMA >= (1, 5)
    message = stream.health_message({**_health_fields(), "heading_reference": "magnetic"}, 0)
    with pytest.raises(stream.StreamError, match="heading_reference"):
        stream.check(message)
    older = stream.health_message(_health_fields(), 0)
    older["schema"] = [1, 4]  # a daemon before 1.5 did not say: still a valid message
    stream.check(older)


def _health_fields() -> dict:
    from wheelinsd.core import FilterCore
    from wheelinsd.daemon import health
    from wheelinsd.ingest import Ingest
    from wheelinsd.schema import FilterStatus

    return health.health_fields(
        started=0.0, source={"state": "connected"}, samples=0, rate_hz=0.0, nominal_hz=200.0,
        ingest=Ingest().counters, core=FilterCore().counters,
        filter_status=FilterStatus.ALIGNING, recorder=None, publisher={}, pipeline_errors=0)


# --- the configuration: what counts as stating the start heading ---------------------------

VEHICLE = """
[vehicle]
track_width_m = 0.4
[modules.left]
source = "simpair://stop-and-go/left?seed=0&speed=0&duration=6"
[modules.right]
source = "simpair://stop-and-go/right?seed=0&speed=0&duration=6"
"""


@pytest.mark.parametrize(("text", "reference"), [
    ("", "start"),
    ('[filter]\nmodel = "velocity"\n', "start"),
    ("[filter]\ninitial_heading_deg = 0.0\n", "configured"),
    ("[filter]\ninitial_heading_deg = -123.5\n", "configured"),
    ("[filter]\ninitial_heading_std_deg = 5.0\n", "start"),  # a sigma states no heading
])
def test_one_module_the_filter_table_states_the_heading(tmp_path, text, reference):
    path = tmp_path / "w.toml"
    path.write_text(text)
    config = daemon_config.load(path)
    assert config.heading_reference() == reference
    assert (KEY in config.heading_problem()) == (reference == "start")


@pytest.mark.parametrize(("common", "left", "right", "reference"), [
    ("", "", "", "start"),
    ("[filter]\ninitial_heading_deg = 90.0\n", "", "", "configured"),
    ("", "initial_heading_deg = 90.0\n", "initial_heading_deg = 90.0\n", "configured"),
    ("", "initial_heading_deg = 90.0\n", "", "start"),  # the right wheel would start at 0
])
def test_two_modules_the_common_filter_or_both_modules_state_it(tmp_path, common, left, right,
                                                                reference):
    text = VEHICLE.replace("[modules.left]\n", "[modules.left]\n" + left).replace(
        "[modules.right]\n", "[modules.right]\n" + right)
    path = tmp_path / "v.toml"
    path.write_text(common + text)
    config = daemon_config.load(path)
    assert config.heading_reference() == reference
    if left and not right:
        assert "only [modules.left] gives one" in config.heading_problem()


def test_two_modules_with_one_wheels_heading_send_nothing_and_say_start(tmp_path):
    pytest.importorskip("pynmea2", reason="pynmea2 (the test extra) is not installed")
    from wheelinsd.daemon.vehicle import VehiclePipeline

    sock = udp_receiver()
    text = VEHICLE.replace("[modules.left]\n", "[modules.left]\ninitial_heading_deg = 0.0\n")
    path = tmp_path / "v.toml"
    path.write_text(text + f'[origin]\nlat_deg = {ORIGIN.lat_deg}\nlon_deg = {ORIGIN.lon_deg}\n'
                    f'height_m = {ORIGIN.height_m}\n[publish]\naddress = "udp://127.0.0.1:0"\n'
                    f'[nmea]\nuri = "udp://127.0.0.1:{sock.getsockname()[1]}"\n')
    config = daemon_config.load(path)
    with capture_logs() as logs:
        pipeline = VehiclePipeline(config)
        assert asyncio.run(pipeline.run()) == 0
    assert received(sock) == [] and pipeline.pose_seq > 50
    (said,) = [e for e in logs if e["event"] == "heading_reference"]
    assert said["log_level"] == "warning" and said["reference"] == "start"
    assert "only [modules.left] gives one" in said["problem"] and KEY in said["problem"]
    sock.close()
    health = pipeline.last_health
    assert health["heading_reference"] == "start"
    assert health["outputs"]["nmea"]["state"] == "no_heading"
    assert health["outputs"]["nmea"]["withheld_no_heading"] == pipeline.pose_seq
    both = daemon_config.load(path).with_overrides({"filter.initial_heading_deg": 0.0})
    stated = VehiclePipeline(both).health_fields()
    assert stated["heading_reference"] == "configured"
    assert stated["outputs"]["nmea"]["state"] == "no_fix"  # ready to send once it navigates


def test_run_heading_flag_states_it_and_is_checked(tmp_path, capsys):
    from wheelinsd.cli import build_parser, main

    args = build_parser().parse_args(["run", "--heading", "0"])
    assert args.heading == 0.0
    quiet = ["--no-record", "--publish", "udp://127.0.0.1:0", "--log-format", "json"]
    assert main(["run", "--source", SIM, *quiet, "--heading", "400"]) == 2
    assert "filter.initial_heading_deg" in capsys.readouterr().err
    path = tmp_path / "v.toml"
    path.write_text(VEHICLE.replace("[modules.left]\n",
                                    "[modules.left]\ninitial_heading_deg = 10.0\n"))
    assert main(["run", "--config", str(path), *quiet, "--heading", "0"]) == 2
    err = capsys.readouterr().err
    assert "modules.left.initial_heading_deg" in err and "Traceback" not in err


# --- Foxglove /fix ---------------------------------------------------------------------------

def foxglove_run(filter_table: dict, topics: list[str]):
    pytest.importorskip("foxglove", reason="foxglove-sdk is not installed (extra [foxglove])")
    pytest.importorskip("websockets", reason="websockets is not installed")
    pytest.importorskip("google.protobuf", reason="protobuf is not installed (extra [test])")
    from test_outputs_foxglove import watch

    config = daemon_config.from_mapping({
        "source": {"uri": "sim://straight?seed=0&duration=12&speed=4"},
        "publish": {"address": "udp://127.0.0.1:0"},
        "foxglove": {"address": "127.0.0.1:0", "origin": [ORIGIN.lat_deg, ORIGIN.lon_deg,
                                                          ORIGIN.height_m], "imu_rate_hz": 0},
        "filter": filter_table})
    with capture_logs() as logs:
        pipeline = Pipeline(config)
        channels, got, _ = asyncio.run(watch(pipeline, topics))
    return pipeline, channels, got, logs


def test_foxglove_without_a_heading_reference_has_no_fix_and_says_why():
    pipeline, channels, got, logs = foxglove_run({}, ["/pose", "/health"])
    assert "/fix" not in channels and got["/pose"]
    fix = pipeline.last_health["outputs"]["foxglove"]["fix"]
    assert fix["state"] == "no_heading" and KEY in fix["reason"]
    assert fix["withheld_no_heading"] == pipeline.pose_seq > 0
    assert pipeline.last_health["outputs"]["foxglove"]["logged"]["/fix"] == 0
    _, seen = got["/health"][-1]  # what a viewer's Raw Messages panel shows
    assert seen["heading_reference"] == "start"
    assert seen["outputs"]["foxglove"]["fix"]["state"] == "no_heading"
    warned = [e for e in logs if e["event"] == "foxglove_fix_no_heading"]
    assert len(warned) == 1 and warned[0]["log_level"] == "warning"


def test_foxglove_with_an_explicit_zero_heading_publishes_fix():
    pipeline, channels, got, logs = foxglove_run({"initial_heading_deg": 0.0},
                                                 ["/pose", "/fix", "/health"])
    assert channels["/fix"]["schemaName"] == "foxglove.LocationFix"
    fixes = [m for _, m in got["/fix"]]
    assert len(fixes) > 10
    assert all(abs(f.latitude - ORIGIN.lat_deg) < 0.01 for f in fixes)
    fix = pipeline.last_health["outputs"]["foxglove"]["fix"]
    assert fix["state"] == "publishing" and fix["withheld_no_heading"] == 0
    assert got["/health"][-1][1]["heading_reference"] == "configured"
    assert not [e for e in logs if e["event"] == "foxglove_fix_no_heading"]
