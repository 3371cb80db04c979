"""Writing a SimRun's link bytes to a capture file or raw dump, and its truth to CSV."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from firmware_protocol import CaptureWriter
from wheelinsd.errors import UserError
from wheelinsd.io import installation
from wheelinsd.io.trajectory_files import write_csv
from wheelinsd.sim.simulator import SimRun
from wheelinsd.sim.transport import HOST_T0_NS, FaultCounts

if TYPE_CHECKING:
    from wheelinsd.sim.two_wheels import TwoWheelRun

CAPTURE_CREATED_NS = 1_700_000_000_000_000_000
"""Fixed creation time in simulated captures, so a seed always gives the same file."""


def metadata(run: SimRun, faults: str) -> dict:
    """The capture header's JSON metadata: what produced the capture, and its installation
    record (the simulated truth of the wheel geometry, `SimConfig.installation`)."""
    c = run.config
    return {
        "source": "wheelinsd sim",
        "scenario": c.scenario,
        "seed": c.seed,
        "grade": c.grade,
        "chips": c.chips,
        "rate_hz": c.rate_hz,
        "duration_s": c.duration,
        "radius_m": c.radius,
        "lever_arm_m": list(c.lever_arm),
        "mounting_deg": list(c.mounting_deg),
        "faults": faults,
        "host_t0_ns": HOST_T0_NS,
        installation.METADATA_KEY: installation.record(c.installation, "sim"),
    }


def write_capture(run: SimRun, out: Path, fmt: str = "capture", faults: str = "",
                  batch: int = 4) -> FaultCounts:
    """Write the link bytes to ``out`` as a capture (with host times) or a raw dump."""
    if fmt not in ("capture", "raw"):
        raise UserError(f"--format: {fmt!r} is not valid, expected capture or raw")
    stream = run.chunks(batch=batch, faults=faults)
    try:
        with open(out, "wb") as fh:
            if fmt == "capture":
                writer = CaptureWriter(fh, metadata=metadata(run, faults),
                                       created_ns=CAPTURE_CREATED_NS)
                for host_ns, data in stream:
                    writer.write(host_ns, data)
            else:
                for _, data in stream:
                    fh.write(data)
    except OSError as exc:
        raise UserError(f"{out}: cannot write: {exc.strerror}") from None
    return stream.counts


def write_truth(run: SimRun | TwoWheelRun, path: Path) -> None:
    """Write the truth trajectory CSV (docs/formats.md): a run's, or a pair's axle centre."""
    try:
        write_csv(path, run.truth)
    except OSError as exc:
        raise UserError(f"{path}: cannot write: {exc.strerror}") from None
