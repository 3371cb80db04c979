"""The Foxglove sink, seen by a real WebSocket client speaking the Foxglove protocol: connect,
read serverInfo and advertise, subscribe, decode the protobuf and JSON messages with the schemas
the server advertised, and compare them with the UDP stream of the same run."""

from __future__ import annotations

import asyncio
import base64
import json
import math
import struct

import pytest

pytest.importorskip("foxglove", reason="foxglove-sdk is not installed (extra [foxglove])")
websockets = pytest.importorskip("websockets", reason="websockets is not installed")
pytest.importorskip("google.protobuf", reason="protobuf is not installed (extra [test])")

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory  # noqa: E402
from stream_helpers import frames_while  # noqa: E402

from wheelinsd.client import Client  # noqa: E402
from wheelinsd.daemon import config as daemon_config  # noqa: E402
from wheelinsd.daemon.pipeline import Pipeline  # noqa: E402
from wheelinsd.errors import ConfigError  # noqa: E402
from wheelinsd.outputs import foxglove as fox  # noqa: E402

ORIGIN = (47.3769, 8.5417, 408.0)
SUBPROTOCOL = "foxglove.sdk.v1"
EARTH_RADIUS_M = 6_371_000.0


def protobuf_class(channel: dict):
    """The message class for an advertised protobuf channel, from its FileDescriptorSet."""
    files = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for file in files.file:
        pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))


async def until(predicate, timeout: float = 10.0) -> None:
    deadline = asyncio.get_running_loop().time() + timeout
    while not predicate():
        assert asyncio.get_running_loop().time() < deadline, "condition not reached"
        await asyncio.sleep(0.01)


async def watch(pipeline: Pipeline, topics: list[str]):
    """Run the daemon; meanwhile read the Foxglove server and the UDP stream until it ends."""
    run = asyncio.create_task(pipeline.run())
    sink = pipeline.sinks[1]
    assert isinstance(sink, fox.FoxgloveSink)
    await until(lambda: sink._channels)
    udp: list[dict] = []

    async def read_udp():
        host, port = pipeline.publisher.address
        with Client(f"udp://{host}:{port}", kinds=["pose"]) as client:
            async for message in client.aiter():
                udp.append(message)

    reader = asyncio.create_task(read_udp())
    got: dict[str, list] = {topic: [] for topic in topics}
    async with websockets.connect(f"ws://127.0.0.1:{sink.port}",
                                  subprotocols=[SUBPROTOCOL]) as ws:
        assert ws.subprotocol == SUBPROTOCOL
        info = json.loads(await ws.recv())
        assert info["op"] == "serverInfo" and info["name"] == "wheelinsd"
        advertise = json.loads(await ws.recv())
        assert advertise["op"] == "advertise"
        channels = {c["topic"]: c for c in advertise["channels"]}
        subscriptions = {k: channels[topic] for k, topic in enumerate(topics, start=1)}
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": k, "channelId": c["id"]} for k, c in subscriptions.items()]}))
        decoders = {k: protobuf_class(c) if c["encoding"] == "protobuf" else None
                    for k, c in subscriptions.items()}
        async for data in frames_while(ws, run):
            if isinstance(data, str):
                continue
            assert data[0] == 1  # message data
            sub, log_time = struct.unpack_from("<IQ", data, 1)
            payload = data[13:]
            decoder = decoders[sub]
            message = decoder.FromString(payload) if decoder else json.loads(payload)
            got[subscriptions[sub]["topic"]].append((log_time, message))
    assert await run == 0
    reader.cancel()
    await asyncio.gather(reader, return_exceptions=True)
    return channels, got, udp


@pytest.fixture(scope="module")
def seen():
    config = daemon_config.from_mapping({
        "source": {"uri": "sim://loops?seed=0&duration=10&speed=4"},
        "publish": {"address": "udp://127.0.0.1:0"},
        "foxglove": {"address": "127.0.0.1:0", "origin": list(ORIGIN), "imu_rate_hz": 20},
        "filter": {"initial_heading_deg": 30.0},  # sim://loops starts heading 30 deg: /fix
    })
    pipeline = Pipeline(config)
    channels, got, udp = asyncio.run(watch(pipeline, ["/pose", "/tf", "/fix", "/health",
                                                      "/imu"]))
    return pipeline, channels, got, udp


def test_the_server_advertises_foxglove_schemas(seen):
    _, channels, _, _ = seen
    assert {t: (c["encoding"], c["schemaName"]) for t, c in channels.items()} == {
        "/pose": ("protobuf", "foxglove.PoseInFrame"),
        "/tf": ("protobuf", "foxglove.FrameTransform"),
        "/fix": ("protobuf", "foxglove.LocationFix"),
        "/health": ("json", "wheelinsd.Health"),
        "/imu": ("json", "wheelinsd.ImuSample"),
    }
    schema = json.loads(channels["/health"]["schema"])
    assert schema["type"] == "object" and "outputs" in schema["properties"]


def test_poses_are_the_udp_streams_positions_in_east_north_up(seen):
    _, _, got, udp = seen
    by_time = {m["host_ns"]: m for m in udp}
    matched = 0
    for log_time, pose in got["/pose"]:
        stamp = pose.timestamp.seconds * 10**9 + pose.timestamp.nanos
        assert stamp == log_time and pose.frame_id == "world"
        twin = by_time.get(stamp)
        if twin is None:
            continue
        north, east, down = twin["pos_ned_m"]
        p = pose.pose.position
        assert (p.x, p.y, p.z) == (east, north, -down)
        q = pose.pose.orientation
        yaw = math.degrees(math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y**2 + q.z**2)))
        assert (90.0 - yaw - twin["heading_deg"] + 180.0) % 360.0 - 180.0 == pytest.approx(
            0.0, abs=1e-9)
        matched += 1
    assert matched > 50


def test_the_transform_and_the_fix_follow_the_pose(seen):
    _, _, got, _ = seen
    poses = {t: m.pose.position for t, m in got["/pose"]}
    for log_time, tf in got["/tf"]:
        assert (tf.parent_frame_id, tf.child_frame_id) == ("world", "vehicle")
        p = poses.get(log_time)
        if p is not None:
            assert (tf.translation.x, tf.translation.y) == (p.x, p.y)
    assert len(got["/fix"]) > 50
    lat0, lon0, _ = ORIGIN
    for log_time, fix in got["/fix"]:
        p = poses.get(log_time)
        if p is None:
            continue
        # a sphere's small-offset approximation, independent of pymap3d: within 1 cm here
        north = math.radians(fix.latitude - lat0) * EARTH_RADIUS_M
        east = math.radians(fix.longitude - lon0) * EARTH_RADIUS_M * math.cos(math.radians(lat0))
        assert abs(north - p.y) < 0.01 * max(1.0, abs(p.y)) + 0.01
        assert abs(east - p.x) < 0.01 * max(1.0, abs(p.x)) + 0.01
        assert fix.position_covariance_type == 1  # approximated: no cross terms with up
        assert fix.position_covariance[0] > 0 and fix.position_covariance[8] > 0


def test_health_and_thinned_imu_samples_arrive(seen):
    pipeline, _, got, _ = seen
    health = [m for _, m in got["/health"]]
    assert health and health[-1]["kind"] == "health"
    assert health[-1]["outputs"]["foxglove"]["address"].startswith("ws://127.0.0.1:")
    imu = [m for _, m in got["/imu"]]
    steps = [b["t_dev_s"] - a["t_dev_s"] for a, b in zip(imu, imu[1:], strict=False)]
    assert len(imu) > 20 and all(0.045 <= s <= 0.055 for s in steps)  # 20 Hz of 200 Hz
    assert len(imu[0]["gyro_radps"]) == 3 and len(imu[0]["accel_mps2"]) == 3
    described = pipeline.describe_outputs()["foxglove"]
    assert described["logged"]["/pose"] == pipeline.pose_seq and described["errors"] == 0


def test_the_foxglove_table_is_checked():
    for table, key in [({"address": "nohost"}, "foxglove.address"),
                       ({"origin": [91, 0, 0]}, "foxglove.origin"),
                       ({"imu_rate_hz": -1}, "foxglove.imu_rate_hz"),
                       ({"colour": "red"}, "foxglove.colour")]:
        with pytest.raises(ConfigError, match=f"'{key}'"):
            fox.FoxgloveSink.from_config(table)
    assert fox.FoxgloveSink.from_config({}).address == "ws://127.0.0.1:8765"


def test_run_foxglove_flag_defaults_to_loopback_8765():
    from wheelinsd.cli import build_parser

    args = build_parser().parse_args(["run", "--foxglove"])
    assert args.foxglove == "127.0.0.1:8765"


def test_run_foxglove_on_a_taken_port_exits_2_naming_the_address():
    import socket
    import subprocess
    import sys

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        done = subprocess.run(
            [sys.executable, "-m", "wheelinsd", "run", "--source", "sim://loops?duration=1",
             "--no-record", "--publish", "udp://127.0.0.1:0", "--foxglove",
             f"127.0.0.1:{port}"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert f"foxglove address ws://127.0.0.1:{port}" in done.stderr
    assert "Traceback" not in done.stderr
