"""Where the two-wheel fusion's error comes from: along-track and cross-track parts, common and
independent parts of the two wheels' errors, and oracles on the simulator.

``python -m benchmarks.dual_errors [--wid-only | --sim-only] [--seeds 0,1,2] [--segments]
[--oracles] [--scenarios loops,...] [--set KEY=VALUE]``; ``--bound RUNS``: only the chance
that the mean of two wheels with independent errors of one specification is below both.

For every run (the cases of `benchmarks.results_dual`: WID 02/04 IMU4+IMU2, the simulated pair
scenarios) the fused axle centre and each wheel alone (judged at the axle centre, as `compare`
does) are aligned with the truth and each horizontal error is split, with the truth's heading
psi, into its **along-track** part (e . (cos psi, sin psi): the distance, i.e. scale) and its
**cross-track** part (e . (-sin psi, cos psi): what the heading has turned). For the two wheels
alone the errors are further split into their **common** part (e_L + e_R) / 2 and their
**differential** part (e_L - e_R) / 2; rho is sum(e_L e_R) / sqrt(sum e_L^2 sum e_R^2) over the
epochs (1: one error for both wheels, no axle constraint can see it; 0: independent). "mean"
is the trajectory half-way between the two wheels alone (positions and headings averaged): what
averaging two wheels gives with no constraint at all. The rigid axle makes the wheels' errors
equal (the differential part is what it observes), so without new information about the
heading the fused error is that common part; it can only do better where its heading-change
row adds heading information the gyros do not have.

WID: the truth is the GNSS antenna, not the axle centre. Initialised at the antenna, every run's
error holds (R(psi_0) - R(psi)) a (docs/data-wid.md), a the antenna's offset from the axle
centre in the vehicle frame, the same for the fused run and both wheels. ``antenna fit`` fits
one a to both wheels' errors (least squares) and gives each run's drift with that term removed:
a floor no fusion can go below with this truth.

``--oracles`` (simulator): the fused run again with one chip error removed from both modules'
simulated chips (the same random draws, the error's magnitude set to 0 or 1e-12 of itself), and
with one constraint row taken out (its noise made 1e3 times larger): which error source the
fused error is made of, and what each row contributes.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import math
import tempfile
from pathlib import Path

import numpy as np

from benchmarks.results_dual import DOT, import_rear_pair
from wheelinsd.analysis.metrics import align, drift_points
from wheelinsd.commands._pair import compare_models, module_tables
from wheelinsd.commands.compare import run_filter
from wheelinsd.io.modules import load_modules
from wheelinsd.io.trajectory_files import read_csv, write_csv
from wheelinsd.sim import sensor_errors
from wheelinsd.sim.two_wheels import simulate_pair, write_pair_capture
from wheelinsd.trajectory import Trajectory

ROOT = Path(__file__).resolve().parents[1]
SIM = [("loops", 25.0), ("stop-and-go", 25.0), ("slope", 25.0), ("t-track", 100.0)]
TINY = 1e-12
BASE = sensor_errors.GRADES["icm20602"]
GRADES = {
    "no gyro misalignment": dataclasses.replace(BASE, name="nomis", misalignment=0.0),
    "no gyro scale": dataclasses.replace(BASE, name="noscale", gyro_scale=0.0),
    "no gyro turn-on bias": dataclasses.replace(BASE, name="nobias", gyro_bias=0.0),
    "no gyro noise (ARW, instability)": dataclasses.replace(
        BASE, name="nonoise", gyro_arw=BASE.gyro_arw * TINY,
        gyro_bias_instability=BASE.gyro_bias_instability * TINY),
}
ROWS = {
    "without the equal-heading row": {"heading_std_deg": 300.0},
    "without the heading-change row": {"odometry_scale_std": 1.0},
}


@dataclasses.dataclass
class Split:
    """One run's error against the truth on the truth's epochs of the fused run."""

    t: np.ndarray
    along: np.ndarray  # m
    cross: np.ndarray  # m
    heading: np.ndarray  # deg, where the truth moves at least the heading speed
    drift: float  # drift MEAN %, the compare metric


def split(truth: Trajectory, est: Trajectory, t: np.ndarray, segment: float,
          min_speed: float = 0.0) -> Split:
    a = align(truth, est)
    psi = np.radians(np.interp(t, a.t_s, a.truth_heading_deg))
    en = np.interp(t, a.t_s, a.est_north_m - a.truth_north_m)
    ee = np.interp(t, a.t_s, a.est_east_m - a.truth_east_m)
    along = en * np.cos(psi) + ee * np.sin(psi)
    cross = -en * np.sin(psi) + ee * np.cos(psi)
    fast = np.interp(t, truth.t_s, truth.speed_mps) >= min_speed
    heading = np.where(fast, np.interp(t, a.t_s, a.heading_error_deg), np.nan)
    _, rates = drift_points(a, segment)
    return Split(t, along, cross, heading, float(np.mean(rates)))


def mean_track(left: Trajectory, right: Trajectory, w: float = 0.5) -> Trajectory:
    """The two wheels' axle-centre tracks combined with the left's weight ``w`` (heading on
    the circle); 0.5: half-way."""
    t = left.t_s
    cols = {}
    for key in ("north_m", "east_m", "down_m", "speed_mps", "distance_m"):
        cols[key] = w * getattr(left, key) + (1.0 - w) * np.interp(t, right.t_s,
                                                                     getattr(right, key))
    hr = np.degrees(np.unwrap(np.radians(right.heading_deg)))
    dh = (np.interp(t, right.t_s, hr) - left.heading_deg + 180.0) % 360.0 - 180.0
    heading = left.heading_deg + (1.0 - w) * dh
    return Trajectory.from_array(np.column_stack(
        [t, cols["north_m"], cols["east_m"], cols["down_m"], np.zeros(len(t)), np.zeros(len(t)),
         (heading + 180.0) % 360.0 - 180.0, cols["speed_mps"], cols["distance_m"]]))


def rms(x: np.ndarray) -> float:
    """Root mean square over the defined (not NaN) values."""
    return float(np.sqrt(np.nanmean(x**2)))


def rho(a: np.ndarray, b: np.ndarray) -> float:
    den = math.sqrt(float(np.nansum(a * a) * np.nansum(b * b)))
    return float(np.nansum(a * b) / den) if den > 0 else math.nan


def antenna_floor(truth: Trajectory, runs: dict[str, Trajectory], segment: float
                  ) -> tuple[np.ndarray, dict[str, float]]:
    """One antenna offset a (forward, right; m) fitted to both wheels' errors alone, and each
    run's drift MEAN % with (R(psi_0) - R(psi)) a taken out of its error."""
    rows, rhs = [], []
    for name in ("left", "right"):
        a = align(truth, runs[name])
        psi = np.radians(a.truth_heading_deg)
        p, q = np.cos(psi[0]) - np.cos(psi), np.sin(psi[0]) - np.sin(psi)
        # D = [[p, -q], [q, p]] maps (forward, right) onto (north, east)
        rows += [np.column_stack([p, -q]), np.column_stack([q, p])]
        rhs += [a.est_north_m - a.truth_north_m, a.est_east_m - a.truth_east_m]
    off = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)[0]
    out = {}
    for name, est in runs.items():
        a = align(truth, est)
        psi = np.radians(a.truth_heading_deg)
        p, q = np.cos(psi[0]) - np.cos(psi), np.sin(psi[0]) - np.sin(psi)
        en = a.est_north_m - a.truth_north_m - (p * off[0] - q * off[1])
        ee = a.est_east_m - a.truth_east_m - (q * off[0] + p * off[1])
        a.horizontal_error_m = np.hypot(en, ee)
        _, rates = drift_points(a, segment)
        out[name] = float(np.mean(rates))
    return off, out


def report(name: str, truth: Trajectory, runs: dict[str, Trajectory], segment: float,
           segments: bool, wid: bool) -> None:
    t = runs["fused"].t_s
    runs = {**runs, "mean": mean_track(runs["left"], runs["right"])}
    fast = 2.0 if wid else 0.0  # the GNSS course below 2 m/s is no heading (docs/data-wid.md)
    s = {k: split(truth, v, t, segment, fast) for k, v in runs.items()}
    lft, rgt = s["left"], s["right"]
    print(f"\n### {name}\n")
    print("| series | drift MEAN % | heading RMSE deg | along-track RMS m | cross-track RMS m "
          "| along / cross at the end m |")
    print("|---|---|---|---|---|---|")
    for k in ("fused", "left", "right", "mean"):
        v = s[k]
        print(f"| {k} | {v.drift:.3f} | {rms(v.heading):.3f} | {rms(v.along):.2f} | "
              f"{rms(v.cross):.2f} | {v.along[-1]:+.2f} / {v.cross[-1]:+.2f} |")
    for label, sign in (("common (L+R)/2", 1.0), ("differential (L-R)/2", -1.0)):
        print(f"| {label} | | {rms(0.5 * (lft.heading + sign * rgt.heading)):.3f} | "
              f"{rms(0.5 * (lft.along + sign * rgt.along)):.2f} | "
              f"{rms(0.5 * (lft.cross + sign * rgt.cross)):.2f} | |")
    print(f"\nrho(left, right): along {rho(lft.along, rgt.along):+.2f}, cross "
          f"{rho(lft.cross, rgt.cross):+.2f}, heading {rho(lft.heading, rgt.heading):+.2f}; "
          f"fused heading error vs mean: {rho(s['fused'].heading, s['mean'].heading):+.2f}")
    best = min((split(truth, mean_track(runs["left"], runs["right"], w), t, segment).drift, w)
               for w in np.linspace(0.0, 1.0, 21))
    print(f"the best constant weighting of the two wheels alone, chosen with the truth: left "
          f"weight {best[1]:.2f}, drift MEAN {best[0]:.3f} % (no constant weighting "
          "does better)")
    if wid:
        off, floor = antenna_floor(truth, {k: runs[k] for k in ("fused", "left", "right")},
                                   segment)
        print(f"antenna fit a = ({off[0]:+.2f} forward, {off[1]:+.2f} right) m; drift MEAN % "
              "with it removed: " + ", ".join(f"{k} {v:.3f}" for k, v in floor.items()))
    if segments:
        dist = np.interp(t, truth.t_s, truth.distance_m - truth.distance_m[0])
        print("\n| distance m | fused along / cross m | left along / cross m | right along / "
              "cross m | fused / left / right heading deg |")
        print("|---|---|---|---|---|")
        for mark in np.arange(segment, dist[-1] + 1e-9, segment):
            i = int(np.searchsorted(dist, mark, side="right") - 1)
            cells = [f"{s[k].along[i]:+.2f} / {s[k].cross[i]:+.2f}"
                     for k in ("fused", "left", "right")]
            hd = " / ".join(f"{s[k].heading[i]:+.2f}" for k in ("fused", "left", "right"))
            print(f"| {mark:.0f} | " + " | ".join(cells) + f" | {hd} |")


SETTINGS: list[str] = []
"""`--set` settings for both wheels of every run."""


def runs_of(cap: Path, truth_csv: Path, configs: list[str], segment: float, model: str,
            fit: float | None, axle: dict | None = None, **judge: float
            ) -> tuple[Trajectory, dict[str, Trajectory], dict]:
    multi = load_modules(cap)
    truth = read_csv(truth_csv)
    keep: dict[str, Trajectory] = {}
    wheels: dict[str, Trajectory] = {}
    with contextlib.redirect_stderr(io.StringIO()):
        tables = module_tables(multi, configs, SETTINGS)
        results = compare_models(multi, truth, [model], tables, segment, run_filter,
                                 fit_heading_m=fit, keep=keep, keep_wheels=wheels, axle=axle,
                                 **judge)
    names = {m.side: m.name for m in multi.modules}
    out = {"fused": keep[model]}
    out.update({s: wheels[f"{model}/{names[s]}"] for s in ("left", "right")})
    return truth, out, results[model]


def wid(data: Path, work: Path, model: str, segments: bool) -> None:
    for trial in ("02", "04"):
        cap, truth = import_rear_pair(data, work, trial)
        tr, runs, _ = runs_of(cap, truth, [DOT], 100.0, model, 30.0, heading_min_speed_mps=2.0,
                              truth_std_m=0.05, truth_offset_std_m=1.0,
                              truth_offset_fwd_std_m=1.3)
        report(f"WID {trial} IMU4+IMU2, {model}", tr, runs, 100.0, segments, wid=True)


def sim_case(work: Path, scenario: str, seed: int, segment: float, grade: str = "icm20602",
             axle: dict | None = None) -> tuple[Trajectory, dict[str, Trajectory], dict]:
    pair = simulate_pair(scenario, seed=seed, grade=grade)
    cap, truth = work / f"{scenario}-{seed}.wcap", work / f"{scenario}-{seed}.csv"
    write_pair_capture(pair, cap)
    write_csv(truth, pair.truth)
    return runs_of(cap, truth, [], segment, "velocity", None, axle=axle)


def sim(work: Path, seeds: list[int], segments: bool, oracles: bool) -> None:
    for grade in GRADES.values():
        sensor_errors.GRADES[grade.name] = grade
    summary = []
    for scenario, segment in SIM:
        for seed in seeds:
            truth, runs, res = sim_case(work, scenario, seed, segment)
            report(f"sim {scenario} seed {seed}, velocity", truth, runs, segment, segments,
                   wid=False)
            if not oracles:
                continue
            w = res["wheels"]
            line = [f"sim {scenario} {seed}", f"{res['drift_mean_pct']:.3f} / "
                    f"{res['heading_rmse_deg']:.2f}",
                    " / ".join(f"{w[k]['drift_mean_pct']:.3f} / {w[k]['heading_rmse_deg']:.2f}"
                               for k in ("left", "right"))]
            for grade in GRADES.values():
                _, _, r = sim_case(work, scenario, seed, segment, grade=grade.name)
                best = min(r["wheels"].values(), key=lambda m: m["drift_mean_pct"])
                line.append(f"{r['drift_mean_pct']:.3f} / {r['heading_rmse_deg']:.2f} "
                            f"({best['drift_mean_pct']:.3f} / {best['heading_rmse_deg']:.2f})")
            for axle in ROWS.values():
                _, _, r = sim_case(work, scenario, seed, segment, axle=axle)
                line.append(f"{r['drift_mean_pct']:.3f} / {r['heading_rmse_deg']:.2f}")
            summary.append("| " + " | ".join(line) + " |")
            print(summary[-1], flush=True)
    if summary:
        print("\n### Oracles: fused drift MEAN % / heading RMSE deg (better wheel alone)\n")
        print("| run | as simulated | left alone / right alone | " + " | ".join(GRADES) + " | "
              + " | ".join(ROWS) + " |")
        print("|" + "---|" * (3 + len(GRADES) + len(ROWS)))
        print("\n".join(summary))


def bound(runs: int, draws: int = 1_000_000) -> None:
    """How often the mean of two wheels with independent errors of one specification is below
    both wheels (Monte Carlo, seeded): the chance that an unbiased fusion of two equal chips
    beats the better one on a run, and on every one of ``runs`` runs. With equal specifications
    the least-variance weights are 1/2 each, so this is what the best fusion of them does."""
    rng = np.random.default_rng(0)
    for dims, what in ((1, "one error (along-track, scale)"),
                       (2, "two independent errors (along and across)")):
        a, b = rng.standard_normal((2, draws, dims))
        norm = np.linalg.norm
        p = float(np.mean(norm((a + b) / 2, axis=1)
                          < np.minimum(norm(a, axis=1), norm(b, axis=1))))
        print(f"{what}: the mean is below both wheels on {100 * p:.1f} % of runs; "
              f"on all {runs} runs with probability {p ** runs:.1e}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", default=str(ROOT.parent / "shared" / "data" / "wid"))
    p.add_argument("--model", default="velocity")
    p.add_argument("--seeds", default="0,1,2")
    p.add_argument("--sim-only", action="store_true")
    p.add_argument("--wid-only", action="store_true")
    p.add_argument("--segments", action="store_true", help="print every segment's split")
    p.add_argument("--oracles", action="store_true", help="simulator oracles (slow)")
    p.add_argument("--scenarios", default=",".join(name for name, _ in SIM))
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a [filter] setting for both wheels of every run (as compare --set)")
    p.add_argument("--bound", type=int, metavar="RUNS",
                   help="only the chance that two equal wheels' mean beats both, on RUNS runs")
    args = p.parse_args()
    if args.bound:
        bound(args.bound)
        return
    SETTINGS[:] = args.set
    SIM[:] = [(s, seg) for s, seg in SIM if s in args.scenarios.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        if not args.sim_only:
            wid(Path(args.data), Path(tmp), args.model, args.segments)
        if not args.wid_only:
            sim(Path(tmp), [int(s) for s in args.seeds.split(",")], args.segments, args.oracles)


if __name__ == "__main__":
    main()
