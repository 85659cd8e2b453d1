"""The unscented filter's arithmetic, compiled: sigma points, their propagation through the
model's own kernels in SIMD lanes, their moments and the measurement update
(docs/model.md, "The estimator"). No physics here: the lanes run ``model._kernels_drivers.run_block``,
the function every batch runs, each sigma point one member of a block.

The state vector (``model.estimator.STATE_NAMES``): u, v, r, X, Y, psi (the kernels' own six,
in their order), the accelerometer's x and y biases and the gyro's z bias, then optionally the
force scale (a multiplier on the profile's ``fin.force_scale``, one per lane), then the
unmodelled accelerations (docs/model.md, "Unmodelled forces"): fast ones of surge, sway and yaw
(first-order Gauss-Markov, correlation time tau: what the model's form gets wrong within a
stroke) and slow ones of surge and yaw (random walks: a mean thrust or turning moment the model
does not have). They enter linearly (eq E2-E3 of docs/model.md): over an interval dt a fast
one d adds d tau (1 - exp(-dt / tau)) to its velocity and decays by exp(-dt / tau), a slow one
c adds c dt; both are read by the accelerometer (at the IMU's lever arm for yaw). No lane runs
for them: the kernels never see them.

Compiled with numba when the kernels are (``jit_with_kernels``: the cache is keyed on this
file and the kernels'); with ``FINTWIN_BACKEND=numpy`` the same functions run as Python (slow,
for checks only).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from model import _layout as L
from model._typing import FloatArray, IntArray
from model.backend import jit_with_kernels, kernels

N_BODY = 6  # u v r X Y psi: what the kernels integrate
I_BAX, I_BAY, I_BGZ, I_K = 6, 7, 8, 9
N_DIST = 5  # fast d_u d_v d_r, slow c_u c_r: after the force scale (or the biases)
N_MEAS = 3  # accel x, accel y, gyro z

K = kernels()
_run_block = K.run_block
_LANES = L.LANES
_FORCE_SCALE = L.FORCE_SCALE
_O_AX, _O_AY, _O_GZ = L.O_IMU_AX, L.O_IMU_AY, L.O_IMU_GZ
NUMBA = K.BACKEND == "numba"


def cholesky(A: FloatArray, out: FloatArray) -> bool:
    """Lower Cholesky factor of the symmetric ``A`` into ``out``; a pivot that is not positive
    (a covariance that lost its definiteness to rounding) is taken as 1e-300, so the factor
    stays finite. Returns False if that happened."""
    n = A.shape[0]
    ok = True
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= out[j, k] * out[j, k]
        if s <= 0.0:
            s = 1e-300
            ok = False
        d = math.sqrt(s)
        out[j, j] = d
        for i in range(j + 1, n):
            t = A[i, j]
            for k in range(j):
                t -= out[i, k] * out[j, k]
            out[i, j] = t / d
        for i in range(j):
            out[i, j] = 0.0
    return ok


def sigma_points(
    x: FloatArray,
    P: FloatArray,
    q: FloatArray,
    gamma: float,
    sig: FloatArray,
    chol: FloatArray,
    work: FloatArray,
    states: FloatArray,
    phases: FloatArray,
    phase: float,
    run_of: IntArray,
) -> bool:
    """Sigma points of N(x, P + diag(q)) (2n + 1 of them: the mean, then the mean plus and
    minus gamma times each column of the Cholesky factor) into ``sig``; the body states of the
    points that run (lane l runs point ``run_of[l]``) into ``states`` and the phase into
    ``phases``. Returns False if that covariance was not positive definite (see
    :func:`cholesky`)."""
    n = x.shape[0]
    for i in range(n):
        for j in range(n):
            work[i, j] = P[i, j]
        work[i, i] += q[i]
    ok = cholesky(work, chol)
    for j in range(n):
        sig[0, j] = x[j]
    for i in range(n):
        for j in range(n):
            d = gamma * chol[j, i]
            sig[1 + i, j] = x[j] + d
            sig[1 + n + i, j] = x[j] - d
    for lane in range(run_of.shape[0]):
        i = run_of[lane]
        for j in range(N_BODY):
            states[lane, j] = sig[i, j]
        phases[lane] = phase
    return ok


def force_scales_numba(sig: FloatArray, Pl: FloatArray, force_base: float, per: int) -> None:
    """Each lane's force scale (the profile's times the point's multiplier) into the laned
    parameters (blocks of ``per`` lanes; the unused lanes of the last block repeat its last
    member, as ``model.pack.laned`` does)."""
    m = sig.shape[0]
    for i in range(m):
        Pl[i // per, _FORCE_SCALE * _LANES + i % per] = force_base * sig[i, I_K]
    last = (m - 1) // per
    for lane in range(m - last * per, _LANES):
        Pl[last, _FORCE_SCALE * _LANES + lane] = force_base * sig[m - 1, I_K]


def force_scales_numpy(sig: FloatArray, Pl: FloatArray, force_base: float, per: int) -> None:
    """:func:`force_scales_numba` for numpy's layout (slots x members)."""
    Pl[_FORCE_SCALE, :] = force_base * sig[:, I_K]


def advance_numba(
    Pl: FloatArray,
    G: FloatArray,
    E: FloatArray,
    method: int,
    counts: IntArray,
    per: int,
    Z: FloatArray,
    acc: FloatArray,
    states: FloatArray,
    phases: FloatArray,
    duration: float,
    n_steps: int,
    out: FloatArray,
) -> float:
    """Every sigma point (member) by ``duration`` in ``n_steps`` equal steps of motion ``G``
    (the same for every lane: the stepper's own packed block), each block of ``per`` lanes in
    turn on this thread; ``out[i, 0]`` and ``out[i, 1]`` the samples at the start and the end
    (``n_steps`` 0: only the start). Returns the phase at the end (every lane has it)."""
    every = max(n_steps, 1)
    for blk in range(Pl.shape[0]):
        for s in range(Z.shape[0]):
            Z[s] = 0.0
        _run_block(
            Pl[blk],
            G,
            E,
            method,
            counts[blk],
            Z,
            acc[blk],
            states,
            phases,
            blk * per,
            0.0,
            duration / every,
            n_steps,
            every,
            out,
        )
    end: float = phases[0]
    return end


def advance_numpy(
    Pl: FloatArray,
    G: FloatArray,
    E: FloatArray,
    method: int,
    counts: IntArray,
    per: int,
    Z: FloatArray,
    acc: FloatArray,
    states: FloatArray,
    phases: FloatArray,
    duration: float,
    n_steps: int,
    out: FloatArray,
) -> float:
    """:func:`advance_numba` for numpy's kernels: every member in one block (slots x members)."""
    every = max(n_steps, 1)
    Z[...] = 0.0
    kernels("numpy").run_block(
        Pl, G, E, method, states.shape[0], Z, acc, states, phases, 0, 0.0, duration / every, n_steps, every, out
    )
    end: float = phases[0]
    return end


def moments(
    sig: FloatArray,
    x0: FloatArray,
    states: FloatArray,
    out: FloatArray,
    col: int,
    lane_of: IntArray,
    wm: FloatArray,
    wc: FloatArray,
    sigf: FloatArray,
    zs: FloatArray,
    xbar: FloatArray,
    Pbar: FloatArray,
    zbar: FloatArray,
    Szz: FloatArray,
    Pxz: FloatArray,
    D: FloatArray,
    i_d: int,
    gain_fast: float,
    decay_fast: float,
    dt: float,
    imu_x_m: float,
    imu_y_m: float,
) -> None:
    """The propagated sigma points and their predicted measurements (the IMU sample in column
    ``col`` of ``out`` plus each point's biases); their weighted mean and covariance, the
    measurements' mean, covariance and cross-covariance with the state, and ``D``, the
    cross-covariance between the points before (about ``x0``) and after (about the new mean),
    for the smoother.

    Point i ran in lane ``lane_of[i]``, or (-1) differs from the mean point (lane 0) only in
    X, Y, psi and the biases, which no force depends on: its u, v, r are the mean point's, its
    heading is the mean's plus its own offset, and its displacement the mean's turned by that
    offset (the inertial velocity is R(psi) (u, v): exactly so, stage by stage of the
    integration too). The biases and the force scale are random walks: carried. The unmodelled
    accelerations from index ``i_d`` (``N_DIST`` of them; -1: none in the state) act linearly: a fast one adds
    ``gain_fast`` (tau (1 - exp(-dt / tau))) times itself to its velocity and decays by
    ``decay_fast``, a slow one adds ``dt`` times itself; the accelerometer reads both at the end
    of the interval, the yaw ones through the IMU's lever arm (``imu_x_m``, ``imu_y_m``: a_x -=
    rdot y, a_y += rdot x)."""
    m, n = sig.shape
    for i in range(m):
        lane = lane_of[i]
        if lane >= 0:
            for j in range(N_BODY):
                sigf[i, j] = states[lane, j]
        else:
            lane = 0
            dpsi = sig[i, 5] - sig[0, 5]
            c = math.cos(dpsi)
            s = math.sin(dpsi)
            dx = states[0, 3] - sig[0, 3]
            dy = states[0, 4] - sig[0, 4]
            sigf[i, 0] = states[0, 0]
            sigf[i, 1] = states[0, 1]
            sigf[i, 2] = states[0, 2]
            sigf[i, 3] = sig[i, 3] + c * dx - s * dy
            sigf[i, 4] = sig[i, 4] + s * dx + c * dy
            sigf[i, 5] = states[0, 5] + dpsi
        for j in range(N_BODY, n):
            sigf[i, j] = sig[i, j]
        zs[i, 0] = out[lane, col, _O_AX] + sig[i, I_BAX]
        zs[i, 1] = out[lane, col, _O_AY] + sig[i, I_BAY]
        zs[i, 2] = out[lane, col, _O_GZ] + sig[i, I_BGZ]
        if i_d >= 0:
            du = sig[i, i_d]
            dv = sig[i, i_d + 1]
            dr = sig[i, i_d + 2]
            cu = sig[i, i_d + 3]
            cr = sig[i, i_d + 4]
            sigf[i, 0] += gain_fast * du + dt * cu
            sigf[i, 1] += gain_fast * dv
            sigf[i, 2] += gain_fast * dr + dt * cr
            sigf[i, i_d] = decay_fast * du
            sigf[i, i_d + 1] = decay_fast * dv
            sigf[i, i_d + 2] = decay_fast * dr
            au = decay_fast * du + cu
            ar = decay_fast * dr + cr
            zs[i, 0] += au - ar * imu_y_m
            zs[i, 1] += decay_fast * dv + ar * imu_x_m
            zs[i, 2] += gain_fast * dr + dt * cr
    for j in range(n):
        s = 0.0
        for i in range(m):
            s += wm[i] * sigf[i, j]
        xbar[j] = s
    for j in range(N_MEAS):
        s = 0.0
        for i in range(m):
            s += wm[i] * zs[i, j]
        zbar[j] = s
    for a in range(n):
        for b in range(n):
            Pbar[a, b] = 0.0
            D[a, b] = 0.0
        for b in range(N_MEAS):
            Pxz[a, b] = 0.0
    for a in range(N_MEAS):
        for b in range(N_MEAS):
            Szz[a, b] = 0.0
    for i in range(m):
        w = wc[i]
        for a in range(n):
            da = sigf[i, a] - xbar[a]
            d0 = sig[i, a] - x0[a]
            for b in range(n):
                db = sigf[i, b] - xbar[b]
                Pbar[a, b] += w * da * db
                D[a, b] += w * d0 * db
            for b in range(N_MEAS):
                Pxz[a, b] += w * da * (zs[i, b] - zbar[b])
        for a in range(N_MEAS):
            za = zs[i, a] - zbar[a]
            for b in range(N_MEAS):
                Szz[a, b] += w * za * (zs[i, b] - zbar[b])


def inverse3(S: FloatArray, out: FloatArray) -> None:
    """The inverse of a 3 x 3 matrix (its adjugate over its determinant)."""
    a, b, c = S[0, 0], S[0, 1], S[0, 2]
    d, e, f = S[1, 0], S[1, 1], S[1, 2]
    g, h, k = S[2, 0], S[2, 1], S[2, 2]
    A = e * k - f * h
    B = -(d * k - f * g)
    C = d * h - e * g
    det = a * A + b * B + c * C
    inv = 1.0 / det
    out[0, 0] = A * inv
    out[1, 0] = B * inv
    out[2, 0] = C * inv
    out[0, 1] = -(b * k - c * h) * inv
    out[1, 1] = (a * k - c * g) * inv
    out[2, 1] = -(a * h - b * g) * inv
    out[0, 2] = (b * f - c * e) * inv
    out[1, 2] = -(a * f - c * d) * inv
    out[2, 2] = (a * e - b * d) * inv


def quantised(mean: float, var: float, lsb: float) -> tuple[float, float]:
    """The mean and variance of a reading rounded to a step of ``lsb`` when the value before
    rounding is Gaussian (``mean``, ``var``: the prediction's and the sensor's noise together):
    the exact sum over the levels it can land on (a step of at most half the standard
    deviation: the usual var + lsb^2 / 12, exact to 1e-8 there). A reading whose value dwells
    inside a step (an idle, a constant bias) then keeps the spread it really has: between 0.6 and
    1.4 times var + lsb^2 / 12 for the ADXL335's step and 0.03 m/s^2 of noise."""
    sd = math.sqrt(var)
    if not (sd > 0.0 and sd < 1e6 and abs(mean) < 1e6) or lsb <= 0.0 or lsb < 0.5 * sd:
        return mean, var + lsb * lsb / 12.0  # (and a NaN, which must not reach the loop's bounds)
    lo = math.floor((mean - 7.0 * sd) / lsb)
    hi = math.ceil((mean + 7.0 * sd) / lsb)
    scale = 1.0 / (sd * math.sqrt(2.0))
    m1 = 0.0
    m2 = 0.0
    for k in range(int(lo), int(hi) + 1):
        a = (k - 0.5) * lsb
        b = (k + 0.5) * lsb
        p = 0.5 * (math.erf((b - mean) * scale) - math.erf((a - mean) * scale))
        m1 += p * k * lsb
        m2 += p * (k * lsb) * (k * lsb)
    v = m2 - m1 * m1
    return m1, max(v, 1e-30)


def update(
    xbar: FloatArray,
    Pbar: FloatArray,
    zbar: FloatArray,
    Szz: FloatArray,
    Pxz: FloatArray,
    R: FloatArray,
    lsb: FloatArray,
    z: FloatArray,
    x: FloatArray,
    P: FloatArray,
    S: FloatArray,
    Sinv: FloatArray,
    gain: FloatArray,
    innov: FloatArray,
) -> None:
    """The Kalman update with the unscented moments: S = Szz + R, K = Pxz S^-1,
    x = xbar + K (z - zbar), P = Pbar - K S K^T (symmetrised). ``R``: each channel's white
    noise variance; ``lsb``: its quantisation step (:func:`quantised` gives each channel's
    predicted reading and its variance, the prediction's spread included). ``innov``: the
    three innovations, their predicted standard deviations, the three per-channel normalised
    squares and the overall normalised innovation squared (nu^T S^-1 nu)."""
    n = xbar.shape[0]
    for a in range(N_MEAS):
        for b in range(N_MEAS):
            S[a, b] = Szz[a, b]
    for a in range(N_MEAS):
        mq, vq = quantised(zbar[a], Szz[a, a] + R[a], lsb[a])
        zbar[a] = mq
        S[a, a] = vq
    inverse3(S, Sinv)
    nu0 = z[0] - zbar[0]
    nu1 = z[1] - zbar[1]
    nu2 = z[2] - zbar[2]
    for a in range(n):
        for b in range(N_MEAS):
            gain[a, b] = Pxz[a, 0] * Sinv[0, b] + Pxz[a, 1] * Sinv[1, b] + Pxz[a, 2] * Sinv[2, b]
        x[a] = xbar[a] + gain[a, 0] * nu0 + gain[a, 1] * nu1 + gain[a, 2] * nu2
    # K S K^T = Pxz S^-1 Pxz^T = K Pxz^T
    for a in range(n):
        for b in range(a, n):
            v = Pbar[a, b] - (gain[a, 0] * Pxz[b, 0] + gain[a, 1] * Pxz[b, 1] + gain[a, 2] * Pxz[b, 2])
            P[a, b] = v
            P[b, a] = v
    innov[0] = nu0
    innov[1] = nu1
    innov[2] = nu2
    innov[3] = math.sqrt(S[0, 0])
    innov[4] = math.sqrt(S[1, 1])
    innov[5] = math.sqrt(S[2, 2])
    innov[6] = nu0 * nu0 / S[0, 0]
    innov[7] = nu1 * nu1 / S[1, 1]
    innov[8] = nu2 * nu2 / S[2, 2]
    innov[9] = (
        nu0 * (Sinv[0, 0] * nu0 + Sinv[0, 1] * nu1 + Sinv[0, 2] * nu2)
        + nu1 * (Sinv[1, 0] * nu0 + Sinv[1, 1] * nu1 + Sinv[1, 2] * nu2)
        + nu2 * (Sinv[2, 0] * nu0 + Sinv[2, 1] * nu1 + Sinv[2, 2] * nu2)
    )


def update_xy(
    x: FloatArray,
    P: FloatArray,
    ix: int,
    iy: int,
    zx: float,
    zy: float,
    var: float,
    xout: FloatArray,
    Pout: FloatArray,
    innov: FloatArray,
) -> None:
    """A linear measurement of states ``ix`` and ``iy`` (a position fix), each with variance
    ``var``: Kalman's own update into ``xout``, ``Pout``. ``innov``: the two innovations, their
    predicted standard deviations, normalised squares and the NIS."""
    n = x.shape[0]
    s00 = P[ix, ix] + var
    s01 = P[ix, iy]
    s11 = P[iy, iy] + var
    det = s00 * s11 - s01 * s01
    i00 = s11 / det
    i01 = -s01 / det
    i11 = s00 / det
    nx = zx - x[ix]
    ny = zy - x[iy]
    for a in range(n):
        k0 = P[a, ix] * i00 + P[a, iy] * i01
        k1 = P[a, ix] * i01 + P[a, iy] * i11
        xout[a] = x[a] + k0 * nx + k1 * ny
        for b in range(n):
            Pout[a, b] = P[a, b] - (k0 * P[ix, b] + k1 * P[iy, b])
    for a in range(n):
        for b in range(a + 1, n):
            v = 0.5 * (Pout[a, b] + Pout[b, a])
            Pout[a, b] = v
            Pout[b, a] = v
    innov[0] = nx
    innov[1] = ny
    innov[2] = math.sqrt(s00)
    innov[3] = math.sqrt(s11)
    innov[4] = nx * nx / s00
    innov[5] = ny * ny / s11
    innov[6] = nx * (i00 * nx + i01 * ny) + ny * (i01 * nx + i11 * ny)


if NUMBA:
    update_xy = jit_with_kernels(update_xy)
    cholesky = jit_with_kernels(cholesky)
    sigma_points = jit_with_kernels(sigma_points)
    force_scales_numba = jit_with_kernels(force_scales_numba)
    advance_numba = jit_with_kernels(advance_numba)
    moments = jit_with_kernels(moments)
    inverse3 = jit_with_kernels(inverse3)
    quantised = jit_with_kernels(quantised)
    update = jit_with_kernels(update)


def for_backend(backend: str) -> tuple[Callable[..., float], Callable[..., None]]:
    """(advance the lanes, set the lanes' force scales) for the kernels of ``backend``."""
    if backend == "numba":
        return advance_numba, force_scales_numba
    return advance_numpy, force_scales_numpy


def lanes_needed(n: int, has_k: bool) -> tuple[np.ndarray, np.ndarray]:
    """Which of the 2n + 1 sigma points must run through the model (``run_of``: lane -> point)
    and where each point's result is (``lane_of``: point -> lane, or -1: derived from the mean
    point, see :func:`moments`). The Cholesky factor is lower triangular and the state's order
    is u v r X Y psi b_ax b_ay b_gz, then the unmodelled accelerations: the columns after the
    third move only X, Y, psi, the biases and those accelerations, which no force of the kernels
    depends on, so without a force scale only the mean and the six points along u, v, r run (one
    block of lanes, not three; the eighth lane runs the mean again: a full block of eight is
    faster than seven, whose loops do not fill the vector registers). With the force scale
    (last, in every later column) all run."""
    m = 2 * n + 1
    if has_k:
        run_of = np.arange(m, dtype=np.int64)
        return run_of, run_of.copy()
    run_of = np.array([0, 1, 2, 3, n + 1, n + 2, n + 3, 0], dtype=np.int64)
    lane_of = np.full(m, -1, dtype=np.int64)
    lane_of[run_of[:7]] = np.arange(7)
    return run_of, lane_of


def lane_layout(size: int) -> tuple[int, np.ndarray]:
    """Lanes per block and the members in each block, for ``size`` sigma points: full blocks
    of LANES (the SIMD width the kernels are written for), the last one short."""
    per = L.LANES
    blocks = -(-size // per)
    counts = np.minimum(per, size - per * np.arange(blocks)).astype(np.int64)
    return per, counts
