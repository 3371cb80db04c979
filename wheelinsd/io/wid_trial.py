"""One wheel IMU of a WID trial read whole: samples, truth, clock offset, axle, DeviceInfo.

The steps the `import wid` command and the WID format reader share (`wheelinsd.io.wid` holds
each step; docs/data-wid.md the evidence): parse the Xsens file and GNSS.csv, align their clocks
(cross-correlation, refused when not trustworthy unless an offset is given), check the offset
against the body IMU (CAR.csv) where that shares the clock, build the truth, find the axle
direction and check it against the wheel's side, and describe the IMU as a DeviceInfo.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from firmware_protocol import DeviceInfo
from wheelinsd.bounds import Bound
from wheelinsd.errors import UserError
from wheelinsd.io import wid
from wheelinsd.io.recording import Recording
from wheelinsd.io.samples_to_capture import device_time, to_board
from wheelinsd.io.validate import Validation, validation_record
from wheelinsd.trajectory import Trajectory

if TYPE_CHECKING:
    from wheelinsd.io.formats import ReadOptions

CLOCK_OFFSET_S = Bound(-1e6, 1e6, "seconds between the IMU and GNSS clocks: more than 11 days "
                       "apart, the two logs are not of one run")
"""Bound of a given clock offset (`import wid --clock-offset`, the readers' `--clock-offset`)."""
WID_CITATION = ("WID Wheel Inertial Dataset, Nemec, Versano, Simak, Gregor, Savin, Kekelak, "
                "Klein; figshare doi 10.6084/m9.figshare.27129999")


@dataclass
class Trial:
    """What one wheel IMU of a trial holds, and how each figure was found."""

    imu: wid.XsensLog
    """The wheel IMU (its first `duration` seconds when one was given)."""
    gnss: wid.GnssLog
    truth: Trajectory
    offset_s: float
    offset_given: bool
    alignment: wid.Alignment | None
    body: wid.BodyCheck | None
    axle: wid.AxleSign
    side_line: str
    info: DeviceInfo
    static_s: float
    validation: Validation | None
    metadata: dict = field(default_factory=dict)
    """The capture metadata an import writes (no installation record)."""
    whole: wid.XsensLog | None = None
    """The whole recording (`imu` before a `duration` cut): the clocks are found from it."""

    def samples(self) -> np.ndarray:
        """(N, 7) SI rows in the board b frame: t_s on the device clock (`device_time`), gyro
        rad/s, accel m/s^2 (float64, the rotation a signed permutation, so exact)."""
        return np.column_stack((device_time(self.imu.t_s), to_board(self.imu.gyro, self.info),
                                to_board(self.imu.accel, self.info)))


def trial_files(trial: Path, imu: str) -> tuple[Path, Path]:
    """The IMU file and GNSS.csv of a trial folder; UserError naming what is missing."""
    if not trial.exists():
        raise UserError(f"{trial}: no such file or directory (expected a WID trial folder)")
    if not trial.is_dir():
        raise UserError(f"{trial}: not a directory (expected a WID trial folder)")
    return wid.trial_file(trial, imu), wid.trial_file(trial, "GNSS")


def read_trial(trial: Path, imu_name: str, gnss_rate_hz: float = wid.GNSS_ROW_RATE_HZ,
               offset_s: float | None = None, side: str | None = None,
               duration_s: float | None = None, gnss: wid.GnssLog | None = None) -> Trial:
    """Read and check one wheel IMU of a trial and its GNSS truth (module docstring);
    ``gnss``: the trial's GNSS log when already read (two IMUs of one trial share it)."""
    imu_file, gnss_file = trial_files(trial, imu_name)
    imu = wid.read_xsens(imu_file)
    if gnss is None:
        gnss = wid.read_gnss(gnss_file, row_rate_hz=gnss_rate_hz)
    try:
        alignment: wid.Alignment | None = wid.align_clocks(imu, gnss)
    except UserError:
        if offset_s is None:
            raise
        alignment = None  # the user's offset stands; nothing to report it against
    if offset_s is None:
        assert alignment is not None  # without an offset a failed alignment raised above
        wid.require_confident(alignment, imu, gnss)
        offset = alignment.offset_s
    else:
        offset = offset_s
    body = body_check(trial, imu, gnss, offset)
    if offset_s is None and body is not None and body.disagrees:
        raise UserError(
            f"{imu.path}: clock offset {offset:+.3f} s disagrees with the body IMU's "
            f"{body.offset_s:+.3f} s by {-body.difference_s:+.3f} s (tolerance "
            f"{wid.BODY_TOLERANCE_S} s); give the offset with --clock-offset S")
    truth = wid.truth_from_gnss(gnss, offset)
    axle = wid.axle_sign(imu, truth)
    side_line = wid.check_side(imu, axle, side)
    info = wid.device_info(imu, axle.sign, f"{trial.name}/{imu.path.stem}")
    static = wid.static_start_s(imu)
    validation = imu.validation
    whole = imu
    if duration_s is not None:
        imu, truth = first_seconds(imu, truth, duration_s)
    meta: dict = {"source": WID_CITATION, "trial": trial.name, "imu": imu.path.stem,
                  "gnss_offset_s": offset, "axle_sign": axle.sign,
                  "clock_alignment": alignment_record(alignment, body, offset_s)}
    if validation is not None:
        meta["import_validation"] = {**validation_record(validation, wid.XSENS_DOT_BOUNDS),
                                     "gnss_bad_rows": gnss.bad_rows}
    return Trial(imu=imu, gnss=gnss, truth=truth, offset_s=offset,
                 offset_given=offset_s is not None, alignment=alignment, body=body, axle=axle,
                 side_line=side_line, info=info, static_s=static, validation=validation,
                 metadata=meta, whole=whole)


def body_check(trial: Path, imu: wid.XsensLog, gnss: wid.GnssLog,
               offset: float) -> wid.BodyCheck | None:
    """The CAR.csv check when the trial has a body IMU, else None; a body file that cannot be
    read (or is refused by the validation) makes the check not applicable, saying why."""
    path = trial / "CAR.csv"
    if not path.is_file() or imu.path.resolve() == path.resolve():
        return None
    try:
        body = wid.read_xsens(path)
    except UserError as exc:
        return wid.BodyCheck(False, str(exc))
    return wid.body_check(imu, body, gnss, offset)


def alignment_record(alignment: wid.Alignment | None, body: wid.BodyCheck | None,
                     given: float | None) -> dict:
    """The `clock_alignment` metadata: what the cross-correlations found and what was used."""
    rec: dict = {"given_offset_s": given}
    if alignment is not None:
        fit = alignment.fit
        rec.update(found_offset_s=fit.offset_s, peak=fit.peak, next_best=fit.next_best,
                   next_best_offset_s=fit.next_offset_s, margin=fit.margin)
    if body is not None and body.applicable and body.fit is not None:
        rec["body_offset_s"] = body.offset_s
        rec["body_peak"] = body.fit.peak
        rec["body_margin"] = body.fit.margin
    return rec


def first_seconds(imu: wid.XsensLog, truth: Trajectory,
                  duration: float) -> tuple[wid.XsensLog, Trajectory]:
    """The IMU's first `duration` seconds and the truth rows up to one second past them."""
    if not duration > 0:
        raise UserError(f"--duration must be positive, got {duration}")
    keep = imu.t_s <= duration
    if keep.sum() < 2:
        raise UserError(f"--duration {duration:g}: fewer than 2 IMU samples in that time")
    cut = wid.XsensLog(path=imu.path, counter=imu.counter[keep], t_s=imu.t_s[keep],
                       gyro=imu.gyro[keep], accel=imu.accel[keep], start_us=imu.start_us,
                       validation=imu.validation)
    rows = truth.t_s <= duration + 1.0
    if rows.sum() < 2:
        raise UserError(f"--duration {duration:g}: the GNSS truth starts after that time")
    return cut, truth.slice(rows)


def _imu_names(trial: Path) -> list[str]:
    return sorted(p.stem for p in trial.glob("IMU*.csv"))


class WidFormat:
    """A WID trial: a folder with GNSS.csv and IMU*.csv (the wheel IMU chosen with ``--imu``),
    or one Xsens file inside such a folder. Read as float SI samples with the GNSS truth."""

    name = "wid"
    description = "WID trial folder (GNSS.csv, IMU*.csv; --imu NAME) or its IMU*.csv"
    suffixes = (".csv",)
    magic: bytes | None = None
    options: tuple[str, ...] = ("imu", "clock_offset_s", "side")

    def sniff(self, path: Path, head: bytes) -> bool:
        """A folder holding GNSS.csv and an IMU*.csv, or an Xsens export (``sep=`` line or
        PacketCounter header) with GNSS.csv beside it."""
        if path.is_dir():
            return (path / "GNSS.csv").is_file() and bool(_imu_names(path))
        text = head.removeprefix(b"\xef\xbb\xbf").lower()
        return (path.suffix.lower() == ".csv" and (path.parent / "GNSS.csv").is_file()
                and (text.startswith(b"sep=") or text.startswith(b"packetcounter")))

    def read(self, path: Path, options: ReadOptions) -> Recording:
        if path.is_dir():
            if options.imu is None:
                raise UserError(f"{path}: a WID trial folder: choose the wheel IMU with --imu "
                                f"(the trial has {', '.join(_imu_names(path)) or 'none'})")
            trial_dir, imu = path, options.imu
        else:
            trial_dir, imu = path.parent, path.stem
        trial = read_trial(trial_dir, imu, offset_s=options.clock_offset_s, side=options.side)
        samples = trial.samples()
        lines = []
        if trial.validation is not None:
            lines = [trial.validation.summary(),
                     *(f"  {e}" for e in trial.validation.examples)]
        how = "given" if trial.offset_given else "found by cross-correlation"
        lines.append(f"{trial.imu.path}: WID, {len(samples)} float64 samples (no quantisation) "
                     f"at {trial.imu.rate_hz:.3f} Hz; truth from GNSS.csv, clock offset "
                     f"{trial.offset_s:+.3f} s ({how}); {trial.side_line}")
        size = trial.imu.path.stat().st_size
        return Recording.from_samples(str(path), self.name, samples, trial.info,
                                      trial.metadata, size, truth=trial.truth, lines=lines,
                                      keep_samples=options.keep_samples)


WID = WidFormat()
