"""The two-module daemon's outputs beyond poses and health (docs/daemon.md, "Two modules"):

- raw chunks and decoded samples reach the sinks per module: the MCAP file, read with the `mcap`
  reader, holds `/wheelinsd/SIDE/raw` with exactly the bytes and receive stamps the capture
  recorded for that module, and `/wheelinsd/SIDE/imu` with every sample decoded from them, each
  message valid against its channel's JSON schema; a Foxglove viewer (a WebSocket client
  speaking the protocol) sees `/left/imu` and `/right/imu` thinned to `imu_rate_hz`, the same
  samples as the MCAP file's, and the one-module `/imu` withdrawn; a sink written for one module
  (no `device` keyword) gets neither link's data, and is named in a warning;
"""

from __future__ import annotations

import asyncio
import base64
import json
import struct

import numpy as np
import pytest

from wheelinsd.core.dual import SIDES
from wheelinsd.daemon import config as daemon_config
from wheelinsd.outputs import registry
from wheelinsd.outputs.sink import SinkBase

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
    while not sink._channels:
        await asyncio.sleep(0.01)
    websockets = pytest.importorskip("websockets", reason="websockets is not installed")
    channels: dict[int, dict] = {}
    got: dict[str, list] = {}
    withdrawn: set[str] = set()
    by_sub: dict[int, str] = {}
    async with websockets.connect(f"ws://127.0.0.1:{sink.port}",
                                  subprotocols=[SUBPROTOCOL]) as ws:
        while not run.done():
            try:
                data = await asyncio.wait_for(ws.recv(), 0.5)
            except TimeoutError:
                continue
            except websockets.ConnectionClosed:
                break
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


class OneModuleSink(SinkBase):
    """A sink written for the one-module daemon: `raw`/`samples` without `device`."""

    name = "onemodule"
    instances: list[OneModuleSink] = []

    def __init__(self) -> None:
        self.raw_chunks = self.sample_rows = self.poses = 0
        OneModuleSink.instances.append(self)

    @classmethod
    def from_config(cls, table):
        return cls()

    async def start(self, loop):
        pass

    def pose(self, pose, host_ns):
        self.poses += 1

    def samples(self, rows):
        self.sample_rows += len(rows)

    def raw(self, host_ns, data):
        self.raw_chunks += 1

    async def close(self):
        pass

    def describe(self):
        return {}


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
