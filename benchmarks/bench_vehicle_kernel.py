"""The two-module feed's wheel cores with the strapdown's Python loop against numba's kernel.

Each round runs a fresh process per kernel, alternated (so numba's import and cache load count,
as in the daemon): the two-wheel simulator's bytes of both modules (stop-and-go, 4 samples per
frame) fed chunk by chunk through a `VehicleFeed` whose cores are built with that kernel
(`DualCore(kernel=...)`, docs/daemon.md "Two modules"). CPU is the feeding's process time, RSS
the process's peak. Printed per run and as the ratio numba/python of the medians.

    python -m benchmarks vehicle_kernel
    python -m benchmarks.bench_vehicle_kernel --seconds 60 --rounds 3
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys

KERNELS = ("python", "numba")

_RUN = """
import json, resource, sys, time
from wheelinsd.core.config import FilterConfig
from wheelinsd.core.dual import SIDES, AxleConfig
from wheelinsd.daemon.vehicle import VehicleFeed
from wheelinsd.sim.two_wheels import simulate_pair

pair = simulate_pair("stop-and-go", seed=0, duration=float(sys.argv[2]))
chunks = sorted(((s, h, d) for s in SIDES for h, d in pair.runs[s].chunks(batch=4)),
                key=lambda r: r[1])
configs = {s: FilterConfig.from_mapping(dict(pair.installation(s))) for s in SIDES}
feed = VehicleFeed(configs, AxleConfig(pair.track_width_m), 0, 50.0, 0.5, lambda: None,
                   kernel=sys.argv[1])
c0 = time.process_time()
for side, host_ns, data in chunks:
    feed.handle(side, host_ns, data)
for side in SIDES:
    feed.finish(side)
print(json.dumps({"cpu_s": time.process_time() - c0, "numba": "numba" in sys.modules,
                  "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def run(kernel: str, seconds: float) -> dict[str, float]:
    """One fresh process feeding ``seconds`` of both modules with ``kernel``."""
    env = {k: v for k, v in os.environ.items() if k != "WHEELINSD_KERNEL"}
    done = subprocess.run([sys.executable, "-c", _RUN, kernel, str(seconds)], env=env,
                          capture_output=True, text=True, check=True)
    result: dict[str, float] = json.loads(done.stdout.strip().splitlines()[-1])
    return result


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args(argv if argv is not None else [])
    runs: dict[str, list[dict[str, float]]] = {k: [] for k in KERNELS}
    for _ in range(args.rounds):
        for kernel in KERNELS:
            got = run(kernel, args.seconds)
            runs[kernel].append(got)
            print(f"{kernel:6s} cpu {got['cpu_s']:.2f} s  rss {got['rss_mb']:.0f} MB  "
                  f"numba loaded: {bool(got['numba'])}", flush=True)
    med = {k: {m: statistics.median(r[m] for r in runs[k]) for m in ("cpu_s", "rss_mb")}
           for k in KERNELS}
    print(f"medians numba/python: x{med['numba']['cpu_s'] / med['python']['cpu_s']:.2f} CPU, "
          f"x{med['numba']['rss_mb'] / med['python']['rss_mb']:.2f} RSS "
          f"({args.seconds:g} s of two modules, {args.rounds} rounds)")


if __name__ == "__main__":
    main(sys.argv[1:])
