"""Every numeric [filter] key has a range with a reason; each end runs, beyond is refused."""

import math
from pathlib import Path

import msgspec
import numpy as np
import pytest

from wheelinsd.core import FilterConfig, FilterCore
from wheelinsd.core.config import _RANGES, _VECTORS
from wheelinsd.errors import ConfigError

FIELDS = {f.name: f for f in msgspec.structs.fields(FilterConfig)}


def _value(key, x):
    if key in _VECTORS:
        return [x] * _VECTORS[key][0]
    return int(x) if isinstance(FIELDS[key].default, int) else float(x)


def _bound(key):
    return _VECTORS[key][1] if key in _VECTORS else _RANGES[key]


def test_every_numeric_key_has_a_range_with_a_reason():
    numeric = {name for name, f in FIELDS.items() if not isinstance(f.default, str)}
    assert numeric == set(_RANGES) | set(_VECTORS)
    for key in numeric:
        bound = _bound(key)
        assert bound.lo < bound.hi and len(bound.why) > 15, key
        default = FIELDS[key].default
        assert all(bound.lo <= v <= bound.hi
                   for v in (default if isinstance(default, tuple) else (default,))), key


@pytest.fixture(scope="module")
def samples():
    from wheelinsd.sim import simulate

    return simulate("loops", seed=1, duration=14.0).samples()


@pytest.mark.parametrize("key", sorted(set(_RANGES) | set(_VECTORS)))
def test_each_end_of_each_range_runs_and_beyond_is_refused(key, samples):
    bound = _bound(key)
    for end in (bound.lo, bound.hi):
        core = FilterCore(FilterConfig.from_mapping({key: _value(key, end)}))
        core.run(samples)
        pose = core.pose()
        assert all(math.isfinite(v) for v in (pose.north_m, pose.east_m, pose.heading_deg)), key
        # ... and with a covariance: a legal value may not fault the filter (update_interval_s
        # 0.005 once aligned on two samples and turned P to NaN)
        assert np.isfinite(core.ekf.P).all() and pose.status != "fault", (key, end, pose)
    step = 1 if isinstance(FIELDS[key].default, int) else 1e-6 * max(abs(bound.lo),
                                                                       abs(bound.hi))
    for beyond in (bound.lo - step, bound.hi + step):
        with pytest.raises(ConfigError) as err:
            FilterConfig.from_mapping({key: _value(key, beyond)})
        assert err.value.key == key and bound.why in str(err.value)
    if not isinstance(FIELDS[key].default, int):
        with pytest.raises(ConfigError, match=key):
            FilterConfig.from_mapping({key: _value(key, math.nan)})


def test_the_filter_doc_lists_each_range():
    doc = (Path(__file__).resolve().parents[1] / "docs" / "filter.md").read_text()
    table = doc.split("| key | lower | upper | why |", 1)[1].split("\n\n", 1)[0]
    rows = {line.split("|")[1].strip().strip("`"): [c.strip() for c in line.split("|")[2:4]]
            for line in table.splitlines() if line.startswith("| `")}
    assert set(rows) == set(_RANGES) | set(_VECTORS)
    for key, (lo, hi) in rows.items():
        assert (float(lo), float(hi)) == (_bound(key).lo, _bound(key).hi), key
