"""The two-module daemon's outputs beyond poses and health (docs/daemon.md, "Two modules"):

- raw chunks and decoded samples reach the sinks per module: the MCAP file, read with the `mcap`
  reader, holds `/wheelinsd/SIDE/raw` with exactly the bytes and receive stamps the capture
  recorded for that module, and `/wheelinsd/SIDE/imu` with every sample decoded from them, each
  message valid against its channel's JSON schema; a Foxglove viewer (a WebSocket client
  speaking the protocol) sees `/left/imu` and `/right/imu` thinned to `imu_rate_hz`, the same
  samples as the MCAP file's, and the one-module `/imu` withdrawn; a sink written for one module
  (no `device` keyword) gets neither link's data, and is named in a warning;
- a module's DeviceInfo `imu_sample`: stated before its wheel's first sample is fused, that
  wheel's filter is built with it (the poses are those of a configuration naming it, and the
  recording replays them); stated later and different, it is flagged in health
  `wheels.SIDE` and a warning naming the module and both values, the filter left as it runs; a
  convention set in the configuration stays, with a warning;
- the kernel: the vehicle daemon's wheel cores run the strapdown's Python loop by their own
  choice (`FilterCore(kernel=...)`), the process environment untouched and numba never loaded,
  an explicit `WHEELINSD_KERNEL` still obeyed; a core's choice gives the same bits as the other
  kernel, and an unknown one is refused naming `kernel`.
"""

from __future__ import annotations

import asyncio
import base64
import importlib.util
import json
import os
import struct
import subprocess
import sys

import numpy as np
import pytest
from stream_helpers import frames_while

from wheelinsd.core.dual import SIDES, AxleConfig
from wheelinsd.daemon import config as daemon_config
from wheelinsd.outputs import registry
from wheelinsd.outputs.sink import SinkBase
from wheelinsd.sources.base import Source

mcap_reader = pytest.importorskip("mcap.reader", reason="the [mcap] extra is not installed")
jsonschema = pytest.importorskip("jsonschema", reason="jsonschema (test extra)")

SUBPROTOCOL = "foxglove.sdk.v1"
IMU_RATE_HZ = 20.0


def vehicle_config(tmp_path, speed: float, duration: float = 12.0, **tables) -> dict:
    src = f"simpair://stop-and-go/{{side}}?seed=0&speed={speed:g}&duration={duration:g}"
    return {
        "vehicle": {"track_width_m": 0.4},
        "filter": {"initial_heading_deg": -45.0},
        "publish": {"address": "udp://127.0.0.1:0", "stale_timeout_s": 3600},
        "record": {"dir": str(tmp_path / "caps")},
        "modules": {s: {"source": src.format(side=s), "name": f"rear-{s}"} for s in SIDES},
        **tables,
    }


async def watch_foxglove(pipeline, sink) -> tuple[dict, dict, set]:
    """Run the daemon; a viewer subscribes to every channel advertised, also those advertised
    later, until the run ends. Returns ({topic: channel}, {topic: [message]}, topics withdrawn)."""
    run = asyncio.create_task(pipeline.run())
    deadline = asyncio.get_running_loop().time() + 30.0
    while not sink._channels:
        if run.done():  # it ended before its server was up: say why
            raise AssertionError(f"the daemon ended before serving: {run.result()!r}")
        assert asyncio.get_running_loop().time() < deadline, "the Foxglove server never started"
        await asyncio.sleep(0.01)
    websockets = pytest.importorskip("websockets", reason="websockets is not installed")
    channels: dict[int, dict] = {}
    got: dict[str, list] = {}
    withdrawn: set[str] = set()
    by_sub: dict[int, str] = {}
    async with websockets.connect(f"ws://127.0.0.1:{sink.port}",
                                  subprotocols=[SUBPROTOCOL]) as ws:
        async for data in frames_while(ws, run):
            if isinstance(data, str):
                op = json.loads(data)
                if op["op"] == "advertise":
                    new = [c for c in op["channels"] if c["id"] not in channels]
                    for c in new:
                        channels[c["id"]] = c
                        by_sub[c["id"]] = c["topic"]  # subscription id = channel id
                    if new:
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                            {"id": c["id"], "channelId": c["id"]} for c in new]}))
                elif op["op"] == "unadvertise":
                    withdrawn.update(channels[i]["topic"] for i in op["channelIds"])
                continue
            assert data[0] == 1  # message data
            sub, _log_time = struct.unpack_from("<IQ", data, 1)
            topic = by_sub[sub]
            if channels[sub]["encoding"] == "json":
                got.setdefault(topic, []).append(json.loads(data[13:]))
    assert await run == 0
    return {c["topic"]: c for c in channels.values()}, got, withdrawn


@pytest.fixture(scope="module")
def vehicle_run(tmp_path_factory):
    """Both modules of the simulated vehicle (12 s at 4x real time) into the recorder, an
    `[mcap]` sink and a `[foxglove]` server watched by a viewer."""
    pytest.importorskip("foxglove", reason="foxglove-sdk is not installed (extra [foxglove])")
    from wheelinsd.daemon.vehicle import VehiclePipeline

    tmp_path = tmp_path_factory.mktemp("vehicle")
    config = daemon_config.from_mapping(vehicle_config(
        tmp_path, speed=4.0, mcap={"directory": str(tmp_path / "mcap")},
        foxglove={"address": "127.0.0.1:0", "imu_rate_hz": IMU_RATE_HZ}))
    pipeline = VehiclePipeline(config)
    sink = next(s for s in pipeline.sinks if s.name == "foxglove")
    channels, got, withdrawn = asyncio.run(watch_foxglove(pipeline, sink))
    (capture,) = sorted((tmp_path / "caps").glob("*.wcap"))
    (mcap_file,) = sorted((tmp_path / "mcap").glob("*.mcap"))
    return pipeline, capture, mcap_file, (channels, got, withdrawn)


def read_mcap(path) -> tuple[dict[str, list], dict[str, dict]]:
    """{topic: [(log_time, message)]} and {topic: channel metadata}, every message checked
    against its channel's JSON schema."""
    by_topic: dict[str, list] = {}
    with open(path, "rb") as fh:
        reader = mcap_reader.make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None, f"{path} is not finished"
        meta = {c.topic: dict(c.metadata) for c in summary.channels.values()}
        validators: dict[str, object] = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
            if channel.topic not in validators:
                validators[channel.topic] = jsonschema.Draft7Validator(json.loads(schema.data))
            obj = json.loads(message.data)
            validators[channel.topic].validate(obj)
            by_topic.setdefault(channel.topic, []).append((message.log_time, obj))
    return by_topic, meta


def capture_modules(capture) -> tuple[dict[str, list], dict[str, np.ndarray]]:
    """Per side the capture's (host_ns, chunk) records and the samples decoded from them."""
    from wheelinsd.daemon.vehicle import replay_records
    from wheelinsd.ingest import Ingest

    records: dict[str, list] = {s: [] for s in SIDES}
    for side, host_ns, data in replay_records(capture):
        records[side].append((host_ns, data))
    decoded = {}
    for side in SIDES:
        ingest = Ingest()
        rows = [r for _, data in records[side] for r in ingest.feed_rows(data)]
        rows += ingest.flush().tolist()
        decoded[side] = np.array(rows)
    return records, decoded


def test_the_mcap_file_holds_each_modules_raw_bytes_as_the_capture_recorded_them(vehicle_run):
    _, capture, mcap_file, _ = vehicle_run
    topics, meta = read_mcap(mcap_file)
    records, _ = capture_modules(capture)
    # a vehicle has no one-module link channels: each module's are its own
    assert "/wheelinsd/raw" not in meta and "/wheelinsd/imu" not in meta
    for side in SIDES:
        raw = topics[f"/wheelinsd/{side}/raw"]
        assert meta[f"/wheelinsd/{side}/raw"] == {"device": side}
        assert len(records[side]) > 100
        assert [m["host_ns"] for _, m in raw] == [h for h, _ in records[side]]
        got = b"".join(base64.b64decode(m["data"]) for _, m in raw)
        assert got == b"".join(d for _, d in records[side])
    # the two links differ (independent chip errors): nothing was sent to both channels
    assert topics["/wheelinsd/left/raw"][0][1] != topics["/wheelinsd/right/raw"][0][1]


def test_the_mcap_file_holds_each_modules_samples_on_the_vehicle_timeline(vehicle_run):
    _, capture, mcap_file, _ = vehicle_run
    topics, meta = read_mcap(mcap_file)
    _, decoded = capture_modules(capture)
    poses = np.array([m["t_s"] for _, m in topics["/wheelinsd/state"]])
    for side in SIDES:
        imu = [m for _, m in topics[f"/wheelinsd/{side}/imu"]]
        assert meta[f"/wheelinsd/{side}/imu"] == {"device": side}
        assert {m["frame_id"] for m in imu} == {f"imu_{side}"}
        values = np.array([[*m["angular_velocity"].values(), *m["linear_acceleration"].values()]
                           for m in imu])
        want = decoded[side]
        assert len(values) == len(want) > 1000
        assert np.array_equal(values, want[:, 1:])  # every sample, in SI units, in order
        t = np.array([m["t_dev_s"] for m in imu])
        assert np.all(np.diff(t) > 0)
        # the timeline's time (the poses'), not the module's own clock, which starts at 0
        assert np.all(np.abs(np.diff(t) - np.diff(want[:, 0])) < 1e-3)
        assert t[0] <= poses[0] + 0.05 and t[-1] >= poses[-1] - 0.05
        assert want[0, 0] == pytest.approx(0.0, abs=0.05) and abs(t[0] - want[0, 0]) > 0.01


def test_a_foxglove_viewer_sees_each_modules_thinned_samples(vehicle_run):
    _, _, mcap_file, (channels, got, withdrawn) = vehicle_run
    topics, _ = read_mcap(mcap_file)
    assert "/imu" in withdrawn  # the one-module channel does not stay empty
    for side in SIDES:
        channel = channels[f"/{side}/imu"]
        assert (channel["encoding"], channel["schemaName"]) == ("json", "wheelinsd.ImuSample")
        seen = got[f"/{side}/imu"]
        assert len(seen) > 30
        t = np.array([m["t_dev_s"] for m in seen])
        steps = np.diff(t)
        assert np.all((steps >= 0.9 / IMU_RATE_HZ) & (steps <= 1.1 / IMU_RATE_HZ))
        # the same samples as the MCAP file's, by their time
        by_t = {m["t_dev_s"]: m for _, m in topics[f"/wheelinsd/{side}/imu"]}
        for m in seen:
            twin = by_t[m["t_dev_s"]]
            assert m["gyro_radps"] == list(twin["angular_velocity"].values())
            assert m["accel_mps2"] == list(twin["linear_acceleration"].values())


class _TestSink(SinkBase):
    """What a sink for these tests needs beside what it keeps: made from any table, nothing
    to start, close or describe."""

    @classmethod
    def from_config(cls, table):
        return cls()

    async def start(self, loop):
        pass

    async def close(self):
        pass

    def describe(self):
        return {}


class OneModuleSink(_TestSink):
    """A sink written for the one-module daemon: `raw`/`samples` without `device`."""

    name = "onemodule"
    instances: list[OneModuleSink] = []

    def __init__(self) -> None:
        self.raw_chunks = self.sample_rows = self.poses = 0
        OneModuleSink.instances.append(self)

    def pose(self, pose, host_ns):
        self.poses += 1

    def samples(self, rows):
        self.sample_rows += len(rows)

    def raw(self, host_ns, data):
        self.raw_chunks += 1


class ModulesSink(OneModuleSink):
    """A sink that takes the `device` keyword: it gets both modules' data, by side."""

    name = "bymodule"

    def __init__(self) -> None:
        super().__init__()
        self.by_device: dict[str | None, list[int]] = {}

    def samples(self, rows, device=None):
        self.by_device.setdefault(device, [0, 0])[1] += len(rows)

    def raw(self, host_ns, data, device=None):
        self.by_device.setdefault(device, [0, 0])[0] += len(data)


@pytest.fixture
def toy_sinks():
    OneModuleSink.instances.clear()
    registry.register(OneModuleSink)
    registry.register(ModulesSink)
    yield
    registry.unregister("onemodule")
    registry.unregister("bymodule")


def test_a_sink_without_device_gets_no_modules_data_and_is_named(tmp_path, toy_sinks):
    from structlog.testing import capture_logs

    from wheelinsd.daemon.vehicle import VehiclePipeline

    config = daemon_config.from_mapping(vehicle_config(tmp_path, speed=0.0, duration=6.0,
                                                       onemodule={}, bymodule={}))
    with capture_logs() as logs:
        pipeline = VehiclePipeline(config)
        assert asyncio.run(pipeline.run()) == 0
    one, both = OneModuleSink.instances
    assert isinstance(both, ModulesSink) and not isinstance(one, ModulesSink)
    assert one.poses == both.poses > 100  # poses reach every sink
    assert one.raw_chunks == one.sample_rows == 0  # two links' data never mixed into one
    warned = {(e["sink"], e["method"]) for e in logs if e["event"] == "sink_without_devices"}
    assert warned == {("onemodule", "raw"), ("onemodule", "samples")}
    records, decoded = capture_modules(next((tmp_path / "caps").glob("*.wcap")))
    assert set(both.by_device) == set(SIDES)
    for side in SIDES:
        assert both.by_device[side] == [sum(len(d) for _, d in records[side]),
                                        len(decoded[side])]
    assert pipeline.sink_errors == {"publish": 0, "onemodule": 0, "bymodule": 0}


# -- a module's sample convention (DeviceInfo `imu_sample`) ------------------------------------


class _Conductor:
    """Hands the chunks of both modules out in their host order, one at a time."""

    def __init__(self, merged: list[tuple[str, int, bytes]]) -> None:
        self.merged = merged
        self.pos = 0


class ListSource(Source):
    """One module's link: its chunks of a `_Conductor`, each handled before the next goes out
    (so the vehicle daemon sees both links in the order of their receive stamps)."""

    kind = "list"
    finite = True

    def __init__(self, side: str, conductor: _Conductor) -> None:
        super().__init__(f"list://{side}")
        self.side, self.conductor = side, conductor

    async def chunks(self):
        self._set_state("connected")
        c = self.conductor
        while True:
            while c.pos < len(c.merged) and c.merged[c.pos][0] != self.side:
                await asyncio.sleep(0)
            if c.pos >= len(c.merged):
                break
            _, host_ns, data = c.merged[c.pos]
            self.bytes_in += len(data)
            yield host_ns, data  # the pipeline handles it before this resumes
            c.pos += 1
        self._set_state("finished")


class PoseSink(_TestSink):
    """Keeps every pose the daemon publishes."""

    name = "keepposes"
    last: PoseSink | None = None

    def __init__(self) -> None:
        self.poses: list[dict] = []
        PoseSink.last = self

    def pose(self, pose, host_ns):
        self.poses.append(pose.as_dict())


@pytest.fixture(scope="module")
def mean_pair():
    """Both modules sampling interval means, each stating it in its DeviceInfo (the first
    chunk of its link); 20 s of stop-and-go (standstill, then driving)."""
    from wheelinsd.sim.two_wheels import simulate_pair

    pair = simulate_pair("stop-and-go", seed=1, duration=20.0, imu_sample="mean")
    return pair, {s: list(pair.runs[s].chunks(batch=4)) for s in SIDES}


def _module_toml(pair, side: str, **keys) -> dict:
    """A module on a serial link (no installation of its own) with the simulator's mounting;
    its `imu_sample` only if ``keys`` give it."""
    table = {k: list(v) if isinstance(v, tuple) else v
             for k, v in pair.installation(side).items() if k != "imu_sample"}
    return {"source": f"serial:///dev/wheel-{side}?baud=921600", "name": f"rear-{side}",
            **table, **keys}


def run_vehicle(tmp_path, pair, chunks, **module_keys):
    """The daemon over both links (chunks in host order) with a recorder; returns the
    pipeline, its config, its poses and its log events."""
    merged = sorted(((s, h, d) for s in SIDES for h, d in chunks[s]), key=lambda r: r[1])
    conductor = _Conductor(merged)
    registry.register(PoseSink)
    try:
        return _run_vehicle(conductor, pair, tmp_path, module_keys)
    finally:
        registry.unregister("keepposes")


def _run_vehicle(conductor, pair, tmp_path, module_keys):
    from structlog.testing import capture_logs

    from wheelinsd.daemon.vehicle import VehiclePipeline

    config = daemon_config.from_mapping({
        "vehicle": {"track_width_m": pair.track_width_m},
        "filter": {"initial_heading_deg": float(pair.truth.heading_deg[0])},
        "publish": {"address": "udp://127.0.0.1:0", "stale_timeout_s": 3600},
        "record": {"dir": str(tmp_path / "caps")},
        "keepposes": {},
        "modules": {s: _module_toml(pair, s, **module_keys.get(s, {})) for s in SIDES}})
    with capture_logs() as logs:
        pipeline = VehiclePipeline(config, sources={s: ListSource(s, conductor) for s in SIDES})
        assert asyncio.run(pipeline.run()) == 0
    assert PoseSink.last is not None and pipeline.pipeline_errors == 0
    return pipeline, config, PoseSink.last.poses, logs


def offline_poses(pair, chunks, imu_sample: str, epoch_ns: int) -> list[dict]:
    """The poses of a feed whose modules are configured with ``imu_sample`` (DeviceInfo not
    consulted), over the same chunks in the same order."""
    from wheelinsd.core.config import FilterConfig
    from wheelinsd.daemon.vehicle import VehicleFeed
    from wheelinsd.daemon.vehicle import wheel_centre as centre

    heading = float(pair.truth.heading_deg[0])
    configs = {s: FilterConfig.from_mapping({
        **dict(pair.installation(s)), "imu_sample": imu_sample, "initial_heading_deg": heading,
        "initial_position_m": centre((0.0, 0.0, 0.0), heading, s, pair.track_width_m)})
        for s in SIDES}
    poses: list[dict] = []
    feed = VehicleFeed(configs, AxleConfig(pair.track_width_m), epoch_ns, 50.0, 0.5,
                       lambda: poses.append(feed.pose().as_dict()))
    for side, host_ns, data in sorted(((s, h, d) for s in SIDES for h, d in chunks[s]),
                                      key=lambda r: r[1]):
        feed.handle(side, host_ns, data)
    for side in SIDES:
        feed.finish(side)
    return poses


def _same(a: list[dict], b: list[dict]) -> bool:
    keys = ("t_s", "north_m", "east_m", "heading_deg", "status")
    return len(a) == len(b) and all(
        [x[k] for k in keys] == [y[k] for k in keys] for x, y in zip(a, b, strict=True))


def test_a_convention_stated_on_connecting_builds_the_wheels_filter_with_it(tmp_path,
                                                                           mean_pair):
    from wheelinsd.daemon.vehicle import replay_capture

    pair, chunks = mean_pair
    pipeline, config, poses, logs = run_vehicle(tmp_path, pair, chunks)
    taken = {e["module"]: e["imu_sample"] for e in logs
             if e["event"] == "imu_sample_from_device"}
    assert taken == {"rear-left": "mean", "rear-right": "mean"}
    wheels = pipeline.last_health["wheels"]
    for side in SIDES:
        assert (wheels[side]["imu_sample"], wheels[side]["imu_sample_device"],
                wheels[side]["imu_sample_conflict"]) == ("mean", "mean", False)
    assert poses[-1]["status"] == "navigating" and len(poses) > 500
    # the poses of a vehicle configured for interval means, not those of point samples
    assert _same(poses, offline_poses(pair, chunks, "mean", pipeline.epoch_ns))
    assert not _same(poses, offline_poses(pair, chunks, "point", pipeline.epoch_ns))
    # the recording holds the DeviceInfo: its replay takes it the same way
    (capture,) = sorted((tmp_path / "caps").glob("*.wcap"))
    replayed = [p.as_dict() for p in replay_capture(capture, config)]
    assert _same(poses, replayed)


def test_a_convention_stated_after_the_wheel_was_fed_is_flagged_not_taken(tmp_path, mean_pair):
    pair, chunks = mean_pair
    info, *link = chunks["left"]
    late = {**chunks, "left": link[:150] + [(link[150][0], info[1])] + link[150:]}  # after 3 s
    pipeline, _, poses, logs = run_vehicle(tmp_path, pair, late)
    wheels = pipeline.last_health["wheels"]
    assert (wheels["left"]["imu_sample"], wheels["left"]["imu_sample_device"],
            wheels["left"]["imu_sample_conflict"]) == ("point", "mean", True)
    assert (wheels["right"]["imu_sample"], wheels["right"]["imu_sample_conflict"]) == (
        "mean", False)
    (warning,) = [e for e in logs if e["event"] == "imu_sample_late"]
    assert (warning["module"], warning["device"], warning["running"]) == (
        "rear-left", "mean", "point")
    assert "rear-left" in warning["problem"] and "'mean'" in warning["problem"]
    assert warning["log_level"] == "warning" and warning["samples_fed"] > 0
    assert [e["module"] for e in logs if e["event"] == "imu_sample_from_device"] == [
        "rear-right"]
    assert len(poses) > 500  # the vehicle goes on

    # a convention the configuration sets stays (the user overrules the firmware), warned
    pipeline, _, _, logs = run_vehicle(tmp_path / "set", pair, chunks,
                                       left={"imu_sample": "point"})
    wheels = pipeline.last_health["wheels"]
    assert (wheels["left"]["imu_sample"], wheels["left"]["imu_sample_device"],
            wheels["left"]["imu_sample_conflict"]) == ("point", "mean", False)
    assert any(e["event"] == "imu_sample_mismatch" and e["module"] == "rear-left"
               and e["configured"] == "point" for e in logs)


# -- the wheel cores' kernel --------------------------------------------------------------------

_KERNEL_PROBE = """
import json, os, sys
from wheelinsd.core import kernels
from wheelinsd.core.core import FilterCore
from wheelinsd.daemon import config as daemon_config
from wheelinsd.daemon.vehicle import VehiclePipeline
from wheelinsd.sim.two_wheels import simulate_pair

before = dict(os.environ)
config = daemon_config.load(sys.argv[1])
pipeline = VehiclePipeline(config)
pair = simulate_pair("stop-and-go", seed=0, duration=14.0)
chunks = sorted(((s, h, d) for s in ("left", "right") for h, d in pair.runs[s].chunks(batch=4)),
                key=lambda r: r[1])
for side, host_ns, data in chunks:
    pipeline.feed.handle(side, host_ns, data)
print(json.dumps({
    "env_unchanged": dict(os.environ) == before,
    "cores": [w.core.kernel for w in pipeline.feed.core.wheels.values()],
    "navigating": [str(w.core.status) for w in pipeline.feed.core.wheels.values()],
    "numba_loaded": "numba" in sys.modules,
    "other_core": FilterCore().kernel,
    "process_choice": kernels.choice(),
}))
"""


def _probe(env_kernel: str | None) -> dict:
    from test_daemon_e2e import ROOT

    env = {k: v for k, v in os.environ.items() if k != "WHEELINSD_KERNEL"}
    if env_kernel is not None:
        env["WHEELINSD_KERNEL"] = env_kernel
    done = subprocess.run([sys.executable, "-c", _KERNEL_PROBE,
                           str(ROOT / "configs" / "two-wheels.toml")], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_the_vehicle_daemon_picks_its_cores_kernel_and_changes_no_environment():
    got = _probe(None)
    assert got["env_unchanged"]  # no WHEELINSD_KERNEL set behind the user's back
    assert got["cores"] == ["python", "python"]
    assert "navigating" in got["navigating"]  # the cores ran (not just were built)
    assert not got["numba_loaded"]
    # nothing else in the process is changed: another core follows the variable (auto)
    assert got["other_core"] is None and got["process_choice"] == "auto"
    if importlib.util.find_spec("numba") is not None:  # the user's explicit choice stands
        assert _probe("numba")["cores"] == [None, None]


needs_numba = pytest.mark.skipif(importlib.util.find_spec("numba") is None,
                                 reason="numba is not installed (the [fast] extra)")


@needs_numba
def test_a_cores_own_kernel_gives_the_same_bits_as_the_other(monkeypatch):
    """`DualCore.run` (whole arrays: the compiled kernel takes its blocks) with the Python loop
    chosen per core, and with numba chosen per core, the variable saying the opposite."""
    from wheelinsd.core.config import FilterConfig
    from wheelinsd.core.dual import AxleConfig, DualCore
    from wheelinsd.sim.two_wheels import simulate_pair

    pair = simulate_pair("stop-and-go", seed=0, duration=40.0)
    samples = {s: pair.runs[s].samples() for s in SIDES}
    configs = {s: FilterConfig.from_mapping(dict(pair.installation(s))) for s in SIDES}
    runs = {}
    for kernel, env in (("python", "numba"), ("numba", "python")):
        monkeypatch.setenv("WHEELINSD_KERNEL", env)
        dual = DualCore(configs, AxleConfig(pair.track_width_m), record=True, kernel=kernel)
        dual.run(samples)
        dual.finish()
        runs[kernel] = dual
    from wheelinsd.core import kernels

    assert kernels.enabled("numba") and not kernels.enabled("python")  # two paths were taken
    assert {w.core.kernel for w in runs["numba"].wheels.values()} == {"numba"}
    a, b = (runs[k].trajectory().as_array() for k in ("python", "numba"))
    assert len(a) > 1000 and np.array_equal(a, b, equal_nan=True)
    assert runs["python"].counters == runs["numba"].counters
    for side in SIDES:
        assert np.array_equal(runs["python"].wheels[side].core.ekf.P,
                              runs["numba"].wheels[side].core.ekf.P)


def test_an_unknown_kernel_is_refused_naming_it():
    from wheelinsd.core.core import FilterCore
    from wheelinsd.errors import ConfigError

    with pytest.raises(ConfigError) as err:
        FilterCore(kernel="fortran")
    assert err.value.key == "kernel" and "fortran" in str(err.value)
