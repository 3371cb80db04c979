"""The live pipeline: source -> recorder -> ingest -> filter core -> output sinks, in one loop.

Each chunk is handled synchronously as it arrives: queued for the recorder (raw, before any
parsing), decoded by the ingest, every sample stepped through the core in order, and a pose
pose handed to every output sink whenever a sample crosses the publish grid (`PoseSchedule`, on
the device clock, so a live run and a replay of its capture publish the same poses). The sinks
(`wheelinsd.outputs`: the UDP stream of `[publish]`, and one per other configured table) also get
every raw chunk, the fused samples of every block and the health message; a sink that raises is
counted and logged, and the others and the filter go on. Nothing on this path waits for disk,
network or logging: the recorder and the logger are fed through bounded queues to threads and
sinks never block. A health message goes out at `health_rate_hz`, with the systemd STATUS and
WATCHDOG pings. A source that can wait (serial: the port's VMIN) is told after each chunk how
many bytes come before the next pose is due (`wheelinsd.daemon.pacing`), so the loop wakes once
per pose rather than once per frame.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import gc
import math
import signal
import time
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import structlog

from wheelinsd.daemon import health
from wheelinsd.daemon.config import DaemonConfig
from wheelinsd.daemon.pacing import ReadPacer
from wheelinsd.daemon.recorder import Recorder, host_clock
from wheelinsd.daemon.sdnotify import Notifier
from wheelinsd.errors import ConfigError
from wheelinsd.outputs import registry, stream
from wheelinsd.outputs.sink import Sink, SinkBase, takes_device
from wheelinsd.outputs.udp import UdpSink
from wheelinsd.schema.status import FilterStatus
from wheelinsd.sources import Source, open_source
from wheelinsd.sources.base import session_time

if TYPE_CHECKING:
    import numpy as np

    from firmware_protocol import Ack, DeviceInfo
    from wheelinsd.core import FilterConfig, FilterCore, VehiclePose
    from wheelinsd.io.installation import Resolved
    from wheelinsd.schema.counters import CoreCounters

log = structlog.get_logger("wheelinsd.daemon")

MAX_ERROR_LOGS = 10
"""Unexpected errors while handling a chunk are logged in full this many times, then counted."""
ALIGNMENT_LOG_S = 60.0
"""While the core cannot align, `not_aligned` says why this often (not every health tick)."""


class NavigationCore(Protocol):
    """What the pipeline asks of the filter core (`wheelinsd.core.FilterCore` is it)."""

    config: FilterConfig
    counters: CoreCounters

    def step(self, t_s: float, gx: float, gy: float, gz: float,
             ax: float, ay: float, az: float) -> None: ...

    def pose(self) -> VehiclePose: ...

    def alignment_problem(self) -> str | None: ...


class PoseSchedule:
    """Which samples produce a pose: the first at or after each multiple of 1/rate_hz.

    Keyed to the device time alone (deterministic); after a gap it resumes on the grid.
    """

    def __init__(self, rate_hz: float) -> None:
        self.rate_hz = float(rate_hz)
        self._next = -math.inf

    def due(self, t_s: float) -> bool:
        """True if the sample at `t_s` is the one to publish."""
        k = t_s * self.rate_hz + 1e-6
        if k >= self._next:
            self._next = math.floor(k) + 1
            return True
        return False

    def next_s(self) -> float:
        """The device time (s) of the next grid point: the first sample at or after it is the
        next to publish (-inf before the first sample)."""
        return self._next / self.rate_hz


def daemon_installation(config: DaemonConfig) -> Resolved:
    """The filter configuration the daemon runs with (`wheelinsd.io.installation.Resolved`): the
    installation of a `replay://` capture or of a `sim://` scenario, under the `[filter]` table.
    A file or scenario that cannot be read gives no base; the source refuses it at start."""
    from wheelinsd.io import installation
    from wheelinsd.sources.registry import source_class
    from wheelinsd.sources.uri import parse_source_uri

    spec = parse_source_uri(config.source.uri)
    cls = source_class(spec.kind)
    base = None if cls is None else cls.installation(spec.target)
    label = config.path or "the daemon configuration"
    origin = f"config:{config.path}" if config.path else "daemon"
    table = dict(config.filter)
    layer = installation.Layer(label, table, dict.fromkeys(table, origin))
    return installation.Resolved(base, [layer],
                                 hint=f"the [filter] table of {config.path or 'the config'}")


def publish_table(config: DaemonConfig) -> dict[str, object]:
    """The `[publish]` table (the UDP sink's) as the daemon config checked it."""
    table = config.publish
    return {"address": table.address, "allow_remote": table.allow_remote,
            "keepalive_timeout_s": table.keepalive_timeout_s,
            "max_subscribers": table.max_subscribers,
            "max_subscribers_per_source": table.max_subscribers_per_source}


def build_sinks(config: DaemonConfig) -> list[Sink]:
    """One sink per output table: the UDP stream (`[publish]`) first, then `config.outputs` in
    the order the config gives them. `ConfigError` naming the table or key."""
    sinks: list[Sink] = [UdpSink.from_config(publish_table(config))]
    for name, table in config.outputs.items():
        sinks.append(registry.sink_class(name).from_config(table))
    return sinks


def _overrides(sink: Sink, method: str) -> bool:
    """Whether `sink` does something in `method` (SinkBase's no-ops are not called at all)."""
    return getattr(type(sink), method, None) is not getattr(SinkBase, method, None)


def make_core(config: DaemonConfig, resolved: Resolved | None = None) -> FilterCore:
    """Build the core from `daemon_installation(config)` (or `resolved`); error keys get the
    `filter.` prefix."""
    from wheelinsd.core import FilterCore

    try:
        return FilterCore((resolved or daemon_installation(config)).config())
    except ConfigError as exc:
        raise ConfigError(f"filter.{exc.key}", exc.problem) from None


def settle_heap() -> None:
    """Collect once after start-up, then freeze what survived (modules, numpy, the core).

    The collector's older generations are then walked over the objects made while running only,
    so a full collection on the hot path takes microseconds instead of milliseconds.
    """
    gc.collect()
    gc.freeze()


class Pipeline:
    """One daemon run; `await run()` returns the exit status."""

    def __init__(self, config: DaemonConfig, source: Source | None = None,
                 notifier: Notifier | None = None) -> None:
        from wheelinsd.ingest import Ingest

        self.config = config
        self.installation = daemon_installation(config)
        self.core: NavigationCore = make_core(config, self.installation)
        self.ingest = Ingest()
        self._info_seen: DeviceInfo | None = None
        from firmware_protocol import DeviceSession

        self.source = source or open_source(config.source.uri, session=DeviceSession())
        if self.source.session is not None:  # a link that takes commands: its acks go back
            self.ingest.on_ack = self._on_ack
        self.sinks = build_sinks(config)
        udp = self.sinks[0]
        assert isinstance(udp, UdpSink)
        self.publisher = udp.publisher
        self.sink_errors = dict.fromkeys((sink.name for sink in self.sinks), 0)
        self._to: dict[str, list[tuple[Sink, Any]]] = {
            method: [(sink, getattr(sink, method)) for sink in self.sinks
                     if _overrides(sink, method)]
            for method in ("pose", "health", "samples", "raw")}
        # a vehicle's modules: raw chunks and samples with `device`, to the sinks that take it
        self._to_device = {method: [(sink, emit) for sink, emit in self._to[method]
                                    if takes_device(emit)] for method in ("samples", "raw")}
        self._clock = host_clock()
        self._chunk_ns: int | None = None  # monotonic receive stamp of the newest chunk
        self._newest_t = -math.inf  # device time of the newest sample stepped
        self._pacer: ReadPacer | None = None  # while `_consume` runs a source that `holds`
        self._pacer_info: DeviceInfo | None = None  # the DeviceInfo the pacer has seen
        self.origin = config.origin.value()
        self.heading_reference = config.heading_reference()
        for sink in self.sinks:  # the sinks that place poses on the Earth (NMEA, Foxglove)
            tell = getattr(sink, "set_heading_reference", None)  # a sink before it: no-op
            if tell is not None:
                tell(self.heading_reference)
            sink.set_origin(self.origin)
        if config.control.allow_set_origin:
            self.publisher.on_set_origin = self._set_origin
        self.recorder: Recorder | None = None
        if config.record.dir:
            self.recorder = Recorder(config.record.dir, max_bytes=config.record.max_bytes,
                                     max_age_s=config.record.max_age_s,
                                     queue_chunks=config.record.queue_chunks,
                                     max_total_bytes=config.record.max_total_bytes,
                                     keep_s=config.record.keep_s,
                                     metadata=self.capture_metadata())
        self.notifier = notifier or Notifier()
        self.schedule = PoseSchedule(config.publish.rate_hz)
        self.samples = 0
        self.pose_seq = 0
        self.health_seq = 0
        self.pipeline_errors = 0
        self.started = time.monotonic()
        self.last_health: dict[str, Any] = {}
        self._rate = health.RateMeter()
        self._stop = asyncio.Event()
        self._last_status = ""
        self._last_reason = ""
        self._next_alignment_log = 0.0
        self._last_data = self.started  # monotonic time of the newest sample stepped
        self._running = False  # stale is judged only while `run()` runs the source
        self.stale = False

    @property
    def source_uri(self) -> str:
        """The source as the start-up log and the systemd STATUS name it."""
        return self.config.source.uri

    def capture_metadata(self) -> dict[str, Any]:
        """Metadata of every capture file: the source and the installation the filter runs
        with, every key (unset ones as "default"), so a replay of the file reproduces it."""
        from wheelinsd.io.installation import METADATA_KEY

        return {"source": self.config.source.uri, "writer": "wheelinsd",
                METADATA_KEY: self.installation.record(include_defaults=True)}

    def handle_chunk(self, host_ns: int, data: bytes) -> None:
        """Record, decode, step and publish one chunk; the hot path, never waits."""
        if self.recorder is not None:
            self.recorder.submit(host_ns, data)
        self._chunk_ns = host_ns
        self._emit_raw(host_ns, data)
        try:
            rows = self.ingest.feed_rows(data)
            if self.ingest.device_info is not self._info_seen:
                self._device_convention()
            self._process(rows)
        except Exception:
            self._error()

    def _on_ack(self, ack: Ack) -> None:
        """An ACK decoded from the device's stream settles the session's pending command."""
        session = self.source.session
        if session is not None:
            self.source.log_session(session.receive(ack, session_time()))

    def _device_convention(self) -> None:
        """A DeviceInfo that states its sample convention joins the installation's base
        (`installation.with_device`): it sets the core's unless `[filter]` names `imu_sample`
        (then a disagreement is logged). The device sends it on connection, before any sample;
        a core that already ran is rebuilt (it aligns again)."""
        info = self._info_seen = self.ingest.device_info
        stated = None if info is None else info.imu_sample
        if stated is None:
            return
        resolved = self.installation.with_device(info)
        chosen = resolved.config().imu_sample
        if chosen != stated:
            log.warning("imu_sample_mismatch", device=stated, configured=chosen)
        if chosen == self.core.config.imu_sample:
            self.installation = resolved
            return
        log.info("imu_sample_from_device", imu_sample=chosen,
                 samples_before=self.core.counters["samples"])
        self.installation = resolved
        self.core = make_core(self.config, resolved)

    def _process(self, rows: list[list[float]]) -> None:
        """Step the core through a chunk's samples (rows: `Ingest.feed_rows`), publishing
        poses on the schedule; the samples as an array only for sinks that take them."""
        if not rows:
            return
        self._last_data = time.monotonic()
        if self.stale:
            self.stale = False
            log.info("data_resumed", t_dev_s=round(rows[0][0], 3))
        self._newest_t = rows[-1][0]
        core, due = self.core, self.schedule.due
        for row in rows:
            core.step(*row)
            self.samples += 1
            if due(row[0]):
                self._publish_pose()
        if self._to["samples"]:
            self._emit_samples(np.array(rows))

    def _emit_raw(self, host_ns: int, data: bytes, device: str | None = None) -> None:
        """One raw chunk to the sinks (``device``: a vehicle module's side, see `Sink.raw`)."""
        if device is None:
            for sink, raw in self._to["raw"]:
                try:
                    raw(host_ns, data)
                except Exception:
                    self._sink_error(sink, "raw")
            return
        for sink, raw in self._to_device["raw"]:
            try:
                raw(host_ns, data, device=device)
            except Exception:
                self._sink_error(sink, "raw")

    def _emit_samples(self, samples: np.ndarray, device: str | None = None) -> None:
        """Samples to the sinks (``device``: a vehicle module's side, see `Sink.samples`)."""
        if device is None:
            for sink, emit in self._to["samples"]:
                try:
                    emit(samples)
                except Exception:
                    self._sink_error(sink, "samples")
            return
        for sink, emit in self._to_device["samples"]:
            try:
                emit(samples, device=device)
            except Exception:
                self._sink_error(sink, "samples")

    def _sink_error(self, sink: Sink, method: str) -> None:
        """A sink raised: count it, log it in full the first times; the others go on."""
        count = self.sink_errors[sink.name] = self.sink_errors.get(sink.name, 0) + 1
        if count <= MAX_ERROR_LOGS:
            log.exception("sink_failed", sink=sink.name, method=method, count=count)

    def host_utc_ns(self, monotonic_ns: int | None = None) -> int:
        """UTC ns of a monotonic receive stamp (the newest chunk's by default; now before any),
        through the wall-clock/monotonic pair taken at start (as captures' `host_clock`)."""
        stamp = self._chunk_ns if monotonic_ns is None else monotonic_ns
        if stamp is None:
            stamp = time.monotonic_ns()
        return self._clock["realtime_ns"] + stamp - self._clock["monotonic_ns"]

    def check_stale(self, now: float | None = None) -> bool:
        """Enter `stale` once no sample has arrived for `stale_timeout_s`: logged once, and a
        pose message with status `stale` (the last pose; none before the first sample) goes out
        at once and then with every health message until data resumes. True while stale."""
        if not self._running:
            return False
        now = time.monotonic() if now is None else now
        idle = now - self._last_data
        if idle >= self.config.publish.stale_timeout_s and not self.stale:
            self.stale = True
            log.warning("data_stale", idle_s=round(idle, 3),
                        timeout_s=self.config.publish.stale_timeout_s,
                        source_state=self.source.state)
            if self.samples:
                self._publish_pose()
        return self.stale

    def _publish_pose(self) -> None:
        pose = self.core.pose()
        if self.stale:
            pose = dataclasses.replace(pose, status=FilterStatus.STALE)
        host_ns = self.host_utc_ns()
        self.pose_seq += 1
        for sink, emit in self._to["pose"]:
            try:
                emit(pose, host_ns)
            except Exception:
                self._sink_error(sink, "pose")
        status = pose.status
        reason = pose.status_reason
        if status != self._last_status or reason != self._last_reason:
            log.info("filter_status", status=status, reason=reason,
                     t_dev_s=round(pose.t_s, 3))
            self._last_status = status
            self._last_reason = reason

    def _set_origin(self, values: list[float]) -> tuple[str, tuple | None]:
        """A `set_origin` command the publisher accepted: checked, then given to every sink
        that places positions on the Earth. Returns (result, the origin now in force)."""
        from wheelinsd.geodesy import Origin

        current = self.origin
        try:
            origin = Origin.checked(values[0], values[1], values[2])
        except ConfigError as exc:
            log.warning("origin_refused", result="bad_origin", problem=exc.problem)
            return "bad_origin", None if current is None else dataclasses.astuple(current)
        self.origin = origin
        for sink in self.sinks:
            try:
                sink.set_origin(origin)
            except Exception:
                self._sink_error(sink, "set_origin")
        log.info("origin_set", origin=origin.describe(),
                 previous=None if current is None else current.describe())
        return "set", dataclasses.astuple(origin)

    def _error(self) -> None:
        self.pipeline_errors += 1
        if self.pipeline_errors <= MAX_ERROR_LOGS:
            log.exception("chunk_failed", count=self.pipeline_errors)

    def health_fields(self) -> dict[str, Any]:
        """The current health figures."""
        info = self.ingest.device_info
        nominal = float(info.output_rate_hz) if info is not None else 200.0
        pose_status = (FilterStatus.STALE if self.stale
                       else FilterStatus(self._last_status or FilterStatus.ALIGNING))
        fields = health.health_fields(
            started=self.started, source=self.source.describe(), samples=self.samples,
            rate_hz=self._rate.read(self.samples), nominal_hz=nominal,
            ingest=self.ingest.counters, core=self.core.counters, filter_status=pose_status,
            recorder=self.recorder.describe() if self.recorder else None,
            publisher=self.publisher.describe(), pipeline_errors=self.pipeline_errors,
            filter_status_reason=self._last_reason,
            session=self.source.session.describe() if self.source.session else None)
        fields["outputs"] = self.describe_outputs()
        fields["heading_reference"] = str(self.heading_reference)
        return fields

    def describe_outputs(self) -> dict[str, dict[str, object]]:
        """Health `outputs`: each sink's `describe()` and its `errors` count."""
        outputs: dict[str, dict[str, object]] = {}
        for sink in self.sinks:
            try:
                described = dict(sink.describe())
            except Exception:
                self._sink_error(sink, "describe")
                described = {}
            outputs[sink.name] = {**described, "errors": self.sink_errors.get(sink.name, 0)}
        return outputs

    def send_health(self) -> None:
        """Publish a health message and tell systemd the status line."""
        was_stale = self.stale
        if self.check_stale() and was_stale and self.samples:
            self._publish_pose()
        fields = self.health_fields()
        self.last_health = fields
        message = stream.health_message(fields, self.health_seq)
        self.health_seq += 1
        for sink, emit in self._to["health"]:
            try:
                emit(message)
            except Exception:
                self._sink_error(sink, "health")
        self.notifier.status(health.status_line(fields))
        problem = self.core.alignment_problem()
        now = time.monotonic()
        if problem and now >= self._next_alignment_log:
            log.warning("not_aligned", reason=problem)
            self._next_alignment_log = now + ALIGNMENT_LOG_S

    async def _health_loop(self) -> None:
        interval = 1.0 / self.config.publish.health_rate_hz
        watchdog = self.notifier.watchdog_s
        tick = min(interval, watchdog / 2) if watchdog else interval
        next_health = time.monotonic() + interval
        while True:
            now = time.monotonic()
            stale_at = self._last_data + self.config.publish.stale_timeout_s
            wake = min(next_health, stale_at) if not self.stale else next_health
            await asyncio.sleep(max(0.0, min(tick, wake - now)))
            self.notifier.watchdog()
            if not self.stale and self.check_stale():
                try:
                    self.send_health()  # the health and STATUS line say it at once
                except Exception:
                    self._error()
            if time.monotonic() >= next_health:
                next_health += interval
                try:
                    self.send_health()
                except Exception:
                    self._error()

    def stop(self) -> None:
        """Ask the run to end (SIGTERM/SIGINT)."""
        self._stop.set()

    def _take(self, host_ns: int, data: bytes) -> None:
        """One chunk from the source: `handle_chunk`, then, for a source that can wait
        (`Source.holds`), what it may wait for before the next (`daemon.pacing`)."""
        pacer = self._pacer
        if pacer is None:
            self.handle_chunk(host_ns, data)
            return
        samples, poses, held = self.samples, self.pose_seq, self.ingest.decoder.pending
        self.handle_chunk(host_ns, data)
        if self.ingest.device_info is not self._pacer_info:  # other chips, other frames
            self._pacer_info, pacer = self.ingest.device_info, ReadPacer()
            self._pacer = pacer
        pending = self.ingest.decoder.pending
        hold = pacer.after(host_ns * 1e-9, self._newest_t, self.samples - samples,
                           len(data) + held - pending, self.pose_seq != poses,
                           self.schedule.next_s(), pending)
        if hold is not None:  # never so long that a healthy stream looks stale
            cap = time.monotonic() + self.config.publish.stale_timeout_s / 2
            self.source.hold(min(hold[0], cap), hold[1])

    async def _consume(self) -> None:
        source = self.source
        self._pacer = (ReadPacer() if source.holds and self.config.source.paced_reads
                       else None)
        self._pacer_info = self.ingest.device_info
        source.deliver = self._take
        try:
            async for host_ns, data in source.chunks():
                self._take(host_ns, data)
                if self._stop.is_set():
                    break
        finally:
            source.deliver = None
        try:
            self._process(self.ingest.flush().tolist())
        except Exception:
            self._error()

    async def run(self) -> int:
        """Run until the source ends (finite sources) or a stop signal; return 0 when clean."""
        loop = asyncio.get_running_loop()
        await self._start_sinks(loop)
        if self.recorder is not None:
            self.recorder.start()
        for sig, action in ((signal.SIGTERM, self.stop), (signal.SIGINT, self.stop),
                            (signal.SIGHUP, self._rotate)):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.add_signal_handler(sig, action)
        log.info("daemon_started", source=self.source_uri,
                 publish=self.config.publish.address, rate_hz=self.config.publish.rate_hz,
                 record=self.config.record.dir or None,
                 model=self.core.config.model, outputs=[sink.name for sink in self.sinks],
                 heading_reference=str(self.heading_reference))
        problem = self.config.heading_problem()
        if problem:  # one wheel's start heading alone: the other starts at 0, say so loudly
            (log.warning if self.config.heading_modules() else log.info)(
                "heading_reference", reference=str(self.heading_reference), problem=problem)
        log.info("installation", values=self.installation.summary())
        for warning in self.installation.warnings():
            log.warning("installation", problem=warning)
        settle_heap()
        self._last_data, self._running = time.monotonic(), True
        self.notifier.ready(f"started; source {self.source_uri}")
        health_task = asyncio.create_task(self._health_loop())
        consume = asyncio.create_task(self._consume())
        stopping = asyncio.create_task(self._stop.wait())
        status = 0
        try:
            await asyncio.wait({consume, stopping}, return_when=asyncio.FIRST_COMPLETED)
            if not consume.done():
                await self.source.close()
                try:
                    await asyncio.wait_for(asyncio.shield(consume), 2.0)
                except TimeoutError:
                    consume.cancel()
                    await asyncio.gather(consume, return_exceptions=True)
            elif consume.exception() is not None:
                exc = consume.exception()
                log.error("source_failed", error=f"{type(exc).__name__}: {exc}")
                status = 1
        finally:
            self.notifier.stopping()
            stopping.cancel()
            health_task.cancel()
            await asyncio.gather(health_task, stopping, return_exceptions=True)
            self.send_health()
            if self.recorder is not None:
                await asyncio.to_thread(self.recorder.close)
            for sink in self.sinks:
                try:
                    await sink.close()
                except Exception:
                    self._sink_error(sink, "close")
            for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
                with contextlib.suppress(NotImplementedError, RuntimeError):
                    loop.remove_signal_handler(sig)
            log.info("daemon_stopped", samples=self.samples, poses=self.pose_seq,
                     status=status, pipeline_errors=self.pipeline_errors)
        return status

    async def _start_sinks(self, loop: asyncio.AbstractEventLoop) -> None:
        """Start every sink in order; if one cannot start (a `UserError`: the daemon exits 2),
        close those already started and raise."""
        for k, sink in enumerate(self.sinks):
            try:
                await sink.start(loop)
            except BaseException:
                for started in self.sinks[:k]:
                    with contextlib.suppress(Exception):
                        await started.close()
                raise

    def _rotate(self) -> None:
        log.info("sighup", action="new capture file")
        if self.recorder is not None:
            self.recorder.rotate()
