"""`wheelinsd export`: a capture (run through the filter as `replay` does; a capture of two
modules: the fused axle centre) or a trajectory CSV written for other tools: csv, tum (evo),
mcap (Foxglove), rosbag2 (ROS 2)."""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from wheelinsd.commands._inputs import damage_note, read_pair
from wheelinsd.commands._progress import progress
from wheelinsd.core import MODELS
from wheelinsd.errors import UserError
from wheelinsd.io.modules import MultiCapture
from wheelinsd.io.paths import check_outputs
from wheelinsd.io.trajectory_files import looks_like_csv, read_csv
from wheelinsd.trajectory import Trajectory

FORMATS = ("csv", "tum", "mcap", "rosbag2")
EXTRAS = {"mcap": ("mcap", "mcap"), "rosbag2": ("rosbags", "ros")}
"""Format -> (the package it needs, the wheelinsd extra that installs it)."""


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``export`` subcommand."""
    p = subparsers.add_parser(
        "export", help="write a capture's estimate or a trajectory as csv, tum, mcap or rosbag2",
        description="Write a trajectory for other tools. PATH is a capture or raw dump (run "
        "through the filter as `replay` does, with the same --config, --set, --model and "
        "--init-from; a capture of two modules: the fused axle centre, as replay writes it) "
        "or a trajectory CSV (a truth or an estimate; written as it is). Formats: "
        "csv (the truth CSV format), tum (for evo), mcap (Foxglove: raw chunks, samples, poses "
        "and health of a capture, per module on /wheelinsd/SIDE/raw and /wheelinsd/SIDE/imu "
        "for two modules; poses of a trajectory), rosbag2 (a ROS 2 bag folder: "
        "nav_msgs/Odometry on /odom and /tf, ENU world, FLU body). See docs/formats.md.")
    p.add_argument("path", metavar="PATH", help="capture, raw dump or trajectory CSV")
    p.add_argument("--format", required=True, choices=FORMATS, help="output format")
    p.add_argument("--out", required=True, metavar="FILE",
                   help="file to write (rosbag2: a folder that must not exist)")
    p.add_argument("--model", choices=MODELS, help="measurement model (default from config)")
    p.add_argument("--config", action="append", default=[], metavar="FILE",
                   help="TOML file with a [filter] table over the capture's installation "
                   "record; repeatable, later files win")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override one [filter] key (TOML value syntax), repeatable")
    p.add_argument("--init-from", metavar="TRUTH.csv",
                   help="initial position and heading from this trajectory, as replay does")
    p.set_defaults(func=run)


@dataclass
class Loaded:
    """What an export writes: the trajectory and its log times, and for a capture the raw
    chunks and fused samples with theirs."""

    trajectory: Trajectory
    pose_ns: np.ndarray
    time_base: str
    """``host_utc_ns`` (a live capture's receive stamps on UTC), ``capture_host_ns`` (a
    capture's own record times: simulated, imported) or ``device_ns`` (ns from the first
    sample: a raw dump or a trajectory CSV)."""
    chunks: list[tuple[int | None, bytes]] = field(default_factory=list)
    chunk_ns: np.ndarray | None = None
    chunk_samples: np.ndarray | None = None
    samples: np.ndarray | None = None
    sample_ns: np.ndarray | None = None
    summary: dict[str, object] | None = None
    metadata: dict[str, str] = field(default_factory=dict)
    chunk_devices: list[str | None] | None = None
    """A capture of two modules: each chunk's module (its side), the samples in chunk order."""
    pose_ends: np.ndarray | None = None
    """A capture of two modules: the trajectory rows written once each chunk is."""


def _is_capture(path: str) -> bool:
    """A recording (a capture, raw dump, WID trial folder, Wheel-INS binary: any format of
    `wheelinsd.io.formats`), not a trajectory CSV (text whose first line is a header naming
    ``t_s``)."""
    from firmware_protocol.capture import CAPTURE_MAGIC
    from wheelinsd.io import formats

    if Path(path).is_dir():
        return True
    try:
        with open(path, "rb") as fh:
            head = fh.read(4096)
    except OSError as exc:
        raise UserError(f"{path}: cannot read: {exc.strerror}") from None
    if head.startswith(CAPTURE_MAGIC):
        return True
    if Path(path).suffix.lower() == ".csv" and formats.detect(path).name == formats.FALLBACK:
        return False  # a .csv no recording format reads: the trajectory reader says what is wrong
    return not looks_like_csv(head)


def load(args: argparse.Namespace, need_raw: bool) -> Loaded:
    """The export's one loader: a trajectory CSV as it is, or a capture through the filter."""
    if not _is_capture(args.path):
        if args.init_from or args.config or args.set or args.model:
            raise UserError(f"{args.path}: a trajectory CSV is written as it is; --model, "
                            "--config, --set and --init-from apply to captures only")
        traj = read_csv(args.path)
        return Loaded(traj, np.round(traj.t_s * 1e9).astype(np.int64), "device_ns",
                      metadata={"source": str(args.path)})
    multi = read_pair(args, args.path)
    if multi is not None:
        return _load_pair(args, multi, need_raw)
    return _load_capture(args, need_raw)


def _load_pair(args: argparse.Namespace, multi: MultiCapture, need_raw: bool) -> Loaded:
    """A capture of two modules through the two-wheel fusion as `replay` runs it (the fused
    axle centre); with ``need_raw`` each module's chunks and samples on the host clock, as
    `_load_capture` places one module's, and after each chunk the poses both modules' samples
    so far determine (the rows up to the earlier of their latest samples: the order the live
    daemon publishes them in)."""
    from wheelinsd.commands._pair import fused_core, fused_counters
    from wheelinsd.commands.replay import pair_tables
    from wheelinsd.io.modules import load_modules

    core = fused_core(multi, pair_tables(args, multi))
    traj = core.trajectory()
    model = next(iter(core.wheels.values())).core.config.model
    summary: dict[str, object] = {
        "kind": "export", "source": {"kind": "capture", "name": str(args.path),
                                     "modules": [{"name": m.name, "side": m.side}
                                                 for m in multi.modules],
                                     "track_width_m": multi.track_width_m},
        "samples": sum(m.data.sample_count for m in multi.modules), "model": model,
        "filter_status": core.status.value, "filter_status_reason": core.status_reason,
        "filter_counters": fused_counters(multi, core),
        "ingest_counters": {m.name: dict(m.data.counters) for m in multi.modules}}
    loaded = Loaded(traj, np.zeros(len(traj), dtype=np.int64), "device_ns", summary=summary,
                    metadata={"source": str(args.path), "model": model,
                              "modules": ",".join(f"{m.name}={m.side}" for m in multi.modules),
                              "track_width_m": f"{multi.track_width_m:g}"})
    if not need_raw:
        return loaded
    records: list[tuple[int, int, bytes, int]] = []
    chunked = load_modules(args.path, records=records)
    for whole, alone in zip(multi.modules, chunked.modules, strict=True):
        a, b = whole.data.kept_samples(), alone.data.kept_samples()
        if a.shape != b.shape or not np.array_equal(a, b, equal_nan=True):
            raise UserError(f"{args.path}: module {whole.name}: ingest chunk by chunk gave "
                            "other samples than the whole file: cannot place samples on the "
                            "chunks' receive times")
    sides = [m.side for m in multi.modules]
    by_device = [m.data.kept_samples() for m in multi.modules]
    taken = [0] * len(sides)
    last_record = {d: i for i, (d, *_) in enumerate(records)}
    latest = [-np.inf] * len(sides)
    parts, frontier = [], np.empty(len(records))
    for i, (device, _, _, n) in enumerate(records):
        rows = by_device[device][taken[device]:taken[device] + n]
        taken[device] += n
        parts.append(rows)
        if n:
            latest[device] = float(rows[-1, 0])
        waiting = [latest[d] for d in range(len(sides)) if last_record.get(d, -1) > i]
        frontier[i] = min(waiting) if waiting else np.inf
    samples = np.concatenate(parts or [np.empty((0, 7))])
    per_chunk = np.array([r[3] for r in records], dtype=np.int64)
    t_ns = np.round(samples[:, 0] * 1e9).astype(np.int64)
    utc, loaded.time_base = _utc_offset(multi.metadata)
    chunk_ns = np.array([r[1] for r in records], dtype=np.int64) + utc
    offset = int(np.min(np.repeat(chunk_ns, per_chunk) - t_ns)) if len(samples) else 0
    loaded.chunks = [(host_ns, data) for _, host_ns, data, _ in records]
    loaded.chunk_devices = [sides[r[0]] for r in records]
    loaded.chunk_ns, loaded.chunk_samples = chunk_ns, per_chunk
    loaded.samples, loaded.sample_ns = samples, t_ns + offset
    loaded.pose_ns = np.round(traj.t_s * 1e9).astype(np.int64) + offset
    loaded.pose_ends = np.maximum.accumulate(
        np.searchsorted(traj.t_s, frontier, side="right")) if len(records) else None
    loaded.metadata["time_offset_ns"] = str(offset)
    return _not_before_zero(loaded)


def _load_capture(args: argparse.Namespace, need_raw: bool) -> Loaded:
    from wheelinsd.commands.replay import run_filter
    from wheelinsd.io.formats import read_recording

    data = read_recording(args.path)
    note = damage_note(data.capture)
    if note:
        print(note, file=sys.stderr)
    core, config = run_filter(args, data, record=True)
    traj = core.trajectory()
    samples = data.kept_samples()
    pose = core.pose()
    summary: dict[str, object] = {
        "kind": "export", "source": {"kind": data.kind, "name": str(args.path)},
        "samples": len(samples), "model": config.model, "filter_status": pose.status,
        "filter_status_reason": pose.status_reason, "filter_counters": dict(core.counters),
        "ingest_counters": dict(data.capture.counters) if data.capture else {}}
    loaded = Loaded(traj, np.zeros(len(traj), dtype=np.int64), "device_ns", summary=summary,
                    metadata={"source": str(args.path), "model": config.model})
    if not need_raw:
        return loaded
    t_ns = np.round(samples[:, 0] * 1e9).astype(np.int64)
    if data.kind not in ("capture", "raw"):  # float SI samples read from a file: no link bytes
        loaded.samples, loaded.sample_ns = samples, t_ns
        loaded.pose_ns = np.round(traj.t_s * 1e9).astype(np.int64)
        loaded.chunk_ns = np.empty(0, dtype=np.int64)
        loaded.chunk_samples = np.empty(0, dtype=np.int64)
        return loaded
    chunks, per_chunk = _chunks(args.path, samples)
    host = [h for h, _ in chunks]
    if data.kind == "capture" and len(samples) and all(h is not None for h in host):
        utc, loaded.time_base = _utc_offset(data.metadata)
        chunk_ns = np.array(host, dtype=np.int64) + utc
        # device time on the host clock: the smallest receive-minus-device offset, that of
        # the least-delayed chunk (every sample then precedes its chunk's receive time)
        offset = int(np.min(np.repeat(chunk_ns, per_chunk) - t_ns))
    else:  # a raw dump: no receive times
        offset = 0
        chunk_ns = _device_times(per_chunk, t_ns)
    loaded.chunks, loaded.chunk_ns, loaded.chunk_samples = chunks, chunk_ns, per_chunk
    loaded.samples, loaded.sample_ns = samples, t_ns + offset
    loaded.pose_ns = np.round(traj.t_s * 1e9).astype(np.int64) + offset
    loaded.metadata["time_offset_ns"] = str(offset)
    return _not_before_zero(loaded)


def _not_before_zero(loaded: Loaded) -> Loaded:
    """Log times are unsigned (MCAP, rosbag2): a capture whose records count from 0 and are
    stamped at their first sample (the importers' SI captures) puts its first samples, placed
    before their chunk's stamp, before 0. Then every log time (chunks too) moves later by the
    same amount, stated in the metadata as ``time_shift_ns`` (a chunk's own stamp stays in its
    message's ``host_ns``); any other file is left as it is."""
    times = [a for a in (loaded.chunk_ns, loaded.sample_ns, loaded.pose_ns)
             if a is not None and len(a)]
    low = min((int(a.min()) for a in times), default=0)
    if low >= 0:
        return loaded
    shift = -low
    if loaded.chunk_ns is not None:
        loaded.chunk_ns = loaded.chunk_ns + shift
    if loaded.sample_ns is not None:
        loaded.sample_ns = loaded.sample_ns + shift
    loaded.pose_ns = loaded.pose_ns + shift
    loaded.metadata["time_shift_ns"] = str(shift)
    return loaded


def _device_times(per_chunk: np.ndarray, t_ns: np.ndarray) -> np.ndarray:
    """Log times of a raw dump's chunks: the device time of the first sample each completes;
    a chunk that completes none takes its predecessor's (0 before the first sample)."""
    firsts = np.cumsum(per_chunk) - per_chunk  # index of each chunk's first sample
    has = per_chunk > 0
    times = np.zeros(len(per_chunk), dtype=np.int64)
    times[has] = t_ns[firsts[has]]
    return np.maximum.accumulate(times) if len(times) else times


def _utc_offset(metadata: dict) -> tuple[int, str]:
    """UTC minus the records' clock, and the time base's name: a live recording's
    ``host_clock`` pair (firmware_protocol/SPEC.md section 9) puts its monotonic stamps on UTC;
    without it (simulator, importers) the records' own time is kept (``capture_host_ns``)."""
    clock = metadata.get("host_clock")
    if isinstance(clock, dict):
        wall, mono = clock.get("realtime_ns"), clock.get("monotonic_ns")
        if isinstance(wall, int) and isinstance(mono, int):
            return wall - mono, "host_utc_ns"
    return 0, "capture_host_ns"


def _chunks(path: str, samples: np.ndarray) -> tuple[list[tuple[int | None, bytes]], np.ndarray]:
    """The file's chunks and how many samples each produced, fed through ingest one by one
    as the daemon does; they must be the samples `load_capture` gave (else an error)."""
    from wheelinsd.ingest import Ingest
    from wheelinsd.io.capture_files import open_capture

    ingest = Ingest()
    chunks: list[tuple[int | None, bytes]] = []
    counts: list[int] = []
    parts: list[np.ndarray] = []
    with open_capture(path) as reader:
        for host_ns, data in reader:
            chunks.append((host_ns, data))
            out = ingest.feed(data)
            counts.append(len(out))
            parts.append(out)
    tail = ingest.flush()
    if len(tail):
        if counts:
            counts[-1] += len(tail)
        parts.append(tail)
    got = np.concatenate(parts) if parts else np.empty((0, 7))
    if got.shape != samples.shape or not np.array_equal(got, samples, equal_nan=True):
        raise UserError(f"{path}: ingest chunk by chunk gave other samples than the whole "
                        "file: cannot place samples on the chunks' receive times")
    return chunks, np.array(counts, dtype=np.int64)


def _need(fmt: str) -> None:
    """Refuse a format whose optional package is missing, naming the extra."""
    if fmt not in EXTRAS:
        return
    import importlib

    package, extra = EXTRAS[fmt]
    try:
        importlib.import_module(package)
    except ImportError:
        raise UserError(f"--format {fmt} needs the {package} package: "
                        f"pip install 'wheelinsd[{extra}]'") from None


def run(args: argparse.Namespace) -> int:
    """Export; returns 0. Bad input raises UserError."""
    _need(args.format)
    out = Path(args.out)
    check_outputs({"--out": args.out}, {"PATH": args.path, "--init-from": args.init_from,
                                        **{f"--config {c}": c for c in args.config}})
    if args.format == "rosbag2" and out.exists():
        raise UserError(f"--out {out}: exists; a rosbag2 bag is a new folder")
    loaded = load(args, need_raw=args.format in ("mcap", "rosbag2"))
    traj = loaded.trajectory
    if not len(traj):
        raise UserError(f"{args.path}: no trajectory rows to export")
    what = f"{len(traj)} poses"
    if args.format in ("csv", "tum"):  # the trajectory writers of the format registry
        from wheelinsd.io import formats

        formats.write_trajectory(out, traj, args.format)
    elif args.format == "mcap":
        from wheelinsd.io.mcap import write_mcap

        with progress(len(traj), "export", unit="pose") as bar:
            count = write_mcap(out, traj, loaded.pose_ns, time_base=loaded.time_base,
                               chunks=loaded.chunks, chunk_ns=loaded.chunk_ns,
                               chunk_samples=loaded.chunk_samples, samples=loaded.samples,
                               sample_ns=loaded.sample_ns, chunk_devices=loaded.chunk_devices,
                               pose_ends=loaded.pose_ends, summary=loaded.summary,
                               metadata=loaded.metadata,
                               progress=lambda n: bar.update(n - bar.n))
        what = f"{count} messages ({len(traj)} poses, {len(loaded.chunks)} raw chunks" + (
            f" of modules {', '.join(map(str, dict.fromkeys(loaded.chunk_devices)))})"
            if loaded.chunk_devices else ")")
    else:
        from wheelinsd.io.rosbag2 import write_rosbag2

        with progress(len(traj), "export", unit="pose") as bar:
            count = write_rosbag2(out, traj, loaded.pose_ns,
                                  progress=lambda n: bar.update(n - bar.n))
        what = f"{count} messages ({len(traj)} /odom, {len(traj)} /tf)"
    print(f"{args.path}: wrote {out} ({args.format}): {what}; time base {loaded.time_base}",
          file=sys.stderr)
    return 0
