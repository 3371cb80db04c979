"""Daemon cost at 200 Hz live: CPU share of one core and resident memory over a run.

The same rig as bench_latency (simulator bytes into a pty at the real rate, `wheelinsd run` on
the slave side, recording on, one consumer subscribed), for `--seconds` (default 120). CPU is the
daemon's user+system time over the playing window divided by its wall time; RSS is sampled every
`--every` seconds to show it stays flat.

Then, in this process, what the share is made of: the pipeline's own work per chunk run back to
back (caches warm), with a 5 ms sleep before each one-frame chunk (as live before the reads were
paced), and four frames per chunk after a 20 ms sleep (as the paced serial source reads them at
50 Hz poses, `wheelinsd.daemon.pacing`), and the floor: an asyncio loop that only reads the pty
at 200 Hz. On a shared
VM the same work costs several times more after a sleep than back to back (cold caches), and
that, not the code, is most of the live share. `pipeline_parts` splits that work (thread CPU time
of each step, recording on and one loopback subscriber, as live).

`--source sim` runs `wheelinsd run --source sim://loops` instead of the pty: the simulator then
generates the bytes inside the daemon (its block-wise generation is part of the figure), no
writer thread, no pty.

    python -m benchmarks daemon
    python -m benchmarks.bench_daemon --seconds 300
    python -m benchmarks.bench_daemon --seconds 60 --source sim
    python -m benchmarks.bench_daemon --seconds 60 --live-only --tree /tmp/base   # A/B
"""

from __future__ import annotations

import argparse
import asyncio
import gc
import json
import os
import signal
import socket
import sys
import tempfile
import threading
import time
import tty
from collections.abc import Callable
from pathlib import Path
from typing import Any

from benchmarks.bench_latency import (
    ROOT,
    LiveRig,
    daemon_process,
    free_port,
    grouped,
    in_process,
    loop_frames,
)


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a process, from /proc."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def rss_mb(pid: int) -> float:
    """Resident set size in MB, from /proc."""
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def pipeline_share(seconds: float, sleep_s: float, per_chunk: int = 1) -> float:
    """Percent of one core `Pipeline.handle_chunk` takes at 200 Hz, sleeping `sleep_s` before
    each chunk of `per_chunk` frames (thread CPU time, so the sleeps themselves do not count)."""
    chunk_ms = in_process(seconds, sleep_s, time.thread_time_ns, per_chunk).mean()
    return float(chunk_ms) * 200 / per_chunk / 1e3 * 100


def pipeline_parts(seconds: float, sleep_s: float,
                   per_chunk: int = 1) -> tuple[float, dict[str, float]]:
    """Thread-CPU microseconds per chunk of `per_chunk` frames of `Pipeline.handle_chunk` at
    200 Hz and of its parts (ingest, core step, pose, message build and encode, UDP send to one
    loopback subscriber, recorder hand-off), sleeping `sleep_s` before each chunk as live."""
    from wheelinsd.core.core import FilterCore
    from wheelinsd.daemon.config import DaemonConfig
    from wheelinsd.daemon.pipeline import Pipeline, settle_heap
    from wheelinsd.outputs import stream

    chunks = grouped(loop_frames(seconds), per_chunk)
    clock = time.thread_time_ns
    spent: dict[str, int] = {}

    def timed(key: str, f: Callable[..., Any]) -> Callable[..., Any]:
        def g(*a: Any, **k: Any) -> Any:
            t0 = clock()
            try:
                return f(*a, **k)
            finally:
                spent[key] = spent.get(key, 0) + clock() - t0
        return g

    saved = FilterCore.step, FilterCore.pose, stream.pose_message, stream.encode
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    with tempfile.TemporaryDirectory(prefix="wheelinsd-bench-") as tmp:
        try:
            FilterCore.step = timed("core step", FilterCore.step)
            FilterCore.pose = timed("core pose", FilterCore.pose)
            stream.pose_message = timed("pose message", stream.pose_message)
            stream.encode = timed("msgpack encode", stream.encode)
            pipeline = Pipeline(DaemonConfig().with_overrides({"source.uri": "sim://loops",
                                                               "record.dir": tmp}))
            rx.bind(("127.0.0.1", 0))
            tx.bind(("127.0.0.1", 0))
            tx.setblocking(False)
            publisher = pipeline.publisher
            publisher._sock = tx  # as `start` would, without an event loop
            publisher._next_expiry = float("inf")
            publisher.subscribers[rx.getsockname()] = float("inf")
            threading.Thread(target=_drain, args=(rx,), daemon=True).start()
            pipeline.ingest.feed_rows = timed("ingest", pipeline.ingest.feed_rows)
            publisher.publish = timed("UDP send", publisher.publish)
            if pipeline.recorder is not None:
                pipeline.recorder.submit = timed("recorder submit", pipeline.recorder.submit)
            settle_heap()
            total = 0
            for host_ns, data in chunks:
                if sleep_s:
                    time.sleep(sleep_s)
                t0 = clock()
                pipeline.handle_chunk(host_ns, data)
                total += clock() - t0
        finally:
            gc.unfreeze()
            FilterCore.step, FilterCore.pose, stream.pose_message, stream.encode = saved
            tx.close()
            rx.close()
    n = len(chunks)
    parts = {k: v / n / 1e3 for k, v in spent.items()}
    return total / n / 1e3, parts


def _drain(sock: socket.socket) -> None:
    while True:
        try:
            sock.recv(65536)
        except OSError:
            return


class SimRig:
    """`wheelinsd run --source sim://loops` (the simulator in the daemon, at its real rate)."""

    def __init__(self, seconds: float, tree: Path = ROOT) -> None:
        self.seconds = seconds
        self.port = free_port()
        self.tmp = tempfile.TemporaryDirectory(prefix="wheelinsd-bench-")
        args = ["run", "--source", f"sim://loops?duration={seconds + 10.0:g}",
                "--publish", f"udp://127.0.0.1:{self.port}",
                "--rate", "50", "--log-format", "json", "--record", self.tmp.name]
        self.proc = daemon_process(args, tree)
        self.connected = threading.Event()
        threading.Thread(target=self._log, daemon=True).start()
        if not self.connected.wait(60):
            raise RuntimeError("the daemon's simulator source did not connect")

    def _log(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            try:
                event = json.loads(line)
            except ValueError:
                continue
            if event.get("event") == "source_state" and event.get("state") == "connected":
                self.connected.set()

    def play(self) -> None:
        """Let the daemon run for `seconds` (its source lasts 10 s longer)."""
        time.sleep(self.seconds)

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        status = self.proc.wait(30)
        self.tmp.cleanup()
        return status


def bare_loop_share(seconds: float, frame: int = 218) -> float:
    """Percent of one core an asyncio loop takes that only reads a pty written at 200 Hz."""
    master, slave = os.openpty()
    tty.setraw(slave)
    os.set_blocking(slave, False)

    def write() -> None:
        due = time.monotonic()
        for _ in range(int(seconds * 200)):
            due += 0.005
            time.sleep(max(0.0, due - time.monotonic()))
            os.write(master, bytes(frame))

    async def read() -> float:
        loop = asyncio.get_running_loop()
        loop.add_reader(slave, os.read, slave, 65536)
        writer = threading.Thread(target=write)
        cpu0, wall0 = time.thread_time(), time.monotonic()
        writer.start()
        while writer.is_alive():
            await asyncio.sleep(0.1)
        loop.remove_reader(slave)
        return 100 * (time.thread_time() - cpu0) / (time.monotonic() - wall0)

    try:
        return asyncio.run(read())
    finally:
        os.close(master)
        os.close(slave)


def main(argv: list[str] | None = None) -> None:
    """Print the daemon's CPU share and RSS while it navigates a live 200 Hz stream."""
    from wheelinsd.client import Client

    parser = argparse.ArgumentParser(prog="bench_daemon")
    parser.add_argument("--seconds", type=float,
                        default=float(os.environ.get("WHEELINSD_BENCH_SECONDS", 120)))
    parser.add_argument("--every", type=float, default=10.0)
    parser.add_argument("--per-write", type=int, default=1, metavar="N",
                        help="frames per write into the pty (1: each frame alone, the worst case;"
                             " a USB-serial adapter's latency timer delivers several)")
    parser.add_argument("--source", choices=("pty", "sim"), default="pty",
                        help="pty: simulator bytes written into a pty at 200 Hz (a serial "
                             "device); sim: the daemon's own sim:// source")
    parser.add_argument("--tree", type=Path, default=ROOT,
                        help="run the daemon of this source tree (another revision's `git "
                             "archive`) with this interpreter, to compare; default this one")
    parser.add_argument("--live-only", action="store_true",
                        help="print the live figures only, not this tree's in-process breakdown")
    args = parser.parse_args(argv or [])
    rig: LiveRig | SimRig
    tree = args.tree.resolve()
    if args.source == "sim":
        rig = SimRig(args.seconds + 1.0, tree)
    else:
        rig = LiveRig(args.seconds + 1.0, per_write=args.per_write, tree=tree)
    pid = rig.proc.pid
    client = Client(f"udp://127.0.0.1:{rig.port}", timeout_s=10.0)
    count = [0]

    def listen() -> None:
        try:
            for _ in client:
                count[0] += 1
        except (OSError, TimeoutError):
            pass

    threading.Thread(target=listen, daemon=True).start()
    player = threading.Thread(target=rig.play, daemon=True)
    time.sleep(0.3)
    cpu0, wall0 = cpu_seconds(pid), time.monotonic()
    player.start()
    rss = [(0.0, rss_mb(pid))]
    while player.is_alive():
        player.join(args.every)
        rss.append((time.monotonic() - wall0, rss_mb(pid)))
    cpu1, wall1 = cpu_seconds(pid), time.monotonic()
    status = rig.stop()
    client.close()
    share = 100 * (cpu1 - cpu0) / (wall1 - wall0)
    how = "sim:// source" if args.source == "sim" else f"{args.per_write} frame(s) per write"
    print(f"daemon at 200 Hz, {how}, for {wall1 - wall0:.0f} s "
          f"(recording, 1 consumer, "
          f"{count[0]} messages received), exit {status}")
    print(f"CPU {share:.2f} % of one core (target < 5 %); RSS start {rss[0][1]:.1f} MB, "
          f"max {max(r for _, r in rss):.1f} MB, end {rss[-1][1]:.1f} MB (target < 100 MB)")
    print("RSS over time: " + ", ".join(f"{t:.0f}s {r:.1f}" for t, r in rss))
    print(f"load average during the run: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print(f"daemon tree: {tree}")
    if args.live_only:
        return
    part = min(args.seconds, 20.0)
    warm, cold = pipeline_share(part, 0.0), pipeline_share(part, 0.005)
    paced = pipeline_share(part, 0.020, per_chunk=4)
    floor = bare_loop_share(part)
    print(f"of which (in this process, {part:.0f} s each, % of one core at 200 Hz): pipeline work "
          f"back to back {warm:.2f} %, the same with a 5 ms sleep before each chunk {cold:.2f} % "
          f"(x{cold / warm:.1f}, cold caches), four frames per chunk after a 20 ms sleep (the "
          f"paced reads at 50 Hz poses) {paced:.2f} %; a bare asyncio loop reading the pty "
          f"{floor:.2f} %")
    for label, sleep_s, per_chunk in (("1 frame back to back", 0.0, 1),
                                      ("1 frame, 5 ms sleep before each", 0.005, 1),
                                      ("4 frames, 20 ms sleep before each", 0.020, 4)):
        total, parts = pipeline_parts(part, sleep_s, per_chunk)
        print(f"handle_chunk {label}: {total:.1f} us per chunk "
              f"({total * 200 / per_chunk / 1e4:.2f} % of one core at 200 Hz): "
              + ", ".join(f"{k} {v:.1f}" for k, v in sorted(parts.items(), key=lambda kv: -kv[1])))

if __name__ == "__main__":
    main(sys.argv[1:])
