"""The two-wheel tables of docs/results.md: the fused axle centre beside each wheel alone.

``python -m benchmarks.results_dual [--data ../shared/data/wid] [--sim-only | --wid-only]
[--set KEY=VALUE] [--calibrated-mounting] [--misalignment-estimates]``

- WID trials 02 and 04, rear pair IMU4 (left) + IMU2 (right): `wheelinsd import wid TRIAL --imu
  IMU4,IMU2 --track-width 1.49 --config configs/wid-xsens-dot.toml --module-config
  IMU4=configs/wid-imu4.toml --module-config IMU2=configs/wid-imu2.toml` (into a temporary
  directory), then `compare`'s pair run with configs/wid-xsens-dot.toml, the initial heading
  fitted over 30 m, the heading error above 2 m/s and the truth uncertainty of results_wid
  (0.05 m, 1.0 m, 1.3 m): the same as ``wheelinsd compare PAIR --truth T --config
  configs/wid-xsens-dot.toml --fit-heading 30 --heading-min-speed 2 --truth-std 0.05
  --truth-offset-std 1.0 --truth-offset-fwd-std 1.3 --json``.
- Simulator: `sim.two_wheels.simulate_pair(SCENARIO, seed)` (the scenarios' default pair:
  different radii, lever arms, mountings and chips), written as a capture and compared the same
  way with the initial state from the truth (its first moving stretch). With
  ``--calibrated-mounting`` each simulated wheel's `mounting_deg` is what `wheelinsd calibrate
  mounting` finds in its own samples (`analysis.calibration.mounting_angles`: the gyro's mean
  rotation axis, as the WID configs are made) instead of the simulator's true geometry.

``--misalignment-estimates`` (with ``--set gyro_misalignment_std_deg=X``): only each WID wheel's
estimated gyro misalignment and its sigma at the end of the fused run (from the configured
start, not compare's fitted heading), per trial.

One Markdown row per run: drift MEAN %, heading RMSE, final error, 3-sigma coverage for the
fused run and each wheel alone, and the constraint's rejected / forced updates.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import tempfile
from pathlib import Path

from wheelinsd.analysis.calibration import mounting_angles
from wheelinsd.cli import main as cli
from wheelinsd.commands._pair import compare_models, module_tables
from wheelinsd.commands.compare import run_filter
from wheelinsd.io.modules import load_modules
from wheelinsd.io.trajectory_files import read_csv, write_csv
from wheelinsd.sim.two_wheels import simulate_pair, write_pair_capture

ROOT = Path(__file__).resolve().parents[1]
DOT = str(ROOT / "configs" / "wid-xsens-dot.toml")
MODELS = ["velocity", "displacement", "contact"]
TRACK_SCALE = [1.0]
AXLE: dict[str, float] = {}
"""`AxleConfig` settings of every fused run (``--axle KEY=VALUE``)."""
SIM = [("loops", 25.0), ("stop-and-go", 25.0), ("slope", 25.0), ("t-track", 100.0)]
HEADER = ("| run | model | fused MEAN % | fused heading RMSE deg | fused final m | fused 3-sigma % "
          "| left alone MEAN % / RMSE deg | right alone MEAN % / RMSE deg | constraint rejected "
          "/ forced |")


def _row(name: str, model: str, r: dict, names: dict[str, str]) -> str:
    w = r["wheels"]
    fusion = r["counters"]["fusion"]
    alone = [f"{w[names[s]]['drift_mean_pct']:.2f} / {w[names[s]]['heading_rmse_deg']:.2f}"
             for s in ("left", "right")]
    return (f"| {name} | {model} | {r['drift_mean_pct']:.2f} | {r['heading_rmse_deg']:.2f} | "
            f"{r['final_error_m']:.2f} | {r['coverage_3sigma_pct']:.1f} | {alone[0]} | "
            f"{alone[1]} | {fusion['constraint_rejected']} / {fusion['constraint_forced']} |")


def _compare(cap: Path, truth_csv: Path, configs: list[str], segment: float, models: list[str],
             fit: float | None, settings: list[str] | None = None,
             mounting: dict[str, list[float]] | None = None,
             **judge: float) -> tuple[dict, dict[str, str]]:
    multi = load_modules(cap)
    with contextlib.redirect_stderr(io.StringIO()):
        tables = module_tables(multi, configs, settings or [])
        for side, angles in (mounting or {}).items():
            tables[side]["mounting_deg"] = angles
        results = compare_models(multi, read_csv(truth_csv), models, tables, segment, run_filter,
                                 fit_heading_m=fit, axle=AXLE or None, **judge)
    return results, {m.side: m.name for m in multi.modules}


def import_rear_pair(data: Path, work: Path, trial: str) -> tuple[Path, Path]:
    """WID trial `trial`'s rear pair IMU4 (left) + IMU2 (right) as one capture and its truth."""
    cap, truth = work / f"t{trial}.wcap", work / f"t{trial}.csv"
    with contextlib.redirect_stdout(io.StringIO()):
        code = cli(["import", "wid", str(data / f"trial{trial}"), "--imu", "IMU4,IMU2",
                    "--track-width", "1.49", "--config", DOT,
                    "--module-config", f"IMU4={ROOT / 'configs' / 'wid-imu4.toml'}",
                    "--module-config", f"IMU2={ROOT / 'configs' / 'wid-imu2.toml'}",
                    "--out", str(cap), "--truth", str(truth)])
    if code:
        raise SystemExit(f"import of trial{trial} failed")
    return cap, truth


def wid(data: Path, work: Path, models: list[str], settings: list[str] | None = None
        ) -> list[str]:
    rows = []
    for trial in ("02", "04"):
        cap, truth = import_rear_pair(data, work, trial)
        results, names = _compare(cap, truth, [DOT], 100.0, models, 30.0, settings,
                                  heading_min_speed_mps=2.0, truth_std_m=0.05,
                                  truth_offset_std_m=1.0, truth_offset_fwd_std_m=1.3)
        rows += [_row(f"WID {trial} IMU4+IMU2", m, r, names) for m, r in results.items()]
    return rows


def misalignment_estimates(data: Path, work: Path, settings: list[str]) -> list[str]:
    """Each rear wheel's estimated misalignment (deg) and sigma after the fused run."""
    from wheelinsd.commands._pair import samples_by_side
    from wheelinsd.core import FilterConfig
    from wheelinsd.core.dual import SIDES, AxleConfig, DualCore
    from wheelinsd.core.layout import GYRO_MISALIGNMENT, N_STATES
    from wheelinsd.units import DEG

    lines = []
    for trial in ("02", "04"):
        cap, _ = import_rear_pair(data, work, trial)
        multi = load_modules(cap)
        with contextlib.redirect_stderr(io.StringIO()):
            tables = module_tables(multi, [DOT], settings)
        core = DualCore({s: FilterConfig.from_mapping(tables[s]) for s in SIDES},
                        AxleConfig(multi.track_width_m))
        core.run(samples_by_side(multi))
        core.finish()
        names = {m.side: m.name for m in multi.modules}
        for s in SIDES:
            c = core.wheels[s].core
            if c.nav is None or c.ekf.n == N_STATES:  # not navigating, or not estimated
                continue
            sd = c.ekf.P.diagonal()[GYRO_MISALIGNMENT] ** 0.5 / DEG
            m = c.nav.misalignment / DEG
            lines.append(f"trial{trial} {s} {names[s]}: m = {m[0]:+.3f} {m[1]:+.3f} deg, "
                         f"sigma {sd[0]:.3f} {sd[1]:.3f} deg")
    return lines


def sim(work: Path, seeds: list[int], settings: list[str] | None = None,
        calibrated_mounting: bool = False) -> list[str]:
    rows = []
    for scenario, segment in SIM:
        for seed in seeds:
            pair = simulate_pair(scenario, seed=seed)
            if TRACK_SCALE[0] != 1.0:
                pair = dataclasses.replace(pair, track_width_m=pair.track_width_m * TRACK_SCALE[0])
            cap, truth = work / f"{scenario}-{seed}.wcap", work / f"{scenario}-{seed}.csv"
            write_pair_capture(pair, cap)
            write_csv(truth, pair.truth)
            mounting = None
            if calibrated_mounting:
                found = {s: mounting_angles(r.samples()) for s, r in pair.runs.items()}
                mounting = {s: [m.pitch_deg, m.heading_deg] for s, m in found.items()}
            results, names = _compare(cap, truth, [], segment, ["velocity"], None, settings,
                                      mounting)
            rows += [_row(f"sim {scenario} seed {seed}", m, r, names)
                     for m, r in results.items()]
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", default=str(ROOT.parent / "shared" / "data" / "wid"))
    p.add_argument("--seeds", default="0,1,2")
    p.add_argument("--sim-only", action="store_true")
    p.add_argument("--wid-only", action="store_true")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a [filter] setting for both wheels of every run (as compare --set)")
    p.add_argument("--axle", action="append", default=[], metavar="KEY=VALUE",
                   help="an `AxleConfig` setting of every fused run (e.g. odometry_scale_std=1)")
    p.add_argument("--track-scale", type=float, default=1.0, metavar="F",
                   help="simulator: configure the track width F times the true one (a "
                   "measuring error)")
    p.add_argument("--misalignment-estimates", action="store_true",
                   help="only print each WID wheel's estimated gyro misalignment (with --set "
                   "gyro_misalignment_std_deg=X)")
    p.add_argument("--calibrated-mounting", action="store_true",
                   help="simulator: each wheel's mounting from its own samples (as `wheelinsd "
                   "calibrate mounting`), not the simulator's true geometry")
    args = p.parse_args()
    for item in args.axle:
        key, _, value = item.partition("=")
        AXLE[key] = float(value)
    TRACK_SCALE[0] = args.track_scale
    with tempfile.TemporaryDirectory() as tmp:
        if args.misalignment_estimates:
            print("\n".join(misalignment_estimates(Path(args.data), Path(tmp), args.set)))
            return
        print(HEADER)
        print("|" + "---|" * 9)
        if not args.sim_only:
            for row in wid(Path(args.data), Path(tmp), MODELS, args.set):
                print(row, flush=True)
        if not args.wid_only:
            for row in sim(Path(tmp), [int(s) for s in args.seeds.split(",")], args.set,
                           args.calibrated_mounting):
                print(row, flush=True)


if __name__ == "__main__":
    main()
