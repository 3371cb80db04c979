"""The two-module daemon's cost against the one-module daemon's, in the same minutes.

Each round runs `wheelinsd run` twice, alternated: reading one serial link, and reading two
(`[modules.left]`/`[modules.right]`, docs/daemon.md "Two modules"). Each link is a pty into
which a thread of this process writes a simulated module's bytes at the real rate (200 Hz, one
sample per frame, as bench_daemon; the two-wheel simulator's left and right modules, the one-
module run gets the left one), recording on, no consumer. CPU is the daemon's user+system time
over a window after start-up divided by its wall time; RSS at the window's end. Printed per run
and as the ratio two/one of the medians.

    python -m benchmarks daemon_dual
    python -m benchmarks.bench_daemon_dual --seconds 30 --rounds 3
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import tty
from pathlib import Path

from benchmarks.bench_daemon import cpu_seconds, rss_mb
from benchmarks.bench_latency import ROOT, free_port

SETTLE_S = 5.0
"""Seconds of data before the window opens: start-up, alignment."""
SIDES = ("left", "right")


class Link:
    """A pty whose slave the daemon opens; `play` writes chunks at their recorded pace."""

    def __init__(self, chunks: list[tuple[int, bytes]]) -> None:
        self.chunks = chunks
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.path = os.ttyname(self.slave)
        self.stop = threading.Event()
        threading.Thread(target=self._drain, daemon=True).start()

    def _drain(self) -> None:  # the daemon's greeting to the device
        while not self.stop.is_set():
            try:
                if not os.read(self.master, 4096):
                    return
            except OSError:
                return

    def play(self, start_ns: int) -> None:
        first = self.chunks[0][0]
        for host_ns, data in self.chunks:
            if self.stop.is_set():
                return
            delay = (start_ns + host_ns - first - time.monotonic_ns()) / 1e9
            if delay > 0:
                time.sleep(delay)
            try:
                os.write(self.master, data)
            except OSError:  # closed at the end of the run
                return

    def close(self) -> None:
        self.stop.set()
        os.close(self.master)
        os.close(self.slave)


def measure(modules: int, chunks: dict[str, list[tuple[int, bytes]]], seconds: float,
            tmp: Path) -> tuple[float, float]:
    """(percent of one core, RSS MB) of one daemon run over the window."""
    links = {s: Link(chunks[s]) for s in SIDES[:modules]}
    record = f'[record]\ndir = "{tmp / f"caps-{modules}"}"\n'
    uri = "serial://{}?baud=921600"
    config = tmp / f"bench-{modules}.toml"
    if modules == 1:
        config.write_text(f'[source]\nuri = "{uri.format(links["left"].path)}"\n' + record)
    else:
        config.write_text(f"[vehicle]\ntrack_width_m = 0.4\n{record}" + "".join(
            f'[modules.{s}]\nsource = "{uri.format(link.path)}"\n' for s, link in links.items()))
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "wheelinsd", "run", "--config", str(config),
                             "--publish", f"udp://127.0.0.1:{free_port()}",
                             "--log-format", "json"], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(3.0)  # imports, the sources open their ports
        start = time.monotonic_ns() + 100_000_000
        writers = [threading.Thread(target=link.play, args=(start,), daemon=True)
                   for link in links.values()]
        for w in writers:
            w.start()
        time.sleep(SETTLE_S)
        c0, t0 = cpu_seconds(proc.pid), time.monotonic()
        time.sleep(seconds)
        c1, t1 = cpu_seconds(proc.pid), time.monotonic()
        rss = rss_mb(proc.pid)
    finally:
        proc.terminate()
        proc.wait(30)
        for link in links.values():
            link.close()
    return 100.0 * (c1 - c0) / (t1 - t0), rss


def main(argv: list[str] | None = None) -> None:
    from wheelinsd.sim.two_wheels import simulate_pair

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seconds", type=float, default=30.0, help="measured window per run")
    p.add_argument("--rounds", type=int, default=3, help="alternated rounds")
    args = p.parse_args(argv if argv is not None else [])
    pair = simulate_pair("stop-and-go", seed=0, duration=args.seconds + SETTLE_S + 5.0)
    chunks = {s: list(pair.runs[s].chunks(batch=1)) for s in SIDES}
    print(f"load average {os.getloadavg()[0]:.2f}")
    got: dict[int, list[tuple[float, float]]] = {1: [], 2: []}
    with tempfile.TemporaryDirectory(prefix="wheelinsd-bench-dual-") as tmp:
        for k in range(args.rounds):
            for modules in (1, 2):
                cpu, rss = measure(modules, chunks, args.seconds, Path(tmp))
                got[modules].append((cpu, rss))
                print(f"round {k}: {modules} module(s): CPU {cpu:.1f} % of a core, "
                      f"RSS {rss:.0f} MB", flush=True)
    cpu = {m: statistics.median(c for c, _ in v) for m, v in got.items()}
    rss = {m: statistics.median(r for _, r in v) for m, v in got.items()}
    print(f"median: one module {cpu[1]:.1f} %, {rss[1]:.0f} MB; two modules {cpu[2]:.1f} %, "
          f"{rss[2]:.0f} MB; two/one CPU x{cpu[2] / cpu[1]:.2f}, RSS x{rss[2] / rss[1]:.2f}; "
          f"load average {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main(sys.argv[1:])
