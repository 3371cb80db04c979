"""`wheelinsd eval`: the paper's drift-rate and heading metrics of a trajectory against truth."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from wheelinsd.analysis.metrics import align, evaluate
from wheelinsd.bounds import SEGMENT_M, SPEED_LIMIT_MPS
from wheelinsd.errors import UserError
from wheelinsd.io.paths import check_outputs
from wheelinsd.io.trajectory_files import read_csv


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the `eval` subcommand."""
    p = subparsers.add_parser(
        "eval",
        help="drift rate and heading error of a trajectory against truth (paper IV-B)",
        description="Compare an estimated trajectory (truth CSV format) with the truth: "
        "horizontal drift rate every SEGMENT metres (MEAN, STD) and heading error (MAX, RMSE).",
    )
    p.add_argument("traj", metavar="TRAJ", help="estimated trajectory (CSV, e.g. from replay)")
    p.add_argument("--truth", required=True, metavar="TRUTH.csv", help="reference trajectory")
    p.add_argument("--segment", type=SEGMENT_M.arg(), default=100.0, metavar="M",
                   help="distance increment l of the drift rate, metres, 1..1e6 (default 100)")
    p.add_argument("--heading-min-speed", type=SPEED_LIMIT_MPS.arg(), default=0.0, metavar="MPS",
                   help="heading error only where the truth is at least this fast (a GNSS "
                   "course is undefined at rest); default 0: every epoch")
    add_truth_uncertainty(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", metavar="OUT.png", help="also save trajectory and error plots")
    p.set_defaults(func=run)


def add_truth_uncertainty(p: argparse.ArgumentParser) -> None:
    """The options that say how uncertain the truth itself is (for the 3-sigma coverage)."""
    p.add_argument("--truth-std", type=float, default=0.0, metavar="M",
                   help="the truth's own position noise per horizontal axis, metres, added to "
                   "the estimate's sigma for the coverage and NEES (default 0: exact truth)")
    p.add_argument("--truth-offset-std", type=float, default=0.0, metavar="M",
                   help="per-axis std of an unknown constant offset between the truth's point "
                   "and the wheel centre (e.g. a GNSS antenna), metres; it enters as "
                   "2 M |sin(heading change / 2)| (docs/results.md); default 0")
    p.add_argument("--truth-offset-fwd-std", type=float, default=0.0, metavar="M",
                   help="a further std of that offset along the vehicle's forward axis, "
                   "metres (an antenna somewhere between the axles: a wheelbase W gives "
                   "about W / sqrt(3) in all); default 0")


def check_truth_uncertainty(args: argparse.Namespace) -> None:
    """Refuse a negative or non-finite truth uncertainty, naming the option."""
    for name in ("truth_std", "truth_offset_std", "truth_offset_fwd_std"):
        value = getattr(args, name)
        if not (math.isfinite(value) and value >= 0.0):
            raise UserError(f"--{name.replace('_', '-')} {value!r}: expected metres >= 0")


def format_consistency(m: dict) -> str:
    """The coverage line of the summary."""
    if m.get("coverage_3sigma_pct") is None:
        return "sigma           the estimate has no std_north_m/std_east_m: no coverage"
    return (f"sigma           {m['coverage_3sigma_pct']:.1f} % of epochs within 3 sigma "
            f"(per axis); NEES north {m['nees_north']:.2f} east {m['nees_east']:.2f}; "
            f"max {m['max_sigma_ratio']:.1f} sigma, {m['epochs_above_10sigma']} epochs "
            f"above 10 sigma")


def format_summary(m: dict) -> str:
    """The metrics as a few human-readable lines."""
    return "\n".join([
        f"distance        {m['distance_m']:.1f} m over {m['duration_s']:.1f} s",
        f"drift rate      MEAN {m['drift_mean_pct']:.3f} %  STD "
        + (f"{m['drift_std_pct']:.3f} %" if len(m["points"]) > 1 else "n/a")
        + f"  ({len(m['points'])} point{'s' if len(m['points']) != 1 else ''} every "
        f"{m['segment_m']:g} m)",
        f"heading error   MAX {m['heading_max_deg']:.3f} deg  RMSE {m['heading_rmse_deg']:.3f} deg",
        f"final error     {m['final_error_m']:.3f} m (max {m['max_error_m']:.3f} m; "
        f"{m['early_error_m']:.3f} m in the first {m['early_m']:g} m)",
        format_consistency(m),
    ])


def run(args: argparse.Namespace) -> int:
    """Read both files, print the metrics, optionally plot."""
    check_outputs({"--plot": args.plot}, {"TRAJ": args.traj, "--truth": args.truth})
    check_truth_uncertainty(args)
    truth = read_csv(args.truth)
    est = read_csv(args.traj)
    try:
        metrics = evaluate(truth, est, segment_m=args.segment,
                           heading_min_speed_mps=args.heading_min_speed,
                           truth_std_m=args.truth_std, truth_offset_std_m=args.truth_offset_std,
                           truth_offset_fwd_std_m=args.truth_offset_fwd_std)
    except UserError as exc:
        if str(exc).startswith("truth"):  # the metrics do not know the file: name it
            raise UserError(f"{args.truth}: {exc}") from None
        raise
    if args.plot:
        from wheelinsd.analysis.plots import plot_evaluation

        name = Path(args.traj).stem
        title = (f"{Path(args.traj).name} against {Path(args.truth).name}: "
                 f"{metrics['distance_m']:.0f} m in {metrics['duration_s']:.0f} s; drift rate at "
                 f"every {metrics['segment_m']:g} m (Wu, Niu, Kuang 2021, Sec. IV-B)")
        plot_evaluation({name: align(truth, est)}, args.plot, title=title,
                        metrics={name: metrics})
    print(json.dumps(metrics) if args.json else format_summary(metrics))
    return 0
