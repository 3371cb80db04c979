"""The 21-state error-state EKF (paper eq. 5-9): covariance, propagation, gated update, health.

Optionally 23 states: the gyro misalignment across the spin axis (`with_misalignment`).

Error state x = [dr^n, dv^n, phi, b_g, b_a, s_g, s_a] (eq. 5) with the phi-angle model
(eq. 6-8) and first-order Gauss-Markov sensor errors (eq. 9). The covariance is propagated at a
lower rate than the mechanization: at each update epoch the logged per-sample attitude, rate and
specific force are cut into sub-intervals of ``propagation_samples`` samples, each gets the mean
F over its samples and Phi = I + F dt + (F dt)^2 / 2, and the Phi's are chained. The F's of all
sub-intervals are built at once from time integrals (`interval_sums`); only the chaining of P
loops in Python.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from wheelinsd.core.config import FilterConfig
from wheelinsd.core.gate import UpdateGate
from wheelinsd.core.layout import (
    ATT,
    BA,
    BG,
    GYRO_BIAS,
    GYRO_MISALIGNMENT,
    GYRO_SCALE,
    MIS,
    N_MISALIGNED,
    N_STATES,
    POS,
    SA,
    SG,
    TERM_CF,
    TERM_LEN,
    VEL,
    across,
)
from wheelinsd.units import DEG

# Phi = I + A + A^2 / 2 of one sub-interval, A = F T, in closed form. With C, Cw, Cf the
# integrals of C, C diag(w), C diag(f) (row-major, `interval_sums`), S = (f^n_int x) their
# specific force, d = -T / tau (the Gauss-Markov states) and e = 1 + d / 2, A has the blocks
# A[r,v] = T I, A[v,phi] = S, A[v,ba] = C, A[v,sa] = Cf, A[phi,bg] = -C, A[phi,sg] = -Cw and
# d on the sensor diagonal, so A^2 has A^2[r,phi] = T S, A^2[r,ba] = T C, A^2[r,sa] = T Cf,
# A^2[v,bg] = -S C, A^2[v,sg] = -S Cw, d times A on the sensor columns and d^2 on their
# diagonal; nothing else. Every entry of Phi is then the product of two columns of one source
# row per sub-interval: one gather and one scatter for all of them, no 21 x 21 product
# (tests/test_core_kernels.py checks it against I + A + A^2 / 2 by matrix products).
_SRC_C, _SRC_CW, _SRC_CF, _SRC_FN, _SRC_SC, _SRC_SCW, _SRC_SCALARS = 0, 9, 18, 27, 30, 39, 48
# the per-interval scalars, each a + b T + c T^2 (d = -T / tau), signs folded in
_ONE, _MINUS_HALF, _T, _HALF_T, _MINUS_HALF_T, _E, _MINUS_E, _GM, _MINUS_ONE = range(
    _SRC_SCALARS, _SRC_SCALARS + 9)
_SRC_LEN = _SRC_SCALARS + 9
_SKEW_ENTRIES = ((0, 1, 2, -1.0), (0, 2, 1, 1.0), (1, 0, 2, 1.0), (1, 2, 0, -1.0),
                 (2, 0, 1, -1.0), (2, 1, 0, 1.0))  # (f x)[i, k] = sign f_j


def _transition_layout() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Phi's non-zero entries as flat indices into 21 x 21 and, for each, the two source
    columns whose product it is; and for each entry of S [C Cw] (column by column,
    f x c = (f1 c2 - f2 c1, f2 c0 - f0 c2, f0 c1 - f1 c0)) its four source columns."""
    rows: list[tuple[int, int, int]] = []

    def put(r: int, c: int, source: int, scalar: int) -> None:
        rows.append((r * N_STATES + c, source, scalar))

    for i in range(ATT + 3):
        put(i, i, _ONE, _ONE)
    for g in range(BG, N_STATES):
        put(g, g, _GM, _ONE)  # 1 + d + d^2 / 2
    for i in range(3):
        put(POS + i, VEL + i, _T, _ONE)
        for j in range(3):
            e = 3 * i + j
            put(POS + i, BA + j, _SRC_C + e, _HALF_T)
            put(POS + i, SA + j, _SRC_CF + e, _HALF_T)
            put(VEL + i, BA + j, _SRC_C + e, _E)
            put(VEL + i, SA + j, _SRC_CF + e, _E)
            put(VEL + i, BG + j, _SRC_SC + e, _MINUS_HALF)
            put(VEL + i, SG + j, _SRC_SCW + e, _MINUS_HALF)
            put(ATT + i, BG + j, _SRC_C + e, _MINUS_E)
            put(ATT + i, SG + j, _SRC_CW + e, _MINUS_E)
    for i, k, j, sign in _SKEW_ENTRIES:
        put(VEL + i, ATT + k, _SRC_FN + j, _ONE if sign > 0 else _MINUS_ONE)
        put(POS + i, ATT + k, _SRC_FN + j, _HALF_T if sign > 0 else _MINUS_HALF_T)
    dest = np.array([r[0] for r in rows])
    pairs = np.array([[r[1] for r in rows], [r[2] for r in rows]])
    cross_src: list[list[int]] = [[], [], [], []]
    for m in range(2):  # C, Cw
        for i in range(3):
            for c in range(3):
                i1, i2 = (i + 1) % 3, (i + 2) % 3
                for slot, col in enumerate((_SRC_FN + i1, 9 * m + 3 * i2 + c,
                                            _SRC_FN + i2, 9 * m + 3 * i1 + c)):
                    cross_src[slot].append(col)
    return dest, pairs, np.array(cross_src)


_PHI_DEST, _PHI_PAIRS, _CROSS_SRC = _transition_layout()


@lru_cache(maxsize=8)
def _scalar_polynomials(inv_tau: float) -> np.ndarray:
    """(3, 9): the scalars' coefficients a, b, c of 1, T, T^2 (source columns `_ONE` on)."""
    h = 0.5 * inv_tau
    return np.array([[1.0, -0.5, 0.0, 0.0, 0.0, 1.0, -1.0, 1.0, -1.0],
                     [0.0, 0.0, 1.0, 0.5, -0.5, -h, h, -inv_tau, 0.0],
                     [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, h * inv_tau, 0.0]])


def transition_matrices(sums: np.ndarray, span: np.ndarray, inv_tau: float) -> np.ndarray:
    """Phi_j = I + A_j + A_j^2 / 2, A_j = F_j T_j, of each sub-interval (j, 21, 21) from the
    integrals ``sums`` (j, 27) and lengths ``span`` (j,) (`interval_sums`); ``inv_tau`` is
    1 / the sensor errors' correlation time. See the layout above."""
    nsub = len(span)
    src = np.empty((nsub, _SRC_LEN))
    src[:, :TERM_LEN] = sums
    fn = src[:, _SRC_FN : _SRC_FN + 3]
    np.add(sums[:, TERM_CF.start : TERM_CF.stop : 3],
           sums[:, TERM_CF.start + 1 : TERM_CF.stop : 3], out=fn)
    fn += sums[:, TERM_CF.start + 2 : TERM_CF.stop : 3]
    cross_ = np.take(src, _CROSS_SRC, axis=1)
    sc = src[:, _SRC_SC:_SRC_SCALARS]
    np.multiply(cross_[:, 0], cross_[:, 1], out=sc)
    sc -= cross_[:, 2] * cross_[:, 3]
    poly = _scalar_polynomials(inv_tau)
    scalars = src[:, _SRC_SCALARS:]
    np.multiply(span[:, None], poly[1], out=scalars)
    scalars += poly[0]
    scalars += (span * span)[:, None] * poly[2]
    factors = np.take(src, _PHI_PAIRS, axis=1)
    phi = np.zeros((nsub, N_STATES * N_STATES))
    phi[:, _PHI_DEST] = factors[:, 0] * factors[:, 1]
    return phi.reshape(nsub, N_STATES, N_STATES)


def spin_terms(c_all: np.ndarray, gyro: np.ndarray, spin_axis: int) -> np.ndarray:
    """Per-sample (k, 6) rows C_b^n[:, j] w_a for the two axes j != a (row-major 3 x 2; a =
    ``spin_axis``): the attitude error's sensitivity to the misalignment states
    (`GYRO_MISALIGNMENT`), integrated over the sub-intervals by `interval_sums`. From the
    epoch's arrays (the same bits from numpy and the compiled kernel), in numpy."""
    terms: np.ndarray = c_all[:, :, across(spin_axis)] * gyro[:, spin_axis, None, None]
    return terms.reshape(len(c_all), 6)


def with_misalignment(phi: np.ndarray, sums: np.ndarray, spin_sums: np.ndarray) -> np.ndarray:
    """The transition matrices (j, 23, 23) of the state with the misalignment (random
    constants), from the 21-state ones ``phi`` (j, 21, 21): with Cm the sub-interval's
    integral of C[:, j] w_a (``spin_sums`` (j, 6), `spin_terms`), A[phi, m] = -Cm (as
    A[phi, s_g] = -C diag(w): the misalignment turns the spin w_a into the axes j), so
    Phi[phi, m] = -Cm and, through A[v, phi] = (f^n x), Phi[v, m] = -(f^n x) Cm / 2; the
    21 x 21 block is ``phi`` unchanged."""
    nsub = len(phi)
    out = np.zeros((nsub, N_MISALIGNED, N_MISALIGNED))
    out[:, :N_STATES, :N_STATES] = phi
    out[:, GYRO_MISALIGNMENT, GYRO_MISALIGNMENT] = np.eye(2)
    cm = spin_sums.reshape(nsub, 3, 2)
    fn = sums[:, TERM_CF].reshape(nsub, 3, 3).sum(axis=2)
    out[:, ATT:ATT + 3, MIS:MIS + 2] = -cm
    out[:, VEL:VEL + 3, MIS:MIS + 2] = -0.5 * np.cross(fn[:, :, None], cm, axis=1)
    return out


_TILE3 = np.array([0, 1, 2, 0, 1, 2, 0, 1, 2])  # column c of a row-major 3x3 -> c


def sample_terms(c_bn: np.ndarray, w: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Per-sample (k, 27) rows [C_b^n, C_b^n diag(w), C_b^n diag(f)] (row-major 3x3 each): the
    attitude-dependent entries of F, integrated over time by `interval_sums`. Entry (r, c) of
    C diag(w) is C[r, c] w[c]: the rows of C times w tiled three times, as 2-d products (a 4-d
    broadcast with inner axes of 3 cost twice as much)."""
    k = len(c_bn)
    c9 = c_bn.reshape(k, 9)
    out = np.empty((k, 27))
    out[:, 0:9] = c9
    np.multiply(c9, w[:, _TILE3], out=out[:, 9:18])
    np.multiply(c9, f[:, _TILE3], out=out[:, 18:27])
    return out


def interval_sums(terms: np.ndarray, dt: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
    """Integrals sum(dt * terms) over consecutive sub-intervals of ``m`` samples (the last may
    be shorter) and the sub-interval lengths: ((j, w), (j,)) for (k, w) terms.

    Summed in sample order (``np.add.accumulate`` along the samples of each sub-interval, the
    last one padded with zeros: a reduction would sum pairwise in an order numpy chooses), so
    the compiled epoch kernel (`kernels.epoch`), which sums the same way, gives the same
    bits."""
    k, width = terms.shape
    j = -(-k // m)
    buf = np.zeros((j * m, width + 1))
    np.multiply(terms, dt[:, None], out=buf[:k, :width])
    buf[:k, width] = dt
    acc = np.add.accumulate(buf.reshape(j, m, width + 1), axis=1)[:, -1].copy()
    return acc[:, :width], acc[:, width]


def initial_covariance(config: FilterConfig, axle_b: np.ndarray | None = None) -> np.ndarray:
    """P0: the configured initial uncertainties and the sensor-error standard deviations.

    The gyro scale factor about the axle gets its own, wider prior
    (`axle_gyro_scale_std_ppm`, along the axle direction in b from the mounting angles): it
    turns the wheel angle, so gravity, turning with the wheel, shows it within seconds, while
    the other two axes are seen only through turns and keep `gyro_scale_std_ppm`."""
    tilt = config.initial_tilt_std_deg * DEG
    sd = np.concatenate(
        [
            np.full(3, config.initial_position_std_m),
            np.full(3, config.initial_velocity_std_mps),
            [tilt, tilt, config.initial_heading_std_deg * DEG],
            np.full(3, config.gyro_bias_std_deg_h * DEG / 3600.0),
            np.full(3, config.accel_bias_std_mgal * 1e-5),
            np.full(3, config.gyro_scale_std_ppm * 1e-6),
            np.full(3, config.accel_scale_std_ppm * 1e-6),
        ]
    )
    if config.gyro_misalignment_std_deg > 0.0:  # the two misalignment states
        sd = np.concatenate([sd, np.full(2, config.gyro_misalignment_std_deg * DEG)])
    P0 = np.diag(sd * sd)
    if axle_b is None:
        return P0
    extra = (config.axle_gyro_scale_std_ppm * 1e-6) ** 2 - (config.gyro_scale_std_ppm * 1e-6) ** 2
    P0[GYRO_SCALE, GYRO_SCALE] += max(extra, 0.0) * np.outer(axle_b, axle_b)
    return P0


def process_noise_psd(config: FilterConfig) -> np.ndarray:
    """Diagonal of the continuous process-noise PSD: white noise and Gauss-Markov drivers."""
    arw = config.arw_deg_sqrt_h * DEG / 60.0
    vrw = config.vrw_m_s_sqrt_h / 60.0
    tau = config.correlation_time_s
    gm = [
        config.gyro_bias_std_deg_h * DEG / 3600.0,
        config.accel_bias_std_mgal * 1e-5,
        config.gyro_scale_std_ppm * 1e-6,
        config.accel_scale_std_ppm * 1e-6,
    ]
    q = [0.0] * 3 + [vrw * vrw] * 3 + [arw * arw] * 3
    for sigma in gm:
        q += [2.0 * sigma * sigma / tau] * 3
    if config.gyro_misalignment_std_deg > 0.0:
        q += [0.0, 0.0]  # the misalignment: random constants
    return np.array(q)


class ErrorStateEKF:
    """Covariance bookkeeping of the error state; the nominal state lives in the core."""

    def __init__(self, config: FilterConfig, axle_b: np.ndarray | None = None) -> None:
        self.config = config
        self.axle_b = axle_b
        self.P0 = initial_covariance(config, axle_b)
        self.n = len(self.P0)
        """The error state's length: `N_STATES`, or `N_MISALIGNED` with the misalignment."""
        self._eye = np.eye(self.n)
        self._eye_augmented = np.eye(self.n + 1)
        self.P = self.P0.copy()
        self.qc = process_noise_psd(config)
        self.inv_tau = 1.0 / config.correlation_time_s
        self.gate = UpdateGate(config.gate_probability, config.max_rejections_in_row)
        self.resets = 0
        # The wheel-radius scale error k (relative) as a *consider* parameter (Schmidt-Kalman):
        # never estimated, but its variance and its cross-covariance with the state enter every
        # update and so the published sigma, which then grows with the distance along the track.
        self.k_var = (config.wheel_radius_std_m / config.wheel_radius_m) ** 2
        self.P_xk = np.zeros(self.n)
        self.cross: np.ndarray | None = None
        """With `track_cross`: the linear map (on [x, k], 22 x 22, or 24 x 24 with the
        misalignment states) that propagation and updates
        applied to the error state since the owner last took it (`take_cross`), or since
        `start` when that came later; a filter fused with another (`core.dual`) carries their
        cross-covariance with it."""
        self.starts = 0
        """How many times `start` drew the error from P0 (an aligning core: once)."""

    def track_cross(self) -> None:
        """Start recording the maps applied to the error state (see `cross`)."""
        self.cross = np.eye(self.n + 1)

    def take_cross(self) -> np.ndarray:
        """The map recorded since the last call (zero after a reset), and restart recording."""
        assert self.cross is not None  # track_cross() was called
        out, self.cross = self.cross, np.eye(self.n + 1)
        return out

    def reset(self) -> None:
        """Return the covariance to its initial values (after a fault or a restart)."""
        self.P = self.P0.copy()
        self.P_xk = np.zeros(self.n)
        if self.cross is not None:  # the error is drawn anew: no correlation is left
            self.cross = np.zeros((self.n + 1, self.n + 1))

    def start(self, tilt_std: float, gyro_bias_std: np.ndarray) -> None:
        """Start from P0 widened by what the static alignment could not resolve: ``tilt_std``
        (rad) for roll and pitch, ``gyro_bias_std`` (rad/s, per b axis) for the gyro bias, each
        added in quadrature to the configured figure (a shaking mount leaves a mean of its
        static data less certain than the sensor's noise figures say)."""
        P0 = initial_covariance(self.config, self.axle_b)
        P0[ATT, ATT] += tilt_std * tilt_std
        P0[ATT + 1, ATT + 1] += tilt_std * tilt_std
        P0[GYRO_BIAS, GYRO_BIAS] += np.diag(np.asarray(gyro_bias_std, dtype=float) ** 2)
        self.P0 = P0
        self.reset()
        self.starts += 1
        if self.cross is not None:  # the map from the start's error on (`cross`)
            self.cross = np.eye(self.n + 1)

    def propagate(self, sums: np.ndarray, span: np.ndarray,
                  spin_sums: np.ndarray | None = None) -> None:
        """Propagate P over consecutive sub-intervals of lengths ``span`` (j,), given the
        time integrals ``sums`` (j, 27) of [C_b^n, C_b^n diag(w), C_b^n diag(f)] over each
        (see `interval_sums`): Phi_j = I + F_j T_j + (F_j T_j)^2 / 2 with F_j the mean over the
        sub-interval, built from the integrals directly (`transition_matrices`, in closed
        form); P is chained through the Phi_j with the process noise Q_j = qc T_j added after
        each.

        The chain P_j = Phi_j P_{j-1} Phi_j^T + Q_j is evaluated in its closed form
        P_J = M P_0 M^T + sum_j S_j Q_j S_j^T, with the suffix products
        S_j = Phi_J ... Phi_{j+1} (S_J = I) and M = S_1 Phi_1: J - 1 products for the S_j,
        three for M P_0 M^T and one for the whole noise sum, instead of 2 J products and J
        diagonal additions (docs/filter.md, "Speed"); the S_j are kept transposed, so stacked
        they are the noise sum's rows without a copy. The same sum in another order: the
        covariance moves at the 1e-16 relative level.

        With the misalignment states ``spin_sums`` (j, 6) are the sub-intervals' integrals of
        `spin_terms` (`with_misalignment`)."""
        nsub = len(span)
        if nsub == 0:
            return
        n = self.n
        phi = transition_matrices(sums, span, self.inv_tau)
        if n != N_STATES:
            assert spin_sums is not None  # the core gives them with the misalignment states
            phi = with_misalignment(phi, sums, spin_sums)
        # the suffix products transposed, R_j = S_j^T = Phi_{j+1}^T R_{j+1}: stacked they are
        # (21 J, 21) rows without a copy, and the noise sum is R^T diag(q) R
        back = np.empty_like(phi)
        back[-1] = self._eye
        phi_t = phi.transpose(0, 2, 1)
        for j in range(nsub - 2, -1, -1):
            np.dot(phi_t[j + 1], back[j + 1], out=back[j])
        total = back[0].T @ phi[0]
        side = back.reshape(nsub * n, n)
        noise = (span[:, None] * self.qc).reshape(nsub * n, 1)
        P = total @ self.P @ total.T
        P += (side * noise).T @ side
        P += P.T
        P *= 0.5
        self.P = P
        if self.cross is not None:  # the interval's transition is the chain's product
            self.cross[:n] = total @ self.cross[:n]
        if self.k_var:
            self.P_xk = total @ self.P_xk

    def inflate(self, variances: np.ndarray) -> None:
        """Add to the diagonal (e.g. to bridge a data gap). P is replaced, as everywhere here,
        never changed in place: `FilterCore.pose` keeps what it reads from P until then."""
        P = self.P.copy()
        P[np.diag_indices(self.n)] += variances
        self.P = P

    @property
    def rejected(self) -> int:
        """Updates the gate rejected so far."""
        return self.gate.rejected

    @property
    def forced(self) -> bool:
        """The last update was outside the gate and applied as a forced one."""
        return self.gate.forced

    def update(self, z: np.ndarray, H: np.ndarray, R: np.ndarray,
               h_k: np.ndarray | None = None) -> np.ndarray | None:
        """Gated Kalman update; returns the error-state estimate, or None if rejected.

        The innovation z (predicted - measured) is tested by the `gate` (chi-square quantile
        of ``gate_probability``, forced updates after ``max_rejections_in_row``); a rejected
        update leaves P unchanged.
        ``h_k``: dz/dk of the wheel-radius scale (consider parameter), when the model has one;
        a measurement without it (standstill) still updates the cross-covariance with k.
        """
        if self.k_var:
            dzdk = np.zeros(len(z)) if h_k is None else np.asarray(h_k, dtype=float)
            return self._update_considering(z, H, R, dzdk)
        P = self.P
        PHt = P @ H.T
        s_inv = self.gate.admit(z, H @ PHt + R)
        if s_inv is None:
            return None
        K = PHt @ s_inv
        dx: np.ndarray = K @ z
        ikh = self._eye - K @ H
        P = ikh @ P @ ikh.T + K @ R @ K.T
        self.P = 0.5 * (P + P.T)
        if self.cross is not None:
            self.cross[:self.n] = ikh @ self.cross[:self.n]
        return dx

    def _update_considering(self, z: np.ndarray, H: np.ndarray, R: np.ndarray,
                            h_k: np.ndarray) -> np.ndarray | None:
        """`update` with the state augmented by the consider parameter k: the gain of k is zero
        (k keeps its variance), the Joseph form holds for that suboptimal gain."""
        n = self.n
        Pa = np.empty((n + 1, n + 1))
        Pa[:n, :n] = self.P
        Pa[:n, n] = Pa[n, :n] = self.P_xk
        Pa[n, n] = self.k_var
        Ha = np.empty((len(z), n + 1))
        Ha[:, :n] = H
        Ha[:, n] = h_k
        PHt = Pa @ Ha.T
        s_inv = self.gate.admit(z, Ha @ PHt + R)
        if s_inv is None:
            return None
        K = PHt @ s_inv
        K[n] = 0.0
        ikh = self._eye_augmented - K @ Ha
        if self.cross is not None:
            self.cross = ikh @ self.cross
        Pa = ikh @ Pa @ ikh.T
        Pa += K @ R @ K.T
        Pa += Pa.T
        Pa *= 0.5
        self.P = Pa[:n, :n].copy()
        self.P_xk = Pa[:n, n].copy()
        dx: np.ndarray = K[:n] @ z
        return dx

    def healthy(self) -> bool:
        """True if P is finite, symmetric and positive definite, but for states known exactly
        (a configured sigma of 0: their rows stay exactly zero through Phi and every update);
        else reset it and count."""
        P = self.P
        # a finite sum says every entry is finite (inf and nan propagate); only one that is
        # not needs the test of each entry (a sum can overflow)
        ok = math.isfinite(float(P.sum())) or bool(np.isfinite(P).all())
        if ok:
            try:
                np.linalg.cholesky(P)
            except np.linalg.LinAlgError:
                known = np.diag(P) == 0.0
                ok = bool(known.any()) and not P[known].any()
                if ok:
                    try:
                        np.linalg.cholesky(P[np.ix_(~known, ~known)])
                    except np.linalg.LinAlgError:
                        ok = False
        if not ok:
            self.resets += 1
            self.reset()
        return ok
