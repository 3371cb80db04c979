"""Write SI IMU samples from another system as a capture in our protocol (one chip).

Importers hand over samples in the *chip's* axes (rad/s, m/s^2) and a DeviceInfo whose chip
rotation maps those axes into the board b frame and whose `imu_sample` says what a sample means
(point value or interval mean). `write_si_capture` keeps them at full float64 precision: it
rotates them into b and writes IMU_SI_BATCH frames (SPEC.md 5a); importers of floating-point
logs use it, since rounding to counts would add an error the source does not have.
`write_capture` quantises them to ICM-20602 int16 counts at the DeviceInfo's full-scale ranges,
flags saturation and writes ImuBatch frames, as the module itself would. Both write the
DeviceInfo frame first. Host receive times are synthetic: the device time in nanoseconds (the
capture then replays at the recorded rate).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from firmware_protocol import (
    ACCEL_RANGES_G,
    FLAG_ACCEL_SAT,
    FLAG_GYRO_SAT,
    FLAG_VALID,
    GYRO_RANGES_DPS,
    CaptureWriter,
    ChipSample,
    DeviceInfo,
    ImuBatch,
    ImuSample,
    ImuSiBatch,
    Message,
    SiSample,
    accel_lsb_per_g,
    encode_frame,
    gyro_lsb_per_dps,
)
from wheelinsd.errors import UserError

STANDARD_GRAVITY = 9.80665
BATCH = 10
SI_BATCH = 10


HEADROOM = 0.95


def fitting_ranges(gyro_rad_s: np.ndarray, accel_m_s2: np.ndarray) -> tuple[int, int]:
    """The smallest gyro (deg/s) and accel (g) full-scale ranges that hold every sample with 5 %
    headroom (finest resolution without saturating); the largest range if nothing fits."""
    g_max = float(np.degrees(np.max(np.abs(gyro_rad_s)))) if np.size(gyro_rad_s) else 0.0
    a_max = float(np.max(np.abs(accel_m_s2))) / STANDARD_GRAVITY if np.size(accel_m_s2) else 0.0
    gyro = next((r for r in sorted(GYRO_RANGES_DPS) if g_max <= HEADROOM * r), max(GYRO_RANGES_DPS))
    accel = next((r for r in sorted(ACCEL_RANGES_G) if a_max <= HEADROOM * r), max(ACCEL_RANGES_G))
    return gyro, accel


@dataclass
class Quantised:
    """int16 counts per sample, saturation flags, and what the rounding cost."""

    gyro: np.ndarray
    accel: np.ndarray
    flags: np.ndarray
    gyro_saturated: int
    accel_saturated: int
    gyro_lsb_rad_s: float
    accel_lsb_m_s2: float
    invalid: int = 0
    """Samples with a non-finite value: written without FLAG_VALID."""


def quantise(gyro_rad_s: np.ndarray, accel_m_s2: np.ndarray, info: DeviceInfo) -> Quantised:
    """Round SI samples to counts at the ranges of `info`; clip and flag what does not fit."""
    g_scale = gyro_lsb_per_dps(info.gyro_range_dps) * 180.0 / math.pi
    a_scale = accel_lsb_per_g(info.accel_range_g) / STANDARD_GRAVITY
    g = np.rint(np.asarray(gyro_rad_s) * g_scale)
    a = np.rint(np.asarray(accel_m_s2) * a_scale)
    # A non-finite value has no count: the sample goes out without FLAG_VALID (ingest drops and
    # counts it) and its counts are 0 only as padding; NaN must never read as 0 rad/s.
    bad = ~(np.all(np.isfinite(g), axis=1) & np.all(np.isfinite(a), axis=1))
    g, a = np.where(bad[:, None], 0.0, g), np.where(bad[:, None], 0.0, a)
    g_sat = np.any((g > 32767) | (g < -32768), axis=1)
    a_sat = np.any((a > 32767) | (a < -32768), axis=1)
    flags = (FLAG_VALID | np.where(g_sat, FLAG_GYRO_SAT, 0) | np.where(a_sat, FLAG_ACCEL_SAT, 0))
    flags = np.where(bad, 0, flags)
    return Quantised(
        gyro=np.clip(g, -32768, 32767).astype(np.int16),
        accel=np.clip(a, -32768, 32767).astype(np.int16),
        flags=flags.astype(np.uint8),
        gyro_saturated=int(g_sat.sum()),
        accel_saturated=int(a_sat.sum()),
        gyro_lsb_rad_s=1.0 / g_scale,
        accel_lsb_m_s2=1.0 / a_scale,
        invalid=int(bad.sum()),
    )


def write_capture(
    path: str | Path,
    t_s: np.ndarray,
    gyro_rad_s: np.ndarray,
    accel_m_s2: np.ndarray,
    info: DeviceInfo,
    counter: np.ndarray | None = None,
    metadata: dict | None = None,
) -> Quantised:
    """Write the capture; `t_s` device time (s, any origin), `counter` the sample counter."""
    t_s, tl, cl = _device_clock(path, t_s, counter)
    q = quantise(gyro_rad_s, accel_m_s2, info)
    gl, al, fl = q.gyro.tolist(), q.accel.tolist(), q.flags.tolist()
    _write(path, metadata, info, t_s, BATCH, lambda start, end: ImuBatch([
        ImuSample(tl[i], cl[i], (ChipSample(tuple(gl[i]), tuple(al[i]), 0, fl[i]),))
        for i in range(start, end)]))
    return q


def _device_clock(path: str | Path, t_s: np.ndarray, counter: np.ndarray | None
                  ) -> tuple[np.ndarray, list[int], list[int]]:
    """The times as an array, and the device's u32 microsecond timestamps (from the first
    sample) and u32 counters (0.. unless given) as lists; no samples is an error."""
    t_s = np.asarray(t_s, dtype=float)
    if len(t_s) == 0:
        raise UserError(f"{path}: no samples to write")
    ts_us = np.rint((t_s - t_s[0]) * 1e6).astype(np.int64) % (1 << 32)
    counts = (np.arange(len(t_s)) if counter is None else np.asarray(counter)).astype(np.int64)
    return t_s, ts_us.tolist(), (counts % (1 << 32)).tolist()


def _write(path: str | Path, metadata: dict | None, info: DeviceInfo, t_s: np.ndarray,
           batch: int, message: Callable[[int, int], Message]) -> None:
    """A capture of the DeviceInfo, then ``message(start, end)`` for each batch of samples, each
    record stamped with its first sample's time as the host time."""
    try:
        fh = open(path, "wb")  # noqa: SIM115 - closed by the with below
    except OSError as exc:
        raise UserError(f"{path}: cannot write: {exc.strerror}") from None
    with fh:
        writer = CaptureWriter(fh, metadata=metadata or {}, created_ns=0)
        writer.write(0, encode_frame(info, 0))
        for seq, start in enumerate(range(0, len(t_s), batch), start=1):
            end = min(start + batch, len(t_s))
            writer.write(int(round((t_s[start] - t_s[0]) * 1e9)),
                         encode_frame(message(start, end), seq))


def device_time(t_s: np.ndarray) -> np.ndarray:
    """Times (s, any origin) as a capture carries them: whole microseconds from the first
    sample (the protocol's device clock), as floats equal to what ingest makes of the written
    timestamps; a format read directly then gives the same samples as its import."""
    t = np.asarray(t_s, dtype=float)
    return np.rint((t - t[0]) * 1e6) * 1e-6


def to_board(values: np.ndarray, info: DeviceInfo) -> np.ndarray:
    """(N, 3) chip-axis vectors rotated into b by chip 0's layout, v_b = R v_chip, as explicit
    sums (a signed permutation, as every importer's, is then exact)."""
    r = info.chips[0].rotation
    v = np.asarray(values, dtype=float)
    return np.column_stack([v[:, 0] * r[3 * i] + v[:, 1] * r[3 * i + 1] + v[:, 2] * r[3 * i + 2]
                            for i in range(3)])


def write_si_capture(
    path: str | Path,
    t_s: np.ndarray,
    gyro_rad_s: np.ndarray,
    accel_m_s2: np.ndarray,
    info: DeviceInfo,
    counter: np.ndarray | None = None,
    metadata: dict | None = None,
) -> int:
    """Write the capture with IMU_SI_BATCH frames (float64, in b); returns the sample count."""
    if info.chip_count != 1 or info.chips[0].position_m != (0.0, 0.0, 0.0):
        raise UserError(f"{path}: SI samples are one IMU at the board centre; got "
                        f"{info.chip_count} chip(s) at {info.chips[0].position_m}")
    t_s, ts_us, cl = _device_clock(path, t_s, counter)
    g = to_board(gyro_rad_s, info).tolist()
    a = to_board(accel_m_s2, info).tolist()
    _write(path, metadata, info, t_s, SI_BATCH, lambda start, end: ImuSiBatch([
        SiSample(ts_us[i], cl[i], tuple(g[i]), tuple(a[i])) for i in range(start, end)]))
    return len(t_s)


def si_records(path: str | Path, device: int, t_s: np.ndarray, gyro: np.ndarray,
               accel: np.ndarray, info: DeviceInfo, counter: np.ndarray | None
               ) -> list[tuple[int, int, bytes]]:
    """One module's SI samples (chip axes, one chip at the board centre) as the (host_ns,
    device, chunk) records of a capture: its DeviceInfo, then IMU_SI_BATCH frames stamped with
    the first sample's time from its own first sample."""
    if info.chip_count != 1 or info.chips[0].position_m != (0.0, 0.0, 0.0):
        raise UserError(f"{path}: SI samples are one IMU at the board centre")
    t_s, ts_us, cl = _device_clock(path, t_s, counter)
    g, a = to_board(gyro, info).tolist(), to_board(accel, info).tolist()
    records = [(0, device, encode_frame(info, 0))]
    for seq, start in enumerate(range(0, len(t_s), SI_BATCH), start=1):
        end = min(start + SI_BATCH, len(t_s))
        batch = ImuSiBatch([SiSample(ts_us[i], cl[i], tuple(g[i]), tuple(a[i]))
                            for i in range(start, end)])
        records.append((int(round((t_s[start] - t_s[0]) * 1e9)), device,
                        encode_frame(batch, seq)))
    return records


def write_si_modules(path: str | Path, metadata: dict,
                     modules: list[tuple[np.ndarray, np.ndarray, np.ndarray, DeviceInfo,
                                         np.ndarray | None]]) -> None:
    """Several modules' SI samples in one capture of several devices (SPEC.md 9.2): per module
    (t_s, gyro, accel, DeviceInfo, counter) written as `write_si_capture` writes one (its
    DeviceInfo, then IMU_SI_BATCH frames stamped with the first sample's time from its own
    first sample), the records of all merged by host time; ``metadata["devices"]`` lists the
    modules in this order."""
    records = [r for device, module in enumerate(modules)
               for r in si_records(path, device, *module)]
    records.sort(key=lambda r: (r[0], r[1]))
    write_device_records(path, metadata, records, len(modules))


def write_device_records(path: str | Path, metadata: dict,
                         records: Iterable[tuple[int, int, bytes]], devices: int) -> None:
    """A capture of several devices from its (host_ns, device, chunk) records in file order;
    errors name the file."""
    try:
        fh = open(path, "wb")  # noqa: SIM115 - closed by the with below
    except OSError as exc:
        raise UserError(f"{path}: cannot write: {exc.strerror}") from None
    with fh:
        writer = CaptureWriter(fh, metadata=metadata, created_ns=0, devices=devices)
        for host_ns, device, data in records:
            writer.write(host_ns, data, device)
