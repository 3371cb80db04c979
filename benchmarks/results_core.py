"""Accuracy table (paper Table III style) of the three models on simulated scenarios.

``python -m benchmarks.results_core [--seeds N] [--set KEY=VALUE] [scenario ...]`` prints a
Markdown table of MEAN/STD horizontal drift (%, per 100 m, paper IV-B) and heading MAX/RMSE
(deg), averaged over seeds, using ``wheelinsd.analysis.metrics.evaluate``. Default: t-track,
car-drive, robot-track, 3 seeds.
"""

from __future__ import annotations

import argparse

import numpy as np

from wheelinsd.analysis.metrics import evaluate
from wheelinsd.core import MODELS, FilterConfig, FilterCore
from wheelinsd.io.tomlfile import filter_table
from wheelinsd.sim import simulate


def evaluate_run(scenario: str, seed: int, model: str, grade: str = "icm20602",
                 settings: list[str] | None = None) -> dict:
    """Simulate, filter with the default config (true initial heading; ``settings``: `--set`
    KEY=VALUE on top) and evaluate."""
    run = simulate(scenario, seed=seed, grade=grade)
    samples = np.column_stack([run.t_s, run.gyro[0], run.accel[0]])
    cfg = FilterConfig.from_mapping({
        **filter_table((), settings or []), "model": model,
        "initial_heading_deg": float(run.truth.heading_deg[0]),
        "wheel_radius_m": float(run.config.wheel.radius)})
    core = FilterCore(cfg, record=True)
    core.run(samples)
    core.finish()
    result = evaluate(run.truth, core.trajectory())
    result["rejected"] = core.counters["rejected_updates"]
    return result


def main(argv: list[str] | None = None) -> None:
    """Print the table."""
    p = argparse.ArgumentParser(prog="python -m benchmarks.results_core")
    p.add_argument("scenarios", nargs="*", default=["t-track", "car-drive", "robot-track"])
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a [filter] setting for every run (as replay --set)")
    args = p.parse_args(argv)
    print("| scenario | model | drift MEAN % | drift STD % | heading MAX deg | heading RMSE deg |"
          " rejected updates |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for scenario in args.scenarios:
        for model in MODELS:
            rs = [evaluate_run(scenario, seed, model, settings=args.set)
                  for seed in range(args.seeds)]
            m = {k: float(np.mean([r[k] for r in rs])) for k in
                 ("drift_mean_pct", "drift_std_pct", "heading_max_deg", "heading_rmse_deg",
                  "rejected")}
            print(f"| {scenario} | {model} | {m['drift_mean_pct']:.2f} | {m['drift_std_pct']:.2f}"
                  f" | {m['heading_max_deg']:.2f} | {m['heading_rmse_deg']:.2f} |"
                  f" {m['rejected']:.0f} |", flush=True)


if __name__ == "__main__":
    main()
