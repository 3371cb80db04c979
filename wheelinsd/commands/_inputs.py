"""The recording a command reads, in any registered format, and the options that pick it.

`replay`, `compare`, `calibrate` and `inspect` share these options, so every format the registry
reads (`wheelinsd.io.formats`) is accepted by each of them the same way. A capture of two wheel
modules (SPEC.md 9.2) is not one recording: `read_pair` tells it apart, for the commands that
run the two-wheel fusion (`replay`, `compare`, `batch`).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from wheelinsd.bounds import IMU_RATE_HZ
from wheelinsd.errors import UserError
from wheelinsd.io import formats
from wheelinsd.io.capture_files import CaptureData
from wheelinsd.io.modules import MultiCapture, is_multi, load_modules
from wheelinsd.io.recording import Recording
from wheelinsd.io.wid_trial import CLOCK_OFFSET_S

FLAGS = {"imu": "--imu", "rate_hz": "--rate", "clock_offset_s": "--clock-offset",
         "side": "--side"}
"""The `ReadOptions` fields and the flags that give them."""
INPUT_HELP = ("capture, raw dump, WID trial folder (with --imu) or Xsens file, or Wheel-INS "
              "binary; the format is detected (--input-format to name it)")


def add_input_options(p: argparse.ArgumentParser) -> None:
    """``--input-format``, ``--imu`` and ``--rate``."""
    p.add_argument("--input-format", metavar="NAME",
                   help="read the input as this format instead of detecting it: "
                   f"{', '.join(formats.BUILTIN_READERS)} or a registered one "
                   "(docs/formats.md)")
    p.add_argument("--imu", metavar="NAME",
                   help="WID trial folder: the wheel IMU's file, e.g. IMU3")
    p.add_argument("--clock-offset", type=CLOCK_OFFSET_S.arg(), metavar="S",
                   help="WID trial: t_imu = t_gnss + S (default: found by cross-correlation, "
                   "refused when not trustworthy)")
    p.add_argument("--side", choices=("left", "right"),
                   help="WID trial: the wheel's side (default: the WID file's documented side)")
    p.add_argument("--rate", type=IMU_RATE_HZ.arg(), metavar="HZ",
                   help="Wheel-INS binary: its output rate, Hz, 1..2000 (default 200)")


def add_format_option(p: argparse.ArgumentParser, what: str) -> None:
    """``--format NAME``: the trajectory writer of ``what`` (checked by the command before it
    starts work, so registered writers count)."""
    p.add_argument("--format", default="csv", metavar="NAME",
                   help=f"{what} format: csv (truth CSV with std columns, the default), tum "
                   "(TUM for evo), or a registered trajectory writer (docs/formats.md)")


def damage_note(data: CaptureData | None, tail: bool = True) -> str | None:
    """One stderr line saying what a capture or raw dump lost on its link or disk (CRC errors,
    skipped bytes, missed samples, a tail cut off; ``tail=False``: not the file's tail, said
    once for a capture of several modules), None when nothing: the filter runs over what is
    left, and its own counters do not show it."""
    if data is None:
        return None
    c = data.counters
    parts = [f"{c['crc_errors']} CRC errors" if c["crc_errors"] else "",
             f"{c['bytes_skipped']} bytes skipped" if c["bytes_skipped"] else "",
             f"{c['malformed']} malformed frames" if c["malformed"] else "",
             (f"{c['missed_samples']} samples missed in {c['gaps']} gaps"
              if c["missed_samples"] else ""),
             f"{data.truncated_bytes} bytes cut off at the tail"
             if tail and data.truncated_bytes else ""]
    said = ", ".join(p for p in parts if p)
    return f"note: {data.path}: {said} (wheelinsd inspect: the whole report)" if said else None


def _trajectory_csv(path: str) -> bool:
    """True when ``path`` is a file that starts with a trajectory CSV's header."""
    from wheelinsd.io.trajectory_files import looks_like_csv

    try:
        with open(path, "rb") as fh:
            return looks_like_csv(fh.read(formats.HEAD_BYTES * 64))
    except OSError:
        return False  # the reader names the problem


def read_input(args: argparse.Namespace, path: str, keep_samples: bool = True,
               report: bool = True, note_damage: bool = True) -> Recording:
    """The recording at ``path`` with the options in ``args``; what the reader found goes to
    stderr when ``report`` (with what a capture lost, `damage_note`, when ``note_damage``)."""
    given = {field: getattr(args, flag.lstrip("-").replace("-", "_"), None)
             for field, flag in FLAGS.items()}
    forced = getattr(args, "input_format", None)
    if forced is None and not Path(path).exists():  # before any format's options are judged
        raise UserError(f"{path}: no such file or directory")
    reader = formats.detect(path, forced)
    if reader.name == formats.FALLBACK and forced is None and _trajectory_csv(path):
        raise UserError(f"{path}: a trajectory CSV (its header names t_s), not a recording; "
                        "a truth goes to --truth or --init-from, an estimate to eval or export")
    unused = [FLAGS[f] for f, v in given.items() if v is not None and f not in reader.options]
    if unused:
        raise UserError(f"{', '.join(unused)}: not an option of a {reader.name} ({path}: "
                        f"{reader.description})")
    options = formats.ReadOptions(**given, keep_samples=keep_samples)
    recording = reader.read(Path(path), options)
    if report:
        note = damage_note(recording.capture) if note_damage else None
        for line in [*recording.lines, *([note] if note else [])]:
            print(line, file=sys.stderr)
    return recording


def read_pair(args: argparse.Namespace | None, path: str, keep_samples: bool = True,
              note_damage: bool = True) -> MultiCapture | None:
    """The capture of several modules at ``path`` read per module, or None when ``path`` is
    anything else (then `read_input` reads it). The single-recording options do not apply to
    it and are refused, naming them. ``keep_samples=False``: counts and spans only;
    ``note_damage``: what each module (and the file's tail) lost to stderr (`damage_note`)."""
    forced = None if args is None else getattr(args, "input_format", None)
    if forced not in (None, "capture") or not is_multi(path):
        return None
    given = [flag for field, flag in FLAGS.items()
             if args is not None and getattr(args, flag.lstrip("-").replace("-", "_"), None)
             is not None]
    if given:
        raise UserError(f"{', '.join(given)}: not an option of a capture of several modules "
                        f"({path})")
    multi = load_modules(path, keep_samples=keep_samples)
    if note_damage:
        notes = [damage_note(m.data, tail=False) for m in multi.modules]
        first = multi.modules[0].data if multi.modules else None
        if first is not None and first.truncated_bytes:
            notes.append(f"note: {path}: {first.truncated_bytes} bytes cut off at the tail")
        for note in notes:
            if note:
                print(note, file=sys.stderr)
    return multi
