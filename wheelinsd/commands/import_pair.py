"""`wheelinsd import pair LEFT RIGHT`: two modules' own recordings into one capture of both.

Each module of a two-wheel vehicle may record alone: its SD card's raw link bytes, or a capture
of its own (another system's logger: a Wheel-INS binary per wheel). The fusion (`replay`,
`compare`, `eval`, `batch` on a capture of two modules, docs/filter.md "Two wheels") needs
both on one timeline with the track width between them.
This writes a capture of two devices (SPEC.md 9.2) holding each recording's link bytes as they
are (nothing re-encoded: ingest reads the same frames; a Wheel-INS binary's float64 samples
as IMU_SI_BATCH frames, as `import wheelins-bin` writes them), each device placed by
``time_origin_s`` on the clock of the one that started first (so no time is negative). The
two clocks are aligned, unless ``--clock-offset`` gives the offset, by the normalised
cross-correlation of the two wheels' rotation rates |w| (two wheels of one vehicle turn at
nearly the same rate), as `import wid` aligns a WID pair, and refused when the peak is not
confident (docs/data-wid.md, "Clock alignment").
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import heapq
import os
from pathlib import Path

import numpy as np

from firmware_protocol import CaptureError, ChipLayout
from wheelinsd.bounds import IMU_RATE_HZ, TRACK_WIDTH_M
from wheelinsd.errors import UserError
from wheelinsd.io import clock, formats, installation
from wheelinsd.io.capture_files import open_capture
from wheelinsd.io.modules import is_multi
from wheelinsd.io.paths import check_outputs
from wheelinsd.io.recording import Recording
from wheelinsd.io.samples_to_capture import si_records, write_device_records

SIDES = ("left", "right")
LINK = ("capture", "raw")
"""Recordings of the modules' own link bytes (a capture or a raw dump): copied as they are."""
CONVERTED = ("wheelins-bin",)
"""Recordings of float SI samples in b: written as IMU_SI_BATCH frames, as `import
wheelins-bin` writes one (no quantisation)."""
SMOOTH_S = 0.5
"""The rotation rates are averaged over this before they are correlated (as a WID pair's)."""


def register(fmt: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add `import pair` (its --config/--set are added with the other formats')."""
    p = fmt.add_parser(
        "pair", help="two modules' own recordings (capture, raw dump, Wheel-INS binary) into "
        "one capture",
        description="Put the recordings of a vehicle's two wheel modules (each a capture or a "
        "raw dump of its link bytes, e.g. from its SD card) into one capture of two devices "
        "that the two-wheel fusion reads, the clocks aligned by the wheels' rotation rates "
        "(docs/formats.md, 'Two modules' own recordings').")
    p.add_argument("left", metavar="LEFT", help="the left wheel module's recording")
    p.add_argument("right", metavar="RIGHT", help="the right wheel module's recording")
    p.add_argument("--track-width", type=TRACK_WIDTH_M.arg(), required=True, metavar="M",
                   help="distance between the two wheel centres, m (0.1..5)")
    p.add_argument("--track-width-std", type=float, metavar="M",
                   help="how well the track width is known, m (default: the fusion's, 0.01)")
    p.add_argument("--names", metavar="LEFT,RIGHT",
                   help="the modules' names (default: the files' names)")
    p.add_argument("--rate", type=IMU_RATE_HZ.arg(), metavar="HZ",
                   help="a Wheel-INS binary input: its output rate, Hz (default 200)")
    p.add_argument("--clock-offset", type=float, metavar="S",
                   help="t_right = t_left + S, each recording's time from its first sample "
                   "(default: found from the rotation rates; refused when not trustworthy)")
    p.add_argument("--module-config", action="append", default=[], metavar="SIDE=FILE",
                   help="a TOML file with a [filter] table for the module on SIDE (left or "
                   "right) only, over --config; repeatable")
    p.add_argument("--out", required=True, metavar="CAPTURE", help="capture file to write")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """`import pair`: read both, align their clocks, write the capture of both."""
    if args.track_width_std is not None and not 0.0 <= args.track_width_std < args.track_width:
        raise UserError(f"--track-width-std {args.track_width_std!r}: expected 0 or more and "
                        "less than the track width")
    paths = {"left": args.left, "right": args.right}
    names = _names(args.names, paths)
    own = _module_configs(args.module_config)
    check_outputs({"--out": args.out}, {f"{s.upper()}": p for s, p in paths.items()})
    recs = {s: _read(p, args.rate) for s, p in paths.items()}
    if args.rate is not None and not any(r.kind in CONVERTED for r in recs.values()):
        raise UserError("--rate: only for a Wheel-INS binary input (neither is one)")
    offset, how = _offset(args.clock_offset, recs)
    devices, lines = [], []
    for side in SIDES:
        rec = recs[side]
        configs = [*args.config, *own.get(side, [])]
        if configs or args.set:
            record, line = installation.record_for_import(configs, args.set)
        else:  # the module's own record, where its capture holds one
            record = rec.metadata.get(installation.METADATA_KEY)
            line = ("installation: the recording's own" if record else
                    "installation: none recorded (replays will use the built-in defaults "
                    "unless given --config or --set)")
        # t_right = t_left + offset: the right's first sample is at -offset on the left's clock
        origin = {"left": max(offset, 0.0), "right": max(-offset, 0.0)}[side]
        entry: dict = {"name": names[side], "side": side, "time_origin_s": origin,
                       "source": os.path.abspath(rec.path), "source_kind": rec.kind,
                       "source_sha256": _sha256(rec.path)}
        if record:
            entry[installation.METADATA_KEY] = record
        devices.append(entry)
        lines.append(f"{names[side]} ({side}): {rec.sample_count} samples over "
                     f"{rec.duration:.1f} s; {line}")
    vehicle: dict = {"track_width_m": args.track_width, "from": "--track-width"}
    if args.track_width_std is not None:
        vehicle["track_width_std_m"] = args.track_width_std
    meta = {"source": "wheelinsd import pair", "devices": devices, "vehicle": vehicle,
            "pair_clock": how}
    _write(args.out, meta, [recs[s] for s in SIDES])
    print("\n".join(lines))
    first = names["left"] if offset <= 0.0 else names["right"]
    print(f"pair: {names['left']} left, {names['right']} right; track width "
          f"{args.track_width:g} m (given); common timeline: {first}'s clock (it started "
          f"first); t_{names['right']} = t_{names['left']} {offset:+.4f} s ({how['describe']})")
    print(f"wrote {args.out}")
    return 0


def _names(given: str | None, paths: dict[str, str]) -> dict[str, str]:
    if given is None:
        stems = {s: Path(p).stem or s for s, p in paths.items()}
        return stems if stems["left"] != stems["right"] else {s: s for s in SIDES}
    names = [n.strip() for n in given.split(",")]
    if len(names) != 2 or not all(names) or names[0] == names[1]:
        raise UserError(f"--names {given}: give two different names, LEFT,RIGHT")
    return dict(zip(SIDES, names, strict=True))


def _module_configs(items: list[str]) -> dict[str, list[str]]:
    own: dict[str, list[str]] = {}
    for item in items:
        side, sep, path = item.partition("=")
        if not sep or side not in SIDES or not path:
            raise UserError(f"--module-config {item!r}: expected SIDE=FILE with SIDE left or "
                            "right")
        own.setdefault(side, []).append(path)
    return own


def _read(path: str, rate_hz: float | None) -> Recording:
    """One module's recording (its samples for the clock alignment)."""
    if is_multi(path):
        raise UserError(f"{path}: already a capture of several modules")
    reader = formats.detect(path, None)
    if reader.name not in LINK + CONVERTED:
        raise UserError(f"{path}: a {reader.name} ({reader.description}); `import pair` takes "
                        "one module's recording each: a capture or a raw dump of its link, or "
                        "a Wheel-INS binary (a WID trial's pair: `import wid --imu IMU4,IMU2`)")
    rec = reader.read(Path(path), formats.ReadOptions(
        rate_hz=rate_hz if reader.name in CONVERTED else None))
    if rec.sample_count == 0:
        raise UserError(f"{path}: no IMU samples in the file")
    return rec


def _offset(given: float | None, recs: dict[str, Recording]) -> tuple[float, dict]:
    """t_right = t_left + offset, each from its first sample; and how it was found."""
    if given is not None:
        if not np.isfinite(given):
            raise UserError(f"--clock-offset {given!r}: expected seconds")
        return float(given), {"offset_s": float(given), "from": "--clock-offset",
                              "describe": "given"}
    a, b = (recs[s].kept_samples() for s in SIDES)
    span = max(a[-1, 0] - a[0, 0], b[-1, 0] - b[0, 0])
    fit = clock.align_rates(a[:, 0], np.linalg.norm(a[:, 1:4], axis=1), b[:, 0],
                            np.linalg.norm(b[:, 1:4], axis=1), span, SMOOTH_S)
    left, right = (recs[s].path for s in SIDES)
    if fit is None:
        raise UserError(f"{left} and {right}: the recordings overlap too little to align "
                        "their clocks; give --clock-offset")
    if not fit.confident:
        raise UserError(f"{right}: its clock against {left}'s is not confident from the "
                        f"rotation rates ({fit.describe()}; needs a correlation of at least "
                        f"{clock.MIN_PEAK} and a margin of {clock.MIN_MARGIN}: both wheels "
                        "must have turned, with some changes of speed); give --clock-offset")
    return fit.offset_s, {"offset_s": fit.offset_s, "from": "rotation rates",
                          "peak": fit.peak, "margin": fit.margin,
                          "describe": f"from the rotation rates, {fit.describe()}"}


def _sha256(path: str) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(1 << 20):
            digest.update(block)
    return digest.hexdigest()


def _write(out: str, meta: dict, recs: list[Recording]) -> None:
    """Each recording's records as they are, in their order (a raw dump's chunks at host
    time 0), or a converted one's SI frames; the two interleaved by host time from each one's
    first record."""
    per_device: list[list[tuple[int, int, bytes]]] = []
    for device, rec in enumerate(recs):
        if rec.kind in CONVERTED:  # its samples are in b: a chip at the centre, unrotated
            assert rec.device_info is not None
            info = dataclasses.replace(rec.device_info, chip_count=1, chips=(ChipLayout(),))
            s = rec.kept_samples()
            per_device.append(si_records(out, device, s[:, 0], s[:, 1:4], s[:, 4:7], info,
                                         None))
            continue
        records: list[tuple[int, int, bytes]] = []
        try:
            with open_capture(rec.path) as reader:
                first = None
                for host_ns, data in reader:
                    if host_ns is not None and first is None:
                        first = host_ns
                    records.append((0 if host_ns is None else host_ns - (first or 0),
                                    device, data))
        except CaptureError as exc:
            raise UserError(str(exc)) from exc
        per_device.append(records)
    merged = heapq.merge(*per_device, key=lambda r: r[0])  # never reorders one device's
    write_device_records(out, meta, ((max(h, 0), d, data) for h, d, data in merged),
                         len(recs))
