"""`wheelinsd sim`: write a simulated capture (or raw dump) and its truth trajectory."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from wheelinsd.bounds import BATCH, IMU_RATE_HZ, RUN_SECONDS, SEED, SIM_CHIPS
from wheelinsd.commands._progress import Steps
from wheelinsd.errors import UserError
from wheelinsd.io.paths import check_outputs


def _floats(option: str, text: str, count: int) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != count:
        raise UserError(f"{option}: {text!r} is not {count} comma-separated numbers")
    return values


class _ListScenarios(argparse.Action):
    """``--list``: print the scenarios and exit 0 at once (SCENARIO, --out, --truth not needed)."""

    def __init__(self, option_strings: list[str], dest: str, **kwargs: object) -> None:
        kwargs.pop("nargs", None)
        super().__init__(option_strings, dest, nargs=0, **kwargs)  # type: ignore[arg-type]  # argparse passes its own typed keywords through

    def __call__(self, parser: argparse.ArgumentParser, *_args: object) -> None:
        from wheelinsd.sim import scenario_description, scenario_names

        for name in scenario_names():
            print(f"{name:12s} {scenario_description(name)}")
        parser.exit(0)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the `sim` subcommand."""
    p = subparsers.add_parser(
        "sim",
        help="simulate a wheel-IMU run: capture + truth CSV",
        description="Simulate a scenario through exact wheel-IMU kinematics and chip error "
        "models; write the bytes a link would carry (capture or raw dump) and the truth CSV.",
    )
    p.add_argument("scenario", help="scenario name (see --list)")
    p.add_argument("--list", action=_ListScenarios, help="list the scenarios and exit")
    p.add_argument("--out", type=Path, required=True, help="capture (or raw dump) to write")
    p.add_argument("--truth", type=Path, required=True, help="truth trajectory CSV to write")
    p.add_argument("--seed", type=SEED.arg(), default=0,
                   help=f"random seed, {SEED.describe()} (default 0)")
    p.add_argument("--duration", type=RUN_SECONDS.arg(),
                   help="stop after S seconds (default: whole run)")
    p.add_argument("--chips", type=SIM_CHIPS.arg(),
                   help="number of chips 1..4 (default 1)")
    p.add_argument("--grade", default="icm20602", help="icm20602 (default) or ideal")
    p.add_argument("--radius", type=float, help="wheel radius m (default: the scenario's)")
    p.add_argument("--lever-arm",
                   help="wheel centre from the IMU in b, m, as X,Y,Z (default -0.015,0.005,0.005)")
    p.add_argument("--mounting", help="mounting pitch,heading in deg (default 0,0)")
    p.add_argument("--rate", type=IMU_RATE_HZ.arg(), default=200.0,
                   help="output rate Hz, 1..2000 (default 200)")
    p.add_argument("--imu-sample", choices=("point", "mean"), default="point",
                   help="what a sample means: point (default: the value at its time, as the "
                   "module's firmware) or mean (exact mean over the interval since the previous "
                   "sample); DeviceInfo states it")
    p.add_argument("--batch", type=BATCH.arg(), default=4,
                   help="samples per IMU frame, 1..255 (default 4)")
    p.add_argument("--faults", default="",
                   help="link faults, e.g. drop=0.01,corrupt=0.001,garbage=0.01,"
                   "fragment=ble:20,jitter=2ms")
    p.add_argument("--format", choices=("capture", "raw"),
                   help="capture (default) or raw")
    p.add_argument("--pair", action="store_true",
                   help="a vehicle with a module on each rear wheel (docs/simulator.md, \"Two "
                   "wheels\"): one capture of both links, the truth the rear-axle centre; "
                   "the modules are the scenario's default pair (--radius, --lever-arm, "
                   "--mounting, --chips do not apply)")
    p.add_argument("--track-width", type=float, metavar="M",
                   help="with --pair: between the wheel centres, m, 0.1..5 (default: 0.4 on the "
                   "robot scenarios, 1.5 on car-drive)")
    p.set_defaults(func=run)


OPTIONS = {"scenario": "SCENARIO", "chips": "--chips", "grade": "--grade", "radius": "--radius",
           "lever_arm": "--lever-arm", "mounting_deg": "--mounting", "rate_hz": "--rate",
           "imu_sample": "--imu-sample", "track width": "--track-width"}
"""The simulator's names for what it refuses, as the command line's options."""


def _as_option(exc: UserError) -> UserError:
    """The simulator's refusal naming the option (``radius: ...`` -> ``--radius: ...``)."""
    key = str(exc).split(":", 1)[0]
    return UserError(f"{OPTIONS[key]}{str(exc)[len(key):]}") if key in OPTIONS else exc


_SINGLE_ONLY = {"--chips": "chips", "--radius": "radius", "--lever-arm": "lever_arm",
                "--mounting": "mounting", "--format": "format"}
"""Options a pair does not take (its modules are `two_wheels.default_modules`), by their
argparse names (default None): given, they are refused rather than ignored."""


def run(args: argparse.Namespace) -> int:
    """Simulate and write the files; prints one summary line."""
    from wheelinsd.sim import simulate
    from wheelinsd.sim.files import write_capture, write_truth
    from wheelinsd.sim.simulator import DEFAULT_LEVER_ARM
    from wheelinsd.sim.transport import parse_faults

    check_outputs({"--out": args.out, "--truth": args.truth})
    parse_faults(args.faults)
    if args.pair:
        return run_pair(args)
    if args.track_width is not None:
        raise UserError("--track-width: only with --pair (a vehicle with two modules)")
    step = Steps("sim", 3)
    step("simulating")
    try:
        sim = simulate(
            args.scenario, seed=args.seed, duration=args.duration, chips=args.chips or 1,
            grade=args.grade, radius=args.radius,
            lever_arm=(DEFAULT_LEVER_ARM if args.lever_arm is None
                       else _floats("--lever-arm", args.lever_arm, 3)),
            mounting_deg=(0.0, 0.0) if args.mounting is None else _floats(
                "--mounting", args.mounting, 2), rate_hz=args.rate,
            imu_sample=args.imu_sample,
        )
    except UserError as exc:
        raise _as_option(exc) from None
    step("writing the capture")
    counts = write_capture(sim, args.out, args.format or "capture", args.faults, args.batch)
    step("writing the truth")
    write_truth(sim, args.truth)
    step.close()
    print(
        f"{args.scenario}: {len(sim.t_s)} samples, {sim.t_s[-1]:.1f} s, "
        f"{sim.truth.distance_m[-1]:.1f} m, {sim.chips} chip(s) {sim.config.grade}; "
        f"{counts.frames_sent} frames ({counts.dropped_frames} dropped, "
        f"{counts.corrupted_frames} corrupted, {counts.garbage_bursts} garbage bursts), "
        f"{counts.bytes_out} bytes -> {args.out}, truth -> {args.truth}",
        file=sys.stderr,
    )
    return 0


def run_pair(args: argparse.Namespace) -> int:
    """`sim --pair`: both rear wheels' modules in one capture (two devices), the axle centre's
    truth; prints one summary line."""
    from wheelinsd.sim.files import write_truth
    from wheelinsd.sim.two_wheels import SIDES, simulate_pair, write_pair_capture

    for option, dest in _SINGLE_ONLY.items():
        if getattr(args, dest) is not None:
            why = ("a raw dump holds one link" if option == "--format" else "the pair's "
                   "modules are the scenario's default pair, docs/simulator.md \"Two wheels\"")
            raise UserError(f"{option}: not with --pair ({why})")
    step = Steps("sim", 3)
    step("simulating")
    try:
        pair = simulate_pair(args.scenario, seed=args.seed, duration=args.duration,
                             track_width_m=args.track_width, grade=args.grade,
                             rate_hz=args.rate, imu_sample=args.imu_sample)
    except UserError as exc:
        raise _as_option(exc) from None
    step("writing the capture")
    write_pair_capture(pair, args.out, args.batch, dict.fromkeys(SIDES, args.faults))
    step("writing the truth")
    write_truth(pair, args.truth)
    step.close()
    radii = ", ".join(f"{s} {pair.modules[s].radius:.4f} m" for s in SIDES)
    print(f"{args.scenario} pair: {len(pair.truth.t_s)} samples per module, "
          f"{pair.truth.t_s[-1]:.1f} s, {pair.truth.distance_m[-1]:.1f} m (axle centre), track "
          f"{pair.track_width_m:g} m, radii {radii} -> {args.out}, truth -> {args.truth}",
          file=sys.stderr)
    return 0
