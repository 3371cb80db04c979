"""Source URIs: what the daemon accepts, and one-line refusals naming the bad part."""

import math
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from wheelinsd.errors import UserError
from wheelinsd.sources import params as source_params
from wheelinsd.sources import registry
from wheelinsd.sources.uri import parse_source_uri


def test_serial_uri_with_baud():
    spec = parse_source_uri("serial:///dev/ttyUSB0?baud=115200")
    assert (spec.kind, spec.target, spec.params["baud"]) == ("serial", "/dev/ttyUSB0", 115200)
    assert not spec.finite


def test_serial_default_baud_and_ble_target():
    assert parse_source_uri("serial:///dev/ttyACM1").params["baud"] == 921600
    spec = parse_source_uri("ble://AA:BB:CC:DD:EE:FF")
    assert (spec.kind, spec.target) == ("ble", "AA:BB:CC:DD:EE:FF")
    assert parse_source_uri("ble://WheelIMU-01").target == "WheelIMU-01"


def test_replay_relative_and_absolute_paths_and_speed():
    assert parse_source_uri("replay://data/run.wcap?speed=0").target == "data/run.wcap"
    spec = parse_source_uri("replay:///tmp/run.wcap")
    assert (spec.target, spec.params["speed"], spec.finite) == ("/tmp/run.wcap", 1.0, True)


def test_sim_with_seed():
    spec = parse_source_uri("sim://loops?seed=7&speed=0&duration=12.5")
    assert (spec.target, spec.params["seed"], spec.params["speed"],
            spec.params["duration"]) == ("loops", 7, 0.0, 12.5)


@pytest.mark.parametrize("uri, named", [
    ("tcp://host:1", "'tcp'"),
    ("/dev/ttyUSB0", "SCHEME://TARGET"),
    ("serial://", "device path"),
    ("serial:///dev/ttyUSB0?baud=fast", "baud='fast'"),
    ("serial:///dev/ttyUSB0?baud=0", "baud=0"),
    ("serial:///dev/ttyUSB0?parity=E", "'parity'"),
    ("replay://x.wcap?speed=-1", "speed=-1.0"),
    ("replay://x.wcap?speed=inf", "speed=inf"),
    ("sim://loops?seed=1.5", "seed='1.5'"),
    ("sim://loops?duration=0", "duration=0.0"),
    ("ble://", "device name or address"),
    ("sim://loops?seed=-1", "seed=-1"),
    ("sim://loops?chips=9", "chips=9"),
    ("sim://loops?batch=256", "batch=256"),
    ("sim://loops?duration=1e300", "duration=1e+300"),
    ("replay://x.wcap?speed=1e-300", "speed=1e-300"),
    ("replay://x.wcap?byte_rate=nan", "byte_rate=nan"),
    ("ble://x?timeout=1e9", "timeout=1000000000.0"),
    ("serial:///dev/ttyUSB0?baud=99999999999", "baud=99999999999"),
    ("sim://loops?seed=1&seed=2", "'seed' given twice"),
    ("ble://[zz]", "'zz' does not appear"),
    ("serial://[::1", "Invalid IPv6 URL"),
])
def test_bad_uris_are_refused_naming_the_part(uri, named):
    with pytest.raises(UserError) as err:
        parse_source_uri(uri)
    assert named in str(err.value)
    assert uri in str(err.value)


@given(st.text(max_size=60))
def test_any_text_parses_or_is_a_user_error(text):
    try:
        spec = parse_source_uri(text)
    except UserError as exc:
        assert str(exc)
    else:
        assert spec.kind in ("serial", "ble", "replay", "sim") and spec.target


@given(st.sampled_from(["serial", "ble", "replay", "sim"]),
       st.text(st.sampled_from(list("[]:/?=&%.@0129az-")), max_size=30) | st.text(max_size=30))
def test_any_text_after_a_scheme_parses_or_is_a_user_error(scheme, text):
    test_any_text_parses_or_is_a_user_error.hypothesis.inner_test(f"{scheme}://{text}")


@given(st.integers(50, 20_000_000), st.sampled_from(["/dev/ttyUSB0", "/dev/serial/by-id/x-if00"]))
def test_serial_round_trip(baud, path):
    spec = parse_source_uri(f"serial://{path}?baud={baud}")
    assert spec.target == path and spec.params["baud"] == baud


def _uri(scheme, query):
    target = {"serial": "/dev/ttyUSB0", "ble": "x", "replay": "x.wcap", "sim": "loops",
              "simpair": "loops/left"}[scheme]
    return f"{scheme}://{target}?{query}"


BOUNDED = [(scheme, p.name, p.bound) for scheme, cls in registry.sources().items()
           for p in source_params.declared(cls.Params) if p.bound is not None]


@pytest.mark.parametrize("scheme, key, bound", BOUNDED, ids=[f"{s}-{k}" for s, k, _ in BOUNDED])
def test_each_parameter_accepts_its_range_and_refuses_beyond(scheme, key, bound):
    step = 1 if bound.integer else 1e-6 * max(abs(bound.lo), abs(bound.hi))
    for value in (bound.lo, bound.hi, *((0,) if bound.zero else ())):
        text = str(int(value)) if bound.integer else repr(float(value))
        assert parse_source_uri(_uri(scheme, f"{key}={text}")).params[key] == value
    bad = [bound.lo - step, bound.hi + step] + ([] if bound.integer else [math.nan, math.inf])
    for value in bad:
        if bound.zero and value == 0:
            continue
        text = str(int(value)) if bound.integer else repr(float(value))
        with pytest.raises(UserError, match=f"parameter {key}=.*out of range"):
            parse_source_uri(_uri(scheme, f"{key}={text}"))


def test_the_daemon_doc_lists_each_parameter_range():
    doc = (Path(__file__).resolve().parents[1] / "docs" / "daemon.md").read_text()
    rows = {tuple(c.strip().strip("`") for c in line.split("|")[1:3]): line.split("|")[4].strip()
            for line in doc.splitlines() if line.startswith("| `") and line.count("|") == 6}
    assert set(rows) == {(s, k) for s, k, _ in BOUNDED}
    for scheme, key, bound in BOUNDED:
        assert rows[(scheme, key)] == bound.describe(), (scheme, key)
