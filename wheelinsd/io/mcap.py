"""`wheelinsd export --format mcap`: a capture or trajectory as an MCAP file of the channels of
`wheelinsd.outputs.mcap` (docs/formats.md "MCAP"). Needs the ``[mcap]`` extra."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from wheelinsd.errors import UserError
from wheelinsd.trajectory import Trajectory

if TYPE_CHECKING:
    from wheelinsd.outputs.mcap import McapLog


def write_mcap(path: str | Path, traj: Trajectory, pose_ns: np.ndarray, *, time_base: str,
               chunks: Sequence[tuple[int | None, bytes]] = (),
               chunk_ns: np.ndarray | None = None, chunk_samples: np.ndarray | None = None,
               samples: np.ndarray | None = None, sample_ns: np.ndarray | None = None,
               chunk_devices: Sequence[str | None] | None = None,
               pose_ends: np.ndarray | None = None,
               summary: Mapping[str, object] | None = None,
               metadata: Mapping[str, str] | None = None,
               progress: Callable[[int], None] | None = None) -> int:
    """Write the file; returns the number of messages.

    With ``chunks`` (a capture) each chunk's raw message (log time ``chunk_ns``) is followed
    by the ``chunk_samples`` samples it produced and the poses of those samples, so the file
    holds them in the order the daemon saw them; ``pose_ns`` and ``sample_ns`` are their log
    times. A capture of several modules: ``chunk_devices`` names each chunk's module (its side:
    the per-module channels of `wheelinsd.outputs.mcap.device_topic`), ``samples`` holds each
    chunk's samples in chunk order, and ``pose_ends[i]`` is the number of trajectory rows
    written once chunk ``i`` is (its default: the rows up to the last sample of the chunk).
    ``summary`` is written last on the health channel. ``progress(n)`` is called with the
    trajectory rows written so far."""
    from wheelinsd.outputs.mcap import McapLog, open_for_export

    meta = {"time_base": time_base, **(metadata or {})}
    with open_for_export(path) as fh:
        try:
            log = McapLog(fh, meta)
            if chunks:
                _interleaved(log, traj, pose_ns, chunks, chunk_ns, chunk_samples, samples,
                             sample_ns, chunk_devices, pose_ends, progress)
            else:
                for start in range(0, len(traj), 10_000):
                    part = slice(start, start + 10_000)
                    log.poses(pose_ns[part], traj.slice(part))
                    if progress:
                        progress(min(start + 10_000, len(traj)))
            if summary is not None:
                log.health(int(pose_ns[-1]) if len(pose_ns) else 0, summary)
            log.finish()
        except OSError as exc:
            raise UserError(f"{path}: cannot write: {exc.strerror or exc}") from None
    return log.messages


def _interleaved(log: McapLog, traj: Trajectory, pose_ns: np.ndarray,
                 chunks: Sequence[tuple[int | None, bytes]], chunk_ns: np.ndarray | None,
                 chunk_samples: np.ndarray | None, samples: np.ndarray | None,
                 sample_ns: np.ndarray | None, chunk_devices: Sequence[str | None] | None,
                 pose_ends: np.ndarray | None, progress: Callable[[int], None] | None) -> None:
    assert chunk_ns is not None and chunk_samples is not None
    assert samples is not None and sample_ns is not None
    from wheelinsd.outputs.mcap import state_rows
    from wheelinsd.trajectory import enu_pose

    xyz, quat = enu_pose(traj)
    states = state_rows(traj)
    ends = np.cumsum(chunk_samples)
    if pose_ends is None:  # the trajectory's rows belong to the samples of equal device time
        row_sample = np.searchsorted(samples[:, 0], traj.t_s)
        pose_ends = np.searchsorted(row_sample, ends, side="left")
    row_ends = pose_ends
    devices = chunk_devices or [None] * len(chunks)
    start = row = 0
    for i, (host_ns, data) in enumerate(chunks):
        log.raw(int(chunk_ns[i]), host_ns, data, devices[i])
        end = int(ends[i])
        if end > start:
            log.samples(sample_ns[start:end], samples[start:end], devices[i])
            start = end
        row_end = int(row_ends[i])
        if row_end > row:
            part = slice(row, row_end)
            log.pose_rows(pose_ns[part], xyz[part], quat[part], states[part])
            if progress and row_end // 10_000 != row // 10_000:
                progress(row_end)
            row = row_end
    if row < len(traj):  # rows past the last sample's chunk (none expected): still written
        part = slice(row, None)
        log.pose_rows(pose_ns[part], xyz[part], quat[part], states[part])
    if progress:
        progress(len(traj))
