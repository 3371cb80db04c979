"""`wheelinsd import wid|wheelins-bin`: convert real recordings into captures (and truth)."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from firmware_protocol import DeviceInfo
from wheelinsd.bounds import IMU_RATE_HZ, RUN_SECONDS, TRACK_WIDTH_M, Bound
from wheelinsd.commands._progress import Steps
from wheelinsd.errors import UserError
from wheelinsd.io import installation, wheelins_bin, wid, wid_trial
from wheelinsd.io.paths import check_outputs
from wheelinsd.io.samples_to_capture import write_si_capture, write_si_modules
from wheelinsd.io.trajectory_files import write_csv
from wheelinsd.io.validate import Validation, validation_record
from wheelinsd.io.wid_trial import CLOCK_OFFSET_S, WID_CITATION

GNSS_ROW_RATE = Bound(0.1, 10_000.0, "rows per second of a GNSS log: from one fix every 10 s "
                      "to beyond any receiver's rate")


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add `import` with its formats."""
    p = subparsers.add_parser("import", help="convert real recordings into captures and truth",
                              description="Convert a recording from a public dataset into a "
                              "capture that replay, compare and calibrate read (and its "
                              "reference trajectory into a truth CSV).")
    fmt = p.add_subparsers(dest="format", metavar="FORMAT", required=True)
    w = fmt.add_parser("wid", help="one wheel IMU of a WID trial, and its GNSS truth",
                       description="Convert one Xsens DOT of a WID trial into a capture and the "
                       "GNSS-RTK log into a truth CSV on the IMU clock (see docs/data-wid.md).")
    w.add_argument("trial", metavar="TRIAL_DIR", help="a WID trial folder (IMU*.csv, GNSS.csv)")
    w.add_argument("--imu", required=True, help="IMU file name in the trial, e.g. IMU3; two "
                   "names (IMU4,IMU2: a left and a right wheel) write one capture of both")
    w.add_argument("--out", required=True, metavar="CAPTURE", help="capture file to write")
    w.add_argument("--truth", metavar="TRUTH.csv", help="also write the truth trajectory")
    w.add_argument("--gnss-rate", type=GNSS_ROW_RATE.arg(), default=wid.GNSS_ROW_RATE_HZ,
                   metavar="HZ",
                   help="rows per second of GNSS.csv (default 100, measured)")
    w.add_argument("--clock-offset", "--offset", dest="offset", type=CLOCK_OFFSET_S.arg(),
                   metavar="S",
                   help="clock offset t_imu = t_gnss + S (default: found by cross-correlation;"
                   " the import refuses when that is not trustworthy)")
    w.add_argument("--side", choices=("left", "right"),
                   help="the wheel's side on the vehicle (default: the WID file's documented "
                   "side); the measured axle direction must point outwards on it")
    w.add_argument("--module-config", action="append", default=[], metavar="NAME=FILE",
                   help="with two IMUs (--imu A,B): a TOML file with a [filter] table for "
                   "module NAME only (its wheel: radius, mounting), over --config; repeatable")
    w.add_argument("--track-width", type=TRACK_WIDTH_M.arg(), metavar="M",
                   help="with two IMUs: the distance between their wheel centres, m")
    w.add_argument("--duration", type=RUN_SECONDS.arg(), metavar="S",
                   help="keep only the first S seconds of the IMU (and the truth over them); "
                   "the clock offset and axle direction still use the whole recording")
    w.set_defaults(func=run_wid)
    b = fmt.add_parser("wheelins-bin", help="a Wheel-INS dataset IMU binary (float64 rows)",
                       description="Convert a Wheel-INS dataset IMU file (little-endian float64 "
                       "rows: time s, gyro x y z rad/s, accel x y z m/s^2, in the Wheel-INS b "
                       "frame) into a capture declaring --rate as its output rate.")
    b.add_argument("file", metavar="FILE", help="the dataset's IMU binary")
    b.add_argument("--rate", type=IMU_RATE_HZ.arg(), default=200.0,
                   help="output rate, Hz, 1..2000 (default 200)")
    b.add_argument("--out", required=True, metavar="CAPTURE", help="capture file to write")
    b.set_defaults(func=run_bin)
    from wheelinsd.commands import import_pair

    pair = import_pair.register(fmt)
    for sub in (w, b, pair):
        sub.add_argument("--config", action="append", default=[], metavar="FILE",
                         help="TOML file whose [filter] installation keys (wheel radius, lever "
                         "arm, mounting, noise profile) go into the capture's installation "
                         "record; repeatable, later files win")
        sub.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                         help="one installation key for the record (TOML value syntax), "
                         "repeatable, over the --config files")


def _precision_line(info: DeviceInfo) -> str:
    meaning = "interval means" if info.imu_sample == "mean" else "point values"
    return f"samples: float64 SI (IMU_SI_BATCH, no quantisation), {meaning}"


def run_wid(args: argparse.Namespace) -> int:
    """Import one WID IMU (and the truth), or several into one capture (`--imu A,B`)."""
    if "," in args.imu:
        return run_wid_pair(args)
    if args.module_config or args.track_width is not None:
        raise UserError("--module-config and --track-width are for a pair (--imu A,B)")
    record, installation_line = installation.record_for_import(args.config, args.set)
    trial_dir = Path(args.trial)
    imu_file, gnss_file = wid_trial.trial_files(trial_dir, args.imu)
    check_outputs({"--out": args.out, "--truth": args.truth},
                  {f"--imu {args.imu}": imu_file, "GNSS": gnss_file})
    step = Steps("import", 2)
    step("reading the trial: IMU, GNSS, clock alignment, truth")
    trial = wid_trial.read_trial(trial_dir, args.imu, gnss_rate_hz=args.gnss_rate,
                                 offset_s=args.offset, side=args.side,
                                 duration_s=args.duration)
    imu, truth, info = trial.imu, trial.truth, trial.info
    meta = dict(trial.metadata)
    if record is not None:
        meta[installation.METADATA_KEY] = record
    step("writing")
    write_si_capture(args.out, imu.t_s, imu.gyro, imu.accel, info, counter=imu.counter,
                     metadata=meta)
    if args.truth:
        write_csv(args.truth, truth)
    step.close()
    _print_trial(trial)
    print(installation_line)
    print(f"wrote {args.out}" + (f" and {args.truth}" if args.truth else ""))
    return 0


def run_wid_pair(args: argparse.Namespace) -> int:
    """Import two WID hub IMUs (one left, one right: a rear pair) into one capture of two
    devices (SPEC.md 9.2), each clock aligned to the GNSS as for one IMU; the truth on the
    first IMU's clock, which is the capture's common timeline."""
    names = [n.strip() for n in args.imu.split(",")]
    if len(names) != 2 or len(set(names)) != 2 or not all(names):
        raise UserError(f"--imu {args.imu}: give two different IMU files, e.g. IMU4,IMU2")
    if args.side is not None:
        raise UserError("--side: the sides of a pair are the WID files' own (docs/data-wid.md)")
    if args.offset is not None:
        raise UserError("--clock-offset: each IMU of a pair has its own clock; found per IMU")
    if args.track_width is None:
        raise UserError("--track-width M: the distance between the two wheel centres is needed "
                        "for a pair (WID's rear pair: 1.49 m, docs/data-wid.md)")
    per_module = _module_configs(args, names)
    trial = Path(args.trial)
    files = [wid_trial.trial_files(trial, n) for n in names]
    check_outputs({"--out": args.out, "--truth": args.truth},
                  {**{f"--imu {n}": f[0] for n, f in zip(names, files, strict=True)},
                   "GNSS": files[0][1]})
    step = Steps("import", 3)
    step("reading the trial: both IMUs, GNSS, clock alignment, truth")
    gnss = wid.read_gnss(files[0][1], row_rate_hz=args.gnss_rate)
    reads = [wid_trial.read_trial(trial, n, gnss=gnss, duration_s=args.duration)
             for n in names]
    sides = ["right" if r.axle.sign > 0 else "left" for r in reads]
    if sorted(sides) != ["left", "right"]:
        raise UserError(f"--imu {args.imu}: both axles point to the {sides[0]}: a pair needs "
                        "one left and one right wheel")
    ref = reads[0]
    # The second clock against the first from the two wheels' own spin rates (sharper than
    # either's GNSS offset); the GNSS offsets' difference is the check.
    step("aligning the two clocks")
    assert ref.whole is not None and reads[1].whole is not None  # read_trial keeps them
    pair = wid.align_pair(ref.whole, reads[1].whole)
    if not (pair.fit.peak >= wid.clock.MIN_PEAK and pair.fit.margin >= wid.clock.MIN_MARGIN):
        raise UserError(f"{reads[1].imu.path}: its clock against {ref.imu.path}'s is not "
                        f"confident ({pair.fit.describe()})")
    shifts = [0.0, pair.offset_s]  # t_this = t_ref + shift
    devices = []
    lines = []
    for name, r, side, shift in zip(names, reads, sides, shifts, strict=True):
        rec, line = installation.record_for_import(per_module[name].config, per_module[name].set)
        entry = {"name": name, "side": side,
                 # the device clock starts at its first sample; on the first IMU's clock that
                 # is t_0 - shift
                 "time_origin_s": float(r.imu.t_s[0] - shift),
                 **{k: v for k, v in r.metadata.items() if k not in ("source", "trial")}}
        if rec is not None:
            entry[installation.METADATA_KEY] = rec
        devices.append(entry)
        lines.append(f"{name}: {line}")
    meta = {"source": WID_CITATION, "trial": trial.name, "devices": devices,
            "pair_clock": {"offset_s": pair.offset_s, "peak": pair.fit.peak,
                           "margin": pair.fit.margin},
            "vehicle": {"track_width_m": args.track_width, "from": "--track-width"}}
    step("writing")
    write_si_modules(args.out, meta,
                     [(r.imu.t_s, r.imu.gyro, r.imu.accel, r.info, r.imu.counter)
                      for r in reads])
    if args.truth:
        write_csv(args.truth, ref.truth)
    step.close()
    for r in reads:
        _print_trial(r)
    print("\n".join(lines))
    print(f"pair: {', '.join(f'{n} {s}' for n, s in zip(names, sides, strict=True))}; track "
          f"width {args.track_width:g} m (given); common timeline: {names[0]}'s clock; "
          f"t_{names[1]} = t_{names[0]} {pair.offset_s:+.4f} s from the spin rates "
          f"({pair.fit.describe()}); the GNSS offsets differ by "
          f"{reads[1].offset_s - ref.offset_s:+.4f} s")
    print(f"wrote {args.out}" + (f" and {args.truth}" if args.truth else ""))
    return 0


def _module_configs(args: argparse.Namespace, names: list[str]) -> dict[str, argparse.Namespace]:
    """Per module the --config files (both), then its own --module-config NAME=FILE files."""
    own: dict[str, list[str]] = {n: [] for n in names}
    for item in args.module_config:
        name, sep, path = item.partition("=")
        if not sep or name not in own or not path:
            raise UserError(f"--module-config {item!r}: expected NAME=FILE with NAME one of "
                            f"{', '.join(names)}")
        own[name].append(path)
    return {n: argparse.Namespace(config=[*args.config, *own[n]], set=args.set) for n in names}


def _print_trial(trial: wid_trial.Trial) -> None:
    """What the import found for one IMU: validation, samples, axle, precision, clock, body."""
    imu, info, truth = trial.imu, trial.info, trial.truth
    if trial.validation is not None:
        _print_validation(trial.validation)
    bias = np.degrees(imu.gyro[imu.t_s < max(trial.static_s - 1.0, 0.5)].mean(axis=0))
    print(f"{imu.path}: {len(imu.t_s)} samples at {imu.rate_hz:.3f} Hz over {imu.t_s[-1]:.1f} s;"
          f" static start {trial.static_s:.1f} s, gyro mean there {np.round(bias, 2).tolist()}"
          " deg/s")
    axle = trial.axle
    side = "right" if axle.sign > 0 else "left"
    print(f"axle: Xsens Z points to the vehicle's {side} (median Z rate "
          f"{axle.median_forward_rate_dps:.0f} deg/s, {axle.agreement:.1%} of {axle.votes} "
          f"moving samples agree); {trial.side_line}; ranges +-{info.gyro_range_dps} deg/s, "
          f"+-{info.accel_range_g} g")
    print(_precision_line(info))
    source = "given" if trial.offset_given else "found"
    alignment = trial.alignment
    found = ("cross-correlation not possible" if alignment is None else
             f"cross-correlation {alignment.offset_s:+.3f} s, {alignment.fit.describe()}")
    print(f"clock: t_imu = t_gnss {trial.offset_s:+.3f} s ({source}; {found}); GNSS "
          f"{len(trial.gnss.t_s)} fixes ({trial.gnss.bad_rows} rows with an invalid position), "
          f"{truth.distance_m[-1]:.1f} m")
    if trial.body is not None:
        print(_body_line(trial.body))


def _body_line(body: wid.BodyCheck) -> str:
    fit = body.fit
    if not body.applicable or fit is None:  # applicable checks always carry their fit
        return f"body IMU check: not applicable: {body.reason}"
    verdict = ("DISAGREES" if body.disagrees else "agrees" if fit.confident
               else "inconclusive (its own correlation is below the thresholds)")
    return (f"body IMU check: CAR yaw rate vs GNSS course rate gives {body.offset_s:+.3f} s on "
            f"this clock ({fit.describe()}); {body.difference_s:+.3f} s from the offset used: "
            f"{verdict} (tolerance {wid.BODY_TOLERANCE_S} s)")


def _print_validation(v: Validation) -> None:
    print(v.summary())
    for example in v.examples:
        print(f"  {example}")


def run_bin(args: argparse.Namespace) -> int:
    """Import a Wheel-INS IMU binary."""
    record, installation_line = installation.record_for_import(args.config, args.set)
    check_outputs({"--out": args.out}, {"FILE": args.file})
    log = wheelins_bin.read(args.file)
    info = wheelins_bin.device_info(log, args.rate)
    meta: dict = {"source": f"Wheel-INS binary {log.path.name}"}
    if log.validation is not None:
        meta["import_validation"] = validation_record(
            log.validation, wheelins_bin.WHEELINS_BIN_BOUNDS)
        _print_validation(log.validation)
    if record is not None:
        meta[installation.METADATA_KEY] = record
    write_si_capture(args.out, log.t_s, log.gyro, log.accel, info, metadata=meta)
    span = log.t_s[-1] - log.t_s[0]
    measured = (len(log.t_s) - 1) / max(span, 1e-9)
    print(f"{args.file}: {len(log.t_s)} rows over {span:.2f} s ({measured:.2f} Hz measured,"
          f" {args.rate:g} Hz declared); ranges +-{info.gyro_range_dps} deg/s, "
          f"+-{info.accel_range_g} g")
    print(_precision_line(info))
    print(installation_line)
    print(f"wrote {args.out}")
    return 0
