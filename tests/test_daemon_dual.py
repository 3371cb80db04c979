"""The daemon with two wheel modules (docs/daemon.md, "Two modules").

- configuration: `[vehicle]` and `[modules.left|right]` parsed and layered over `[filter]`;
  every refusal names its dotted key, and `wheelinsd run` exits 2 on one;
- the host timeline: two drifting device clocks with link latency land on one timeline within
  the latency's spread; a restarted module's clock is stepped, never run backwards;
- the merger: the same samples cut into chunks at random give `DualCore.run`'s bits;
- two serial links (ptys fed the two-wheel simulator's bytes at the real rate): the modules land
  on one timeline by their real receive stamps, the fused pose follows the truth, and equals an
  offline drive of the recording;
- end to end (a real process, two simulated modules, loopback UDP): the poses received equal an
  offline drive of the daemon's own recording through the same feed, bit for bit; the left
  module silent for 8 s mid-run: the pose goes on (degraded, `module_lost:left`, per-wheel
  health says which), it rejoins without a position step beyond speed x interval + sigma, and
  ends navigating within its sigma of the simulator's truth; `wheelinsd replay` of the recording
  reads it on the same timeline.
"""

from __future__ import annotations

import math
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_daemon_e2e import ROOT, Collector, Daemon, Pty, _reap  # noqa: F401 - _reap: autouse

from wheelinsd.core.config import FilterConfig
from wheelinsd.core.dual import SIDES, AxleConfig, DualCore
from wheelinsd.daemon import config as daemon_config
from wheelinsd.errors import ConfigError

GOOD = """
[vehicle]
track_width_m = 1.49
[filter]
model = "velocity"
wheel_radius_m = 0.3
[modules.left]
source = "serial:///dev/ttyUSB0?baud=921600"
name = "IMU2"
wheel_radius_m = 0.31
lever_arm_m = [0.0, 0.0, 0.01]
[modules.right]
source = "serial:///dev/ttyUSB1?baud=921600"
"""


def _load(tmp_path, text: str) -> daemon_config.DaemonConfig:
    path = tmp_path / "vehicle.toml"
    path.write_text(text)
    return daemon_config.load(path)


def test_two_module_config_layers_each_wheel_over_the_common_filter(tmp_path):
    from wheelinsd.daemon.vehicle import module_configs, module_installation

    config = _load(tmp_path, GOOD)
    assert config.vehicle.track_width_m == 1.49 and config.vehicle.module_timeout_s == 0.5
    assert config.vehicle.track_width_std_m == 0.01  # a tape measure's, unless stated
    stated = _load(tmp_path, GOOD.replace("track_width_m = 1.49",
                                          "track_width_m = 1.49\ntrack_width_std_m = 0.002"))
    assert stated.vehicle.track_width_std_m == 0.002
    assert config.modules["left"].name == "IMU2" and config.modules["right"].name == ""
    resolved = {s: module_installation(config, s) for s in SIDES}
    cfg = module_configs(config, resolved)
    assert cfg["left"].wheel_radius_m == 0.31 and cfg["right"].wheel_radius_m == 0.3
    assert cfg["left"].lever_arm_m == (0.0, 0.0, 0.01)
    # the [filter] start is the axle centre's: the wheel centres a half track to each side
    assert cfg["left"].initial_position_m == pytest.approx((0.0, -0.745, 0.0))
    assert cfg["right"].initial_position_m == pytest.approx((0.0, 0.745, 0.0))
    again = config.with_overrides({"publish.rate_hz": 20.0})
    assert again.modules == config.modules and again.publish.rate_hz == 20.0
    single = _load(tmp_path, '[source]\nuri = "sim://loops"\n')
    assert single.modules == {} and single.vehicle.track_width_m is None


@pytest.mark.parametrize(("change", "key"), [
    (lambda t: t.replace("track_width_m = 1.49", ""), "vehicle.track_width_m"),
    (lambda t: t.replace("track_width_m = 1.49", "track_width_m = 9.0"), "vehicle.track_width_m"),
    (lambda t: t.replace("track_width_m = 1.49", "track_width_m = 1.49\ntrack_width_std_m = -0.01"),
     "vehicle.track_width_std_m"),
    (lambda t: t.replace("track_width_m = 1.49", "track_width_m = 0.5\ntrack_width_std_m = 0.6"),
     "vehicle.track_width_std_m"),
    (lambda t: t.split("[modules.right]")[0], "modules.right"),
    (lambda t: t + '[source]\nuri = "sim://loops"\n', "source"),
    (lambda t: t.replace("wheel_radius_m = 0.31", "wheel_radius_m = 5.0"),
     "modules.left.wheel_radius_m"),
    (lambda t: t.replace("wheel_radius_m = 0.31", "wheel_radius = 0.31"),
     "modules.left.wheel_radius"),
    (lambda t: t.replace("wheel_radius_m = 0.3\n", "wheel_radius_m = -1.0\n"),
     "filter.wheel_radius_m"),
    (lambda t: t.replace('name = "IMU2"', 'model = "contact"'), "modules.left.model"),
    (lambda t: t.replace("serial:///dev/ttyUSB1?baud=921600", "serial:///dev/x?baud=7"),
     "modules.right.source"),
    (lambda t: t.replace("[modules.right]", "[modules.front]"), "modules.front"),
    (lambda t: t.replace('name = "IMU2"', 'name = "right"'), "modules.right.name"),
])
def test_a_bad_vehicle_config_is_refused_naming_its_key(tmp_path, change, key):
    with pytest.raises(ConfigError) as err:
        _load(tmp_path, change(GOOD))
    assert err.value.key == key, str(err.value)


def test_the_example_vehicle_config_opens_two_simulated_modules():
    from wheelinsd.daemon.vehicle import VehiclePipeline

    config = daemon_config.load(ROOT / "configs" / "two-wheels.toml")
    pipeline = VehiclePipeline(config)
    assert [src.name for src in pipeline.module_sources.values()] == [
        "simpair://t-track/left", "simpair://t-track/right"]
    assert pipeline.capture_metadata()["vehicle"]["track_width_m"] == 0.4
    assert pipeline.capture_metadata()["vehicle"]["track_width_std_m"] == 0.01
    assert pipeline.feed.core.axle.track_width_std_m == 0.01
    # each wheel's installation is its simulated module's (the left one 0.3 % larger)
    radius = {s: c.wheel_radius_m for s, c in pipeline.feed.configs.items()}
    assert radius["left"] == pytest.approx(1.003 * radius["right"])


def test_run_exits_2_on_a_bad_vehicle_config(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(GOOD.replace("track_width_m = 1.49", ""))
    proc = subprocess.run([sys.executable, "-m", "wheelinsd", "run", "--config", str(path)],
                          cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "vehicle.track_width_m" in proc.stderr and "Traceback" not in proc.stderr


def test_host_timeline_puts_two_drifting_clocks_on_one_time_and_steps_a_restart():
    from wheelinsd.io.timeline import MAX_SLEW, HostTimeline

    rng = np.random.default_rng(3)
    epoch = 10**12
    errors, spacing = [], []
    for ppm, start in ((+80.0, 0.3), (-60.0, 1.1)):  # each clock 0 at its own first sample
        tl = HostTimeline(epoch)
        true = np.arange(start, start + 120.0, 0.005)
        device = (true - start) * (1.0 + ppm * 1e-6)
        mapped = []
        for k in range(0, len(true), 4):  # a chunk of 4 samples, received 2-12 ms later
            host = epoch + int((true[k + 3] + 0.002 + rng.exponential(0.003)) * 1e9)
            mapped += tl.map_times(host, device[k:k + 4].tolist())
        mapped = np.array(mapped)
        errors.append(mapped[4000:] - true[4000:])  # after 20 s of settling
        spacing.append(np.diff(mapped) / np.diff(device))
    # both land on the true time plus the link's smallest latency (2 ms), within its spread
    for err in errors:
        assert np.all(np.abs(err - 0.002) < 1.5e-3)
    assert np.all(np.concatenate(spacing) >= 1.0 - MAX_SLEW - 1e-9)  # never backwards

    # a module that restarted after 20 s: its clock resumes where it was; stepped forward
    tl = HostTimeline(0)
    out = [tl.map_times(int((k * 0.02 + 0.003) * 1e9), [k * 0.02])[0] for k in range(200)]
    late = [tl.map_times(int((24.0 + k * 0.02 + 0.003) * 1e9), [4.0 + k * 0.02])[0]
            for k in range(200)]
    assert tl.steps == 1 and np.all(np.diff(out + late) > 0)
    assert late[-1] == pytest.approx(24.0 + 199 * 0.02 + 0.003, abs=1e-9)  # its receive time


def test_host_timeline_rows_and_arrays_give_the_same_bits():
    from wheelinsd.io.timeline import HostTimeline

    rng = np.random.default_rng(1)
    a, b = HostTimeline(5), HostTimeline(5)
    t = 0.0
    for _ in range(300):
        n = int(rng.integers(1, 6))
        rows = rng.normal(size=(n, 7))
        rows[:, 0] = t + 0.005 * np.arange(1, n + 1)
        t = float(rows[-1, 0])
        host = int((t + rng.exponential(0.004)) * 1e9)
        got = a.map_rows(host, rows.tolist())
        want = b.map_array(host, rows.copy())
        assert np.array_equal(np.array(got), want)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(1, 8), st.floats(1e-4, 0.05), st.floats(0.0, 3.0)),
                min_size=1, max_size=80))
def test_host_timeline_never_runs_backwards_whatever_the_stamps(chunks):
    """Any chunk sizes, sample spacings and receive delays (restarts and stalls included):
    the mapped times rise strictly, as the device times do, and never slower than the slew."""
    from wheelinsd.io.timeline import MAX_SLEW, HostTimeline

    tl, t, host, out, dev = HostTimeline(0), 0.0, 0, [], []
    for n, spacing, delay in chunks:
        times = [t + spacing * (k + 1) for k in range(n)]
        t = times[-1]
        host = max(host, int((t + delay) * 1e9))
        out += tl.map_times(host, times)
        dev += times
    steps = np.diff(out) / np.diff(dev) if len(out) > 1 else np.ones(1)
    assert np.all(steps >= 1.0 - MAX_SLEW - 1e-9)


def _pair_configs(pair) -> dict[str, FilterConfig]:
    return {s: FilterConfig.from_mapping(dict(pair.installation(s))) for s in SIDES}


def test_merger_fed_in_random_chunks_gives_dual_core_run_bits():
    """Both wheels' samples pushed in chunks of 1-7 in a random interleaving, with the left
    silent for 15 s: the merger's events are `DualCore.run`'s, so the fused track is the same
    to the bit, and every pose due on the 50 Hz grid was published."""
    from wheelinsd.daemon.merger import AxleMerger
    from wheelinsd.daemon.pipeline import PoseSchedule
    from wheelinsd.sim.two_wheels import simulate_pair

    pair = simulate_pair("stop-and-go", seed=0, duration=50.0)
    samples = {s: pair.runs[s].samples() for s in SIDES}
    t = samples["left"][:, 0]
    samples["left"] = samples["left"][(t < 22.0) | (t >= 37.0)]
    whole = DualCore(_pair_configs(pair), AxleConfig(pair.track_width_m), record=True)
    whole.run(samples)
    whole.finish()
    parts = DualCore(_pair_configs(pair), AxleConfig(pair.track_width_m), record=True)
    published: list[float] = []
    merger = AxleMerger(parts, PoseSchedule(50.0).due,
                        lambda: published.append(max(w.core.pose().t_s
                                                     for w in parts.wheels.values())))
    rng = np.random.default_rng(7)
    pos = dict.fromkeys(SIDES, 0)
    while any(pos[s] < len(samples[s]) for s in SIDES):
        side = SIDES[int(rng.integers(2))]
        n = int(rng.integers(1, 8))
        merger.push(side, samples[side][pos[side]:pos[side] + n].tolist())
        pos[side] += n
        merger.finished[side] = pos[side] >= len(samples[side])
        merger.release()
    merger.finished.update(dict.fromkeys(SIDES, True))
    merger.release()
    parts.finish()
    a, b = whole.trajectory(), parts.trajectory()
    for name in ("t_s", "north_m", "east_m", "heading_deg"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert whole.counters == parts.counters and whole.counters["module_rejoined"] == 1
    assert merger.late == {"left": 0, "right": 0} and merger.held() == {"left": 0, "right": 0}
    grid = np.floor(np.concatenate(list(samples.values()))[:, 0] * 50.0 + 1e-6)
    assert len(published) == len(np.unique(grid))


@pytest.mark.parametrize("late", [0, 1, 3, 4, 10, 50])
def test_the_axle_distance_is_the_travelled_one_whatever_the_wheels_epochs(late):
    """The left module starts ``late`` samples after the right, so the wheels' update epochs
    (where a core's distance moves) fall into different published poses: the axle centre's
    distance still follows the simulator's (one live run lost a quarter of it)."""
    from wheelinsd.core.axle_pose import AxlePose
    from wheelinsd.daemon.merger import AxleMerger
    from wheelinsd.daemon.pipeline import PoseSchedule
    from wheelinsd.sim.two_wheels import simulate_pair

    pair = simulate_pair("stop-and-go", seed=1, duration=40.0)
    samples = {s: pair.runs[s].samples() for s in SIDES}
    samples["left"] = samples["left"][late:]
    core = DualCore(_pair_configs(pair), AxleConfig(pair.track_width_m))
    axle = AxlePose(core)
    poses = []
    merger = AxleMerger(core, PoseSchedule(50.0).due, lambda: poses.append(axle.pose()))
    for k in range(0, len(samples["right"]), 20):  # 0.1 s chunks, both modules
        for s in SIDES:
            merger.push(s, samples[s][k:k + 20].tolist())
        merger.release()
    merger.finished.update(dict.fromkeys(SIDES, True))
    merger.release()
    truth = pair.truth
    t = np.array([p.t_s for p in poses])
    got = np.array([p.distance_m for p in poses])
    moved = np.interp(t, truth.t_s, truth.distance_m)
    assert moved[-1] > 15.0
    navigating = np.array([str(p.status) == "navigating" for p in poses])
    start = int(np.argmax(navigating))
    want = moved - moved[start]
    # between its epochs a core's distance is carried with the epoch's wheel speed: behind by
    # a T^2 / 2 while accelerating (6 cm at 0.5 m/s^2 over the 0.5 s interval)
    assert np.all(np.abs(got - want)[navigating] < 0.01 * want[navigating] + 0.1), late


def test_a_module_that_connects_after_the_drive_began_joins_the_live_pose_without_a_jump():
    """The left module's first sample arrives 40 s into the drive (its link connected late):
    the live pose runs on the right wheel, the left aligns at the next standstill and takes
    its state over from the right through the axle, and the published axle centre stays
    within 3 sigma of the truth with no step beyond the speed over the pose interval plus the
    sigma (its stale configured start had pulled the pose 18 m off)."""
    from wheelinsd.core.axle_pose import AxlePose
    from wheelinsd.core.dual import wheel_centre
    from wheelinsd.daemon.merger import AxleMerger
    from wheelinsd.daemon.pipeline import PoseSchedule
    from wheelinsd.sim.two_wheels import simulate_pair

    pair = simulate_pair("stop-and-go", seed=0, duration=80.0)
    truth = pair.truth
    heading = float(truth.heading_deg[0])
    centre = [float(c[0]) for c in (truth.north_m, truth.east_m, truth.down_m)]
    configs = {s: c.replace(initial_heading_deg=heading, initial_position_m=tuple(
        wheel_centre(centre, heading, s, pair.track_width_m)))
        for s, c in _pair_configs(pair).items()}
    samples = {s: pair.runs[s].samples() for s in SIDES}
    samples["left"] = samples["left"][samples["left"][:, 0] >= 40.0]
    core = DualCore(configs, AxleConfig(pair.track_width_m))
    axle = AxlePose(core)
    poses = []
    merger = AxleMerger(core, PoseSchedule(50.0).due, lambda: poses.append(axle.pose()))
    right = samples["right"]
    for k in range(0, len(right), 20):  # 0.1 s chunks; the left's from its first sample on
        merger.push("right", right[k:k + 20].tolist())
        rows = samples["left"]
        rows = rows[(rows[:, 0] >= right[k, 0]) & (rows[:, 0] < right[min(k + 20, len(right) -
                                                                            1), 0])]
        if len(rows):
            merger.push("left", rows.tolist())
        merger.release()
    merger.finished.update(dict.fromkeys(SIDES, True))
    merger.release()
    assert core.counters["constraint_updates"] > 50 and core.counters["constraint_forced"] == 0
    nav = [p for p in poses if str(p.status) != "aligning"]
    t = np.array([p.t_s for p in nav])
    assert t[-1] > 75.0 and str(nav[-1].status) == "navigating"
    north, east = np.array([p.north_m for p in nav]), np.array([p.east_m for p in nav])
    dn = north - np.interp(t, truth.t_s, truth.north_m)
    de = east - np.interp(t, truth.t_s, truth.east_m)
    sn, se = np.array([p.std_north_m for p in nav]), np.array([p.std_east_m for p in nav])
    assert np.all(np.abs(dn) < 3.0 * sn + 0.02) and np.all(np.abs(de) < 3.0 * se + 0.02)
    speed = np.abs([p.speed_mps for p in nav])
    step = np.hypot(np.diff(north), np.diff(east))
    assert np.all(step <= speed[1:] * np.diff(t) + sn[1:] + 0.01)


def _vehicle_toml(tmp_path, silence: str) -> str:
    src = "simpair://stop-and-go/{side}?seed=0&speed=6&duration=46"
    return f"""
[vehicle]
track_width_m = 0.4
# the left's 8 s of silence are 1.3 host seconds at speed 6, less where a loaded machine lets
# the source fall behind and catch up (the default 0.5 s missed it once in a loaded run)
module_timeout_s = 0.2
[filter]
initial_heading_deg = -45.0
[publish]
rate_hz = 50.0
stale_timeout_s = 3600
[record]
dir = "{tmp_path / 'caps'}"
[modules.left]
source = "{src.format(side='left')}&silence={silence}"
name = "rear-left"
[modules.right]
source = "{src.format(side='right')}"
name = "rear-right"
"""


def test_two_modules_live_one_silent_then_back_and_the_recording_replays_the_poses(tmp_path):
    import msgpack

    from wheelinsd.daemon.vehicle import replay_capture
    from wheelinsd.outputs.stream import pose_message
    from wheelinsd.sim.two_wheels import simulate_pair

    path = tmp_path / "vehicle.toml"
    path.write_text(_vehicle_toml(tmp_path, "26:34"))
    daemon = Daemon("--config", str(path))
    collector = Collector(daemon.url)
    collector.wait(lambda c: any(h["source"]["state"] == "finished" for h in c.kind("health")),
                   timeout=90)
    assert daemon.stop(timeout=30, terminate=False) == 0
    time.sleep(0.3)
    collector.close()
    stopped = daemon.wait_event("daemon_stopped")

    from wheelinsd.outputs import stream

    poses = sorted(collector.kind("pose"), key=lambda m: m["seq"])
    health = collector.kind("health")
    final = health[-1]
    for message in (final, poses[-1]):
        stream.check(message)  # the schema's own Structs (health `wheels` since 1.3)
    assert set(final["wheels"]) == {"left", "right"}
    assert final["wheels"]["left"]["module"] == "rear-left"
    assert final["wheels"]["left"]["losses"] >= 1  # (either may also be, while starting)
    assert final["filter_counters"]["module_lost"] >= 1
    assert final["filter_counters"]["module_rejoined"] >= 1
    assert any(h["wheels"]["left"]["lost"] and not h["wheels"]["right"]["lost"] for h in health)

    t = np.array([p["t_dev_s"] for p in poses])
    silent = (t > 28.0) & (t < 34.0)  # the left module silent (its loss lags by max_gap_s)
    assert silent.sum() > 200  # the pose went on from the right wheel
    assert all(p["status"] == "degraded" and "module_lost:left" in p["status_reason"]
               for p in np.array(poses)[silent])
    assert poses[-1]["status"] == "navigating"

    north, east = (np.array([p["pos_ned_m"][i] for p in poses]) for i in (0, 1))
    step = np.hypot(np.diff(north), np.diff(east))
    speed = np.abs([p["speed_mps"] for p in poses])[1:]
    sigma = np.hypot(*np.array([p["std_pos_ned_m"][:2] for p in poses]).T)[1:]
    around = t[1:] > 24.0  # before the loss to past the rejoin
    assert np.all(step[around] <= (speed * np.diff(t) + sigma)[around])

    truth = simulate_pair("stop-and-go", seed=0, duration=46.0).truth
    end = poses[-1]
    i = int(np.searchsorted(truth.t_s, end["t_dev_s"] - poses[0]["t_dev_s"] + truth.t_s[0]))
    i = min(i, len(truth.t_s) - 1)
    err = math.hypot(north[-1] - truth.north_m[i], east[-1] - truth.east_m[i])
    assert err < 3.0 * sigma[-1], (err, sigma[-1])

    # the recording, driven through the same feed offline: the same poses, bit for bit
    (capture,) = sorted((tmp_path / "caps").glob("*.wcap"))
    config = daemon_config.load(path)
    offline = [pose_message(p, k, 0) for k, p in enumerate(replay_capture(capture, config))]
    live = {m["seq"]: m for m in poses}
    assert len(offline) == stopped["poses"] and len(live) > 0.5 * len(offline)  # from subscribing
    for seq, message in live.items():
        want = {k: v for k, v in offline[seq].items() if k != "host_ns"}
        got = {k: message[k] for k in want}
        assert msgpack.packb(got) == msgpack.packb(want), f"pose {seq} differs"

    # `wheelinsd replay` reads the recording on the same timeline: one fused track (the start
    # heading is the config's, not an installation key the capture records)
    out = tmp_path / "replay.csv"
    proc = subprocess.run([sys.executable, "-m", "wheelinsd", "replay", str(capture),
                           "--set", "initial_heading_deg=-45", "--out", str(out)], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    from wheelinsd.io.trajectory_files import read_csv

    track = read_csv(out)
    assert track.t_s[0] == pytest.approx(offline[0]["t_dev_s"], abs=0.03)
    k = np.searchsorted(track.t_s, t[-1]) - 1
    assert math.hypot(track.north_m[k] - north[-1], track.east_m[k] - east[-1]) < 0.5


def test_two_serial_links_on_the_host_clock_follow_the_truth_and_replay_bit_for_bit(tmp_path):
    """Real receive stamps: each pty gets its module's frames at their pace (sim time 17-27 s:
    the end of the standstill, then driving), so the daemon's host timeline, not the
    simulator, puts the two clocks together."""
    import msgpack

    from wheelinsd.daemon.vehicle import replay_capture
    from wheelinsd.outputs.stream import pose_message
    from wheelinsd.sim.transport import HOST_T0_NS
    from wheelinsd.sim.two_wheels import simulate_pair

    pair = simulate_pair("stop-and-go", seed=1, duration=27.0)
    chunks = {}
    for s in SIDES:  # the DeviceInfo the module sends on connecting (its chip axes), then data
        (info, *link) = pair.runs[s].chunks(batch=1)
        data = [(h, d) for h, d in link if 17e9 <= h - HOST_T0_NS < 27e9]
        chunks[s] = [(data[0][0] - 50_000_000, info[1]), *data]
    ptys = {s: Pty(tmp_path / f"tty{s}") for s in SIDES}
    path = tmp_path / "vehicle.toml"
    path.write_text(f"""
[vehicle]
track_width_m = {pair.track_width_m}
[filter]
initial_heading_deg = -45.0
[publish]
stale_timeout_s = 3600
[record]
dir = "{tmp_path / 'caps'}"
""" + "".join(f"""[modules.{s}]
source = "serial://{ptys[s].link}?baud=921600"
""" + "".join(f"{k} = {list(v) if isinstance(v, tuple) else repr(v)}\n"
              for k, v in pair.installation(s).items()).replace("'", '"') for s in SIDES))
    daemon = Daemon("--config", str(path))
    for s in SIDES:
        daemon.wait_event("source_state", state="connected", source=f"serial://{ptys[s].link}")
    collector = Collector(daemon.url)
    collector.wait(lambda c: c.kind("health"))
    writers = [threading.Thread(target=ptys[s].write, args=(chunks[s], 1.0)) for s in SIDES]
    for w in writers:
        w.start()
    for w in writers:
        w.join()
    collector.wait(lambda c: c.kind("pose") and c.kind("pose")[-1]["t_dev_s"]
                   > max(p["t_dev_s"] for p in c.kind("pose")[:1]) + 9.0)
    # The last second of the links is still on its way through the merger (a module's samples
    # wait for the other's, the end for the module timeout): wait until the poses stop.
    seen, quiet_since, give_up = -1, time.monotonic(), time.monotonic() + 30.0
    while time.monotonic() - quiet_since < 1.5 and time.monotonic() < give_up:
        if len(collector.kind("pose")) != seen:
            seen, quiet_since = len(collector.kind("pose")), time.monotonic()
        time.sleep(0.1)
    assert daemon.stop() == 0
    time.sleep(0.3)
    collector.close()
    for pty in ptys.values():
        pty.unplug()

    poses = sorted(collector.kind("pose"), key=lambda m: m["seq"])
    final = collector.kind("health")[-1]
    offsets = {s: final["wheels"][s]["timeline_offset_s"] for s in SIDES}
    # both clocks start at their first sample (17.0 s of simulated time): one offset
    assert abs(offsets["left"] - offsets["right"]) < 0.01, offsets
    assert poses[-1]["status"] == "navigating", poses[-1]["status_reason"]
    t0 = offsets["right"] - 17.0  # host timeline time of simulated time 0
    end = poses[-1]
    i = int(np.searchsorted(pair.truth.t_s, end["t_dev_s"] - t0))
    moved = pair.truth.distance_m[i] - np.interp(17.0, pair.truth.t_s, pair.truth.distance_m)
    assert moved > 5.0
    assert abs(end["distance_m"] - moved) < 0.01 * moved + 0.1, (end["distance_m"], moved)
    err = math.hypot(end["pos_ned_m"][0] - pair.truth.north_m[i],
                     end["pos_ned_m"][1] - pair.truth.east_m[i])
    assert err < 3.0 * math.hypot(*end["std_pos_ned_m"][:2]), err

    (capture,) = sorted((tmp_path / "caps").glob("*.wcap"))
    offline = [pose_message(p, k, 0) for k, p in
               enumerate(replay_capture(capture, daemon_config.load(path)))]
    assert len(poses) > 0.8 * len(offline)
    for message in poses:
        want = {k: v for k, v in offline[message["seq"]].items() if k != "host_ns"}
        assert msgpack.packb({k: message[k] for k in want}) == msgpack.packb(want)
