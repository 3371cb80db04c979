"""Setting the geodetic origin at run time: only when configured, only from a loopback
subscriber that echoes its cookie, every answer no larger than the command."""

from __future__ import annotations

import socket
import subprocess
import sys

import pytest

from wheelinsd.cli import main
from wheelinsd.daemon import config as daemon_config
from wheelinsd.errors import ConfigError
from wheelinsd.outputs import stream
from wheelinsd.outputs.udp import Publisher

LOCAL = ("127.0.0.1", 40000)
NOW = 1_000_000.0


class Recorder:
    def __init__(self, result: str = "set") -> None:
        self.calls: list[list[float]] = []
        self.result = result

    def __call__(self, values: list[float]) -> tuple[str, tuple | None]:
        self.calls.append(values)
        return self.result, tuple(values)


def subscribed(pub: Publisher, address=LOCAL) -> bytes:
    """Subscribe `address` and return the cookie the publisher gave it."""
    reply = pub._control(stream.control_datagram("subscribe"), address, NOW)
    cookie = stream.decode(reply)["cookie"]
    assert pub._control(stream.control_datagram("subscribe", cookie), address, NOW) is None
    assert address in pub.subscribers
    return cookie


def command(pub: Publisher, cookie: bytes | None, address=LOCAL, origin=(10.0, 20.0, 30.0)):
    data = stream.set_origin_datagram(*origin, cookie=cookie)
    reply = pub._control(data, address, NOW)
    assert reply is not None and len(reply) <= len(data)  # never an amplifier
    return stream.decode(reply)


def test_off_unless_configured():
    pub = Publisher("127.0.0.1", 0)
    cookie = subscribed(pub)
    assert command(pub, cookie)["result"] == "not_allowed"
    assert pub.describe()["origin_commands"]["not_allowed"] == 1


def test_a_loopback_subscriber_with_its_cookie_sets_it():
    pub = Publisher("127.0.0.1", 0)
    pub.on_set_origin = handler = Recorder()
    cookie = subscribed(pub)
    reply = command(pub, cookie)
    assert reply["result"] == "set" and reply["origin"] == [10.0, 20.0, 30.0]
    assert handler.calls == [[10.0, 20.0, 30.0]]
    assert pub.describe()["origin_commands"]["set"] == 1


@pytest.mark.parametrize("case", ["no_cookie", "wrong_cookie", "not_subscribed"])
def test_a_command_needs_a_subscriber_and_its_cookie_even_on_loopback(case):
    pub = Publisher("127.0.0.1", 0)
    pub.on_set_origin = handler = Recorder()
    cookie = subscribed(pub)
    if case == "not_subscribed":
        pub._control(stream.control_datagram("unsubscribe", cookie), LOCAL, NOW)
    sent = {"no_cookie": None, "wrong_cookie": bytes(8)}.get(case, cookie)
    assert command(pub, sent)["result"] == "not_subscribed"
    assert handler.calls == []
    assert pub.bad_cookie == (case == "wrong_cookie")


def test_never_from_another_host_even_one_taken_as_local():
    remote = ("192.0.2.7", 5000)
    pub = Publisher("127.0.0.1", 0, allow_remote=True, is_local=lambda host: True)
    pub.on_set_origin = handler = Recorder()
    cookie = subscribed(pub, remote)
    assert command(pub, cookie, remote)["result"] == "remote_not_allowed"
    assert handler.calls == []


def test_every_answer_fits_in_the_command():
    for result in stream.ORIGIN_RESULTS:
        reply = stream.encode(stream.origin_message(result, (-89.999999, -179.999999, -10999.5)))
        assert len(reply) <= stream.COMMAND_BYTES
    assert len(stream.set_origin_datagram(0.0, 0.0, 0.0, None)) == stream.COMMAND_BYTES


def test_config_key(tmp_path):
    path = tmp_path / "w.toml"
    path.write_text("[control]\nallow_set_origin = 1\n")
    with pytest.raises(ConfigError, match="control.allow_set_origin.*expected bool"):
        daemon_config.load(path)
    path.write_text("[control]\nallow_set_origin = true\n")
    assert daemon_config.load(path).control.allow_set_origin is True
    assert daemon_config.DaemonConfig().control.allow_set_origin is False


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def nmea_epochs(sock: socket.socket) -> list[bytes]:
    got = []
    sock.setblocking(False)
    while True:
        try:
            got.append(sock.recv(4096))
        except BlockingIOError:
            return got


@pytest.mark.parametrize("allowed", [True, False])
def test_daemon_takes_the_origin_at_run_time_only_when_allowed(tmp_path, capsys, allowed):
    pynmea2 = pytest.importorskip("pynmea2", reason="pynmea2 (the test extra) is not installed")
    nmea = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    nmea.bind(("127.0.0.1", 0))
    publish = free_udp_port()
    config = tmp_path / "w.toml"
    # the start heading given (sim://straight starts due north): only the origin is missing
    config.write_text(f"[control]\nallow_set_origin = {'true' if allowed else 'false'}\n"
                      f'[nmea]\nuri = "udp://127.0.0.1:{nmea.getsockname()[1]}"\n'
                      "rate_hz = 10\n[filter]\ninitial_heading_deg = 0.0\n")
    daemon = subprocess.Popen(
        [sys.executable, "-m", "wheelinsd", "run", "--config", str(config), "--source",
         "sim://straight?speed=1&duration=30", "--no-record", "--publish",
         f"udp://127.0.0.1:{publish}", "--log-format", "json"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        url = f"udp://127.0.0.1:{publish}"
        assert main(["listen", url, "--count", "1", "--kind", "health", "--timeout", "30",
                     "--json"]) == 0
        before = nmea_epochs(nmea)
        status = main(["origin", "-33.9,151.2,40", url])
        out, err = capsys.readouterr()
        if not allowed:
            assert status == 1 and "not_allowed" in err
            assert main(["listen", url, "--count", "2", "--kind", "health", "--timeout",
                         "30"]) == 0
            assert before == [] and nmea_epochs(nmea) == []
            return
        assert status == 0 and "origin set: -33.900000000,151.200000000,40.000" in out
        nmea.setblocking(True)
        nmea.settimeout(30)
        data = nmea.recv(4096)
    finally:
        daemon.terminate()
        daemon.wait(30)
    assert before == []  # nothing before the origin was known
    gga = pynmea2.parse(data.decode().split("\r\n")[0], check=True)
    assert gga.gps_qual == 6
    assert gga.latitude == pytest.approx(-33.9, abs=0.01)
    assert gga.longitude == pytest.approx(151.2, abs=0.01)


def test_bad_origin_leaves_it_unchanged():
    from wheelinsd.daemon.pipeline import Pipeline
    from wheelinsd.geodesy import Origin

    config = daemon_config.DaemonConfig().with_overrides({
        "source.uri": "sim://straight?duration=1", "record.dir": "",
        "publish.address": "udp://127.0.0.1:0", "control.allow_set_origin": True,
        "origin.lat_deg": 1.0, "origin.lon_deg": 2.0, "origin.height_m": 3.0})
    pipeline = Pipeline(config)
    assert pipeline.publisher.on_set_origin == pipeline._set_origin
    assert pipeline._set_origin([95.0, 0.0, 0.0]) == ("bad_origin", (1.0, 2.0, 3.0))
    assert pipeline.origin == Origin(1.0, 2.0, 3.0)
    assert pipeline._set_origin([5.0, 6.0, 7.0]) == ("set", (5.0, 6.0, 7.0))
    assert pipeline.origin == Origin(5.0, 6.0, 7.0)
