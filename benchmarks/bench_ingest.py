"""Ingest cost per chunk on the live path (one frame per chunk), against an earlier revision.

Streams: 20 s of the simulator (`loops`), 1 and 4 chips (4: with lever arms), 1, 4 and 16
samples per IMU batch frame, each frame fed as one chunk as a serial or BLE link delivers it.
The ingest of git revision `REV` (default `995aca4`, the last with the pure-Python small-batch
twin `_SmallBatch`; the module was `wheelinsd/ingest.py` then) is loaded beside today's and both
are timed in alternation in this one process, so the ratio holds under any machine load.
Reports the best of `ROUNDS` per-chunk times (us) and today / REV, checking that both give the
same samples bit for bit; then the bulk cost per sample of a raw dump read in 64 KiB chunks
(`bench_decoder`'s stream: 4 chips, 4 samples per frame).

    python -m benchmarks.bench_ingest [REV]
"""

from __future__ import annotations

import sys
import time
from types import ModuleType

import numpy as np

from benchmarks.bench_decoder import CHUNK, build_stream
from benchmarks.revision import import_at
from wheelinsd.ingest import Ingest
from wheelinsd.sim import simulate

BASELINE = "995aca4"
ROUNDS = 7


def load_ingest(rev: str) -> ModuleType:
    """The ingest module at git revision `rev` (wheelinsd/ingest.py or its package), imported
    with that revision's own packages (its fusion, its firmware_protocol)."""
    return import_at(rev, "wheelinsd.ingest")[0]


def per_chunk_us(make: type, frames: list[bytes]) -> tuple[float, np.ndarray]:
    """Seconds per `feed` of one frame, in us, and the samples."""
    ing = make()
    out = []
    t0 = time.perf_counter()
    for f in frames:
        out.append(ing.feed(f))
    dt = time.perf_counter() - t0
    return dt / len(frames) * 1e6, np.concatenate(out)


def main(rev: str = BASELINE) -> None:
    """Print per-chunk times of today's ingest and `rev`'s, and their ratio."""
    old = load_ingest(rev).Ingest
    print(f"per-chunk ingest cost, us (best of {ROUNDS}, alternating): today vs {rev}")
    for chips in (1, 4):
        run = simulate("loops", seed=0, duration=20.0, chips=chips)
        for per in (1, 4, 16):
            frames = [d for _, d in run.chunks(batch=per)]
            best = {"today": float("inf"), rev: float("inf")}
            rows: dict[str, np.ndarray] = {}
            for _ in range(ROUNDS):
                for name, make in (("today", Ingest), (rev, old)):
                    us, rows[name] = per_chunk_us(make, frames)
                    best[name] = min(best[name], us)
            same = np.array_equal(rows["today"].view(np.uint64), rows[rev].view(np.uint64))
            print(f"  {chips} chip(s), {per:2d} samples/frame: today {best['today']:7.1f}  "
                  f"{rev} {best[rev]:7.1f}  ratio {best['today'] / best[rev]:.3f}  "
                  f"same bits {same}")
    stream, n = build_stream(1.0)
    chunks = [stream[i : i + CHUNK] for i in range(0, len(stream), CHUNK)]
    best = {"today": float("inf"), rev: float("inf")}
    for _ in range(ROUNDS):
        for name, make in (("today", Ingest), (rev, old)):
            us, got = per_chunk_us(make, chunks)
            assert len(got) == n
            best[name] = min(best[name], us * len(chunks) / n)
    print(f"bulk (bench_decoder's stream, 1 min, {len(chunks)} chunks of {CHUNK} B), us per "
          f"sample: today {best['today']:.2f}  {rev} {best[rev]:.2f}  "
          f"ratio {best['today'] / best[rev]:.3f}")


if __name__ == "__main__":
    main(*sys.argv[1:2])
