"""Reflection amplification of the stream's control plane, on a loopback rig.

What one subscribe datagram with a forged source address makes the daemon send to that address,
per byte of the subscribe, in UDP payload and on the wire (each datagram + 28 bytes of IPv4 and
UDP header). The forged address is a socket on 127.0.0.2 that sends the subscribe itself: what
arrives there is what a spoofed subscribe reflects. The publisher runs as a daemon exposed with
`allow_remote = true` (only 127.0.0.1 counts as local here), publishing the daemon's own pose
datagrams at 50 Hz and its health message at 1 Hz for `keepalive_timeout_s` + 1 s.

    python -m benchmarks amplification                         # this tree
    python -m benchmarks.bench_amplification --baseline efde439 --timeout 10   # also before

`--baseline REV` repeats the measurement with `wheelinsd/outputs/udp.py` as it was at git revision
REV (the publisher before the cookie handshake), in the same process and minute.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import socket
import subprocess
import sys
import time

import msgpack

from benchmarks.revision import ROOT, import_at
from wheelinsd.core.pose import VehiclePose
from wheelinsd.daemon import health
from wheelinsd.outputs import stream
from wheelinsd.outputs import udp as publish
from wheelinsd.schema.counters import CoreCounters, IngestCounters, zeroed
from wheelinsd.schema.status import FilterStatus

WIRE_OVERHEAD = 28
"""IPv4 (20) + UDP (8) header bytes per datagram."""
POSE_HZ = 50.0
LEGACY_SUBSCRIBE = msgpack.packb({"schema": [1, 0], "kind": "subscribe"})


def pose_datagram(seq: int) -> bytes:
    """A pose datagram as the daemon builds it (every float a float64)."""
    v = 0.123456789 + seq
    pose = VehiclePose(t_s=v, north_m=v, east_m=-v, down_m=0.01 * v, vn=1.01, ve=0.02,
                       vd=0.003, roll_deg=0.11, pitch_deg=math.nan, heading_deg=13.3,
                       speed_mps=1.01, distance_m=v, std_north_m=0.011, std_east_m=0.012,
                       std_down_m=0.021, std_vel_mps=0.004, std_heading_deg=0.31,
                       model="velocity", status="navigating", cov_ne_m2=(1.2e-4, 1e-6, 1.4e-4),
                       var_down_m2=4.4e-4, var_heading_deg2=0.096, forward_mps=1.01,
                       var_forward_m2s2=1.6e-5, yaw_rate_dps=0.5, var_yaw_rate_deg2s2=0.08)
    return stream.encode(stream.pose_message(pose, seq, time.time_ns()))


def health_datagram(seq: int, publisher_counters: dict) -> bytes:
    """A health datagram with the daemon's keys (counters as a running daemon has them)."""
    ingest = zeroed(IngestCounters)
    core = zeroed(CoreCounters)
    fields = health.health_fields(
        started=time.monotonic() - 60, source={"kind": "serial", "name": "serial:///dev/ttyUSB0",
                                               "state": "connected", "connects": 1,
                                               "bytes_in": 123456, "last_error": None},
        samples=12000, rate_hz=200.0, nominal_hz=200.0, ingest=ingest, core=core,
        filter_status=FilterStatus.NAVIGATING, recorder={"state": "recording", "file": "x.wcap"},
        publisher=publisher_counters, pipeline_errors=0)
    return stream.encode(stream.health_message(fields, seq))


def load_publisher(rev: str) -> type:
    """`Publisher` at git revision `rev`: wheelinsd/outputs/udp.py, or wheelinsd/publish.py
    before the move (99e6281), imported with that revision's own package."""
    for name, path in (("wheelinsd.outputs.udp", "wheelinsd/outputs/udp.py"),
                       ("wheelinsd.publish", "wheelinsd/publish.py")):
        there = subprocess.run(["git", "-C", str(ROOT), "cat-file", "-e", f"{rev}:{path}"],
                               capture_output=True).returncode == 0
        if there:
            return import_at(rev, name)[0].Publisher
    raise SystemExit(f"no UDP publisher at revision {rev}")


async def reflect(make_publisher, request: bytes, timeout_s: float) -> tuple[int, int]:
    """Datagrams and payload bytes that reach the forged address after one `request`."""
    pub = make_publisher()
    pub.start()
    victim = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    victim.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    victim.bind(("127.0.0.2", 0))
    victim.setblocking(False)
    victim.sendto(request, pub.address)
    datagrams = payload = 0
    seq = 0
    end = time.monotonic() + timeout_s + 1.0
    next_health = time.monotonic()
    while time.monotonic() < end:
        pub.publish(pose_datagram(seq))
        seq += 1
        if time.monotonic() >= next_health:
            pub.publish(health_datagram(seq, pub.describe()))
            next_health += 1.0
        await asyncio.sleep(1.0 / POSE_HZ)
        while True:
            try:
                data = victim.recv(65535)
            except BlockingIOError:
                break
            datagrams += 1
            payload += len(data)
    victim.close()
    pub.close()
    return datagrams, payload


def row(name: str, request: bytes, datagrams: int, payload: int) -> str:
    wire_in = len(request) + WIRE_OVERHEAD
    wire_out = payload + WIRE_OVERHEAD * datagrams
    return (f"{name:<44} request {len(request):3d} B ({wire_in:3d} on the wire) -> "
            f"{datagrams:4d} datagrams, {payload:7d} B ({wire_out:7d} on the wire): "
            f"x{payload / len(request):8.2f} payload, x{wire_out / wire_in:8.2f} wire")


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--timeout", type=float, default=10.0,
                   help="keepalive_timeout_s of the publisher (default 10, the daemon's)")
    p.add_argument("--baseline", metavar="REV", default=None,
                   help="also measure wheelinsd/outputs/udp.py of this git revision")
    args = p.parse_args(argv if argv is not None else [])

    def local_only(host: str) -> bool:
        return host == "127.0.0.1"

    cases = []
    if args.baseline:
        old = load_publisher(args.baseline)
        cases.append((f"before ({args.baseline}), 1.0 subscribe", LEGACY_SUBSCRIBE,
                      lambda: old("127.0.0.1", 0, allow_remote=True, timeout_s=args.timeout)))

    def new() -> publish.Publisher:
        return publish.Publisher("127.0.0.1", 0, allow_remote=True, timeout_s=args.timeout,
                                 is_local=local_only)

    cases.append(("after, 1.0 subscribe (unpadded)", LEGACY_SUBSCRIBE, new))
    cases.append(("after, 1.1 subscribe (padded, no cookie)", stream.control_datagram("subscribe"),
                  new))
    for name, request, make in cases:
        datagrams, payload = asyncio.run(reflect(make, request, args.timeout))
        print(row(name, request, datagrams, payload), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
