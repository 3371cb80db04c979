"""Where `FilterCore.run`'s time goes, per model, on `wheelinsd bench`'s input.

Each part is timed with `time.process_time` around it (CPU seconds of this process, which a
shared machine disturbs less than the wall clock), best of `--repeat` runs; microseconds per
sample. The parts nest: `_nav_epoch` contains the EKF parts, `epoch arrays` (the per-sample
arrays: `epocharrays`, numpy or the compiled kernel), `_emit` and `_pending_log`; "run
itself" is what is left of the total outside the epoch and the strapdown loop. The kernel
switch (`WHEELINSD_KERNEL`) applies as in any run.

    python -m benchmarks.profile_core
    WHEELINSD_KERNEL=python python -m benchmarks.profile_core --duration 60
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from typing import Any

from wheelinsd.commands.bench import simulated_samples
from wheelinsd.core import core as core_module
from wheelinsd.core import ekf, kernels, navstate
from wheelinsd.core.config import MODELS, FilterConfig
from wheelinsd.core.measurements import model_class

spent: dict[str, float] = {}


def _timed(key: str, f: Callable[..., Any]) -> Callable[..., Any]:
    def g(*a: Any, **k: Any) -> Any:
        t0 = time.process_time()
        try:
            return f(*a, **k)
        finally:
            spent[key] = spent.get(key, 0.0) + time.process_time() - t0
    return g


def _instrument() -> None:
    core_module.propagate = _timed("strapdown loop", core_module.propagate)
    core_module.epoch_arrays = _timed("epoch arrays", core_module.epoch_arrays)
    core_module.epoch_arrays_compiled = _timed("epoch arrays",
                                               core_module.epoch_arrays_compiled)
    for name, key in (("propagate", "covariance propagation"), ("update", "ekf.update"),
                      ("healthy", "ekf.healthy")):
        setattr(ekf.ErrorStateEKF, name, _timed(key, getattr(ekf.ErrorStateEKF, name)))
    for name in ("_nav_epoch", "_emit", "_pending_log", "_pending_rows"):
        cls = core_module.FilterCore
        setattr(cls, name, _timed(name, getattr(cls, name)))
    navstate.NavState.correct = _timed("feedback", navstate.NavState.correct)
    for model in (*MODELS, "standstill"):
        cls = model_class(model)
        cls.measure = _timed(f"{model}.measure", cls.measure)


def main(argv: list[str] | None = None) -> None:
    """Print the per-part breakdown of each model's run."""
    parser = argparse.ArgumentParser(prog="profile_core")
    parser.add_argument("--duration", type=float, default=180.0)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args(argv or [])
    compile_s = kernels.warm()
    samples, heading = simulated_samples(args.duration)
    _instrument()
    print(f"kernel: {kernels.choice()} ({'on' if kernels.enabled() else 'off'}; first load "
          f"{compile_s:.2f} s), {len(samples)} samples, us per sample, best of {args.repeat}")
    for model in MODELS:
        best: tuple[float, dict[str, float]] | None = None
        for _ in range(args.repeat):
            spent.clear()
            core = core_module.FilterCore(FilterConfig(model=model, initial_heading_deg=heading))
            t0 = time.process_time()
            core.run(samples)
            total = time.process_time() - t0
            if best is None or total < best[0]:
                best = (total, dict(spent))
        assert best is not None
        total, parts = best
        n = len(samples)
        outside = total - parts.get("_nav_epoch", 0.0) - parts.get("strapdown loop", 0.0)
        print(f"{model:12s} total {total / n * 1e6:5.2f} ({n / total:,.0f}/s); "
              + ", ".join(f"{k} {v / n * 1e6:.2f}" for k, v in parts.items())
              + f", run itself {outside / n * 1e6:.2f}")


if __name__ == "__main__":
    main(sys.argv[1:])
