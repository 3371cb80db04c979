"""`wheelinsd calibrate radius|mounting`: wheel radius and mounting angles from a capture.

A capture of two wheel modules (format version 2) is calibrated per module: each on its own
samples, against its own installation record (under ``--config``/``--set``, as `replay` and
`compare` resolve it), and for the radius against its own wheel centre's path, the truth (the
axle centre) moved a half track to the wheel's side (`calibration.wheel_distance`).
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import TypeVar

import numpy as np

from wheelinsd.analysis import calibration
from wheelinsd.bounds import SEGMENT_M
from wheelinsd.commands._inputs import INPUT_HELP, add_input_options, read_input, read_pair
from wheelinsd.core.dual import side_sign
from wheelinsd.errors import UserError
from wheelinsd.io.installation import Resolved, for_capture
from wheelinsd.io.modules import MultiCapture
from wheelinsd.io.trajectory_files import read_csv
from wheelinsd.trajectory import Trajectory


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add `calibrate` with `radius` and `mounting`."""
    p = subparsers.add_parser("calibrate", help="wheel radius and mounting angles from data",
                              description="Estimate the wheel radius (against a reference "
                              "trajectory) or the IMU's mounting angles from a capture.")
    what = p.add_subparsers(dest="what", metavar="WHAT", required=True)
    r = what.add_parser("radius", help="wheel radius from a reference distance",
                        description="Radius = reference distance / integrated x-gyro rotation "
                        "(bias from the static start); uncertainty from SEGMENT-metre pieces. "
                        "Also prints the mounting angles seen in the data. A capture of two "
                        "modules is calibrated per module, each against its own wheel centre's "
                        "path (the truth moved a half track to its side).")
    r.add_argument("capture", metavar="RECORDING",
                   help="recording of a drive that starts at a standstill: " + INPUT_HELP)
    r.add_argument("--truth", metavar="TRUTH.csv",
                   help="reference trajectory of the same drive (its distance column; default: "
                   "the recording's own, e.g. a WID trial's GNSS)")
    r.add_argument("--segment", type=SEGMENT_M.arg(), default=100.0, metavar="M",
                   help="piece length for the uncertainty, metres, 1..1e6 (default 100)")
    r.add_argument("--json", action="store_true", help="print one JSON object")
    r.set_defaults(func=run_radius)
    m = what.add_parser("mounting", help="mounting pitch/heading angles from the rotation axis",
                        description="Mounting angles (paper eq. 3): the wheel's rotation axis "
                        "seen in the IMU frame while rolling gives the pitch and heading of the "
                        "IMU relative to the wheel (roll about the axle is not observable). "
                        "Needs a static start (for the gyro bias) and some rolling. A capture of "
                        "two modules is calibrated per module.")
    m.add_argument("capture", metavar="RECORDING",
                   help="recording with some rolling: " + INPUT_HELP)
    m.add_argument("--json", action="store_true", help="print one JSON object")
    m.set_defaults(func=run_mounting)
    for sub in (r, m):
        add_input_options(sub)
        sub.add_argument("--config", action="append", default=[], metavar="FILE",
                         help="TOML file with a [filter] table, over the capture's "
                         "installation record: the values the estimates are compared with")
        sub.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                         help="override one [filter] key (TOML value syntax), repeatable")
        sub.add_argument("--module", metavar="NAME",
                         help="a capture of two modules: calibrate this module only (default: "
                         "each, on its own samples and installation record)")


T = TypeVar("T")

PER_MODULE = ("each wheel's figures go in its own module's [filter] keys: the file of "
              "`wheelinsd import wid ... --module-config NAME=FILE`, or the daemon's "
              "[modules.SIDE] table (docs/daemon.md, \"Two modules\"); --config and --set "
              "apply to both wheels of a pair")


@dataclass
class Wheel:
    """One module to calibrate: its samples, installation and the truth it carries; ``name``
    and ``side`` for a module of a capture of several (None: a one-module recording)."""

    label: str
    """What its errors name: the file, or ``FILE[MODULE]``."""
    samples: np.ndarray
    installation: Resolved
    truth: Trajectory | None = None
    name: str | None = None
    side: str | None = None


def _enough(path: str, samples: np.ndarray) -> None:
    """Refuse a recording (or module) with fewer than 10 IMU samples, naming it."""
    if len(samples) < 10:
        raise UserError(f"{path}: only {len(samples)} IMU samples")


def _no_truth(args: argparse.Namespace, multi: MultiCapture | None) -> UserError:
    """The refusal of a radius calibration that has no reference trajectory."""
    what = "" if multi is None else " (a capture of two modules)"
    return UserError(f"--truth: required: {args.capture}{what} carries no reference trajectory")


def _samples(args: argparse.Namespace, need_truth: bool
             ) -> tuple[np.ndarray, Resolved, Trajectory | None]:
    """The recording's samples, its installation (recording < --config < --set), reported, and
    the truth it carries (``need_truth``: refused first, before anything is printed, when it
    carries none)."""
    try:
        data = read_input(args, args.capture)
    except (OSError, ValueError) as exc:
        raise UserError(str(exc)) from None
    _enough(args.capture, data.kept_samples())
    if need_truth and data.truth is None:
        raise _no_truth(args, None)
    installation = for_capture(data, args.config, args.set)
    installation.config()
    installation.report()
    return data.kept_samples(), installation, data.truth


def _wheels(args: argparse.Namespace, need_truth: bool = False
            ) -> tuple[list[Wheel], MultiCapture | None]:
    """The modules to calibrate: the recording's one, or those of a capture of several
    (``--module`` picks one), each with its installation reported on stderr. ``need_truth``:
    the calibration needs a reference trajectory and ``--truth`` gave none, so a recording
    that carries none (a capture of several never does) is refused before any report."""
    from wheelinsd.commands._pair import module_installations

    multi = read_pair(args, args.capture)
    if multi is None:
        if args.module is not None:
            raise UserError(f"--module {args.module}: {args.capture} is not a capture of "
                            "several modules: it holds one stream, calibrated as a whole")
        samples, installation, truth = _samples(args, need_truth)
        return [Wheel(args.capture, samples, installation, truth)], None
    picked = [m for m in multi.modules if args.module in (None, m.name)]
    if not picked:
        raise UserError(f"--module {args.module}: {args.capture} holds no such module; its "
                        f"modules are {', '.join(f'{m.name} ({m.side})' for m in multi.modules)}")
    for m in picked:
        _enough(m.data.path, m.data.kept_samples())
    if need_truth:
        raise _no_truth(args, multi)
    resolved = module_installations(multi, args.config, args.set, picked)
    return [Wheel(m.data.path, m.data.kept_samples(), resolved[m.name], None, m.name, m.side)
            for m in picked], multi


def _named(label: str, work: Callable[[], T]) -> T:
    """``work()``, its UserError (a calibration's refusal) naming the file or module."""
    try:
        return work()
    except UserError as exc:
        raise UserError(f"{label}: {exc}") from None


def _installation(installation: Resolved, keys: tuple[str, ...]) -> dict:
    """The installation's values of `keys` and where each came from, for --json."""
    config = installation.config()
    return {"installation": {k: list(v) if isinstance(v := getattr(config, k), tuple) else v
                             for k in keys},
            "installation_from": {k: installation.where(k) for k in keys}}


def _against(installation: Resolved, mount: calibration.Mounting) -> str:
    config = installation.config()
    pitch, heading = config.mounting_deg
    return (f"installation mounting_deg [{pitch:g}, {heading:g}] "
            f"({installation.where('mounting_deg')}); measured "
            f"[{mount.pitch_deg:.2f}, {mount.heading_deg:.2f}]")


def _mounting_lines(mount: calibration.Mounting) -> str:
    a = ", ".join(f"{v:+.4f}" for v in mount.axis_b)
    return (f"rotation axis in b while rolling: ({a}) over {mount.samples} samples\n"
            f"mounting angles (eq. 3): pitch {mount.pitch_deg:+.2f} deg, heading "
            f"{mount.heading_deg:+.2f} deg (roll about the axle is not observable)")


def _print_modules(args: argparse.Namespace, multi: MultiCapture | None,
                   results: list[tuple[Wheel, dict, list[str]]]) -> None:
    """Each wheel's JSON object and text lines: as they are for a one-module recording;
    for a capture of several, ``{"modules": {NAME: {..., "side"}}, "track_width_m"}`` and one
    block per module headed by its name and side."""
    if multi is None:
        _, obj, lines = results[0]
        print(json.dumps(obj) if args.json else "\n".join(lines))
        return
    if args.json:
        print(json.dumps({"modules": {w.name: {**obj, "side": w.side} for w, obj, _ in results},
                          "track_width_m": multi.track_width_m}))
        return
    for w, _, lines in results:
        print(f"{w.name} ({w.side} wheel):")
        print("\n".join("  " + line for text in lines for line in text.split("\n")))
    print(PER_MODULE)


def _set_hint(wheel: Wheel, key: str, value: str) -> str:
    """How to use an estimate: ``--set`` for a one-module recording; for a module of a pair
    its own config (a ``--set`` would set both wheels)."""
    if wheel.name is None:
        return f"--set {key}={value}"
    return (f"{key} = {value} in [modules.{wheel.side}] or {wheel.name}'s --module-config "
            f"file (here: --module {wheel.name} --set {key}={value})")


def _radius(args: argparse.Namespace, wheel: Wheel, truth: Trajectory,
            multi: MultiCapture | None) -> tuple[dict, list[str]]:
    """One wheel's radius and mounting: its JSON object and its text lines."""
    offset = 0.0 if multi is None or wheel.side is None else \
        side_sign(wheel.side) * 0.5 * multi.track_width_m
    est = _named(wheel.label, lambda: calibration.wheel_radius(
        wheel.samples, truth, segment_m=args.segment, offset_m=offset))
    mount = _named(wheel.label, lambda: calibration.mounting_angles(
        wheel.samples, bias=np.array(est.bias_rad_s)))
    installation = wheel.installation
    obj = {**est.as_dict(), **mount.as_dict(),
           **_installation(installation, ("wheel_radius_m", "mounting_deg"))}
    d = est.as_dict()
    bias = ", ".join(f"{b:+.3f}" for b in d["gyro_bias_deg_s"])
    path = "" if offset == 0.0 else (
        f" (this wheel's own path: the truth moved {abs(offset):g} m to the {wheel.side} "
        "across its heading)")
    radius = installation.config().wheel_radius_m
    lines = [
        f"gyro bias from the static start: ({bias}) deg/s",
        f"wheel radius {est.radius_m:.4f} m +- {est.std_error_m:.4f} m (standard error over "
        f"{d['segments']} pieces of {args.segment:g} m; spread {d['segment_spread_m']:.4f} m)",
        f"from {est.distance_m:.1f} m of reference distance{path} over "
        f"{math.degrees(est.rotation_rad) / 360.0:.1f} wheel turns",
        _mounting_lines(mount),
        f"installation wheel_radius_m {radius:g} m ({installation.where('wheel_radius_m')}): "
        f"the estimate differs by {100.0 * (est.radius_m / radius - 1.0):+.2f} %; to use the "
        f"estimate: {_set_hint(wheel, 'wheel_radius_m', f'{est.radius_m:.4f}')}",
        _against(installation, mount),
    ]
    return obj, lines


def run_radius(args: argparse.Namespace) -> int:
    """Print the radius estimate (and the mounting angles), per module for a pair."""
    given = None if args.truth is None else read_csv(args.truth)
    wheels, multi = _wheels(args, need_truth=given is None)
    results = []
    for wheel in wheels:
        truth = given if given is not None else wheel.truth
        if truth is None:  # refused by _wheels already; kept for the type checker
            raise _no_truth(args, multi)
        results.append((wheel, *_radius(args, wheel, truth, multi)))
    _print_modules(args, multi, results)
    return 0


def run_mounting(args: argparse.Namespace) -> int:
    """Print the mounting angles visible in the data, per module for a pair."""
    wheels, multi = _wheels(args)
    results = []
    for wheel in wheels:
        mount = _named(wheel.label, partial(calibration.mounting_angles, wheel.samples))
        obj = {**mount.as_dict(), **_installation(wheel.installation, ("mounting_deg",))}
        results.append((wheel, obj, [_mounting_lines(mount), _against(wheel.installation,
                                                                        mount)]))
    _print_modules(args, multi, results)
    return 0
