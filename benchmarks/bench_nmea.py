"""Cost of one NMEA epoch against one UDP pose datagram, in the same process (docs/nmea.md).

An epoch: the pose's geodetic conversion, five sentences, one non-blocking UDP send to a
loopback socket; the baseline: `stream.encode(stream.pose_message(...))` and one `sendto`.

    python -m benchmarks nmea
"""

from __future__ import annotations

import asyncio
import os
import socket
import time
import timeit

from wheelinsd.core.pose import VehiclePose
from wheelinsd.geodesy import Origin
from wheelinsd.outputs import stream
from wheelinsd.outputs.nmea import NmeaSink
from wheelinsd.schema.status import HeadingReference

CALLS = 3000


def main() -> None:
    pose = VehiclePose(10.0, 3.0, -4.0, 0.1, 1.0, 0.2, 0.0, 0.0, float("nan"), 30.0, 1.0, 5.0,
                       0.1, 0.1, 0.2, 0.05, 1.0, "navigating", "velocity")
    receiver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    receiver.bind(("127.0.0.1", 0))
    address = receiver.getsockname()
    sink = NmeaSink.from_config({"uri": f"udp://127.0.0.1:{address[1]}", "rate_hz": 50})
    sink.set_origin(Origin(52.2, 21.0, 110.0))
    sink.set_heading_reference(HeadingReference.CONFIGURED)  # else every epoch is withheld
    loop = asyncio.new_event_loop()
    loop.run_until_complete(sink.start(loop))
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sender.setblocking(False)

    def epoch() -> None:
        sink._next = -float("inf")  # every call is due
        sink.pose(pose, time.time_ns())

    def datagram() -> None:
        sender.sendto(stream.encode(stream.pose_message(pose, 1, time.time_ns())), address)

    print(f"load average {os.getloadavg()[0]:.2f}; best of 5 x {CALLS} calls")
    for _ in range(3):
        a = min(timeit.repeat(epoch, number=CALLS, repeat=5)) / CALLS
        b = min(timeit.repeat(datagram, number=CALLS, repeat=5)) / CALLS
        print(f"NMEA epoch {a * 1e6:6.1f} us   UDP pose datagram {b * 1e6:6.1f} us   "
              f"ratio x {a / b:.1f}")
    loop.run_until_complete(sink.close())
    loop.close()
    sender.close()
    receiver.close()


if __name__ == "__main__":
    main()
