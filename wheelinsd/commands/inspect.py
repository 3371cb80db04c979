"""`wheelinsd inspect PATH [--json]`: what a recording holds and how healthy it is: for a capture
or raw dump the link's frames and errors (a capture of several modules: per module), for other
formats the samples, rate and truth."""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict

from firmware_protocol.capture import MULTI_DEVICE_VERSION
from wheelinsd.commands._inputs import INPUT_HELP, add_input_options, read_input, read_pair
from wheelinsd.errors import UserError
from wheelinsd.io import installation
from wheelinsd.io.capture_files import CaptureData
from wheelinsd.io.installation import METADATA_KEY
from wheelinsd.io.modules import MultiCapture
from wheelinsd.io.recording import Recording


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the `inspect` subcommand."""
    p = subparsers.add_parser(
        "inspect",
        help="summarise a recording: frames, samples, rate, errors, device info",
        description="Read a capture file or raw byte dump and report duration, frames by type, "
                    "IMU samples and rate, CRC failures, skipped bytes, sequence gaps, the "
                    "truncated tail and the device info. The file is streamed (bounded memory "
                    "whatever its size). Exit status 2 when it cannot be read, is empty or holds "
                    "no valid frame (the report is printed first). A capture of several "
                    "modules (format version 2) is reported per module (its name, side, source "
                    "and installation record), with the track width and the timeline. Other "
                    "formats (WID trials, Wheel-INS binaries) report their samples, rate, "
                    "device info and truth.",
    )
    p.add_argument("path", help=INPUT_HELP)
    add_input_options(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def summary(data: CaptureData) -> dict:
    """The report as a JSON-ready dict."""
    c = data.counters
    n = data.sample_count
    info = data.device_info
    return {
        "path": data.path,
        "kind": data.kind,
        "file_bytes": data.file_bytes,
        "duration_s": round(data.duration, 6),
        "host_span_s": None if data.host_span_s is None else round(data.host_span_s, 6),
        "frames": c["frames"],
        "frames_by_type": dict(sorted(data.frames_by_type.items())),
        "samples": n,
        "rate_hz": round((n - 1) / data.duration, 3) if n > 1 and data.duration > 0 else None,
        "crc_errors": c["crc_errors"],
        "bytes_in": c["bytes_in"],
        "bytes_skipped": c["bytes_skipped"],
        "seq_gaps": c["seq_gaps"],
        "unknown_types": c["unknown_types"],
        "unsupported_versions": c["unsupported_versions"],
        "malformed": c["malformed"],
        "truncated_bytes": data.truncated_bytes,
        "missed_samples": c["missed_samples"],
        "sample_gaps": c["gaps"],
        "duplicates": c["duplicates"],
        "out_of_order": c["out_of_order"],
        "clock_errors": c["clock_errors"],
        "clock_rebases": c["clock_rebases"],
        "device_restarts": c["device_restarts"],
        "samples_dropped": c["samples_dropped"],
        "chips_dropped": c["chips_dropped"],
        "device_info": None if info is None else asdict(info),
        "status": None if data.status is None else {
            k: int(v) for k, v in asdict(data.status).items()},
        "metadata": data.metadata,
    }


def _text(s: dict) -> str:
    lines = [
        f"{s['path']} ({s['kind']}, {s['file_bytes']} bytes)",
        f"  duration      {s['duration_s']:.3f} s device clock"
        + ("" if s["host_span_s"] is None else f", {s['host_span_s']:.3f} s host clock"),
        f"  frames        {s['frames']}"
        + "".join(f"  {k}={v}" for k, v in s["frames_by_type"].items()),
        f"  IMU samples   {s['samples']}"
        + ("" if s["rate_hz"] is None else f" at {s['rate_hz']:.2f} Hz"),
        f"  missed        {s['missed_samples']} samples in {s['sample_gaps']} gaps;"
        f" {s['duplicates']} duplicates, {s['out_of_order']} out of order,"
        f" {s['samples_dropped']} with no valid chip",
        f"  device clock  {s['clock_errors']} samples off their counter step,"
        f" {s['clock_rebases']} re-bases, {s['device_restarts']} device restarts",
        f"  CRC errors    {s['crc_errors']}",
        f"  bytes         {s['bytes_in']} in, {s['bytes_skipped']} skipped",
        f"  seq gaps      {s['seq_gaps']}",
        f"  other frames  {s['unknown_types']} unknown type, {s['unsupported_versions']}"
        f" unsupported version, {s['malformed']} malformed",
        f"  truncated     {s['truncated_bytes']} bytes at the tail",
    ]
    info = s["device_info"]
    if info is None:
        lines.append("  device info   none in stream (defaults applied)")
    else:
        lines.append(
            f"  device info   firmware {info['firmware_version']}, serial {info['serial']},"
            f" {info['chip_count']} chips, +-{info['gyro_range_dps']} dps,"
            f" +-{info['accel_range_g']} g, {info['output_rate_hz']:g} Hz, samples "
            f"{info.get('imu_sample') or 'not stated (protocol 1.0)'}")
        for i, chip in enumerate(info["chips"]):
            pos = ", ".join(f"{v * 1000:.1f}" for v in chip["position_m"])
            lines.append(f"    chip {i}      at ({pos}) mm")
    if s["status"] is not None:
        st = s["status"]
        lines.append(f"  status        battery {st['battery_pct']} %, sd_state {st['sd_state']},"
                     f" dropped {st['dropped_samples']}, uptime {st['uptime_s']} s")
    if s["metadata"]:
        lines.append(f"  metadata      {json.dumps(s['metadata'], sort_keys=True)}")
    return "\n".join(lines)


def nothing_decodable(s: dict) -> str | None:
    """Why the report describes no data at all (an empty file, or not one valid frame in it),
    or None when at least one frame decoded."""
    if s["frames"]:
        return None
    if s["file_bytes"] == 0:
        return f"{s['path']}: empty file (0 bytes), nothing to inspect"
    if s["bytes_in"] == 0:
        return f"{s['path']}: a {s['kind']} with no link data in it ({s['file_bytes']} bytes)"
    return (f"{s['path']}: nothing decodable: no valid frame in {s['bytes_in']} bytes of link data"
            f" ({s['bytes_skipped']} skipped, {s['crc_errors']} CRC errors); not a capture or raw"
            " dump of the module's protocol (firmware_protocol/SPEC.md)")


def recording_summary(rec: Recording) -> dict:
    """The report of a recording in a format other than the module's own, as a JSON-ready dict
    (the keys a capture's report shares, and its truth)."""
    info = rec.device_info
    n = rec.sample_count
    truth = rec.truth
    return {
        "path": rec.path,
        "kind": rec.kind,
        "file_bytes": rec.file_bytes,
        "duration_s": round(rec.duration, 6),
        "samples": n,
        "rate_hz": round((n - 1) / rec.duration, 3) if n > 1 and rec.duration > 0 else None,
        "device_info": None if info is None else asdict(info),
        "truth": None if truth is None else {
            "epochs": len(truth), "duration_s": round(float(truth.t_s[-1] - truth.t_s[0]), 6),
            "distance_m": round(float(truth.distance_m[-1]), 3)},
        "metadata": rec.metadata,
    }


def _recording_text(s: dict) -> str:
    lines = [f"{s['path']} ({s['kind']}, {s['file_bytes']} bytes)",
             f"  duration      {s['duration_s']:.3f} s device clock",
             f"  IMU samples   {s['samples']}"
             + ("" if s["rate_hz"] is None else f" at {s['rate_hz']:.2f} Hz")
             + " (float64 SI, not quantised)"]
    info = s["device_info"]
    if info is not None:
        lines.append(f"  device info   {info['firmware_version']}, serial {info['serial']}, "
                     f"{info['output_rate_hz']:g} Hz, samples {info.get('imu_sample')}")
    truth = s["truth"]
    lines.append("  truth         none" if truth is None else
                 f"  truth         {truth['epochs']} epochs over {truth['duration_s']:.1f} s, "
                 f"{truth['distance_m']:.1f} m")
    if s["metadata"]:
        lines.append(f"  metadata      {json.dumps(s['metadata'], sort_keys=True)}")
    return "\n".join(lines)


PAIR_KEYS = ("path", "kind", "file_bytes", "truncated_bytes")
"""The keys of a module's report that are the file's, reported once for a capture of several."""


def pair_summary(multi: MultiCapture) -> dict:
    """The report of a capture of several modules as a JSON-ready dict: the file's keys, the
    vehicle and timeline metadata, and per module (in the file's device order) the single
    capture's report of its own stream, its name, side, source, time span on the common
    timeline and installation record."""
    first = multi.modules[0].data
    modules = []
    for m in multi.modules:
        own = summary(m.data)
        meta = dict(own.pop("metadata"))
        for key in PAIR_KEYS:
            own.pop(key)
        modules.append({
            "name": m.name, "side": m.side, "source": meta.get("source"),
            "t_first_s": m.first_t_s, "t_last_s": m.last_t_s, **own,
            "installation": meta.get(METADATA_KEY)})
    meta = multi.metadata
    return {
        "path": multi.path, "kind": first.kind, "format_version": MULTI_DEVICE_VERSION,
        "file_bytes": first.file_bytes, "truncated_bytes": first.truncated_bytes,
        "track_width_m": multi.track_width_m, "track_from": multi.track_from,
        "track_width_std_m": multi.track_width_std_m,
        "timeline": meta.get("timeline"), "modules": modules,
        "metadata": {k: v for k, v in meta.items()
                     if k not in ("devices", "vehicle", "timeline", METADATA_KEY)}}


def _default_track_std() -> float:
    from wheelinsd.core.dual import AxleConfig

    return AxleConfig(1.0).track_width_std_m  # any valid track: the default does not depend


def _pair_text(s: dict) -> str:
    timeline = s["timeline"]
    lines = [f"{s['path']} ({s['kind']} of {len(s['modules'])} modules, format version "
             f"{s['format_version']}, {s['file_bytes']} bytes)",
             f"  track width   {s['track_width_m']:g} m ({s['track_from']}), +- "
             + (f"{s['track_width_std_m']:g} m" if s["track_width_std_m"] is not None
                else f"{_default_track_std():g} m (the fusion's default: the capture records "
                "no track_width_std_m)"),
             "  timeline      " + ("each device's time_origin_s on one clock (as imported or "
                                   "simulated)" if timeline is None
                                   else json.dumps(timeline, sort_keys=True)),
             f"  truncated     {s['truncated_bytes']} bytes at the tail"]
    for m in s["modules"]:
        span = ("no samples" if m["t_first_s"] is None
                else f"{m['t_first_s']:.3f} .. {m['t_last_s']:.3f} s on the common timeline")
        lines.append(f"  module {m['name']} ({m['side']}), source {m['source'] or 'not stated'}"
                     f", {span}")
        own = {**m, **{k: s[k] for k in PAIR_KEYS}, "metadata": {}}
        lines += ["  " + line.replace("s device clock", "s common timeline")
                  for line in _text(own).splitlines()[1:]
                  if not line.lstrip().startswith("truncated")]
        lines.append(f"    installation  {installation.describe(m['installation'])}")
    if s["metadata"]:
        lines.append(f"  metadata      {json.dumps(s['metadata'], sort_keys=True)}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Stream the file (bounded memory), print the report; a bad file raises UserError (exit 2),
    and so does a file with nothing decodable in it, after its report."""
    multi = read_pair(args, args.path, keep_samples=False, note_damage=False)
    if multi is not None:
        s = pair_summary(multi)
        print(json.dumps(s, sort_keys=True) if args.json else _pair_text(s))
        for m in s["modules"]:
            problem = nothing_decodable({**m, "path": f"{s['path']} (module {m['name']})",
                                         "kind": "capture", "file_bytes": s["file_bytes"]})
            if problem:
                raise UserError(problem)
        return 0
    rec = read_input(args, args.path, keep_samples=False, report=not args.json,
                     note_damage=False)
    if rec.capture is None:
        r = recording_summary(rec)
        print(json.dumps(r, sort_keys=True) if args.json else _recording_text(r))
        return 0
    s = summary(rec.capture)
    print(json.dumps(s, sort_keys=True) if args.json else _text(s))
    problem = nothing_decodable(s)
    if problem:
        raise UserError(problem)
    return 0
