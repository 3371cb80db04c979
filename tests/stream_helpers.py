"""Helpers shared by the stream tests: a health message to publish, waiting on a condition
inside an event loop, and a Foxglove viewer's frames while a daemon runs."""

from __future__ import annotations

import asyncio
import time
from collections.abc import AsyncIterator, Callable
from typing import Any

from wheelinsd.outputs import stream


def health(seq: int = 0) -> bytes:
    """An encoded health message with sequence number ``seq``."""
    fields = dict(host_ns=1, uptime_s=2.0, source={"state": "connected"}, packet_rate_hz=200.0,
                  nominal_rate_hz=200.0, samples=seq, crc_errors=0, bytes_skipped=0, seq_gaps=0,
                  sample_gaps=0, saturations=0, rejected_updates=0, filter_status="navigating",
                  filter_counters={}, recorder={"state": "off"}, publisher={})
    return stream.encode(stream.health_message(fields, seq))


async def until(predicate: Callable[[], object], timeout: float = 3.0) -> None:
    """Wait until ``predicate()`` is true; fail the test after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, "condition not reached"
        await asyncio.sleep(0.005)


async def frames_while(ws: Any, run: asyncio.Task) -> AsyncIterator[str | bytes]:
    """The frames a WebSocket (`websockets`) client receives until the daemon's ``run`` ends or
    the server closes the connection (a receive waits at most 0.5 s, to look at ``run``)."""
    import websockets

    while not run.done():
        try:
            yield await asyncio.wait_for(ws.recv(), 0.5)
        except TimeoutError:
            continue
        except websockets.ConnectionClosed:
            return
