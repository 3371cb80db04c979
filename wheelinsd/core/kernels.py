"""Optional compiled kernels (numba, the ``[fast]`` extra) for `FilterCore.run`: the strapdown
loop and an epoch's per-sample arrays.

`mechanization.propagate` hands a block of rows to `strapdown` when the block is an array of
at least `MIN_ROWS` rows and the kernel is enabled (`enabled`); inside `run` each epoch's
arrays come from `epoch` (`epocharrays.epoch_arrays_compiled`). Each loop below is the same
floating-point operations in the same order as its Python or numpy counterpart
(`mechanization.propagate`'s loop, `epocharrays.epoch_arrays`; no ``fastmath``: no
reassociation, no fused multiply-add), so both give the same bits; `tests/test_core_kernels.py`
checks that, and that a simulated drive gives the same trajectory through both paths. Numba is
imported on the first such block only: `FilterCore.step` (the daemon, one row at a time) never
imports it, so the daemon's memory does not grow by numba's ~170 MB of resident LLVM
(docs/filter.md, "Speed").

The switch: environment variable ``WHEELINSD_KERNEL`` = ``auto`` (default: numba when
installed), ``numba`` (required: an error if it is not installed) or ``python`` (never); a core
built with its own choice (`FilterCore(kernel=...)`, the same values) uses that one instead,
whatever the variable says (the two-module daemon's cores: docs/daemon.md "Two modules").
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from wheelinsd.errors import ConfigError

ENV = "WHEELINSD_KERNEL"
CHOICES = ("auto", "numba", "python")
MIN_ROWS = 16  # below this the Python loop is as fast as a call into the kernel

_compiled: dict[str, dict[str, Callable[..., Any]] | None] = {}


def choice(kernel: str | None = None) -> str:
    """``kernel`` (a core's own choice) or, when None, the choice of ``WHEELINSD_KERNEL``
    (``auto`` when unset); an unknown value is refused naming ``kernel`` or the variable."""
    key = ENV if kernel is None else "kernel"
    text = os.environ.get(ENV, "auto") if kernel is None else kernel
    value = text.strip().lower() or "auto"
    if value not in CHOICES:
        raise ConfigError(key, f"{value!r} is not one of {', '.join(CHOICES)}")
    return value


def _kernels(kernel: str | None = None) -> dict[str, Callable[..., Any]] | None:
    """The compiled functions for the choice (`choice`, by name), or None for numpy/Python.

    Each is compiled (or loaded from numba's on-disk cache) on its first call per process."""
    mode = choice(kernel)
    if mode == "python":
        return None
    if mode not in _compiled:
        try:
            import numba
        except ImportError:
            if mode == "numba":
                raise ConfigError(ENV, "numba is not installed (pip install "
                                       "'wheelinsd[fast]')") from None
            _compiled[mode] = None
        else:
            jit = numba.njit(cache=True, nogil=True)
            _compiled[mode] = {"strapdown": jit(strapdown), "epoch": jit(epoch)}
    return _compiled[mode]


def strapdown_kernel(kernel: str | None = None) -> Callable[..., Any] | None:
    """The compiled `strapdown` for the choice (`choice`), or None for the Python loop."""
    kernels = _kernels(kernel)
    return None if kernels is None else kernels["strapdown"]


def epoch_kernel(kernel: str | None = None) -> Callable[..., Any] | None:
    """The compiled `epoch` for the choice (`choice`), or None for numpy
    (`epocharrays.epoch_arrays`)."""
    kernels = _kernels(kernel)
    return None if kernels is None else kernels["epoch"]


def warm() -> float:
    """Compile (or load from the cache) the kernels now, not on the first block; returns the
    seconds it took (0 when the Python loop is chosen)."""
    t0 = time.perf_counter()
    kernels = _kernels()
    if kernels is None:
        return 0.0
    kernel = kernels["strapdown"]
    state = np.zeros(21)
    state[7] = 1.0
    rows = np.zeros((2, 7))
    rows[:, 0] = (0.005, 0.01)
    log = np.empty((2, 10))
    kernel(state, rows, np.array((0.0, 0.0, 0.0, 1.0, 1.0, 1.0) * 2), 9.8, log, True,
           np.empty(6))
    from wheelinsd.core.epocharrays import epoch_arrays_compiled

    epoch_arrays_compiled(kernels["epoch"], rows, log, 0.0, np.zeros(6), np.ones(6),
                          np.array((1.0, 0.0, 0.0)), 0.3, 10, 0.0, 0.0, True)
    return time.perf_counter() - t0


def enabled(kernel: str | None = None) -> bool:
    """True if blocks of rows go through the compiled kernel (for the choice, `choice`)."""
    return strapdown_kernel(kernel) is not None


def strapdown(state: np.ndarray, rows: np.ndarray, correction: np.ndarray, gravity: float,
              log: np.ndarray, do_log: bool, last: np.ndarray) -> None:
    """`mechanization.propagate` on arrays: ``state`` (21,) in place, ``rows`` (k, 7),
    ``correction`` (12,), ``log`` (k, 10) filled when ``do_log``, ``last`` (6,) set to the
    corrected rate and specific force of the last row. Plain Python: numba compiles it."""
    bgx, bgy, bgz = correction[0], correction[1], correction[2]
    kgx, kgy, kgz = correction[3], correction[4], correction[5]
    bax, bay, baz = correction[6], correction[7], correction[8]
    kax, kay, kaz = correction[9], correction[10], correction[11]
    tp = state[0]
    wpx, wpy, wpz = state[1], state[2], state[3]
    fpx, fpy, fpz = state[4], state[5], state[6]
    q0, q1, q2, q3 = state[7], state[8], state[9], state[10]
    vx, vy, vz = state[11], state[12], state[13]
    px, py, pz = state[14], state[15], state[16]
    w2x, w2y, w2z = state[17], state[18], state[19]
    dtp = state[20]
    wx, wy, wz = wpx, wpy, wpz
    fx = fy = fz = 0.0
    g2 = 2.0 * gravity
    for i in range(rows.shape[0]):
        t = rows[i, 0]
        gx, gy, gz = rows[i, 1], rows[i, 2], rows[i, 3]
        ax, ay, az = rows[i, 4], rows[i, 5], rows[i, 6]
        dt = t - tp
        tp = t
        h = 0.5 * dt
        c12 = dt * dt * (1.0 / 12.0)
        wx = (gx - bgx) * kgx
        wy = (gy - bgy) * kgy
        wz = (gz - bgz) * kgz
        if -1e-6 < dt - dtp < 1e-6:
            k = dt * (1.0 / 12.0)
            rx = (8.0 * wpx + 5.0 * wx - w2x) * k + (wpy * wz - wpz * wy) * c12
            ry = (8.0 * wpy + 5.0 * wy - w2y) * k + (wpz * wx - wpx * wz) * c12
            rz = (8.0 * wpz + 5.0 * wz - w2z) * k + (wpx * wy - wpy * wx) * c12
        else:
            rx = (wpx + wx) * h + (wpy * wz - wpz * wy) * c12
            ry = (wpy + wy) * h + (wpz * wx - wpx * wz) * c12
            rz = (wpz + wz) * h + (wpx * wy - wpy * wx) * c12
        dtp = dt
        a2 = rx * rx + ry * ry + rz * rz
        if a2 < 1e-2:
            c = 1.0 - a2 * (0.125 - a2 * (1.0 / 384.0 - a2 * (1.0 / 46080.0)))
            s = 0.5 - a2 * (1.0 / 48.0 - a2 * (1.0 / 3840.0 - a2 * (1.0 / 645120.0)))
        else:
            a = math.sqrt(a2)
            c = math.cos(0.5 * a)
            s = math.sin(0.5 * a) / a
        ux = s * rx
        uy = s * ry
        uz = s * rz
        n0 = q0 * c - q1 * ux - q2 * uy - q3 * uz
        n1 = q0 * ux + q1 * c + q2 * uz - q3 * uy
        n2 = q0 * uy - q1 * uz + q2 * c + q3 * ux
        n3 = q0 * uz + q1 * uy - q2 * ux + q3 * c
        k = 1.5 - 0.5 * (n0 * n0 + n1 * n1 + n2 * n2 + n3 * n3)
        q0 = n0 * k
        q1 = n1 * k
        q2 = n2 * k
        q3 = n3 * k
        fx = (ax - bax) * kax
        fy = (ay - bay) * kay
        fz = (az - baz) * kaz
        tx = 2.0 * (q2 * fz - q3 * fy)
        ty = 2.0 * (q3 * fx - q1 * fz)
        tz = 2.0 * (q1 * fy - q2 * fx)
        fnx = fx + q0 * tx + q2 * tz - q3 * ty
        fny = fy + q0 * ty + q3 * tx - q1 * tz
        fnz = fz + q0 * tz + q1 * ty - q2 * tx
        nvx = vx + (fpx + fnx) * h
        nvy = vy + (fpy + fny) * h
        nvz = vz + (fpz + fnz + g2) * h
        px += (vx + nvx) * h
        py += (vy + nvy) * h
        pz += (vz + nvz) * h
        vx = nvx
        vy = nvy
        vz = nvz
        if do_log:
            log[i, 0] = q0
            log[i, 1] = q1
            log[i, 2] = q2
            log[i, 3] = q3
            log[i, 4] = px
            log[i, 5] = py
            log[i, 6] = pz
            log[i, 7] = vx
            log[i, 8] = vy
            log[i, 9] = vz
        w2x = wpx
        w2y = wpy
        w2z = wpz
        wpx = wx
        wpy = wy
        wpz = wz
        fpx = fnx
        fpy = fny
        fpz = fnz
    state[0] = tp
    state[1], state[2], state[3] = wpx, wpy, wpz
    state[4], state[5], state[6] = fpx, fpy, fpz
    state[7], state[8], state[9], state[10] = q0, q1, q2, q3
    state[11], state[12], state[13] = vx, vy, vz
    state[14], state[15], state[16] = px, py, pz
    state[17], state[18], state[19] = w2x, w2y, w2z
    state[20] = dtp
    last[0], last[1], last[2] = wx, wy, wz
    last[3], last[4], last[5] = fx, fy, fz


def epoch(rows: np.ndarray, log: np.ndarray, t0: float, bias6: np.ndarray, scale6: np.ndarray,
          axle: np.ndarray, radius: float, m: int, speed0: float, distance0: float,
          qidx: np.ndarray, qweight: np.ndarray, dt_out: np.ndarray, sensors: np.ndarray,
          c9: np.ndarray, speed: np.ndarray, distance: np.ndarray, acc: np.ndarray,
          do_moments: bool, moments: np.ndarray, wheel_path: np.ndarray) -> None:
    """`epocharrays.epoch_arrays` sample by sample, the same operations in the same order:
    fills ``dt_out`` (k,), ``sensors`` (k, 6), ``c9`` (k, 9: row-major C_b^n), ``speed`` (k,),
    ``distance`` (k,) and ``acc`` (j, 28: the sub-intervals' integrals of [C, C diag(w),
    C diag(f)] and their lengths); with ``do_moments`` also ``moments`` (11, 4) and
    ``wheel_path`` (2,) (`epocharrays.forward_moments`). Plain Python: numba compiles it."""
    k = rows.shape[0]
    width = acc.shape[1] - 1
    a0, a1, a2 = axle[0], axle[1], axle[2]
    neg_r = -radius
    qq = np.empty(16)
    tp = t0
    prev = abs(speed0)
    run = 0.0
    for i in range(k):
        t = rows[i, 0]
        dt = t - tp
        tp = t
        dt_out[i] = dt
        for c in range(6):
            sensors[i, c] = (rows[i, 1 + c] - bias6[c]) / scale6[c]
        for a in range(4):
            for b in range(4):
                qq[4 * a + b] = log[i, a] * log[i, b]
        for e in range(9):
            v = qq[qidx[e, 0]] * qweight[e, 0] + qq[qidx[e, 1]] * qweight[e, 1]
            v = v + qq[qidx[e, 2]] * qweight[e, 2]
            c9[i, e] = v + qq[qidx[e, 3]] * qweight[e, 3]
        s = neg_r * (sensors[i, 0] * a0 + sensors[i, 1] * a1 + sensors[i, 2] * a2)
        speed[i] = s
        if i > 0:
            step = dt
        elif k > 1:
            step = rows[1, 0] - rows[0, 0]
        else:
            step = dt  # an epoch of one sample: its own step (`epocharrays.travelled`)
        cur = abs(s)
        piece = ((prev + cur) * 0.5) * step
        run = piece if i == 0 else run + piece
        distance[i] = distance0 + run
        prev = cur
        seg = i // m
        first = i % m == 0
        for e in range(9):
            ce = c9[i, e]
            x0 = ce * dt
            x1 = (ce * sensors[i, e % 3]) * dt
            x2 = (ce * sensors[i, 3 + e % 3]) * dt
            if first:
                acc[seg, e] = x0
                acc[seg, 9 + e] = x1
                acc[seg, 18 + e] = x2
            else:
                acc[seg, e] = acc[seg, e] + x0
                acc[seg, 9 + e] = acc[seg, 9 + e] + x1
                acc[seg, 18 + e] = acc[seg, 18 + e] + x2
        acc[seg, width] = dt if first else acc[seg, width] + dt
        if do_moments:
            y0 = c9[i, 0] * a0 + c9[i, 1] * a1 + c9[i, 2] * a2
            y1 = c9[i, 3] * a0 + c9[i, 4] * a1 + c9[i, 5] * a2
            rho = math.sqrt(y0 * y0 + y1 * y1)
            fx = y1 / rho
            fy = -(y0 / rho)
            both = dt + (rows[i + 1, 0] - t) if i + 1 < k else dt
            coef = both * s
            if i == 0:
                wheel_path[0] = coef * fx
                wheel_path[1] = coef * fy
            else:
                wheel_path[0] = wheel_path[0] + coef * fx
                wheel_path[1] = wheel_path[1] + coef * fy
            for e in range(11):
                xe = (c9[i, e] if e < 9 else (fx if e == 9 else fy)) * dt
                for c in range(4):
                    v = xe * (sensors[i, c] if c < 3 else 1.0)
                    moments[e, c] = v if i == 0 else moments[e, c] + v
    if k % m:  # the last sub-interval is short: the numpy sum adds its zero padding
        last = (k - 1) // m
        for c in range(width + 1):
            acc[last, c] = acc[last, c] + 0.0
