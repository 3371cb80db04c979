"""The daemon for a vehicle with two wheel modules: two sources, one axle fusion, one pose.

`VehicleFeed` is everything between the links' bytes and the poses, with no I/O: per module an
`Ingest` (decoder, clock, calibration) and a `HostTimeline` (its device clock onto the host
receive clock), the loss watch (a module whose last chunk is more than
`vehicle.module_timeout_s` of host time older than the other's is *lost*: the other's samples
are no longer held for it), the `AxleMerger` and the `DualCore`, poses on the `PoseSchedule`
grid of the common timeline through `AxlePose` (the rear-axle centre). It is driven by chunks
in arrival order, each with its host stamp, so the capture the daemon records (format 2, both
devices, host stamps) driven through it again (`replay_capture`) gives the live poses bit for
bit.

`VehiclePipeline` is the single-module `Pipeline` with the feed in place of its ingest and
core: the same sinks, recorder, health loop, stale watch, signals and shutdown; one task per
module source. The sinks get each module's raw chunks and samples with its side (``device``);
a module's DeviceInfo sample convention builds its wheel's filter when it comes in time
(`VehicleFeed.device_convention`). docs/daemon.md, "Two modules".
"""

from __future__ import annotations

import asyncio
import functools
import os
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import structlog

from wheelinsd.core.axle_pose import AxlePose
from wheelinsd.core.dual import SIDES, AxleConfig, DualCore, wheel_centre
from wheelinsd.daemon import health
from wheelinsd.daemon.config import DaemonConfig
from wheelinsd.daemon.merger import AxleMerger
from wheelinsd.daemon.pipeline import Pipeline, PoseSchedule
from wheelinsd.daemon.sdnotify import Notifier
from wheelinsd.errors import ConfigError, UserError
from wheelinsd.io import timeline as host_timeline
from wheelinsd.io.timeline import HostTimeline
from wheelinsd.schema.status import FilterStatus
from wheelinsd.sources import Source, open_source
from wheelinsd.sources.base import session_time

if TYPE_CHECKING:
    from firmware_protocol import Ack, DeviceInfo
    from wheelinsd.core import FilterConfig, VehiclePose
    from wheelinsd.io.installation import Resolved

log = structlog.get_logger("wheelinsd.daemon")


class VehicleFeed:
    """Chunks of both modules in arrival order -> `DualCore` -> `publish()` at each due pose."""

    def __init__(self, configs: dict[str, FilterConfig], axle: AxleConfig, epoch_ns: int,
                 rate_hz: float, timeout_s: float, publish: Callable[[], None],
                 device_config: Callable[[str, DeviceInfo], FilterConfig] | None = None,
                 names: dict[str, str] | None = None, kernel: str | None = None) -> None:
        from wheelinsd.ingest import Ingest

        self.configs = configs
        self.ingests = {s: Ingest() for s in SIDES}
        self.timelines = {s: HostTimeline(epoch_ns) for s in SIDES}
        self.core = DualCore(configs, axle, kernel=kernel)
        self.axle = AxlePose(self.core)
        self.schedule = PoseSchedule(rate_hz)
        self.merger = AxleMerger(self.core, self.schedule.due, publish)
        self.timeout_ns = int(timeout_s * 1e9)
        self.last_host: dict[str, int | None] = dict.fromkeys(SIDES)
        self.first_host: int | None = None
        self.losses = dict.fromkeys(SIDES, 0)
        self.on_rows: Callable[[str, list[list[float]]], None] | None = None
        """Given each chunk's decoded samples of a module on the timeline (the sinks')."""
        self.device_config = device_config
        """A module's FilterConfig with what its DeviceInfo states (`imu_sample`) in its
        installation; None: the DeviceInfo changes nothing."""
        self.names = names or {s: s for s in SIDES}
        self._infos: dict[str, DeviceInfo | None] = dict.fromkeys(SIDES)
        self.stated: dict[str, str | None] = dict.fromkeys(SIDES)
        """The sample convention each module's DeviceInfo states (None: none stated)."""
        self.conflicts: dict[str, bool] = dict.fromkeys(SIDES, False)
        """A module stated, after its wheel had been fed, a convention its configuration
        takes but its wheel filter does not run: flagged in health, never changed silently."""

    def handle(self, side: str, host_ns: int, data: bytes) -> int:
        """One chunk of one module; returns the number of its samples decoded."""
        ingest = self.ingests[side]
        rows = ingest.feed_rows(data)
        if ingest.device_info is not self._infos[side]:  # before its samples reach the fusion
            self._infos[side] = ingest.device_info
            self.device_convention(side, ingest.device_info)
        self.receive(side, host_ns, rows)
        return len(rows)

    def device_convention(self, side: str, info: DeviceInfo | None) -> None:
        """A module's DeviceInfo stating its sample convention (`imu_sample`) joins its
        installation (`installation.with_device`: a key set in `[filter]` or `[modules.SIDE]`
        stays, with a warning). Before any of the wheel's samples is fed to the fusion (the
        module sends it on connecting) the wheel's core is built with it; later, a convention
        other than the one running is flagged (`conflicts`, health `wheels.SIDE`), not taken:
        the wheel would have to align again, mid-run."""
        stated = None if info is None else info.imu_sample
        if stated is None:
            return
        self.stated[side] = stated
        name = self.names[side]
        wheel = self.core.wheels[side]
        running = wheel.core.config.imu_sample
        if self.device_config is None or info is None:
            chosen, cfg = running, wheel.core.config
        else:
            cfg = self.device_config(side, info)
            chosen = cfg.imu_sample
        if chosen != stated:
            log.warning("imu_sample_mismatch", module=name, side=side, device=stated,
                        configured=chosen)
        if chosen == running:
            self.conflicts[side] = False
            return
        if self.merger.samples[side] == 0 and wheel.last_t is None:
            self.core.configure(side, cfg)
            self.configs[side] = cfg
            self.conflicts[side] = False
            log.info("imu_sample_from_device", module=name, side=side, imu_sample=chosen)
            return
        self.conflicts[side] = True
        log.warning("imu_sample_late", module=name, side=side, device=stated, running=running,
                    samples_fed=self.merger.samples[side],
                    problem=f"module {name} ({side}) states imu_sample {stated!r} after its "
                    f"wheel filter started with {running!r}: it keeps {running!r} (set "
                    f"imu_sample in [modules.{side}] or restart the daemon)")

    def receive(self, side: str, host_ns: int, rows: list[list[float]]) -> None:
        """One chunk's decoded samples (device clock) received at ``host_ns``."""
        if self.first_host is None:
            self.first_host = host_ns
        self.last_host[side] = host_ns
        merger = self.merger
        if rows:
            mapped = self.timelines[side].map_rows(host_ns, rows)
            merger.push(side, mapped)
            if self.on_rows is not None:
                self.on_rows(side, mapped)
        if merger.lost[side] and merger.last_t[side] > merger.frontier:
            # back with samples the fusion can still take (a restarted module's first ones
            # map into the past until its timeline steps: waiting for it would stall the pose)
            merger.lost[side] = False
            log.info("module_back", module=side, t_s=round(merger.frontier, 3))
        for other in SIDES:
            last = self.last_host[other]
            ref = self.first_host if last is None else last
            if other != side and not merger.lost[other] and host_ns - ref > self.timeout_ns:
                merger.lost[other] = True
                self.losses[other] += 1
                log.warning("module_silent", module=other, silent_s=round((host_ns - ref) * 1e-9,
                                                                            3))
        merger.release()

    def finish(self, side: str) -> None:
        """The module's source ended: its last samples, then nothing more is waited for."""
        rows = self.ingests[side].flush().tolist()
        last = self.last_host[side]
        if rows and last is not None:
            mapped = self.timelines[side].map_rows(last, rows)
            self.merger.push(side, mapped)
            if self.on_rows is not None:
                self.on_rows(side, mapped)
        self.merger.finished[side] = True
        self.merger.release()

    def pose(self) -> VehiclePose:
        return self.axle.pose()

    def wheel_health(self, names: dict[str, str], sources: dict[str, Source] | None = None
                     ) -> dict[str, dict[str, Any]]:
        """Health `wheels`: per side its module, link, timeline and core figures."""
        out: dict[str, dict[str, Any]] = {}
        dual, merger = self.core, self.merger
        held = merger.held()
        reasons = dual.status_reason.split(",")
        for s in SIDES:
            core = dual.wheels[s].core
            ing = self.ingests[s].counters
            tl = self.timelines[s]
            out[s] = {
                "module": names[s],
                "source": sources[s].describe() if sources else {},
                "device_session": (sources[s].session.describe()  # type: ignore[union-attr]
                                   if sources and sources[s].session else {"state": "off"}),
                "lost": bool(merger.lost[s] or f"module_lost:{s}" in reasons),
                "losses": self.losses[s],
                "samples": merger.samples[s],
                "held_samples": held[s],
                "late_samples": merger.late[s],
                "filter_status": str(core.status),
                "filter_status_reason": core.status_reason,
                "crc_errors": ing["crc_errors"],
                "bytes_skipped": ing["bytes_skipped"],
                "seq_gaps": ing["seq_gaps"],
                "sample_gaps": ing["gaps"],
                "rejected_updates": core.counters["rejected_updates"],
                "timeline_offset_s": tl.offset,
                "timeline_steps": tl.steps,
                "imu_sample": core.config.imu_sample,
                "imu_sample_device": self.stated[s],
                "imu_sample_conflict": self.conflicts[s],
            }
        return out


def feed_kernel() -> str | None:
    """The wheel cores' strapdown kernel in the daemon: the Python loop, unless
    ``WHEELINSD_KERNEL`` is set (then None: its choice). The merger feeds the cores a few rows
    at a time, where the compiled kernel (same bits, `core/kernels.py`) buys no CPU and would
    load numba's LLVM (+61 MB RSS; 60 s of two modules: 2.30 s CPU in Python against 2.48 s
    with it, docs/daemon.md "Two modules"). A choice of these cores only: nothing else in the
    process (another core, `wheelinsd replay`'s whole-array runs) is changed."""
    from wheelinsd.core import kernels

    return None if os.environ.get(kernels.ENV, "").strip() else "python"


def module_installation(config: DaemonConfig, side: str) -> Resolved:
    """One module's filter configuration: its source's installation (a scenario's, a
    capture's) under the common ``[filter]`` and then its own ``[modules.SIDE]`` keys."""
    from wheelinsd.io import installation
    from wheelinsd.sources.registry import source_class
    from wheelinsd.sources.uri import parse_source_uri

    module = config.modules[side]
    spec = parse_source_uri(module.source)
    cls = source_class(spec.kind)
    base = None if cls is None else cls.installation(spec.target)
    label = config.path or "the daemon configuration"
    origin = f"config:{config.path}" if config.path else "daemon"
    common = installation.Layer(f"{label} [filter]", dict(config.filter),
                                dict.fromkeys(config.filter, origin))
    own = installation.Layer(f"{label} [modules.{side}]", dict(module.filter),
                             dict.fromkeys(module.filter, origin))
    return installation.Resolved(base, [common, own],
                                 hint=f"[modules.{side}] of {config.path or 'the config'}")


def module_configs(config: DaemonConfig, resolved: dict[str, Resolved]) -> dict[str, FilterConfig]:
    """Each module's FilterConfig; errors name ``modules.SIDE.KEY`` (or ``filter.KEY``).

    ``[filter] initial_position_m`` is the axle centre's: each wheel centre starts a half track
    to its side across ``initial_heading_deg`` (unless its own table gives its position)."""
    return {side: module_config(config, side, resolved[side]) for side in SIDES}


def module_config(config: DaemonConfig, side: str, resolved: Resolved) -> FilterConfig:
    """One module's FilterConfig (`module_configs`)."""
    track = config.vehicle.track_width_m
    assert track is not None
    try:
        cfg = resolved.config()
        if "initial_position_m" not in config.modules[side].filter:
            cfg = resolved.config(initial_position_m=wheel_centre(
                cfg.initial_position_m, cfg.initial_heading_deg, side, track))
        return cfg
    except ConfigError as exc:
        where = f"modules.{side}" if exc.key in config.modules[side].filter else "filter"
        raise ConfigError(f"{where}.{exc.key}", exc.problem) from None


def device_module_config(config: DaemonConfig, resolved: dict[str, Resolved], side: str,
                         info: DeviceInfo) -> FilterConfig:
    """A module's FilterConfig with its DeviceInfo in its installation's base."""
    return module_config(config, side, resolved[side].with_device(info))


class _Sources(Source):
    """Both module sources as the one `source` the single pipeline's loops look at."""

    kind = "modules"

    def __init__(self, sources: dict[str, Source]) -> None:
        super().__init__(",".join(f"{s}={src.name}" for s, src in sources.items()))
        self.sources = sources

    @property
    def state(self) -> str:
        states = [src.state for src in self.sources.values()]
        for state in ("disconnected", "connecting", "idle"):
            if state in states:
                return state
        return "finished" if all(s == "finished" for s in states) else "connected"

    @state.setter
    def state(self, value: str) -> None:
        pass  # derived from the modules' sources

    def chunks(self) -> Any:
        raise NotImplementedError("the vehicle pipeline reads each module's source")

    async def close(self) -> None:
        for src in self.sources.values():
            await src.close()

    def describe(self) -> dict[str, object]:
        parts = [src.describe() for src in self.sources.values()]
        return {"kind": self.kind, "name": self.name, "state": self.state,
                "connects": sum(int(p["connects"]) for p in parts),  # type: ignore[call-overload]
                "bytes_in": sum(int(p["bytes_in"]) for p in parts),  # type: ignore[call-overload]
                "last_error": "; ".join(f"{s}: {p['last_error']}" for s, p in
                                        zip(self.sources, parts, strict=True)
                                        if p["last_error"])}


class _Installations:
    """Both modules' `Resolved` for the start-up log lines of `Pipeline.run`."""

    def __init__(self, resolved: dict[str, Resolved]) -> None:
        self.resolved = resolved

    def summary(self) -> str:
        return " | ".join(f"{s}: {r.summary()}" for s, r in self.resolved.items())

    def warnings(self) -> list[str]:
        return [f"{s}: {w}" for s, r in self.resolved.items() for w in r.warnings()]


class _CoreView:
    """What `Pipeline` asks of its core, answered by the feed (pose, counters, alignment)."""

    def __init__(self, feed: VehicleFeed) -> None:
        self.feed = feed
        self.config = feed.configs["right"]

    @property
    def counters(self) -> dict[str, int]:
        wheels = [w.core.counters for w in self.feed.core.wheels.values()]
        summed: dict[str, int] = {}
        for counters in wheels:
            for k, v in counters.items():
                summed[k] = summed.get(k, 0) + int(v)  # type: ignore[call-overload]
        return {**summed, **self.feed.core.counters}

    def pose(self) -> VehiclePose:
        return self.feed.pose()

    def alignment_problem(self) -> str | None:
        problems = [f"{s}: {p}" for s, w in self.feed.core.wheels.items()
                    if (p := w.core.alignment_problem())]
        return "; ".join(problems) or None

    def step(self, *row: float) -> None:
        raise NotImplementedError("the vehicle pipeline steps the axle fusion")


class VehiclePipeline(Pipeline):
    """The daemon with ``[modules.left]`` and ``[modules.right]``; `await run()` as `Pipeline`."""

    def __init__(self, config: DaemonConfig, sources: dict[str, Source] | None = None,
                 notifier: Notifier | None = None) -> None:
        from firmware_protocol import DeviceSession

        if sorted(config.modules) != sorted(SIDES) or config.vehicle.track_width_m is None:
            raise ConfigError("modules", "a vehicle needs [modules.left], [modules.right] and "
                              "vehicle.track_width_m")
        self.names = {s: config.modules[s].name or s for s in SIDES}
        self.resolved = {s: module_installation(config, s) for s in SIDES}
        configs = module_configs(config, self.resolved)
        self.epoch_ns = time.monotonic_ns()
        self.feed = VehicleFeed(configs, axle_config(config), self.epoch_ns,
                                config.publish.rate_hz, config.vehicle.module_timeout_s,
                                self._publish_pose,
                                functools.partial(device_module_config, config, self.resolved),
                                self.names, kernel=feed_kernel())
        self.module_sources = sources or {
            s: open_source(config.modules[s].source, session=DeviceSession()) for s in SIDES}
        for s, src in self.module_sources.items():
            if src.session is not None:
                self.feed.ingests[s].on_ack = functools.partial(self._module_ack, s)
        super().__init__(config, source=_Sources(self.module_sources), notifier=notifier)
        self.installation = _Installations(self.resolved)  # type: ignore[assignment]
        self.core = _CoreView(self.feed)  # type: ignore[assignment]
        self.schedule = self.feed.schedule
        if self.recorder is not None:
            self.recorder.devices = len(SIDES)
        for method in ("raw", "samples"):  # a sink for one module gets neither of two links
            device_sinks = {sink.name for sink, _ in self._to_device[method]}
            for sink, _ in self._to[method]:
                if sink.name not in device_sinks:
                    log.warning("sink_without_devices", sink=sink.name, method=method,
                                problem=f"its {method}() takes no `device`: it gets none of "
                                "the two modules'")
        if self._to_device["samples"]:
            self.feed.on_rows = self._module_samples

    @property
    def source_uri(self) -> str:
        return ", ".join(f"{s}={self.config.modules[s].source}" for s in SIDES)

    def capture_metadata(self) -> dict[str, Any]:
        """Format 2 (SPEC.md 9.2): per device its name, side, source and installation record;
        the track width; the timeline (method, constants, epoch) a reader maps times with."""
        from wheelinsd.io.installation import METADATA_KEY

        return {
            "source": self.source_uri, "writer": "wheelinsd",
            "vehicle": {"track_width_m": self.config.vehicle.track_width_m,
                        "track_width_std_m": self.config.vehicle.track_width_std_m,
                        "from": "config"},
            "timeline": {**host_timeline.describe(), "epoch_ns": self.epoch_ns,
                         "module_timeout_s": self.config.vehicle.module_timeout_s},
            "devices": [{"name": self.names[s], "side": s, "time_origin_s": 0.0,
                         "source": self.config.modules[s].source,
                         METADATA_KEY: self.resolved[s].record(include_defaults=True)}
                        for s in SIDES],
        }

    def _module_ack(self, side: str, ack: Ack) -> None:
        src = self.module_sources[side]
        if src.session is not None:
            src.log_session(src.session.receive(ack, session_time()))

    def handle_module_chunk(self, side: str, host_ns: int, data: bytes) -> None:
        """Record (device index = side), decode, map, merge, fuse and publish one chunk."""
        if self.recorder is not None:
            self.recorder.submit(host_ns, data, SIDES.index(side))
        self._chunk_ns = host_ns
        self._emit_raw(host_ns, data, device=side)
        try:
            n = self.feed.handle(side, host_ns, data)
        except Exception:
            self._error()
            return
        if n:
            self.samples += n
            self._last_data = time.monotonic()
            if self.stale:
                self.stale = False
                log.info("data_resumed", module=side)

    def _module_samples(self, side: str, rows: list[list[float]]) -> None:
        """A module's decoded samples (on the timeline) to the sinks, by its side."""
        self._emit_samples(np.array(rows), device=side)

    def health_fields(self) -> dict[str, Any]:
        """The single daemon's health figures over both modules (counters summed, the
        status of the vehicle pose) and `wheels`, each module's own."""
        infos = [ing.device_info for ing in self.feed.ingests.values()]
        nominal = max([float(i.output_rate_hz) for i in infos if i is not None] or [200.0])
        summed: dict[str, int] = {}
        for ing in self.feed.ingests.values():
            for k, v in ing.counters.items():
                summed[k] = summed.get(k, 0) + int(v)  # type: ignore[call-overload]
        pose_status = (FilterStatus.STALE if self.stale
                       else FilterStatus(self._last_status or FilterStatus.ALIGNING))
        fields = health.health_fields(
            started=self.started, source=self.source.describe(), samples=self.samples,
            rate_hz=self._rate.read(self.samples), nominal_hz=2 * nominal,
            ingest=summed,  # type: ignore[arg-type]
            core=self.core.counters,
            filter_status=pose_status,
            recorder=self.recorder.describe() if self.recorder else None,
            publisher=self.publisher.describe(), pipeline_errors=self.pipeline_errors,
            filter_status_reason=self._last_reason, session=None)
        fields["samples"] = sum(self.feed.merger.samples.values())  # stepped (rate: received)
        fields["outputs"] = self.describe_outputs()
        fields["heading_reference"] = str(self.heading_reference)
        fields["wheels"] = self.feed.wheel_health(self.names, self.module_sources)
        return fields

    async def _consume(self) -> None:
        async def one(side: str, src: Source) -> None:
            async for host_ns, data in src.chunks():
                self.handle_module_chunk(side, host_ns, data)
                if self._stop.is_set():
                    break
            try:
                self.feed.finish(side)
            except Exception:
                self._error()

        tasks = [asyncio.create_task(one(s, src)) for s, src in self.module_sources.items()]
        try:
            await asyncio.gather(*tasks)
        finally:
            for task in tasks:
                task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)


def replay_records(path: str | Path) -> Iterator[tuple[str, int, bytes]]:
    """(side, host_ns, chunk) of a two-module capture in file order."""
    from firmware_protocol import CaptureError, CaptureReader
    from wheelinsd.io.capture_files import open_capture

    try:
        with open_capture(path) as reader:
            if not isinstance(reader, CaptureReader) or reader.devices != len(SIDES):
                raise UserError(f"{path}: not a capture of two modules (format version 2)")
            sides = [d["side"] for d in reader.metadata["devices"]]
            for device, host_ns, data in reader.device_records():
                yield sides[device], host_ns, data
    except CaptureError as exc:
        raise UserError(str(exc)) from exc


def axle_config(config: DaemonConfig) -> AxleConfig:
    """The axle fusion's settings from ``[vehicle]`` (checked when the config was read)."""
    assert config.vehicle.track_width_m is not None
    return AxleConfig(config.vehicle.track_width_m,
                      track_width_std_m=config.vehicle.track_width_std_m)


def replay_capture(path: str | Path, config: DaemonConfig) -> list[VehiclePose]:
    """The poses the daemon published while recording ``path`` (its config given): the
    recorded chunks driven through a `VehicleFeed` as they were live."""
    from wheelinsd.io.capture_files import open_capture

    with open_capture(path) as reader:
        meta = dict(reader.metadata)
    timeline = meta.get("timeline")
    if not isinstance(timeline, dict) or not isinstance(timeline.get("epoch_ns"), int):
        raise UserError(f"{path}: not recorded by the two-module daemon (no metadata "
                        "timeline.epoch_ns)")
    resolved = {s: module_installation(config, s) for s in SIDES}
    poses: list[VehiclePose] = []
    feed = VehicleFeed(module_configs(config, resolved), axle_config(config),
                       timeline["epoch_ns"], config.publish.rate_hz,
                       config.vehicle.module_timeout_s, lambda: poses.append(feed.pose()),
                       functools.partial(device_module_config, config, resolved),
                       {s: config.modules[s].name or s for s in SIDES}, kernel=feed_kernel())
    for side, host_ns, data in replay_records(path):
        feed.handle(side, host_ns, data)
    for side in SIDES:
        feed.finish(side)
    return poses
