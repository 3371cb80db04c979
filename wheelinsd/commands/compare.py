"""`wheelinsd compare`: run the measurement models on one capture and tabulate the paper's
metrics like its Table III (drift MEAN/STD, heading MAX/RMSE), best value per column marked."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from wheelinsd.analysis.metrics import evaluate
from wheelinsd.bounds import SEGMENT_M, SPEED_LIMIT_MPS
from wheelinsd.commands._inputs import (
    INPUT_HELP,
    add_format_option,
    add_input_options,
    read_input,
    read_pair,
)
from wheelinsd.commands.eval import (
    add_truth_uncertainty,
    check_truth_uncertainty,
    format_consistency,
)
from wheelinsd.errors import UserError
from wheelinsd.io import formats
from wheelinsd.io.installation import for_capture
from wheelinsd.io.modules import MultiCapture
from wheelinsd.io.paths import check_outputs
from wheelinsd.io.trajectory_files import read_csv
from wheelinsd.trajectory import Trajectory, initial_from_truth, wrap_deg

CHUNK = 20_000
"""Samples per filter call: the progress bar's step (the result does not depend on it)."""
COLUMNS = (("drift_mean_pct", "MEAN %"), ("drift_std_pct", "STD %"),
           ("heading_max_deg", "MAX deg"), ("heading_rmse_deg", "RMSE deg"),
           ("final_error_m", "final m"))


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the `compare` subcommand."""
    p = subparsers.add_parser("compare", help="run the measurement models on a capture and "
                              "tabulate drift rate and heading error (paper Table III)",
                              description="Run each measurement model over one capture with the "
                              "same configuration and tabulate, against the truth, the paper's "
                              "Table III metrics: horizontal drift rate every SEGMENT metres "
                              "(MEAN, STD), heading error (MAX, RMSE) and the final position "
                              "error; the best value of each column is starred.")
    p.add_argument("capture", metavar="RECORDING", help=INPUT_HELP)
    add_input_options(p)
    p.add_argument("--truth", metavar="TRUTH.csv",
                   help="reference trajectory of the same drive (default: the recording's own, "
                   "e.g. a WID trial's GNSS; required for other recordings)")
    p.add_argument("--models", default="velocity,displacement,contact",
                   help="comma-separated models (default all three)")
    p.add_argument("--segment", type=SEGMENT_M.arg(), default=100.0, metavar="M",
                   help="distance increment of the drift rate, metres, 1..1e6 (default 100)")
    p.add_argument("--config", action="append", default=[], metavar="FILE",
                   help="TOML file with a [filter] table, over the capture's installation "
                   "record; repeatable, later files override earlier ones (e.g. a sensor file, "
                   "then a wheel file)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override one [filter] key (TOML value syntax), repeatable")
    p.add_argument("--no-truth-init", action="store_true",
                   help="do not take the initial heading and position from the truth")
    p.add_argument("--fit-heading", type=SEGMENT_M.arg(), metavar="M",
                   help="initial heading: rotate each model's run so that its first M metres "
                   "match the truth path (least squares), then run it again from that heading; "
                   "default: the direction of the truth's first moving stretch, with the "
                   "standard deviation it determines (wheelinsd.trajectory.heading_from_truth)")
    p.add_argument("--heading-min-speed", type=SPEED_LIMIT_MPS.arg(), default=0.0, metavar="MPS",
                   help="heading error only where the truth is at least this fast (a GNSS "
                   "course is undefined at rest); default 0: every epoch")
    add_truth_uncertainty(p)
    p.add_argument("--plot", metavar="OUT.png", help="save trajectories and errors, all models")
    p.add_argument("--trajectories", metavar="DIR",
                   help="write each model's trajectory to DIR/<model>.csv (for `eval --plot`; "
                   "another suffix with --format)")
    add_format_option(p, "--trajectories")
    p.add_argument("--markdown", action="store_true", help="print a Markdown table")
    p.add_argument("--json", action="store_true", help="print one JSON object per model")
    p.set_defaults(func=run)


def run_filter(samples: np.ndarray, table: dict) -> tuple[Trajectory, dict]:
    """One filter run over the samples: its trajectory and counters. A run that never aligned
    says why on stderr (its table row would otherwise be a mystery)."""
    from wheelinsd.commands._progress import progress
    from wheelinsd.core import FilterConfig, FilterCore

    core = FilterCore(FilterConfig.from_mapping(table), record=True)
    with progress(len(samples), f"compare {table.get('model', 'velocity')}") as bar:
        for start in range(0, len(samples), CHUNK):
            block = samples[start : start + CHUNK]
            core.run(block)
            bar.update(len(block))
        core.finish()
    problem = core.alignment_problem()
    if problem:
        print(f"warning: {table.get('model', 'velocity')}: {problem}", file=sys.stderr)
    return core.trajectory(), dict(core.counters)


def run_models(samples: np.ndarray, truth: Trajectory, models: list[str], table: dict,
               segment_m: float, truth_init: bool = True, fit_heading_m: float | None = None,
               keep: dict[str, Trajectory] | None = None,
               heading_min_speed_mps: float = 0.0, truth_std_m: float = 0.0,
               truth_offset_std_m: float = 0.0,
               truth_offset_fwd_std_m: float = 0.0) -> dict[str, dict]:
    """Metrics per model; the same configuration except the model. With `fit_heading_m` each
    model runs twice: once to fit the initial heading over the first metres, once from it.
    Trajectories go into `keep` (model -> Trajectory) when given."""
    from wheelinsd.analysis.calibration import initial_heading_fit
    from wheelinsd.core import FilterConfig

    base = dict(table)
    if truth_init:
        start = initial_from_truth(truth, float(samples[0, 0]),
                                   FilterConfig.from_mapping(base).initial_heading_std_deg)
        std = start.pop("initial_heading_std_deg")
        for key, value in start.items():
            base.setdefault(key, value)
        if fit_heading_m is None and "initial_heading_deg" not in table:
            base["initial_heading_std_deg"] = std  # what the truth determines (or the config)
    base.setdefault("initial_heading_deg", 0.0)
    results = {}
    for model in models:
        cfg = {**base, "model": model}
        fit = None
        if fit_heading_m is not None:
            first, _ = run_filter(samples, cfg)
            fit = initial_heading_fit(truth, first, distance_m=fit_heading_m)
            heading = float(cfg["initial_heading_deg"]) + fit.correction_deg
            cfg["initial_heading_deg"] = float(wrap_deg(heading))
        traj, counters = run_filter(samples, cfg)
        metrics = evaluate(truth, traj, segment_m=segment_m,
                           heading_min_speed_mps=heading_min_speed_mps,
                           truth_std_m=truth_std_m, truth_offset_std_m=truth_offset_std_m,
                           truth_offset_fwd_std_m=truth_offset_fwd_std_m)
        metrics["counters"] = counters
        metrics["initial_heading_deg"] = float(cfg["initial_heading_deg"])
        if fit is not None:
            metrics["heading_fit"] = fit.as_dict()
        results[model] = metrics
        if keep is not None:
            keep[model] = traj
    return results


def _cell(r: dict, key: str) -> float | None:
    """The value of one table cell, None where it cannot be known: the spread of the drift rate
    over a single point (a drive shorter than two segments) is not zero but undefined."""
    if key == "drift_std_pct" and len(r.get("points", (0, 0))) < 2:
        return None
    return r[key]


def format_table(results: dict[str, dict], markdown: bool) -> str:
    """Rows per model, columns as the paper's Table III; the best (smallest) value starred, a
    legend line saying so, and STD n/a (with why) where there is only one drift point."""
    values = {m: {k: _cell(r, k) for k, _ in COLUMNS} for m, r in results.items()}
    best = {k: min((x for x in (v[k] for v in values.values()) if x is not None), default=None)
            for k, _ in COLUMNS}
    star = r"\*" if markdown else "*"
    cells = [["model", *(h for _, h in COLUMNS)]]
    for model, v in values.items():
        cells.append([model, *("n/a" if v[k] is None else f"{v[k]:.2f}"
                               + (star if v[k] == best[k] and len(results) > 1 else "")
                               for k, _ in COLUMNS)])
    notes = []
    if len(results) > 1:
        notes.append(f"{star} best (smallest) value per column")
    single = [m for m, v in values.items() if v["drift_std_pct"] is None]
    if single:
        r = results[single[0]]
        notes.append(f"STD n/a: one drift point only (a {r['distance_m']:.0f} m drive, "
                     f"{r['segment_m']:g} m segments); a shorter --segment gives more")
    if markdown:
        lines = ["| " + " | ".join(row) + " |" for row in cells]
        lines.insert(1, "|" + "---|" * len(cells[0]))
        return "\n\n".join(["\n".join(lines), *notes])
    widths = [max(len(row[i]) for row in cells) for i in range(len(cells[0]))]
    return "\n".join(["  ".join(c.rjust(w) for c, w in zip(row, widths, strict=True))
                      for row in cells] + [f"({n})" for n in notes])


def plot_title(capture: Path, metadata: dict, results: dict[str, dict], segment_m: float) -> str:
    """What a compare figure shows: the capture (and its simulated scenario), distance, models."""
    source = ""
    if metadata.get("scenario"):
        source = (f" (sim {metadata['scenario']}, seed {metadata.get('seed')}, "
                  f"{metadata.get('chips')} chip(s) {metadata.get('grade')})")
    distance = next(iter(results.values()))["distance_m"]
    return (f"{capture.name}{source}: {distance:.0f} m; models {', '.join(results)}; "
            f"drift rate at every {segment_m:g} m (Wu, Niu, Kuang 2021, Sec. IV-B)")


def run(args: argparse.Namespace) -> int:
    """Load, run every model, print the table."""
    from wheelinsd.core.config import MODELS
    models = [m.strip() for m in args.models.split(",") if m.strip()]
    unknown = [m for m in models if m not in MODELS]
    if unknown or not models:
        raise UserError(f"--models: unknown {', '.join(unknown) or '(none given)'}; "
                        f"choose from {', '.join(MODELS)}")
    inputs = {"CAPTURE": args.capture, "--truth": args.truth,
              **{f"--config {c}": c for c in args.config}}
    folder = Path(args.trajectories) if args.trajectories else None
    suffix = formats.trajectory_writer(args.format).suffix
    check_outputs({"--plot": args.plot, **({} if folder is None else {
        f"--trajectories {folder / f'{m}{suffix}'}": folder / f"{m}{suffix}" for m in models})},
        inputs,
        made_dirs=() if folder is None else (folder,))
    check_truth_uncertainty(args)
    if args.fit_heading is not None and args.no_truth_init:
        raise UserError("--fit-heading needs the truth: drop --no-truth-init")
    truth = None if args.truth is None else read_csv(args.truth)
    pair = read_pair(args, args.capture)
    if pair is not None:
        if truth is None:
            raise UserError(f"--truth: required: {args.capture} (a capture of two modules) "
                            "carries no reference trajectory")
        return run_pair(args, models, truth, pair)
    data = read_input(args, args.capture)
    if truth is None:
        if data.truth is None:
            raise UserError(f"--truth: required: {args.capture} ({data.kind}) carries no "
                            "reference trajectory")
        truth = data.truth
    if len(data.kept_samples()) < 2:
        raise UserError(f"{args.capture}: only {len(data.kept_samples())} IMU samples")
    installation = for_capture(data, args.config, args.set)
    installation.config()
    _truth_starts(args, truth, float(data.kept_samples()[0, 0]), args.truth or args.capture)
    installation.report()
    trajectories: dict[str, Trajectory] = {}
    results = run_models(data.kept_samples(), truth, models, installation.table,
                         args.segment, truth_init=not args.no_truth_init,
                         fit_heading_m=args.fit_heading, keep=trajectories,
                         heading_min_speed_mps=args.heading_min_speed,
                         truth_std_m=args.truth_std, truth_offset_std_m=args.truth_offset_std,
                         truth_offset_fwd_std_m=args.truth_offset_fwd_std)
    return report(args, truth, trajectories, results, data.metadata)


def _truth_starts(args: argparse.Namespace, truth: Trajectory, t0_s: float, name: str) -> None:
    """Refuse, naming the truth's file, a truth that does not determine the initial state the
    runs take from it (before the installation lines and any run)."""
    if not args.no_truth_init:
        try:
            initial_from_truth(truth, t0_s, 0.0)
        except UserError as exc:
            raise UserError(f"{name}: {exc}") from None


def report(args: argparse.Namespace, truth: Trajectory, trajectories: dict[str, Trajectory],
           results: dict[str, dict], metadata: dict, title_suffix: str = "") -> int:
    """What `compare` hands the user: the trajectories (``--trajectories``), the figure
    (``--plot``) and the results; exit status 0."""
    if args.trajectories:
        save_trajectories(Path(args.trajectories), trajectories, args.format)
    if args.plot:
        from wheelinsd.analysis.metrics import align
        from wheelinsd.analysis.plots import plot_evaluation

        plot_evaluation({m: align(truth, t) for m, t in trajectories.items()}, args.plot,
                        title=plot_title(Path(args.capture), metadata, results, args.segment)
                        + title_suffix, metrics=results)
    print_results(args, results)
    return 0


def print_results(args: argparse.Namespace, results: dict[str, dict]) -> None:
    """The JSON object, or the table with the initial headings and consistency lines; a
    capture of several modules adds each wheel alone under its fused row."""
    if args.json:
        print(json.dumps(results))
        return
    rows = dict(results)
    if any("wheels" in r for r in results.values()):
        rows = {}
        for m, r in results.items():
            rows[f"{m} fused"] = r
            rows.update({f"{m} {name} alone": w for name, w in r.get("wheels", {}).items()})
    print(format_table(rows, args.markdown))
    print("initial heading (deg): " + ", ".join(
        f"{m} {r['initial_heading_deg']:.2f}" for m, r in rows.items()))
    for m, r in rows.items():
        print(f"{m}: {format_consistency(r).split(None, 1)[1]}; "
              f"{r['early_error_m']:.2f} m max in the first {r['early_m']:g} m")


def run_pair(args: argparse.Namespace, models: list[str], truth: Trajectory,
             multi: MultiCapture) -> int:
    """`compare` on a capture of two modules: per model the fused axle centre under the usual
    keys and ``wheels`` with each module alone (`commands._pair.compare_models`)."""
    from wheelinsd.commands._pair import compare_models, module_tables

    for m in multi.modules:
        if len(m.data.kept_samples()) < 2:
            raise UserError(f"{m.data.path}: only {len(m.data.kept_samples())} IMU samples")
    for m in multi.modules:  # a bad --config or --set first, as for one module
        for_capture(m.data, args.config, args.set).config()
    _truth_starts(args, truth, min(float(m.data.kept_samples()[0, 0]) for m in multi.modules),
                  args.truth or args.capture)
    tables = module_tables(multi, args.config, args.set)
    trajectories: dict[str, Trajectory] = {}
    results = compare_models(multi, truth, models, tables, args.segment, run_filter,
                             truth_init=not args.no_truth_init, fit_heading_m=args.fit_heading,
                             keep=trajectories, heading_min_speed_mps=args.heading_min_speed,
                             truth_std_m=args.truth_std, truth_offset_std_m=args.truth_offset_std,
                             truth_offset_fwd_std_m=args.truth_offset_fwd_std)
    return report(args, truth, trajectories, results, multi.metadata, " (fused axle centre)")


def save_trajectories(folder: Path, trajectories: dict[str, Trajectory],
                      fmt: str = "csv") -> None:
    """Write DIR/<model><suffix> for each run with the trajectory writer ``fmt``."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"{folder}: cannot write trajectories: {exc.strerror}") from None
    suffix = formats.trajectory_writer(fmt).suffix
    for model, traj in trajectories.items():
        formats.write_trajectory(folder / f"{model}{suffix}", traj, fmt)
