"""The NMEA sink: config, origin, rate, status mapping, and each transport over loopback/pty."""

from __future__ import annotations

import asyncio
import contextlib
import os
import socket
import time

import pytest

from wheelinsd.core.pose import VehiclePose
from wheelinsd.daemon import config as daemon_config
from wheelinsd.errors import ConfigError, UserError
from wheelinsd.geodesy import Origin
from wheelinsd.outputs.byte_transports import parse_uri
from wheelinsd.outputs.nmea import NmeaSink
from wheelinsd.schema.status import HeadingReference

pynmea2 = pytest.importorskip("pynmea2", reason="pynmea2 (the test extra) is not installed")

ORIGIN = Origin(-41.2865, 174.7762, 20.0)


def pose(t_s: float, status: str = "navigating", north: float = 0.0, east: float = 0.0,
         **changes: object) -> VehiclePose:
    fields: dict[str, object] = dict(
        t_s=t_s, north_m=north, east_m=east, down_m=0.0, vn=1.0, ve=-1.0, vd=0.0,
        roll_deg=0.0, pitch_deg=float("nan"), heading_deg=-45.0, speed_mps=1.41,
        distance_m=0.0, std_north_m=0.5, std_east_m=0.25, std_down_m=0.1, std_vel_mps=0.05,
        std_heading_deg=1.0, status=status, model="velocity")
    fields.update(changes)
    return VehiclePose(**fields)  # type: ignore[arg-type]


def lines(data: bytes) -> list[pynmea2.NMEASentence]:
    text = data.decode("ascii")
    assert text.endswith("\r\n")
    return [pynmea2.parse(line, check=True) for line in text.split("\r\n")[:-1]]


def run(coro):
    return asyncio.run(coro)


class Recording:
    """Stands in for a transport: keeps what the sink sends."""

    def __init__(self) -> None:
        self.sent: list[bytes] = []

    def send(self, data: bytes) -> None:
        self.sent.append(data)

    def describe(self) -> dict[str, object]:
        return {}


def place(sink: NmeaSink) -> None:
    """Give the sink what the daemon gives it with `[origin]` and `[filter] initial_heading_deg`
    (without a heading reference it sends nothing: tests/test_geodetic_heading.py)."""
    sink.set_origin(ORIGIN)
    sink.set_heading_reference(HeadingReference.CONFIGURED)


def recording_sink(**table: object) -> tuple[NmeaSink, Recording]:
    sink = NmeaSink.from_config({"uri": "udp://127.0.0.1:9", **table})
    sink.transport = rec = Recording()  # type: ignore[assignment]
    return sink, rec


@pytest.mark.parametrize(("table", "key", "message"), [
    ({}, "nmea.uri", "required"),
    ({"uri": "http://x:1"}, "nmea.uri", "scheme must be one of"),
    ({"uri": "udp://127.0.0.1"}, "nmea.uri", "expected udp://HOST:PORT"),
    ({"uri": "udp://127.0.0.1:0"}, "nmea.uri", "cannot be 0"),
    ({"uri": "tcp://127.0.0.1:99999"}, "nmea.uri", "port is not a number"),
    ({"uri": "pty://"}, "nmea.uri", "expected pty://PATH"),
    ({"uri": "pty:///tmp/x?baud=9600"}, "nmea.uri", "no query"),
    ({"uri": "udp://127.0.0.1:9", "rate_hz": 0.0}, "nmea.rate_hz", "out of range"),
    ({"uri": "udp://127.0.0.1:9", "rate_hz": True}, "nmea.rate_hz", "not a number"),
    ({"uri": "udp://127.0.0.1:9", "talker": "gp"}, "nmea.talker", "upper-case"),
    ({"uri": "udp://127.0.0.1:9", "sentences": ["GGA", "GSV"]}, "nmea.sentences", "GSV"),
    ({"uri": "udp://127.0.0.1:9", "sentences": []}, "nmea.sentences", "non-empty"),
    ({"uri": "udp://127.0.0.1:9", "geoid_separation_m": 500}, "nmea.geoid_separation_m",
     "out of range"),
    ({"uri": "udp://127.0.0.1:9", "baud": 4800}, "nmea.baud", "unknown key"),
])
def test_config_errors_name_the_key(table, key, message):
    with pytest.raises(ConfigError, match=message) as info:
        NmeaSink.from_config(table)
    assert info.value.key == key


def test_daemon_config_tables(tmp_path):
    path = tmp_path / "w.toml"
    path.write_text('[origin]\nlat_deg = 47.5\nlon_deg = -122.25\nheight_m = 30\n'
                    '[nmea]\nuri = "tcp://127.0.0.1:10110"\nrate_hz = 5\n')
    config = daemon_config.load(path)
    assert config.origin.value() == Origin(47.5, -122.25, 30.0)
    assert config.outputs["nmea"] == {"uri": "tcp://127.0.0.1:10110", "rate_hz": 5}
    path.write_text('[publish]\nrate_hz = 2\n[nmea]\nuri = "udp://127.0.0.1:9"\nrate_hz = 5\n')
    with pytest.raises(ConfigError, match=r"nmea.rate_hz.*faster than the poses.* \(in "):
        daemon_config.load(path)
    path.write_text('[origin]\nlat_deg = 47.5\nlon_deg = 200\nheight_m = 30\n')
    with pytest.raises(ConfigError, match=r"origin.lon_deg.*out of range"):
        daemon_config.load(path)


QUIET = ("--no-record", "--publish", "udp://127.0.0.1:0", "--log-format", "json")


def test_run_flags_add_the_tables(tmp_path, capsys):
    from wheelinsd.cli import main

    assert main(["run", "--source", "sim://straight?duration=1", *QUIET,
                 "--origin", "1,2"]) == 2
    assert "--origin '1,2': expected LAT,LON,HEIGHT" in capsys.readouterr().err
    # a value starting with a minus (southern latitude) reaches our parser, not argparse's
    assert main(["run", "--source", "sim://straight?duration=1", *QUIET,
                 "--origin", "-1.5,-2"]) == 2
    assert "--origin '-1.5,-2': expected LAT,LON,HEIGHT" in capsys.readouterr().err
    assert main(["run", "--source", "sim://straight?duration=1", *QUIET,
                 "--nmea", "serial:///dev/ttyS0"]) == 2
    assert "nmea.uri" in capsys.readouterr().err
    file = tmp_path / "taken"
    file.write_text("x")
    assert main(["run", "--source", "sim://straight?duration=1", *QUIET,
                 "--nmea", f"pty://{file}"]) == 2
    assert "is not a symlink to a pseudo-terminal" in capsys.readouterr().err
    assert file.read_text() == "x"


def test_without_an_origin_nothing_is_sent_and_describe_says_why():
    sink, rec = recording_sink()
    for i in range(10):
        sink.pose(pose(i * 0.5), time.time_ns())
    assert rec.sent == []
    info = sink.describe()
    assert info["state"] == "no_origin" and "origin" in str(info["reason"])
    assert info["withheld_no_origin"] == 10 and info["origin"] is None
    place(sink)
    sink.pose(pose(5.0, north=100.0, east=-50.0), time.time_ns())
    (gga, rmc, vtg, hdt, gst) = lines(rec.sent[0])
    lat, lon, _ = ORIGIN.to_geodetic(100.0, -50.0, 0.0)
    assert (gga.latitude, gga.longitude) == pytest.approx((lat, lon), abs=2e-9)
    assert sink.describe()["state"] == "sending"


def test_rate_grid_on_device_time_and_status_changes_at_once():
    sink, rec = recording_sink(rate_hz=1.0)
    place(sink)
    statuses = ["aligning"] * 50 + ["navigating"] * 100 + ["stale"] + ["navigating"] * 99
    for i, status in enumerate(statuses):
        sink.pose(pose(i * 0.02, status), 1_765_843_200_000_000_000 + i * 20_000_000)
    kinds = [(lines(d)[0].gps_qual, len(lines(d))) for d in rec.sent]
    # t=0 no fix; t=1.0 fix (also the grid); t=3.0 stale: no fix at once; t=3.02 fix again
    # (a change); t=4.0 the grid
    assert kinds == [(0, 2), (6, 5), (6, 5), (0, 2), (6, 5), (6, 5)]
    assert sink.describe()["no_fix_epochs"] == 2


def test_degraded_is_a_warning_and_fields_follow_the_pose():
    sink, rec = recording_sink(geoid_separation_m=12.5, talker="GP")
    place(sink)
    sink.pose(pose(0.0, "degraded", down_m=-2.0), 1_765_843_200_000_000_000)
    msgs = {m.sentence_type: m for m in lines(rec.sent[0])}
    assert msgs["RMC"].status == "V" and msgs["RMC"].mode_indicator == "E"
    assert msgs["GGA"].gps_qual == 6 and msgs["GGA"].talker == "GP"
    assert float(msgs["GGA"].altitude) == pytest.approx(20.0 + 2.0 - 12.5, abs=1e-3)
    assert float(msgs["RMC"].true_course) == 315.0  # vn 1, ve -1: north-west
    assert float(msgs["HDT"].heading) == 315.0
    assert float(msgs["GST"].std_dev_latitude) == 0.5
    assert float(msgs["GST"].std_dev_major) == 0.5 and float(msgs["GST"].orientation) == 0.0


def test_standstill_gives_no_course():
    sink, rec = recording_sink()
    place(sink)
    sink.pose(pose(0.0, vn=0.03, ve=0.0), 1_765_843_200_000_000_000)  # below 2 sigma (0.1)
    msgs = {m.sentence_type: m for m in lines(rec.sent[0])}
    assert msgs["RMC"].true_course is None and msgs["VTG"].true_track is None


async def _udp_round_trip():
    receiver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    receiver.bind(("127.0.0.1", 0))
    receiver.settimeout(10)
    sink = NmeaSink.from_config({"uri": f"udp://127.0.0.1:{receiver.getsockname()[1]}"})
    place(sink)
    await sink.start(asyncio.get_running_loop())
    sink.pose(pose(0.0), time.time_ns())
    data = receiver.recv(2048)
    await sink.close()
    receiver.close()
    return data, sink.describe()


def test_udp_sends_one_datagram_per_epoch():
    data, info = run(_udp_round_trip())
    assert [m.sentence_type for m in lines(data)] == ["GGA", "RMC", "VTG", "HDT", "GST"]
    assert info["sent"] == 1 and info["endpoint"].startswith("udp://127.0.0.1:")


T0 = 1_765_843_200_000_000_000


def expected_epoch(sink: NmeaSink, p: VehiclePose, host_ns: int) -> bytes:
    from wheelinsd.outputs.nmea_sentences import epoch

    return epoch(sink.fix(p, host_ns), sink.talker, sink.sentences)


def drain(sock: socket.socket, into: bytearray) -> None:
    while True:
        try:
            chunk = sock.recv(65536)
        except BlockingIOError:
            return
        if not chunk:
            return
        into += chunk


async def _tcp_clients():
    loop = asyncio.get_running_loop()
    sink = NmeaSink.from_config({"uri": "tcp://127.0.0.1:0", "rate_hz": 50.0})
    place(sink)
    await sink.start(loop)
    host, port = sink.transport.address
    assert host == "127.0.0.1"
    stalled = socket.socket()  # connects and never reads
    stalled.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    stalled.connect((host, port))
    reader = socket.socket()
    reader.connect((host, port))
    reader.setblocking(False)
    while len(sink.transport.clients) < 2:
        await asyncio.sleep(0.01)
    for client in sink.transport.clients:  # small kernel buffers, so the stalled one backs up
        client.transport.get_extra_info("socket").setsockopt(
            socket.SOL_SOCKET, socket.SO_SNDBUF, 4096)
    received = bytearray()
    epochs = 0
    while sink.transport.dropped < 3:
        p = pose(epochs * 0.02, north=float(epochs))
        sink.pose(p, T0 + epochs * 20_000_000)
        epochs += 1
        await asyncio.sleep(0)
        drain(reader, received)
    last = expected_epoch(sink, p, T0 + (epochs - 1) * 20_000_000)
    while not received.endswith(last):
        await asyncio.sleep(0.005)
        drain(reader, received)
    info = sink.describe()
    await sink.close()
    stalled.close()
    reader.close()
    return bytes(received), info, epochs


def test_tcp_many_clients_a_stalled_one_loses_epochs_the_other_gets_every_one():
    data, info, epochs = run(_tcp_clients())
    parsed = lines(data)
    assert len(parsed) == 5 * epochs  # the reading client lost nothing, no sentence was cut
    lats = [m.latitude for m in parsed if m.sentence_type == "GGA"]
    assert len(lats) == epochs and lats == sorted(lats)
    assert info["clients"] == 2 and info["connections"] == 2
    assert info["dropped"] == 3 and info["sent"] + info["dropped"] == 2 * epochs


async def _pty(path, unread: int):
    loop = asyncio.get_running_loop()
    sink = NmeaSink.from_config({"uri": f"pty://{path}", "rate_hz": 50.0})
    place(sink)
    await sink.start(loop)
    device = os.readlink(path)
    assert device.startswith("/dev/pts/")
    last_flush = -1  # the epoch whose send found the queue full and flushed it
    for i in range(unread + 1):  # nobody reads yet
        p = pose(i * 0.02, north=float(i))
        flushed = sink.transport.flushed
        sink.pose(p, T0 + i * 20_000_000)
        if sink.transport.flushed != flushed:
            last_flush = i
    last = expected_epoch(sink, p, T0 + unread * 20_000_000)
    fd = os.open(path, os.O_RDONLY | os.O_NOCTTY | os.O_NONBLOCK)
    data = bytearray()
    while not data.endswith(last):
        await asyncio.sleep(0.005)
        with contextlib.suppress(BlockingIOError):
            data += os.read(fd, 65536)
    os.close(fd)
    info = sink.describe()
    await sink.close()
    return bytes(data), info, device, last_flush


def test_pty_carries_sentences_and_the_symlink_goes_at_close(tmp_path):
    path = tmp_path / "nmea"
    data, info, device, _ = run(_pty(path, 0))
    (gga, *_rest) = lines(data)
    assert gga.gps_qual == 6 and info["device"] == device and info["sent"] == 1
    assert not path.exists() and not path.is_symlink()


def test_pty_nobody_reading_drops_old_epochs_and_a_late_reader_gets_current_ones(tmp_path):
    unread = 2000
    data, info, _, last_flush = run(_pty(tmp_path / "nmea", unread))
    parsed = lines(data)  # every line whole, checksums right, ending with the newest epoch
    assert info["dropped"] > 0 and info["flushed"] > 0 and info["pending_bytes"] <= 16384
    # Exactly the epochs sent since the last flush, in order: none older (the terminal's
    # queue of old epochs went), none lost. How many that is depends on the kernel's queue.
    gga = [m for m in parsed if m.sentence_type == "GGA"]
    assert 0 < last_flush < unread and parsed[0].sentence_type == "GGA"
    assert len(gga) == unread - last_flush and len(parsed) == 5 * len(gga)
    lats = [m.latitude for m in gga]
    assert lats == sorted(lats) and lats[0] < lats[-1]


def test_pty_path_rules(tmp_path):
    other = tmp_path / "other"
    other.symlink_to("/etc/hostname")
    with pytest.raises(UserError, match="symlink to /etc/hostname, not to a pseudo-terminal"):
        run(_pty(other, 0))
    assert os.readlink(other) == "/etc/hostname"
    with pytest.raises(UserError, match="does not exist"):
        run(_pty(tmp_path / "no" / "nmea", 0))
    stale = tmp_path / "stale"
    stale.symlink_to("/dev/pts/999999")  # left by a run that crashed
    data, _, device, _ = run(_pty(stale, 0))
    assert lines(data)[0].gps_qual == 6 and device != "/dev/pts/999999"


def test_parse_uri_defaults_to_loopback():
    assert str(parse_uri("tcp://:10110")) == "tcp://127.0.0.1:10110"
    assert str(parse_uri("udp://[::1]:10110")) == "udp://[::1]:10110"
    assert parse_uri("pty:///run/wheelinsd/nmea").path == "/run/wheelinsd/nmea"
    assert parse_uri("pty://relative/nmea").path == "relative/nmea"
