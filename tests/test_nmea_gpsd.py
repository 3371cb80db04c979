"""End to end with a real gpsd: `wheelinsd run --nmea pty://PATH` on a short simulated run,
gpsd reading the pseudo-terminal, `gpspipe -w` showing TPV reports with our positions.

Needs Debian's gpsd and gpsd-clients (.ci/run installs them); skipped where they are missing.
gpsd listens on loopback only (no -G) on a free port, reads the device read-only (-b), and is
killed at the end whatever happens.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from datetime import datetime
from pathlib import Path

import pytest

from wheelinsd.client import Client
from wheelinsd.geodesy import Origin

GPSD = shutil.which("gpsd") or next(
    (p for p in ("/usr/sbin/gpsd", "/sbin/gpsd") if os.access(p, os.X_OK)), None)
GPSPIPE = shutil.which("gpspipe")
pytestmark = [
    pytest.mark.skipif(GPSD is None or GPSPIPE is None,
                       reason="gpsd/gpspipe not installed (Debian: apt-get install gpsd "
                       "gpsd-clients; .ci/run does this)"),
    pytest.mark.skipif(not sys.platform.startswith("linux"), reason="pseudo-terminals: Linux"),
]

ORIGIN = Origin(52.2297, 21.0122, 110.0)
STATUS_DR = 5
"""gpsd's TPV "status" for a dead-reckoning fix (gps.h STATUS_DR; `gpsd_json(5)`)."""


def free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def stop(proc: subprocess.Popen) -> None:
    """SIGTERM, then SIGKILL after 5 s, to the process group we started."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def centiseconds(host_ns: int) -> int:
    return host_ns // 10_000_000


def tpv_centiseconds(text: str) -> int:
    t = datetime.fromisoformat(text.replace("Z", "+00:00"))
    return round(t.timestamp() * 100)


def test_gpsd_reports_our_positions(tmp_path):
    link = tmp_path / "nmea"
    publish = free_port(socket.SOCK_DGRAM)
    config = tmp_path / "wheelinsd.toml"
    config.write_text(f'[origin]\nlat_deg = {ORIGIN.lat_deg}\nlon_deg = {ORIGIN.lon_deg}\n'
                      f'height_m = {ORIGIN.height_m}\n'
                      f'[nmea]\nuri = "pty://{link}"\nrate_hz = 5\ngeoid_separation_m = 30.0\n'
                      '[filter]\ninitial_heading_deg = 0.0\n')  # sim://straight: due north
    daemon = subprocess.Popen(
        [sys.executable, "-m", "wheelinsd", "run", "--config", str(config), "--source",
         "sim://straight?speed=4&duration=12", "--no-record", "--rate", "10",
         "--publish", f"udp://127.0.0.1:{publish}", "--log-format", "json"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
    procs = [daemon]
    try:
        deadline = time.monotonic() + 60
        while not link.is_symlink():
            assert daemon.poll() is None, daemon.stdout.read().decode()
            assert time.monotonic() < deadline, "the daemon made no pty in 60 s"
            time.sleep(0.02)
        port = free_port(socket.SOCK_STREAM)
        gpsd = subprocess.Popen([GPSD, "-N", "-n", "-b", "-S", str(port), str(link)],
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                start_new_session=True)
        procs.append(gpsd)
        time.sleep(0.3)  # gpsd binds its port; gpspipe retries nothing
        pipe = subprocess.Popen([GPSPIPE, "-w", "-n", "40", "-x", "30", f"127.0.0.1:{port}"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                start_new_session=True)
        procs.append(pipe)
        ours: dict[int, list[tuple[float, float]]] = {}
        with Client(f"udp://127.0.0.1:{publish}", kinds=["pose"], timeout_s=1.5) as client:
            try:
                for message in client:
                    if message["status"] == "navigating":
                        lat, lon, _ = ORIGIN.to_geodetic(*message["pos_ned_m"])
                        ours.setdefault(centiseconds(message["host_ns"]), []).append(
                            (lat, lon))
                    if daemon.poll() is not None:
                        break
            except TimeoutError:
                pass
        out, err = pipe.communicate(timeout=40)
        assert daemon.wait(30) == 0
    finally:
        for proc in reversed(procs):
            stop(proc)
    reports = [json.loads(line) for line in out.decode().splitlines() if line.startswith("{")]
    tpvs = [r for r in reports if r.get("class") == "TPV" and "lat" in r]
    assert len(tpvs) >= 5, (out.decode(), err.decode())
    matched = 0
    for tpv in tpvs:
        assert tpv["mode"] == 3 and tpv["status"] == STATUS_DR, tpv
        candidates = ours.get(tpv_centiseconds(tpv["time"]))
        if candidates is None:
            continue  # a pose from before our subscription
        assert any(abs(tpv["lat"] - lat) < 1e-6 and abs(tpv["lon"] - lon) < 1e-6
                   for lat, lon in candidates), (tpv, candidates)
        assert tpv["altHAE"] - tpv["altMSL"] == pytest.approx(30.0, abs=1e-3)
        matched += 1
    assert matched >= 5, (len(tpvs), sorted(ours)[:5], [t["time"] for t in tpvs[:5]])
    assert {r["class"] for r in reports} >= {"TPV", "GST", "ATT"}
    assert not link.exists() and not Path(str(link)).is_symlink()
