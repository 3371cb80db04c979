"""`wheelinsd replay`: run the filter core over a recording (any readable format) as fast as
possible."""

from __future__ import annotations

import argparse
import sys

from wheelinsd.commands._inputs import (
    INPUT_HELP,
    add_format_option,
    add_input_options,
    read_input,
    read_pair,
)
from wheelinsd.commands._progress import progress
from wheelinsd.core import MODELS, FilterConfig, FilterCore
from wheelinsd.errors import UserError
from wheelinsd.io import formats
from wheelinsd.io.installation import for_capture
from wheelinsd.io.modules import MultiCapture
from wheelinsd.io.paths import check_outputs
from wheelinsd.io.recording import Recording
from wheelinsd.io.trajectory_files import read_csv
from wheelinsd.trajectory import initial_from_truth

CHUNK = 20_000


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``replay`` subcommand."""
    p = subparsers.add_parser(
        "replay", help="run the filter over a recording and write the trajectory",
        description="Process a recording (a capture or raw dump through ingest; a WID trial or "
        "a Wheel-INS binary as float SI samples) through the filter core; write the vehicle "
        "trajectory at the IMU rate (--format).",
    )
    p.add_argument("path", help=INPUT_HELP)
    add_input_options(p)
    p.add_argument("--model", choices=MODELS, help="measurement model (default from config)")
    p.add_argument("--config", action="append", default=[], metavar="FILE",
                   help="TOML file with a [filter] table, over the capture's installation "
                   "record; repeatable, later files override earlier ones (e.g. a sensor file, "
                   "then a wheel file)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override one [filter] key (TOML value syntax), repeatable")
    p.add_argument("--init-from", metavar="TRUTH.csv",
                   help="take the initial position from this trajectory at the first sample "
                   "and the heading from its first moving stretch, with the standard deviation "
                   "the trajectory determines (or the configured one, whichever is larger)")
    p.add_argument("--out", help="output trajectory file (default: stdout summary only)")
    add_format_option(p, "--out")
    p.set_defaults(func=run)


def run_filter(args: argparse.Namespace, data: Recording, record: bool
               ) -> tuple[FilterCore, FilterConfig]:
    """The filter run over a recording as `replay` does it: the recording's installation
    record under ``--config``/``--set`` files and ``--model``, the initial state from
    ``--init-from``; ``record`` keeps the trajectory. A progress bar on a terminal."""
    samples = data.kept_samples()
    if len(samples) == 0:
        raise UserError(f"{args.path}: no IMU samples in the file")
    truth = None if args.init_from is None else read_csv(args.init_from)
    installation = for_capture(data, args.config, args.set)
    config = installation.config(model=args.model)
    if truth is not None:  # refused before the installation line when it does not move
        try:
            initial = initial_from_truth(truth, float(samples[0, 0]),
                                       config.initial_heading_std_deg)
        except UserError as exc:
            raise UserError(f"{args.init_from}: {exc}") from None
        config = config.replace(**initial)
    installation.report()
    if truth is not None:
        print(f"initial state from {args.init_from}: heading {config.initial_heading_deg:.2f} "
              f"+- {config.initial_heading_std_deg:.2f} deg (its first moving stretch), "
              f"position {[round(x, 3) for x in config.initial_position_m]} m", file=sys.stderr)
    core = FilterCore(config, record=record)
    with progress(len(samples), args.command) as bar:
        for start in range(0, len(samples), CHUNK):
            block = samples[start : start + CHUNK]
            core.run(block)
            bar.update(len(block))
        core.finish()
    return core, config


def run(args: argparse.Namespace) -> int:
    """Replay; returns 0. Bad file or config raises UserError."""
    formats.trajectory_writer(args.format)
    check_outputs({"--out": args.out}, {"PATH": args.path, "--init-from": args.init_from,
                                        **{f"--config {c}": c for c in args.config}})
    pair = read_pair(args, args.path)
    if pair is not None:
        return run_pair(args, pair)
    data = read_input(args, args.path)
    core, config = run_filter(args, data, record=args.out is not None)
    if args.out is not None:
        formats.write_trajectory(args.out, core.trajectory(), args.format)
    pose = core.pose()
    counters = " ".join(f"{k}={v}" for k, v in core.counters.items())
    print(f"{args.path}: {data.sample_count} samples, model {config.model}, status {pose.status}, "
          f"distance {pose.distance_m:.1f} m, final position N {pose.north_m:.2f} "
          f"E {pose.east_m:.2f} m, heading {pose.heading_deg:.1f} deg; {counters}")
    problem = core.alignment_problem()
    if problem:
        print(f"warning: {problem}", file=sys.stderr)
    return 0


def pair_tables(args: argparse.Namespace, multi: MultiCapture) -> dict[str, dict]:
    """Each wheel's [filter] table as `replay` runs a capture of two modules (its installation
    records under ``--config``/``--set``, ``--model``, the start from ``--init-from``); `export`
    runs the same."""
    from wheelinsd.commands._pair import module_tables, start_tables

    for m in multi.modules:
        if len(m.data.kept_samples()) == 0:
            raise UserError(f"{m.data.path}: no IMU samples in the file")
    tables = module_tables(multi, args.config, args.set)
    if args.model:
        tables = {s: {**t, "model": args.model} for s, t in tables.items()}
    truth = None if args.init_from is None else read_csv(args.init_from)
    try:
        tables = start_tables(multi, tables, truth, truth is not None, False)
    except UserError as exc:
        raise UserError(f"{args.init_from}: {exc}") from None
    return tables


def run_pair(args: argparse.Namespace, multi: MultiCapture) -> int:
    """Replay a capture of two modules: the fused axle centre (docs/filter.md, "Two wheels")."""
    from wheelinsd.commands._pair import run_fused

    traj, counters = run_fused(multi, pair_tables(args, multi))
    if args.out is not None:
        formats.write_trajectory(args.out, traj, args.format)
    last = traj.as_array()[-1] if len(traj) else None
    where = ("" if last is None else f", final axle centre N {last[1]:.2f} E {last[2]:.2f} m, "
             f"heading {last[6]:.1f} deg, distance {last[8]:.1f} m")
    fusion = " ".join(f"{k}={v}" for k, v in counters["fusion"].items())
    print(f"{args.path}: {', '.join(m.name + ' ' + m.side for m in multi.modules)}, "
          f"{sum(len(m.data.kept_samples()) for m in multi.modules)} samples{where}; {fusion}")
    return 0
