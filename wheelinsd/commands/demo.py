"""`wheelinsd demo` (`make demo`): the bundled demo capture replayed through the daemon, ending
with its accuracy.

Steps: make the demo capture and its truth (deterministic, cached under `out/demo/`), start
`wheelinsd run` on it as a separate process publishing on a free loopback port, listen to its
pose stream as any consumer would, and check every received pose against an offline replay of
the same capture through the same filter and publish schedule. The accuracy (the paper's
metrics against the truth) is that of every pose the daemon published: the offline replay's,
which the received poses equal bit for bit. UDP may drop datagrams at 50x replay on a busy
machine (the stream has no retransmission); the demo counts them (received of published) instead
of letting them change its figures, so it prints the same accuracy on every run.
"""

from __future__ import annotations

import argparse
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from wheelinsd.analysis.metrics import evaluate
from wheelinsd.client import Client
from wheelinsd.errors import UserError
from wheelinsd.io.trajectory_files import read_csv
from wheelinsd.sim.demo_capture import demo_files
from wheelinsd.sources.params import SPEED
from wheelinsd.trajectory import Trajectory

MODELS = ("velocity", "displacement", "contact")


def free_udp_port() -> int:
    """A UDP port on loopback that nothing uses right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def poses_to_trajectory(poses: list[dict]) -> Trajectory:
    """The vehicle trajectory carried by a list of pose messages."""
    rows = [
        [p["t_dev_s"], *p["pos_ned_m"], p["roll_deg"], p["pitch_deg"], p["heading_deg"],
         p["speed_mps"], p["distance_m"]]
        for p in poses
    ]
    return Trajectory.from_array(np.array(rows, dtype=float).reshape(-1, 9))


def write_config(directory: Path, truth: Trajectory) -> Path:
    """The daemon's config for the demo: the initial heading from the truth (as the paper takes
    it from its reference system), everything else the defaults."""
    path = directory / "demo.toml"
    path.write_text(
        "# wheelinsd demo: see systemd/wheelinsd.toml for every key\n"
        "[filter]\n"
        f"initial_heading_deg = {float(truth.heading_deg[0]):.6f}\n"
    )
    return path


def offline_poses(capture: Path, config: Path, model: str) -> list[dict]:
    """The poses the daemon publishes for ``capture`` (past alignment), by an offline replay:
    the same filter core, configuration and publish schedule (`PoseSchedule`) as the daemon."""
    from wheelinsd.daemon.config import load
    from wheelinsd.daemon.pipeline import PoseSchedule, make_core
    from wheelinsd.io.capture_files import load_capture

    daemon_config = load(str(config)).with_overrides({"filter.model": model})
    core = make_core(daemon_config)
    schedule = PoseSchedule(daemon_config.publish.rate_hz)
    published: list[dict] = []
    for row in load_capture(capture).kept_samples().tolist():
        core.step(*row)
        if schedule.due(row[0]):
            pose = core.pose()
            if pose.status != "aligning":
                published.append({
                    "t_dev_s": pose.t_s, "pos_ned_m": [pose.north_m, pose.east_m, pose.down_m],
                    "roll_deg": pose.roll_deg, "pitch_deg": pose.pitch_deg,
                    "heading_deg": pose.heading_deg, "speed_mps": pose.speed_mps,
                    "distance_m": pose.distance_m})
    return published


def stream_check(received: list[dict], published: list[dict]) -> tuple[int, int]:
    """(received poses found among the published ones, received poses that differ from the
    published pose at their device time or have a time no published pose has)."""
    by_time = {p["t_dev_s"]: [*p["pos_ned_m"], p["heading_deg"]] for p in published}
    same = sum(by_time.get(r["t_dev_s"]) == [*r["pos_ned_m"], r["heading_deg"]]
               for r in received)
    return same, len(received) - same


QUIET_S = 0.5
"""After the daemon exited: the stream has drained when nothing came for this long."""
STALL_S = 60.0
"""While the daemon runs: give up when nothing came for this long (a start on a loaded machine
takes seconds; a replay at 50x sends thousands of poses a second)."""


def stream_daemon(capture: Path, config: Path, model: str, speed: float) -> list[dict]:
    """Run the daemon on ``capture`` and return the pose messages a consumer received."""
    url = f"udp://127.0.0.1:{free_udp_port()}"
    poses: list[dict] = []
    with Client(url, keepalive_s=0.1, kinds=("pose",), timeout_s=QUIET_S) as client:
        client.subscribe()
        daemon = subprocess.Popen(
            [sys.executable, "-m", "wheelinsd", "run", "--config", str(config), "--source",
             f"replay://{capture}?speed={speed:g}", "--publish", url, "--no-record",
             "--model", model, "--log-format", "console", "--log-level", "warning"],
        )
        last = time.monotonic()
        try:
            # Collect until the daemon has exited and the stream has gone quiet; a quiet spell
            # while it still runs (starting up, or starved of CPU) is waited out up to STALL_S.
            while True:
                try:
                    for message in client:
                        last = time.monotonic()
                        if message["status"] != "aligning":
                            poses.append(message)
                except TimeoutError:
                    if daemon.poll() is not None or time.monotonic() - last > STALL_S:
                        break
        finally:
            if daemon.poll() is None:
                daemon.terminate()
            daemon.wait(timeout=10)
    if daemon.returncode != 0:
        raise SystemExit(f"demo: the daemon exited with status {daemon.returncode}"
                         + (f" (stopped after {STALL_S:g} s without a pose)"
                            if daemon.returncode < 0 else ""))
    return poses


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``demo`` subcommand."""
    p = subparsers.add_parser(
        "demo", help="replay the bundled demo capture through the daemon, print its accuracy",
        description=__doc__)
    p.add_argument("--dir", default="out/demo", help="where the demo files are cached")
    p.add_argument("--speed", type=SPEED.arg(), default=50.0,
                   help="replay speed (x real time; the replay:// source's range); default 50")
    p.add_argument("--models", default=",".join(MODELS),
                   help="comma-separated measurement models to run (default: all three)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the demo; prints one line per model and the live-versus-replay check."""

    models = args.models.split(",")
    unknown = [m for m in models if m not in MODELS]
    if unknown:  # refused before a minute of simulation, as the daemon would refuse it after
        raise UserError(f"--models: unknown {', '.join(repr(m) for m in unknown)}; choose from "
                        f"{', '.join(MODELS)}")
    capture, truth_path = demo_files(args.dir)
    truth = read_csv(truth_path)
    config = write_config(Path(args.dir), truth)
    print(f"demo capture: {capture} ({capture.stat().st_size / 1e6:.1f} MB), truth: {truth_path}")
    print(f"{'model':<13} {'poses':>6} {'drift mean %':>13} {'drift std %':>12} "
          f"{'heading max':>12} {'heading rmse':>13} {'final err m':>12}")
    failed = False
    for model in models:
        started = time.monotonic()
        received = stream_daemon(capture, config, model, args.speed)
        published = offline_poses(capture, config, model)
        if len(published) < 2:
            raise SystemExit(f"demo: the replay published {len(published)} pose(s)")
        scores = evaluate(truth, poses_to_trajectory(published))
        print(f"{model:<13} {len(published):>6} {scores['drift_mean_pct']:>13.3f} "
              f"{scores['drift_std_pct']:>12.3f} {scores['heading_max_deg']:>12.2f} "
              f"{scores['heading_rmse_deg']:>13.2f} {scores['final_error_m']:>12.2f}"
              f"   ({time.monotonic() - started:.1f} s)")
        same, differ = stream_check(received, published)
        lost = len(published) - len(received)
        print(f"{'':<13} live stream: received {len(received)} of {len(published)} published "
              f"poses ({lost} lost by UDP), {same} equal to the offline replay bit for bit"
              + (f", {differ} DIFFERENT" if differ else ""))
        failed = failed or bool(differ) or len(received) < 2
    if failed:
        print("demo: the live stream differs from the offline replay", file=sys.stderr)
    print(f"distance {scores['distance_m']:.0f} m; drift = largest horizontal error so far / "
          "distance, at every 100 m (Wu, Niu, Kuang 2021, Sec. IV-B), of every pose published "
          "past alignment")
    return 1 if failed else 0
