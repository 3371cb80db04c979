"""The schema layer's cost: validating the example daemon config and reading FilterConfig fields.

Loads `wheelinsd/daemon/config.py` and `wheelinsd/core/config.py` of git revision `REV`
(default `995aca4`, the hand-written validators and the frozen dataclass) beside today's
msgspec tables and times both in alternation in this one process:

- decode + validate: `from_mapping` of `systemd/wheelinsd.toml` already parsed by tomllib (the
  TOML parse is the same for both), and `FilterConfig.from_mapping` of its `[filter]` table;
- the hot loop's attribute reads: `cfg.wheel_radius_m` on a FilterConfig, and today's
  `FilterCore.run` over 60 s of `loops` given either class (the core reads its fields).

    python -m benchmarks.bench_schema [REV]
"""

from __future__ import annotations

import copy
import dataclasses
import sys
import time
import timeit
import tomllib
from pathlib import Path

from benchmarks.revision import import_at
from wheelinsd.commands.bench import simulated_samples
from wheelinsd.core import FilterCore
from wheelinsd.core.config import FilterConfig
from wheelinsd.daemon import config as daemon_config

BASELINE = "995aca4"
ROOT = Path(__file__).resolve().parents[1]


def known_to(from_mapping, doc: dict) -> tuple[dict, list[str]]:
    """`doc` without the keys an older `from_mapping` refuses as unknown (added since), so
    both revisions validate the same table; and the keys dropped."""
    doc = copy.deepcopy(doc)
    dropped: list[str] = []
    while True:
        try:
            from_mapping(doc)
            return doc, dropped
        except Exception as exc:  # the old revision's ConfigError
            key = getattr(exc, "key", None)
            if not key or ("unknown key" not in str(exc) and "unknown table" not in str(exc)):
                raise
            *tables, last = key.split(".")
            node = doc
            for t in tables:
                node = node[t]
            del node[last]
            dropped.append(key)


def with_fields_of_today(old: type) -> type:
    """The old frozen dataclass with the fields today's core reads that it did not have yet
    (today's defaults), so today's `FilterCore` runs on either class."""
    have = {f.name for f in dataclasses.fields(old)}
    today = FilterConfig()
    extra = [(name, object, dataclasses.field(default=getattr(today, name)))
             for name in FilterConfig.__struct_fields__ if name not in have]
    if not extra:
        return old
    return dataclasses.make_dataclass(old.__name__, extra, bases=(old,), frozen=True)


def best_us(fn, number: int) -> float:
    """Best of 5 runs of `number` calls, us per call."""
    return min(timeit.repeat(fn, number=number, repeat=5)) / number * 1e6


def main(rev: str = BASELINE) -> None:
    """Print both revisions' times and today / REV."""
    old_daemon, old_core_config = import_at(rev, "wheelinsd.daemon.config", "wheelinsd.core.config")
    old_filter = with_fields_of_today(old_core_config.FilterConfig)
    doc = tomllib.loads((ROOT / "systemd" / "wheelinsd.toml").read_text())
    doc, dropped = known_to(old_daemon.from_mapping, doc)
    table, dropped_filter = known_to(old_filter.from_mapping, doc.get("filter", {}))
    dropped += [f"filter.{k}" for k in dropped_filter]
    doc["filter"] = table
    rows = [
        ("daemon config from_mapping", lambda: daemon_config.from_mapping(doc),
         lambda: old_daemon.from_mapping(doc), 2000),
        ("[filter] FilterConfig.from_mapping", lambda: FilterConfig.from_mapping(table),
         lambda: old_filter.from_mapping(table), 2000),
    ]
    new_cfg, old_cfg = FilterConfig(), old_filter()
    rows.append(("FilterConfig attribute read", lambda: new_cfg.wheel_radius_m,
                 lambda: old_cfg.wheel_radius_m, 1_000_000))
    print(f"us per call, best of 5 (today msgspec tables vs {rev})")
    if dropped:
        print(f"  keys of systemd/wheelinsd.toml unknown to {rev}, left out for both: "
              f"{', '.join(dropped)}")
    for name, new, old, number in rows:
        a, b = best_us(new, number), best_us(old, number)
        print(f"  {name:36s} today {a:9.4f}  {rev} {b:9.4f}  ratio {a / b:.2f}")
    samples, heading = simulated_samples(60.0)
    best = {"today": float("inf"), rev: float("inf")}
    for _ in range(4):
        for name, cls in (("today", FilterConfig), (rev, old_filter)):
            core = FilterCore(cls(initial_heading_deg=heading))
            t0 = time.perf_counter()
            core.run(samples)
            best[name] = min(best[name], time.perf_counter() - t0)
    print(f"  FilterCore.run, 60 s loops, with either FilterConfig: today "
          f"{len(samples) / best['today']:,.0f}  {rev} {len(samples) / best[rev]:,.0f} samples/s"
          f"  time ratio {best['today'] / best[rev]:.3f}")


if __name__ == "__main__":
    main(*sys.argv[1:2])
