"""Trajectory files: the truth CSV format (read and written) and the TUM export (docs/formats.md).

The `Trajectory` type and the functions on it stay in `wheelinsd.trajectory`; this module only
moves them to and from files.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from wheelinsd.errors import UserError
from wheelinsd.io.formats import TrajectoryWriter
from wheelinsd.io.textfile import read_text
from wheelinsd.trajectory import COLUMNS, STD_COLUMNS, Trajectory, quaternion_zyx


def write_csv(path: str | Path, traj: Trajectory) -> None:
    """Write the truth CSV format (with std columns when the trajectory has them)."""
    std_names = [n for n in STD_COLUMNS if n in traj.std]
    columns = [traj.as_array()] + [traj.std[n][:, None] for n in std_names]
    table = np.hstack(columns) if len(traj) else np.empty((0, len(COLUMNS) + len(std_names)))
    header = ",".join(COLUMNS + tuple(std_names))
    with open(path, "w", newline="") as fh:
        fh.write(header + "\n")
        np.savetxt(fh, table, delimiter=",", fmt="%.9g")


MAY_BE_NAN = ("roll_deg", "pitch_deg")
"""The columns a trajectory may leave NaN: an angle the filter does not estimate (docs/formats.md);
every other value must be a finite number."""


def _number(path: Path, line: int, column: str, text: str) -> float:
    """One cell as a float; a blank or a word is a UserError naming the line and column."""
    try:
        return float(text)
    except ValueError:
        what = "is blank" if not text.strip() else f"{text.strip()[:40]!r} is not a number"
        raise UserError(f"{path}: line {line}: {column} {what}") from None


def looks_like_csv(head: bytes) -> bool:
    """True when a file's first bytes are a trajectory CSV's header (a line naming ``t_s``)."""
    try:
        first = head.split(b"\n", 1)[0].decode("utf-8-sig")
    except UnicodeDecodeError:
        return False
    return "t_s" in [c.strip() for c in first.split(",")]


def read_csv(path: str | Path) -> Trajectory:
    """Read a truth CSV file; a missing column or a bad number is reported with file and line."""
    path = Path(path)
    reader = csv.reader(io.StringIO(read_text(path), newline=""))
    try:
        header = [h.strip() for h in next(reader)]
    except StopIteration:
        raise UserError(f"{path}: empty file, expected a header row") from None
    except csv.Error as exc:  # e.g. a field over csv.field_size_limit() (128 KiB)
        raise UserError(f"{path}: line {reader.line_num}: not CSV: {exc}") from None
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise UserError(f"{path}: line 1: missing column(s) {', '.join(missing)}")
    wanted = list(COLUMNS) + [c for c in STD_COLUMNS if c in header]
    index = [header.index(c) for c in wanted]
    rows: list[list[float]] = []
    lines: list[int] = []
    try:
        for row in reader:
            if not row:
                continue
            if len(row) != len(header):
                raise UserError(f"{path}: line {reader.line_num}: {len(row)} fields, the "
                                f"header has {len(header)}")
            rows.append([_number(path, reader.line_num, header[i], row[i]) for i in index])
            lines.append(reader.line_num)
    except csv.Error as exc:
        raise UserError(f"{path}: line {reader.line_num}: not CSV: {exc}") from None
    if not rows:
        raise UserError(f"{path}: no rows after the header")
    table = np.array(rows, dtype=float).reshape(-1, len(wanted))
    finite = [i for i, name in enumerate(wanted) if name not in MAY_BE_NAN]
    bad_row, bad_col = np.nonzero(~np.isfinite(table[:, finite]))
    if len(bad_row):  # a NaN position or distance would turn every metric into NaN
        i, j = int(bad_row[0]), finite[int(bad_col[0])]
        raise UserError(f"{path}: line {lines[i]}: {wanted[j]} {float(table[i, j])!r} is not "
                        f"finite (only {' and '.join(MAY_BE_NAN)} may be nan: not "
                        "estimated)")
    t = table[:, 0]
    bad = np.flatnonzero(np.diff(t, prepend=-np.inf) < 0)
    if len(bad):  # every reader interpolates in time: it must not go back
        i = int(bad[0])
        raise UserError(f"{path}: line {lines[i]}: t_s {float(t[i])!r} is not finite or goes "
                        f"back in time (after {float(t[i - 1])!r})")
    std = {name: table[:, len(COLUMNS) + i] for i, name in enumerate(wanted[len(COLUMNS) :])}
    return Trajectory(**{name: table[:, i] for i, name in enumerate(COLUMNS)}, std=std)


def write_tum(path: str | Path, traj: Trajectory) -> None:
    """Write the TUM format (``t x y z qx qy qz qw``) for evo: x north, y east, z down (NED).

    The quaternion rotates the vehicle frame (forward-right-down) into NED, from the vehicle's
    roll, pitch and heading (ZYX Euler angles). A pitch that is not estimated (NaN, as the
    filter's) is written level: TUM has no way to leave one angle out.
    """
    pitch = np.nan_to_num(traj.pitch_deg, nan=0.0)
    qx, qy, qz, qw = quaternion_zyx(traj.roll_deg, pitch, traj.heading_deg)
    table = np.column_stack([traj.t_s, traj.north_m, traj.east_m, traj.down_m, qx, qy, qz, qw])
    with open(path, "w") as fh:
        np.savetxt(fh, table, delimiter=" ", fmt="%.9g")


CSV = TrajectoryWriter("csv", "truth CSV with std columns (docs/formats.md)", ".csv", write_csv)
TUM = TrajectoryWriter("tum", "TUM 't x y z qx qy qz qw' for evo", ".tum", write_tum)
