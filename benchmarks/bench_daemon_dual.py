"""The two-module daemon's cost against the one-module daemon's, in the same minutes.

Each round runs `wheelinsd run` twice, alternated: with one simulated module
(`sim://stop-and-go?batch=4`) and with two (`configs/two-wheels.toml`'s layout:
`simpair://stop-and-go/left|right?batch=4`), both at real time (200 Hz per module), recording
on, no consumer. CPU is the daemon's user+system time over a window after start-up (the
simulation of the run happens at start, before it) divided by the window's wall time; RSS at the
window's end. Printed per round and as the ratio two/one of the medians.

    python -m benchmarks daemon_dual
    python -m benchmarks.bench_daemon_dual --seconds 40 --rounds 3
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.bench_daemon import cpu_seconds, rss_mb
from benchmarks.bench_latency import ROOT, free_port

SETTLE_S = 6.0
"""Seconds after start before the window opens: imports, the simulation, alignment."""


def _config(tmp: Path, modules: int, seconds: float) -> Path:
    duration = seconds + SETTLE_S + 10.0
    path = tmp / f"bench-{modules}.toml"
    record = f'[record]\ndir = "{tmp / f"caps-{modules}"}"\n'
    if modules == 1:
        path.write_text(f'[source]\nuri = "sim://stop-and-go?batch=4&duration={duration}"\n'
                        + record)
        return path
    src = f"simpair://stop-and-go/{{}}?batch=4&duration={duration}"
    path.write_text(f'[vehicle]\ntrack_width_m = 0.4\n{record}'
                    f'[modules.left]\nsource = "{src.format("left")}"\n'
                    f'[modules.right]\nsource = "{src.format("right")}"\n')
    return path


def measure(config: Path, seconds: float) -> tuple[float, float]:
    """(percent of one core, RSS MB) of one daemon run over the window."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "wheelinsd", "run", "--config", str(config),
                             "--publish", f"udp://127.0.0.1:{free_port()}",
                             "--log-format", "json"], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(SETTLE_S)
        c0, t0 = cpu_seconds(proc.pid), time.monotonic()
        time.sleep(seconds)
        c1, t1 = cpu_seconds(proc.pid), time.monotonic()
        rss = rss_mb(proc.pid)
    finally:
        proc.terminate()
        proc.wait(30)
    return 100.0 * (c1 - c0) / (t1 - t0), rss


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seconds", type=float, default=30.0, help="measured window per run")
    p.add_argument("--rounds", type=int, default=3, help="alternated rounds")
    args = p.parse_args(argv if argv is not None else [])
    print(f"load average {os.getloadavg()[0]:.2f}")
    got: dict[int, list[tuple[float, float]]] = {1: [], 2: []}
    with tempfile.TemporaryDirectory(prefix="wheelinsd-bench-dual-") as tmp:
        for k in range(args.rounds):
            for modules in (1, 2):
                cpu, rss = measure(_config(Path(tmp), modules, args.seconds), args.seconds)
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
