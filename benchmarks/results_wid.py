"""The WID table of docs/results.md: four wheels x three models on trials 02 and 04.

``python -m benchmarks.results_wid [--data ../shared/data/wid] [--trials 02,04]`` imports each
hub IMU with `wheelinsd import wid` (into a temporary directory), runs `compare`'s
`run_models` with configs/wid-xsens-dot.toml + configs/wid-imuN.toml, the initial heading fitted
over 30 m and the heading error above 2 m/s (as docs/results.md), and prints one Markdown row per
run: drift MEAN/STD, heading RMSE, final error, the largest error in the first 20 m, the 3-sigma
coverage and NEES per axis (`wheelinsd.analysis.metrics.consistency`) and the rejected / forced
updates. The truth's own uncertainty enters the coverage as documented in docs/results.md:
``--truth-std`` (GNSS noise per axis), ``--truth-offset-std`` (the unknown antenna offset) and
``--truth-offset-fwd-std`` (its further spread along the vehicle: the wheelbase).
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import tempfile
from pathlib import Path

import numpy as np

from wheelinsd.analysis.metrics import align, evaluate
from wheelinsd.cli import main as cli
from wheelinsd.commands.compare import run_models
from wheelinsd.io.capture_files import load_capture
from wheelinsd.io.installation import for_capture
from wheelinsd.io.trajectory_files import read_csv

ROOT = Path(__file__).resolve().parents[1]
MODELS = ["velocity", "displacement", "contact"]
HEADER = ("| trial / IMU | model | MEAN % | STD % | heading RMSE deg | final m | first 20 m max m |"
          " within 3 sigma % | NEES N / E | max sigma | rejected / forced |")


def run_wheel(data: Path, trial: str, imu: int, work: Path, truth_std_m: float,
              truth_offset_std_m: float, truth_offset_fwd_std_m: float = 0.0,
              settings: list[str] | None = None) -> dict[str, dict]:
    """Import one hub IMU of one trial and evaluate the three models (``settings``: `--set`
    KEY=VALUE on top of the config files)."""
    cap, truth_csv = work / f"t{trial}-imu{imu}.cap", work / f"t{trial}-imu{imu}.csv"
    if not cap.exists():
        with contextlib.redirect_stdout(sys.stderr):  # its evidence lines, not table rows
            code = cli(["import", "wid", str(data / f"trial{trial}"), "--imu", f"IMU{imu}",
                        "--out", str(cap), "--truth", str(truth_csv)])
        if code != 0:
            raise SystemExit(f"import of trial{trial} IMU{imu} failed ({code})")
    truth = read_csv(truth_csv)
    data = load_capture(cap)
    samples = data.samples
    # as `compare` does: the capture's installation (its DeviceInfo says the Xsens samples are
    # interval means) under the two config files
    table = for_capture(data, [ROOT / "configs" / "wid-xsens-dot.toml",
                               ROOT / "configs" / f"wid-imu{imu}.toml"], settings or []).table
    keep: dict = {}
    runs = run_models(samples, truth, MODELS, table, 100.0, fit_heading_m=30.0, keep=keep,
                      heading_min_speed_mps=2.0)
    out = {}
    for model, result in runs.items():
        m = evaluate(truth, keep[model], heading_min_speed_mps=2.0, truth_std_m=truth_std_m,
                     truth_offset_std_m=truth_offset_std_m,
                     truth_offset_fwd_std_m=truth_offset_fwd_std_m)
        m["counters"] = result["counters"]
        out[model] = m
    return out


def start_figure(data: Path, work: Path, out: Path) -> None:
    """trial02 IMU3 (velocity model), first 60 m: horizontal error and the published 3 sigma
    with the axle-gyro scale prior of the defaults and with the former 1000 ppm."""
    from wheelinsd.analysis.plots import pyplot

    run_wheel(data, "02", 3, work, 0.0, 0.0)  # imports into `work` if needed
    truth = read_csv(work / "t02-imu3.csv")
    data = load_capture(work / "t02-imu3.cap")
    samples = data.samples
    base = for_capture(data, [ROOT / "configs" / "wid-xsens-dot.toml",
                              ROOT / "configs" / "wid-imu3.toml"]).table
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for label, extra, color in (("default: axle scale prior 1 %", {}, "C0"),
                                ("before: axle scale prior 1000 ppm",
                                 {"axle_gyro_scale_std_ppm": 1000.0}, "C3")):
        keep: dict = {}
        run_models(samples, truth, ["velocity"], {**base, **extra}, 100.0, fit_heading_m=30.0,
                   keep=keep, heading_min_speed_mps=2.0)
        a = align(truth, keep["velocity"])
        sel = a.distance_m <= 60.0
        ax.plot(a.distance_m[sel], a.horizontal_error_m[sel], color=color, label=label)
        ax.plot(a.distance_m[sel], 3.0 * np.hypot(a.est_std_north_m, a.est_std_east_m)[sel],
                color=color, ls="--", lw=0.8,
                label=label.split(":")[0] + ": 3 x hypot(std N, std E)")
    ax.set_xlabel("truth distance since start, m")
    ax.set_ylabel("horizontal error, m")
    ax.set_title("WID trial02 IMU3 (front left, shaking hub), velocity model, start")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=110)


def uturn_figure(data: Path, work: Path, out: Path) -> None:
    """trial02 IMU3 (velocity model): east error and its 3 sigma (filter + truth) with the
    isotropic antenna offset and with its forward spread, along the drive."""
    from wheelinsd.analysis.metrics import truth_variance
    from wheelinsd.analysis.plots import pyplot

    run_wheel(data, "02", 3, work, 0.0, 0.0)  # imports into `work` if needed
    truth = read_csv(work / "t02-imu3.csv")
    capture = load_capture(work / "t02-imu3.cap")
    table = for_capture(capture, [ROOT / "configs" / "wid-xsens-dot.toml",
                                  ROOT / "configs" / "wid-imu3.toml"]).table
    keep: dict = {}
    run_models(capture.samples, truth, ["velocity"], table, 100.0, fit_heading_m=30.0,
               keep=keep, heading_min_speed_mps=2.0)
    a = align(truth, keep["velocity"])
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 4.5))
    ax.plot(a.distance_m, np.abs(a.est_east_m - a.truth_east_m), color="k", label="|east error|")
    for fwd, color in ((0.0, "C3"), (1.3, "C0")):
        var = a.est_std_east_m**2 + truth_variance(a, 0.05, 1.0, fwd)[1]
        ax.plot(a.distance_m, 3.0 * np.sqrt(var), color=color, ls="--",
                label=f"3 sigma east, --truth-offset-std 1.0 --truth-offset-fwd-std {fwd:g}")
    ax.set_xlabel("truth distance since start, m")
    ax.set_ylabel("m")
    ax.set_title("WID trial02 IMU3 (front left), velocity model: the U-turn at 250-300 m")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=110)


PAIRS = ((3, 4, "left: front IMU3 - rear IMU4"), (1, 2, "right: front IMU1 - rear IMU2"),
         (4, 2, "rear: left IMU4 - right IMU2"), (3, 1, "front: left IMU3 - right IMU1"))


def wheel_pairs(data: Path, trial: str, work: Path) -> list[str]:
    """Where the hubs sit relative to each other, from their own tracks (velocity model).

    Each hub's error against the truth holds (R(psi_0) - R(psi)) a, a the antenna's offset from
    that hub (vehicle frame); the difference of two hubs' errors therefore holds
    (R(psi_0) - R(psi)) (a_1 - a_2), and a_1 - a_2 is the position of hub 2 - that of hub 1,
    whatever the antenna. Fitted by least squares over the common epochs (the truth's heading
    psi); a turn of the drive is what makes it observable (trial02's U-turn)."""
    tracks = {}
    for imu in (1, 2, 3, 4):
        run_wheel(data, trial, imu, work, 0.0, 0.0)  # imports into `work` if needed
        truth = read_csv(work / f"t{trial}-imu{imu}.csv")
        capture = load_capture(work / f"t{trial}-imu{imu}.cap")
        table = for_capture(capture, [ROOT / "configs" / "wid-xsens-dot.toml",
                                      ROOT / "configs" / f"wid-imu{imu}.toml"]).table
        keep: dict = {}
        run_models(capture.samples, truth, ["velocity"], table, 100.0, fit_heading_m=30.0,
                   keep=keep, heading_min_speed_mps=2.0)
        tracks[imu] = align(truth, keep["velocity"])
    t = np.arange(max(a.t_s[0] for a in tracks.values()),
                  min(a.t_s[-1] for a in tracks.values()), 0.1)
    psi = np.radians(np.interp(t, tracks[2].t_s, tracks[2].truth_heading_deg))
    p, q = np.cos(psi[0]) - np.cos(psi), np.sin(psi[0]) - np.sin(psi)
    design = np.zeros((2 * len(t), 2))
    design[0::2] = np.column_stack([p, -q])
    design[1::2] = np.column_stack([q, p])
    lines = []
    for one, two, label in PAIRS:
        y = np.empty(2 * len(t))
        for k, axis in enumerate(("north", "east")):
            y[k::2] = sum(sign * np.interp(t, tracks[i].t_s,
                                           getattr(tracks[i], f"est_{axis}_m")
                                           - getattr(tracks[i], f"truth_{axis}_m"))
                          for i, sign in ((one, 1.0), (two, -1.0)))
        fit = np.linalg.lstsq(design, y, rcond=None)[0]
        rest = y - design @ fit
        lines.append(f"trial{trial} {label}: hub 2 - hub 1 = {fit[0]:+.2f} m forward, "
                     f"{fit[1]:+.2f} m right; rms of the error difference "
                     f"{np.sqrt(np.mean(y * y)):.2f} -> {np.sqrt(np.mean(rest * rest)):.2f} m")
    return lines


def row(label: str, model: str, m: dict) -> str:
    """One Markdown row."""
    c = m["counters"]
    return (f"| {label} | {model} | {m['drift_mean_pct']:.2f} | {m['drift_std_pct']:.2f} | "
            f"{m['heading_rmse_deg']:.2f} | {m['final_error_m']:.2f} | {m['early_error_m']:.2f} |"
            f" {m['coverage_3sigma_pct']:.1f} | {m['nees_north']:.2f} / {m['nees_east']:.2f} |"
            f" {m['max_sigma_ratio']:.1f} | {c['rejected_updates']} / {c['forced_updates']} |")


def main(argv: list[str] | None = None) -> None:
    """Print the table (imports are cached in --work when given)."""
    p = argparse.ArgumentParser(prog="python -m benchmarks.results_wid")
    p.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data" / "wid")
    p.add_argument("--trials", default="02,04")
    p.add_argument("--imus", default="1,2,3,4")
    p.add_argument("--work", type=Path, help="keep the imported captures here (default: a "
                   "temporary directory)")
    p.add_argument("--truth-std", type=float, default=0.05)
    p.add_argument("--truth-offset-std", type=float, default=1.0)
    p.add_argument("--truth-offset-fwd-std", type=float, default=1.3,
                   help="with --truth-offset-std 1.0 a forward std of 1.65 m = W / sqrt(3), an "
                   "antenna anywhere between the axles, W = 2.85 m (docs/results.md)")
    p.add_argument("--uturn-figure", type=Path, metavar="OUT.png",
                   help="only draw the trial02 IMU3 U-turn figure of docs/filter.md")
    p.add_argument("--pairs", action="store_true",
                   help="only print where the hubs sit relative to each other (`wheel_pairs`)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a [filter] setting for every run (as compare --set)")
    p.add_argument("--start-figure", type=Path, metavar="OUT.png",
                   help="only draw the trial02 IMU3 start figure of docs/filter.md")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        work = args.work or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        if args.start_figure:
            start_figure(args.data, work, args.start_figure)
            return
        if args.uturn_figure:
            uturn_figure(args.data, work, args.uturn_figure)
            return
        if args.pairs:
            for trial in args.trials.split(","):
                print("\n".join(wheel_pairs(args.data, trial, work)), flush=True)
            return
        print(HEADER)
        print("|" + "---|" * (HEADER.count("|") - 1))
        for trial in args.trials.split(","):
            for imu in (int(i) for i in args.imus.split(",")):
                results = run_wheel(args.data, trial, imu, work, args.truth_std,
                                    args.truth_offset_std, args.truth_offset_fwd_std, args.set)
                for k, (model, m) in enumerate(results.items()):
                    print(row(f"{trial} / IMU{imu}" if k == 0 else "", model, m), flush=True)


if __name__ == "__main__":
    main()
