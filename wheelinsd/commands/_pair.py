"""Filter runs over a capture of two wheel modules (rear pair): the fused axle centre, and each
wheel alone, for `compare` (and through it `eval`/`batch`) and `replay`.

Every run reports the **axle centre**: the fused run publishes it; a wheel processed alone is
started at its own wheel centre (the truth's start -/+ track / 2 across the truth's initial
heading) and its track is moved to the axle centre along its own heading, so all three are
judged at the same point of the vehicle. docs/filter.md, "Two wheels".
"""

from __future__ import annotations

import contextlib
import io
import math
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from wheelinsd.core.config import FilterConfig
from wheelinsd.core.dual import SIDES, AxleConfig, DualCore, axle_centre_track, wheel_centre
from wheelinsd.io.modules import ModuleData, MultiCapture
from wheelinsd.trajectory import STD_COLUMNS, Trajectory, initial_from_truth, wrap_deg

if TYPE_CHECKING:
    from wheelinsd.io.installation import Resolved

SingleRun = Callable[[np.ndarray, dict], tuple[Trajectory, dict]]


def samples_by_side(multi: MultiCapture) -> dict[str, np.ndarray]:
    return {m.side: m.data.kept_samples() for m in multi.modules}


def start_tables(multi: MultiCapture, tables: dict[str, dict], truth: Trajectory | None,
                 truth_init: bool, fixed_heading: bool) -> dict[str, dict]:
    """Each wheel's table with the initial state from the truth (the axle centre's start and
    heading): its own centre at -/+ track / 2 across the heading, the shared heading and the
    standard deviation the truth determines (unless the configuration fixes the heading)."""
    out = {s: dict(t) for s, t in tables.items()}
    if truth is None or not truth_init:
        return out
    t0 = min(float(m.data.kept_samples()[0, 0]) for m in multi.modules)
    std_cfg = max(FilterConfig.from_mapping(t).initial_heading_std_deg for t in tables.values())
    start = initial_from_truth(truth, t0, std_cfg)
    for side, table in out.items():
        pos = wheel_centre([float(v) for v in start["initial_position_m"]],
                           float(start["initial_heading_deg"]), side, multi.track_width_m)
        table.setdefault("initial_position_m", pos)
        table.setdefault("initial_heading_deg", float(start["initial_heading_deg"]))
        if not fixed_heading and "initial_heading_deg" not in tables[side]:
            table["initial_heading_std_deg"] = float(start["initial_heading_std_deg"])
    return out


def run_fused(multi: MultiCapture, tables: dict[str, dict], axle: dict | None = None
              ) -> tuple[Trajectory, dict]:
    """The fused run: the axle centre's trajectory and the counters (each wheel's and the
    constraint's); ``axle``: `AxleConfig` settings other than the track width."""
    core = fused_core(multi, tables, axle)
    return core.trajectory(), fused_counters(multi, core)


def fused_core(multi: MultiCapture, tables: dict[str, dict], axle: dict | None = None
               ) -> DualCore:
    """`run_fused`'s core, run over both modules' samples and finished (a wheel's alignment
    problem is warned on stderr)."""
    stated = {} if multi.track_width_std_m is None else {
        "track_width_std_m": multi.track_width_std_m}
    core = DualCore({s: FilterConfig.from_mapping(tables[s]) for s in SIDES},
                    AxleConfig(multi.track_width_m, **{**stated, **(axle or {})}), record=True)
    core.run(samples_by_side(multi))
    core.finish()
    for s, w in core.wheels.items():
        problem = w.core.alignment_problem()
        if problem:
            print(f"warning: {s}: {problem}", file=sys.stderr)
    sides = core.sides_problem()
    if sides:
        named = ", ".join(f"{m.side} {m.name}" for m in multi.modules)
        print(f"warning: {sides} (configured: {named})", file=sys.stderr)
    return core


def fused_counters(multi: MultiCapture, core: DualCore) -> dict:
    """The fused run's counters: ``fusion`` (the constraint's), then each module's core's."""
    counters: dict = {"fusion": dict(core.counters)}
    counters.update({m.name: dict(core.wheels[m.side].core.counters) for m in multi.modules})
    return counters


def run_alone(multi: MultiCapture, side: str, table: dict, run_single: SingleRun
              ) -> tuple[Trajectory, dict]:
    """One wheel processed alone by ``run_single`` (compare's single-wheel run), its track
    moved to the axle centre."""
    traj, counters = run_single(multi.by_side(side).data.kept_samples(), table)
    sign = -1.0 if side == "left" else 1.0
    cfg = FilterConfig.from_mapping(table)
    est = axle_centre_track(traj, traj.t_s, sign * 0.5 * multi.track_width_m, cfg.max_gap_s)
    std = None
    if traj.std:  # the heading's uncertainty moves the axle centre by half a track
        std = np.column_stack([traj.std[n] for n in STD_COLUMNS])
        arm = 0.5 * multi.track_width_m * np.radians(std[:, 3])
        std[:, :2] = np.hypot(std[:, :2], arm[:, None])
    moved = Trajectory.from_array(
        np.column_stack([traj.t_s, est["north"], est["east"], est["down"], traj.roll_deg,
                         traj.pitch_deg, wrap_deg(traj.heading_deg), traj.speed_mps,
                         traj.distance_m]), std)
    return moved, counters


def compare_models(multi: MultiCapture, truth: Trajectory, models: list[str],
                   tables: dict[str, dict], segment_m: float, run_single: SingleRun,
                   truth_init: bool = True,
                   fit_heading_m: float | None = None,
                   keep: dict[str, Trajectory] | None = None,
                   keep_wheels: dict[str, Trajectory] | None = None,
                   axle: dict | None = None, **judge: float
                   ) -> dict[str, dict]:
    """`compare.run_models` for a pair: per model the fused run's metrics under the usual
    keys, and ``wheels: {MODULE: metrics}`` with each wheel processed alone (same initial
    state rules; with ``fit_heading_m`` each run fits its own initial heading first).
    ``keep``: model -> fused trajectory; ``keep_wheels``: "MODEL/MODULE" -> that wheel's
    trajectory alone (at the axle centre); ``axle``: `AxleConfig` settings for the fusion."""
    from wheelinsd.analysis.calibration import initial_heading_fit
    from wheelinsd.analysis.metrics import evaluate

    base = start_tables(multi, tables, truth, truth_init, fit_heading_m is not None)
    for table in base.values():
        table.setdefault("initial_heading_deg", 0.0)

    def judged(run, cfgs: dict[str, dict]) -> tuple[Trajectory, dict, dict]:
        fit = None
        if fit_heading_m is not None:
            with contextlib.redirect_stderr(io.StringIO()):  # its warnings: the final run's
                first, _ = run(cfgs)
            fit = initial_heading_fit(truth, first, distance_m=fit_heading_m)
            cfgs = {s: {**t, "initial_heading_deg": float(wrap_deg(
                float(t["initial_heading_deg"]) + fit.correction_deg))} for s, t in cfgs.items()}
            _rotate_starts(multi, cfgs, fit.correction_deg)
        traj, counters = run(cfgs)
        metrics = evaluate(truth, traj, segment_m=segment_m, **judge)
        metrics["counters"] = counters
        metrics["initial_heading_deg"] = float(next(iter(cfgs.values()))["initial_heading_deg"])
        if fit is not None:
            metrics["heading_fit"] = fit.as_dict()
        return traj, metrics, cfgs

    results = {}
    for model in models:
        cfgs = {s: {**t, "model": model} for s, t in base.items()}
        traj, metrics, _ = judged(lambda c: run_fused(multi, c, axle), cfgs)
        wheels = {}
        for m in multi.modules:
            alone, wm, _ = judged(lambda c, side=m.side: run_alone(multi, side, c[side],
                                                                   run_single),
                                  {m.side: cfgs[m.side]})
            wheels[m.name] = wm
            if keep_wheels is not None:
                keep_wheels[f"{model}/{m.name}"] = alone
        metrics["wheels"] = wheels
        results[model] = metrics
        if keep is not None:
            keep[model] = traj
    return results


def _rotate_starts(multi: MultiCapture, cfgs: dict[str, dict], angle_deg: float) -> None:
    """A fitted heading turns the whole start about the axle centre: each wheel centre's
    initial position goes round with it (a wheel alone is turned about the axle centre
    too, so that the rotated run is the run started from the rotated state)."""
    if len(cfgs) == 2:
        centre = 0.5 * sum(np.array(c["initial_position_m"], dtype=float) for c in cfgs.values())
    else:
        side, c = next(iter(cfgs.items()))
        psi = math.radians(float(c["initial_heading_deg"]) - angle_deg)
        sign = -1.0 if side == "left" else 1.0
        lat = np.array([-math.sin(psi), math.cos(psi), 0.0])
        centre = np.array(c["initial_position_m"], dtype=float) - sign * 0.5 * \
            multi.track_width_m * lat
    a = math.radians(angle_deg)
    rot = np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0],
                    [0.0, 0.0, 1.0]])
    for c in cfgs.values():
        p = np.array(c["initial_position_m"], dtype=float)
        c["initial_position_m"] = [float(v) for v in centre + rot @ (p - centre)]


def module_tables(multi: MultiCapture, configs: list[str], settings: list[str]
                  ) -> dict[str, dict]:
    """Each module's [filter] table: its own installation record in the capture, under the
    `--config` files and `--set` settings (which apply to both wheels); reported per module."""
    resolved = module_installations(multi, configs, settings)
    return {m.side: resolved[m.name].table for m in multi.modules}


def module_installations(multi: MultiCapture, configs: list[str], settings: list[str],
                         modules: list[ModuleData] | None = None) -> dict[str, Resolved]:
    """The installation of each of ``modules`` (default: all) by name, as `module_tables`
    resolves it; checked and reported per module, then the track width."""
    from wheelinsd.io.installation import for_capture

    out = {}
    for m in multi.modules if modules is None else modules:
        resolved = for_capture(m.data, configs, settings)
        resolved.config()
        print(f"{m.name} ({m.side}):", file=sys.stderr, end=" ")
        resolved.report()
        out[m.name] = resolved
    print(f"track width {multi.track_width_m:g} m ({multi.track_from})", file=sys.stderr)
    return out

