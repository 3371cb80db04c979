"""Live latency: bytes written to a pty -> `wheelinsd run` (serial source) -> pose datagram.

A writer thread plays simulator bytes into the master side of a pseudo-terminal at the real
200 Hz rate (one IMU frame per write, as a USB-serial link delivers them); the daemon reads the
slave, records, filters and publishes at 50 Hz; a client in this process receives the datagrams.
Latency is measured on the samples that produce a datagram: receive time of the pose minus the
write time of the chunk that carried its sample (same clock, `time.monotonic_ns`). A bystander
process that only sleeps shows how often the machine itself stalls (a shared VM does, for up to
~150 ms); the figures are also given for the poses that no such stall overlapped.

    python -m benchmarks latency                    # 30 s
    python -m benchmarks.bench_latency --seconds 60
    python -m benchmarks.bench_latency --tree /tmp/base --live-only   # another revision's daemon
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import tty
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    """An unused UDP port on loopback."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def daemon_process(args: list[str], tree: Path = ROOT) -> subprocess.Popen[str]:
    """`python -m wheelinsd ARGS` with the package of `tree` (this one by default; another
    revision's `git archive` to compare, run with this interpreter), JSON logs on its stdout."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    return subprocess.Popen([sys.executable, "-m", "wheelinsd", *args], cwd=tree, env=env,
                            stdout=subprocess.PIPE, text=True)


def loop_frames(seconds: float) -> list[tuple[int, bytes]]:
    """The simulator's `loops` run as a live module sends it: (host ns, one frame) per sample."""
    from wheelinsd.sim import simulate

    return list(simulate("loops", seed=0, duration=seconds).chunks(batch=1))


def grouped(frames: list[tuple[int, bytes]], per_chunk: int) -> list[tuple[int, bytes]]:
    """`per_chunk` frames joined into one chunk, stamped when its last frame is due (what a
    read gathers that finds several frames waiting)."""
    return [(frames[min(k + per_chunk, len(frames)) - 1][0],
             b"".join(d for _, d in frames[k : k + per_chunk]))
            for k in range(0, len(frames), per_chunk)]


class LiveRig:
    """A pty, a `wheelinsd run` on its slave side, and simulator bytes to play into it."""

    def __init__(self, seconds: float, rate_hz: float = 50.0, record: bool = True,
                 per_write: int = 1, tree: Path = ROOT) -> None:
        from wheelinsd.ingest import Ingest

        self.chunks = grouped(loop_frames(seconds), per_write)
        ingest = Ingest()
        self.chunk_times = [ingest.feed(data)[:, 0].tolist() for _, data in self.chunks]
        self.tmp = tempfile.TemporaryDirectory(prefix="wheelinsd-bench-")
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.port = free_port()
        args = ["run", "--source", f"serial://{os.ttyname(self.slave)}?baud=921600", "--publish",
                f"udp://127.0.0.1:{self.port}", "--rate", str(rate_hz), "--log-format", "json"]
        args += ["--record", self.tmp.name] if record else ["--no-record"]
        self.proc = daemon_process(args, tree)
        self.lines: list[str] = []
        threading.Thread(target=self._log, daemon=True).start()
        threading.Thread(target=self._drain, daemon=True).start()
        self._wait_connected()
        self.write_ns: list[int] = []

    def _log(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line)

    def _drain(self) -> None:
        while True:
            try:
                if not os.read(self.master, 4096):
                    return
            except OSError:
                return

    def _wait_connected(self, timeout: float = 30.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for line in list(self.lines):
                event = json.loads(line)
                if event.get("event") == "source_state" and event.get("state") == "connected":
                    return
            time.sleep(0.02)
        raise RuntimeError(f"daemon did not connect: {self.lines[-5:]}")

    def play(self) -> None:
        """Write the chunks (`per_write` frames each, when the last is due) at their pace;
        note each write's monotonic time."""
        start = time.monotonic_ns()
        first = self.chunks[0][0]
        for host_ns, data in self.chunks:
            due = start + (host_ns - first)
            delay = (due - time.monotonic_ns()) / 1e9
            if delay > 0:
                time.sleep(delay)
            self.write_ns.append(time.monotonic_ns())
            os.write(self.master, data)

    def stop(self) -> int:
        """SIGTERM the daemon and clean up; return its exit status."""
        self.proc.send_signal(signal.SIGTERM)
        status = self.proc.wait(30)
        os.close(self.master)
        os.close(self.slave)
        self.tmp.cleanup()
        return status


BYSTANDER = """
import sys, time
end = time.monotonic() + float(sys.argv[1])
last = time.monotonic_ns()
while time.monotonic() < end:
    time.sleep(0.001)
    now = time.monotonic_ns()
    if now - last > 3_000_000:
        print(last, now, flush=True)
    last = now
"""


class Bystander:
    """A separate process that sleeps 1 ms at a time and notes when it woke > 3 ms late.

    It does no work, so its late wake-ups are the machine's (other load, the hypervisor), not
    the daemon's: latencies that overlap one are not the daemon's doing. Same monotonic clock.
    """

    def __init__(self, seconds: float) -> None:
        self.proc = subprocess.Popen([sys.executable, "-c", BYSTANDER, str(seconds)],
                                     stdout=subprocess.PIPE, text=True)

    def stalls(self) -> np.ndarray:
        """(N, 2) monotonic ns [asleep since, woke] of each late wake-up."""
        out, _ = self.proc.communicate(timeout=60)
        rows = [[int(v) for v in line.split()] for line in out.splitlines()]
        return np.array(rows, dtype=np.int64).reshape(-1, 2)


def in_process(seconds: float, sleep_s: float = 0.0,
               clock: Callable[[], int] = time.perf_counter_ns,
               per_chunk: int = 1) -> np.ndarray:
    """Milliseconds `Pipeline.handle_chunk` takes per chunk (ingest, core, pose, encode), no I/O,
    on `clock`, with the heap settled as the daemon does and `sleep_s` before each chunk of
    `per_chunk` frames."""
    from wheelinsd.daemon.config import DaemonConfig
    from wheelinsd.daemon.pipeline import Pipeline, settle_heap

    chunks = grouped(loop_frames(seconds), per_chunk)
    pipeline = Pipeline(DaemonConfig().with_overrides({"source.uri": "sim://loops"}))
    settle_heap()
    out = []
    try:
        for host_ns, data in chunks:
            if sleep_s:
                time.sleep(sleep_s)
            start = clock()
            pipeline.handle_chunk(host_ns, data)
            out.append((clock() - start) / 1e6)
    finally:
        gc.unfreeze()
    return np.array(out)


def main(argv: list[str] | None = None) -> None:
    """Print p50/p99/max latency of pose datagrams at 200 Hz in, 50 Hz out."""
    from wheelinsd.client import Client

    parser = argparse.ArgumentParser(prog="bench_latency")
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--no-record", action="store_true", help="run the daemon without recording")
    parser.add_argument("--tree", type=Path, default=ROOT,
                        help="run the daemon of this source tree (another revision's `git "
                             "archive`) with this interpreter; default this one")
    parser.add_argument("--live-only", action="store_true",
                        help="skip the in-process handling figures that follow the live run")
    args = parser.parse_args(argv or [])
    rig = LiveRig(args.seconds + 1.0, record=not args.no_record, tree=args.tree.resolve())
    received: dict[float, int] = {}
    client = Client(f"udp://127.0.0.1:{rig.port}", kinds=["pose"], timeout_s=5.0)

    def listen() -> None:
        try:
            for message in client:
                received[round(message["t_dev_s"], 6)] = time.monotonic_ns()
        except (OSError, TimeoutError):
            pass

    reader = threading.Thread(target=listen, daemon=True)
    reader.start()
    time.sleep(0.3)
    bystander = Bystander(args.seconds + 1.5)
    rig.play()
    time.sleep(0.5)
    status = rig.stop()
    client.close()
    stalls = bystander.stalls()
    written = {}
    for write_ns, times in zip(rig.write_ns, rig.chunk_times, strict=True):
        for t in times:
            written[round(t, 6)] = write_ns
    spans = sorted((t, written[t], received[t]) for t in received if t in written)
    pairs = [(t, (r - w) / 1e6) for t, w, r in spans]
    lat = np.array([ms for _, ms in pairs])
    if not len(lat):
        print("no poses received")
        return
    clear = np.array([not np.any((stalls[:, 0] < r) & (stalls[:, 1] > w)) for _, w, r in spans])
    print(f"poses received {len(lat)} (of {int(args.seconds * 50)} expected), daemon exit {status}")
    print(f"latency bytes-in -> datagram-out at 200 Hz in / 50 Hz out: "
          f"p50 {np.percentile(lat, 50):.3f} ms, p90 {np.percentile(lat, 90):.3f} ms, "
          f"p99 {np.percentile(lat, 99):.3f} ms, max {lat.max():.3f} ms "
          f"(targets p50 < 1 ms, p99 < 5 ms)")
    worst = sorted(pairs, key=lambda p: -p[1])[:5]
    print("worst: " + ", ".join(f"{ms:.1f} ms at t={t:.2f} s" for t, ms in worst))
    late = (stalls[:, 1] - stalls[:, 0]) / 1e6
    print(f"bystander (an idle process sleeping 1 ms at a time): {len(late)} wake-ups > 3 ms late,"
          f" longest {late.max() if len(late) else 0:.1f} ms, asleep-too-long "
          f"{late.sum() / 1e3 / args.seconds * 100:.1f} % of the run")
    if clear.any():
        ok = lat[clear]
        print(f"poses not overlapping a bystander stall ({len(ok)} of {len(lat)}): "
              f"p50 {np.percentile(ok, 50):.3f} ms, p99 {np.percentile(ok, 99):.3f} ms, "
              f"max {ok.max():.3f} ms")
    print(f"load average during the run: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    if args.live_only:
        return
    work = in_process(args.seconds)
    print(f"in-process handling per chunk (no I/O, same data): p50 {np.percentile(work, 50):.3f}"
          f" ms, p99 {np.percentile(work, 99):.3f} ms, max {work.max():.3f} ms, "
          f"total {work.sum() / 1e3 / args.seconds * 100:.1f} % of one core")


if __name__ == "__main__":
    main(sys.argv[1:])
