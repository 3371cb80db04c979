"""`wheelinsd batch`: run the filter over many captures (a process pool or Ray tasks), one JSON
record and trajectory per item, a summary table and a drift figure; resumable, failures
recorded."""

from __future__ import annotations

import argparse
import sys
import time
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

from wheelinsd.bounds import SEGMENT_M
from wheelinsd.errors import UserError


def _workers(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if not 1 <= value <= 256:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number 1..256")
    return value


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the `batch` subcommand."""
    from wheelinsd.core import MODELS

    p = subparsers.add_parser(
        "batch", help="run the filter over many captures: a JSON record per item, a summary",
        description="Run the filter over many captures in a process pool or on Ray. For each "
        "item: its trajectory per model (CSV), the paper's metrics when a truth is given, "
        "counters and warnings, as OUT/items/NAME.json; then OUT/summary.csv, OUT/summary.md and "
        "OUT/drift.png. An item whose record exists with the same inputs (file hashes, the "
        "resolved [filter] table, models, code version) is skipped. A failed item is recorded "
        "and the batch goes on; exit status 1 when any item failed. See docs/batch.md.")
    p.add_argument("inputs", nargs="+", metavar="INPUT",
                   help="a capture, a folder (searched recursively for files with the capture "
                   "magic or a .wcap/.cap suffix), or a manifest (.toml or .csv: path, optional "
                   "truth, optional config per item)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    p.add_argument("--model", choices=(*MODELS, "all"),
                   help="measurement model, or all three (default: the configured model)")
    p.add_argument("--config", action="append", default=[], metavar="FILE",
                   help="TOML file with a [filter] table over each capture's installation "
                   "record (before an item's own config); repeatable")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override one [filter] key (TOML value syntax), over everything; "
                   "repeatable")
    p.add_argument("--segment", type=SEGMENT_M.arg(), default=100.0, metavar="M",
                   help="distance increment of the drift rate, metres (default 100)")
    p.add_argument("--engine", choices=("local", "ray"), default="local",
                   help="where items run: local (a process pool on this machine) or ray (Ray "
                   "tasks: a Ray started for the run, or the cluster at --ray-address; needs "
                   "pip install 'wheelinsd[ray]')")
    p.add_argument("--workers", type=_workers, default=None, metavar="N",
                   help="items at a time, 1..256: local worker processes (default 1: in this "
                   "process), the CPUs of the Ray started for the run (default 1), or at most N "
                   "tasks in flight on a Ray cluster (default: as many as it has CPUs)")
    p.add_argument("--ray-address", metavar="ADDR",
                   help="with --engine ray: the cluster to run on, as ray.init(address=ADDR) "
                   "takes it (auto on a cluster node, HOST:PORT of a 'ray start --head'); "
                   "inputs and --out must be on storage every node mounts at the same path")
    p.add_argument("--force", action="store_true", help="redo items even if their record is "
                   "up to date")
    p.set_defaults(func=run)


class Progress:
    """``items done/total, failed, skipped, samples/s`` on one rewritten stderr line, only
    when stderr is a terminal."""

    def __init__(self, total: int) -> None:
        self.total = total
        self.show = sys.stderr.isatty()
        self.start = time.monotonic()
        self.done = self.failed = self.skipped = self.samples = 0

    def update(self, record: dict) -> None:
        """Count one finished item and redraw."""
        self.done += 1
        self.failed += record["status"] == "failed"
        if record["skipped"]:
            self.skipped += 1
        else:
            self.samples += record["samples"]
        if self.show:
            rate = self.samples / max(time.monotonic() - self.start, 1e-9)
            print(f"\rbatch: {self.done}/{self.total} items, {self.failed} failed, "
                  f"{self.skipped} skipped, {rate:,.0f} samples/s", end="", file=sys.stderr,
                  flush=True)

    def end(self) -> None:
        """Finish the line."""
        if self.show and self.done:
            print(file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    """Collect the items, run them, write the summary; 0 all ok, 1 any failed."""
    from wheelinsd.batch import summary
    from wheelinsd.batch.engine import ENGINES, EngineError
    from wheelinsd.batch.items import collect
    from wheelinsd.batch.work import ITEMS_DIR, Job
    from wheelinsd.io.config_files import load_config_file

    # A bad --config or --set (unreadable, or a value out of range) is a usage error, now,
    # naming the file (or --set) the value came from.
    load_config_file(args.config, args.set)
    engine = ENGINES[args.engine](args.workers, args.ray_address)
    items = collect(args.inputs)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out}: exists and is not a folder")
    inputs = {Path(p).resolve() for it in items for p in (it.path, it.truth, *it.configs) if p}
    if out.resolve() in inputs:
        raise UserError(f"--out {out} is an input")
    try:
        (out / ITEMS_DIR).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"--out {out}: cannot create: {exc.strerror}") from None
    job = Job(out=str(out), configs=tuple(args.config), sets=tuple(args.set), model=args.model,
              segment_m=args.segment, force=args.force)
    for stray in (out / ITEMS_DIR).glob(".*.tmp"):  # left by a run that was killed
        stray.unlink(missing_ok=True)
    progress = Progress(len(items))
    records = []
    interrupted = False
    try:
        for record in engine.run(items, job):
            records.append(record)
            progress.update(record)
    except (OSError, BrokenProcessPool, EngineError) as exc:
        progress.end()
        raise UserError(f"--out {out}: stopped after {len(records)} of {len(items)} items: "
                        f"{exc}; finished items are complete, run again to resume") from None
    except KeyboardInterrupt:
        interrupted = True
        progress.end()
        print(f"interrupted after {len(records)} of {len(items)} items: every item with a "
              f"record in {out / ITEMS_DIR} is complete; run the same command again to do "
              "the rest", file=sys.stderr)
        raise
    finally:
        engine.close(interrupted)
    progress.end()
    table = summary.rows(records)
    changed = summary.write_text(out / "summary.csv", summary.csv_text(table))
    summary.write_text(out / "summary.md", summary.markdown(table))
    figure = out / "drift.png"
    try:
        drawn = figure.exists() and not changed or summary.plot_drift(figure, table)
    except UserError as exc:  # matplotlib absent
        drawn = False
        print(f"note: no drift figure: {exc}", file=sys.stderr)
    else:
        if not drawn:
            print("note: no item has a truth: no drift figure", file=sys.stderr)
    if not drawn:
        figure.unlink(missing_ok=True)  # not one of an earlier run's items
    failed = sorted({r["item"] for r in table if r["status"] == "failed"})
    skipped = sum(r["skipped"] for r in records)
    print(f"batch: {len(items)} items ({skipped} up to date, skipped), {len(failed)} failed"
          + (f": {', '.join(failed)}" if failed else "") + f"; summary in {out / 'summary.csv'}")
    return 1 if failed else 0
