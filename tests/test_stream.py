"""The pose-stream schema: round trips, versioning rules, and clear refusals of bad datagrams."""

import msgpack
import pytest
from hypothesis import given
from hypothesis import strategies as st

from wheelinsd.core.pose import VehiclePose
from wheelinsd.outputs import stream

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


def make_pose(**over):
    fields = dict(t_s=1.5, north_m=1.0, east_m=-2.0, down_m=0.1, vn=0.5, ve=0.0, vd=0.0,
                  roll_deg=0.2, pitch_deg=-0.1, heading_deg=45.0, speed_mps=0.5,
                  distance_m=3.0, std_north_m=0.01, std_east_m=0.02, std_down_m=0.03,
                  std_vel_mps=0.004, std_heading_deg=0.3, status="navigating", model="velocity")
    fields.update(over)
    return VehiclePose(**fields)


@given(st.tuples(*[finite] * 17), st.integers(0, 2**63 - 1), st.integers(0, 2**63 - 1),
       st.sampled_from(stream.STATUSES), st.sampled_from(["velocity", "displacement", "contact"]))
def test_pose_round_trip(values, seq, host_ns, status, model):
    names = ["t_s", "north_m", "east_m", "down_m", "vn", "ve", "vd", "roll_deg", "pitch_deg",
             "heading_deg", "speed_mps", "distance_m", "std_north_m", "std_east_m",
             "std_down_m", "std_vel_mps", "std_heading_deg"]
    pose = make_pose(**dict(zip(names, values, strict=True)), status=status, model=model)
    message = stream.decode(stream.encode(stream.pose_message(pose, seq, host_ns)))
    assert message["kind"] == "pose" and message["seq"] == seq and message["host_ns"] == host_ns
    assert message["pos_ned_m"] == [pose.north_m, pose.east_m, pose.down_m]
    assert message["vel_ned_mps"] == [pose.vn, pose.ve, pose.vd]
    assert message["std_pos_ned_m"] == [pose.std_north_m, pose.std_east_m, pose.std_down_m]
    assert (message["heading_deg"], message["status"], message["model"]) == (
        pose.heading_deg, status, model)


def health_fields(**over):
    fields = dict(host_ns=1, uptime_s=2.0, source={"state": "connected"}, packet_rate_hz=199.5,
                  nominal_rate_hz=200.0, samples=400, crc_errors=1, bytes_skipped=7, seq_gaps=0,
                  sample_gaps=0, saturations=0, rejected_updates=2, filter_status="navigating",
                  filter_counters={"updates": 4}, recorder={"state": "off"},
                  publisher={"subscribers": 1})
    fields.update(over)
    return fields


def test_health_round_trip():
    message = stream.decode(stream.encode(stream.health_message(health_fields(), 3)))
    assert message["kind"] == "health" and message["seq"] == 3
    assert message["crc_errors"] == 1 and message["source"] == {"state": "connected"}


def test_a_datagram_fits_comfortably():
    assert len(stream.encode(stream.pose_message(make_pose(), 2**40, 2**62))) < 600


def test_unknown_keys_and_a_newer_minor_are_accepted():
    message = stream.pose_message(make_pose(), 1, 2)
    message["schema"] = [stream.SCHEMA[0], stream.SCHEMA[1] + 5]
    message["wheel_slip"] = 0.1
    assert stream.decode(msgpack.packb(message))["wheel_slip"] == 0.1


def test_other_major_is_refused_naming_the_version():
    message = stream.pose_message(make_pose(), 1, 2)
    message["schema"] = [stream.SCHEMA[0] + 1, 0]
    with pytest.raises(stream.StreamError, match="major version 2"):
        stream.decode(msgpack.packb(message))


@pytest.mark.parametrize("key, value, problem", [
    ("pos_ned_m", [1.0, 2.0], "'pos_ned_m'"),
    ("status", "flying", "'status'"),
    ("seq", -1, "'seq'"),
    ("heading_deg", "north", "'heading_deg'"),
])
def test_bad_values_name_the_key(key, value, problem):
    message = stream.pose_message(make_pose(), 1, 2)
    message[key] = value
    with pytest.raises(stream.StreamError, match=problem):
        stream.decode(msgpack.packb(message))


def test_missing_key_is_named():
    message = stream.pose_message(make_pose(), 1, 2)
    del message["distance_m"]
    with pytest.raises(stream.StreamError, match="missing key 'distance_m'"):
        stream.decode(msgpack.packb(message))


def test_encode_refuses_what_decode_would_refuse():
    with pytest.raises(stream.StreamError):
        stream.encode(stream.pose_message(make_pose(status="weird"), 1, 2))


@given(st.binary(max_size=300))
def test_random_bytes_decode_or_raise_stream_error(data):
    try:
        message = stream.decode(data)
    except stream.StreamError as exc:
        assert str(exc)
    else:
        assert isinstance(message, dict) and isinstance(message["kind"], str)


def test_control_messages_round_trip_and_nothing_else_is_control():
    for kind in stream.CONTROL_KINDS:
        assert stream.decode(stream.encode(stream.control_message(kind)))["kind"] == kind
    with pytest.raises(ValueError, match="'start_streaming'"):
        stream.control_message("start_streaming")


def test_json_safe_replaces_non_finite_numbers():
    assert stream.to_json_safe({"a": [float("nan"), 1.0], "b": float("inf")}) == {
        "a": [None, 1.0], "b": None}


def test_pose_says_why_it_is_degraded():
    """Schema 1.1: the pose carries the core's status_reason ("" when not degraded)."""
    pose = make_pose(status="degraded", status_reason="forced_update,rejected_updates")
    message = stream.decode(stream.encode(stream.pose_message(pose, 1, 2)))
    assert message["status_reason"] == "forced_update,rejected_updates"
    assert tuple(message["schema"]) == stream.SCHEMA == (1, 5)
    assert stream.pose_message(make_pose(), 1, 2)["status_reason"] == ""
