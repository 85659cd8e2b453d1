"""The model's physics, written once and run two ways.

``model.backend`` executes this file twice: once with ``kernel = numba.njit`` (scalars,
compiled, cached), once with ``kernel`` the identity (numpy arrays that broadcast over a
batch axis and, for the blade elements, an element axis). The same lines therefore give the
same numbers in both; only the two loops that cannot be written for both (the sum over the
blade elements and the batch driver at the bottom) come in a loop form and a vector form.

Rules for code in this file: arithmetic and ``np`` ufuncs only, ``select(c, a, b)`` instead
of ``if`` on data, per-member values indexed by the first axis of P and G (``P[RHO]``), and
no allocation in the scalar path. Equation numbers are the paper's (docs/model.md).
"""

import math

import numpy as np

from model._layout import (
    ACC_L2,
    ACC_R2,
    B1,
    B2,
    B3,
    BETA_PWR,
    BETA_REC,
    CHORD,
    COS1_L,
    COS1_R,
    DIRECT_BLADES,
    DP,
    DRAG_N,
    DRAG_X,
    DRAG_Y,
    FACES,
    FIN_AM,
    FIN_S1,
    FIN_S2,
    FORCE_SCALE,
    FREQ,
    GAMMA0,
    GAMMA1,
    GRAVITY,
    HOLD_L1,
    HOLD_L2,
    HOLD_L3,
    HOLD_R1,
    HOLD_R2,
    HOLD_R3,
    IDLE_BLADES,
    IMU_X,
    IMU_Y,
    IZ,
    LAG,
    MASS,
    MAX_ADDED,
    MAY_ADDED,
    MODE,
    MUNK,
    MX,
    MY,
    N_OUT,
    O_IMU_AX,
    O_IMU_AY,
    O_IMU_GZ,
    PLANE,
    RATE_L2,
    RATE_L3,
    RATE_R2,
    RATE_R3,
    RHO,
    SCALE_L,
    SCALE_R,
    SIN1_L,
    SIN1_R,
    SMOOTH_CN,
    SMOOTH_STROKE,
    SUM_CYCLE_DIST,
    SUM_CYCLE_TIME,
    SUM_CYCLES,
    SUM_LAST_MEAN,
    SUM_PEAK_ACCEL,
    SUM_PEAK_THRUST,
    XP,
)

# Injected by model.backend before this file runs; the fallbacks make it importable alone.
kernel = globals().get("kernel", lambda f: f)
kernel_inline = globals().get("kernel_inline", kernel)   # small hot kernels, inlined by numba
kernel_sum = globals().get("kernel_sum", kernel)         # the element loop: its sums may be reordered
select = globals().get("select", np.where)
any_pending = globals().get("any_pending", np.any)
BACKEND = globals().get("BACKEND", "numpy")

PI = math.pi
CN_LOW_SLOPE = 2.5      # eq 18: Cn = 2.5 sin(alpha) for alpha <= pi/4
CN_HIGH = 1.1           # eq 18: Cn = 1.1 otherwise
BLASIUS = 1.328         # eqs 19-20
BOUNDARY_TOL_S = 1e-9   # see substep


# ------------------------------------------------------------------------------------------
# Gait kinematics (eq 27 and the smooth extension)
# ------------------------------------------------------------------------------------------
@kernel_inline
def segment_of(G, phase):
    """Stroke segment at ``phase`` (right-continuous): 0 power, 1 idle, 2 recovery, 3 idle;
    -1 before the gait begins (a negative phase: the servos' lag, ``Servos.lag_s``).

    A zero-length idle is skipped, because its start and end coincide.
    """
    seg = (phase >= G[B1]) * 1 + (phase >= G[B2]) * 1 + (phase >= G[B3]) * 1
    return select(phase < 0.0, -1, seg)


@kernel_inline
def segment_bounds(G, seg):
    start = select(seg <= 0, 0.0, select(seg == 1, G[B1], select(seg == 2, G[B2], G[B3])))
    end = select(seg < 0, 0.0, select(seg == 0, G[B1], select(seg == 1, G[B2], select(seg == 2, G[B3], 1.0))))
    return start, end


@kernel_inline
def fin_kinematics(P, G, phase, seg, sigma):
    """Joint angles of one fin ([Ry Rz Ry], radians) and their rates at ``phase``.

    Returns (theta1, theta2, theta2_dot, theta2_ddot, theta3, theta3_dot, stroking, cos theta1,
    sin theta1), with
    theta2 = sigma * gamma, theta3 = -beta (docs/model.md "Servos"; the sign of theta3 puts the
    plate normal at n = sin(b) e_p + cos(b) z), and ``stroking`` 1.0 in the power and
    recovery strokes, 0.0 in the idles and while a pose is held.
    Within ``seg`` the formulas are used as they are even at its end, so that a sub-step
    that ends on a boundary sees the segment it started in.
    """
    f = G[FREQ]
    start, end = segment_bounds(G, seg)
    width = end - start
    has_width = width > 0.0
    safe_width = select(has_width, width, 1.0)
    x = select(has_width, (phase - start) / safe_width, 1.0)
    inv_t = select(has_width, f / safe_width, 0.0)          # 1 / segment duration, 1/s

    smooth = P[SMOOTH_STROKE] > 0.5
    cos_px = np.cos(PI * x)
    sin_px = np.sin(PI * x)
    p = select(smooth, 0.5 - 0.5 * cos_px, x)
    pd = select(smooth, 0.5 * PI * inv_t * sin_px, inv_t)
    pdd = select(smooth, 0.5 * PI * PI * inv_t * inv_t * cos_px, 0.0)

    g0 = G[GAMMA0]
    dg = G[GAMMA1] - g0
    rel = select(seg == 0, dg * p, select(seg == 1, dg, select(seg == 2, dg * (1.0 - p), 0.0)))
    rel_d = select(seg == 0, dg * pd, select(seg == 2, -dg * pd, 0.0))
    rel_dd = select(seg == 0, dg * pdd, select(seg == 2, -dg * pdd, 0.0))

    bp = G[BETA_PWR]
    br = G[BETA_REC]
    beta_idle1 = select(smooth, bp + (br - bp) * p, br)       # instant in `paper`
    beta_idle2 = select(smooth, br + (bp - br) * p, bp)
    beta = select(seg <= 0, bp, select(seg == 1, beta_idle1, select(seg == 2, br, beta_idle2)))
    beta_d = select(smooth, select(seg == 1, (br - bp) * pd, select(seg == 3, (bp - br) * pd, 0.0)), 0.0)

    left = sigma > 0.0
    scale = select(left, G[SCALE_L], G[SCALE_R])
    hold = G[MODE] > 0.5            # held still (MODE_HOLD), or driven angle by angle (MODE_DIRECT)
    direct = G[MODE] > 1.5
    stroking = select(direct, G[DIRECT_BLADES], select(hold, 0.0, select((seg == 0) | (seg == 2), 1.0, 0.0)))

    th1 = select(hold, select(left, G[HOLD_L1], G[HOLD_R1]), G[PLANE])
    c1 = select(left, G[COS1_L], G[COS1_R])     # theta1's cosine and sine, packed with the motion
    s1 = select(left, G[SIN1_L], G[SIN1_R])
    th2 = select(hold, select(left, G[HOLD_L2], G[HOLD_R2]), sigma * (g0 + scale * rel))
    th2d = select(direct, select(left, G[RATE_L2], G[RATE_R2]), select(hold, 0.0, sigma * scale * rel_d))
    th2dd = select(direct, select(left, G[ACC_L2], G[ACC_R2]), select(hold, 0.0, sigma * scale * rel_dd))
    th3 = select(hold, select(left, G[HOLD_L3], G[HOLD_R3]), -beta)
    th3d = select(direct, select(left, G[RATE_L3], G[RATE_R3]), select(hold, 0.0, -beta_d))
    return th1, th2, th2d, th2dd, th3, th3d, stroking, c1, s1


# ------------------------------------------------------------------------------------------
# Blade elements (eqs 10-20 in vector form)
# ------------------------------------------------------------------------------------------
@kernel_inline
def fin_frame(P, sigma, c1, s1, c2, s2, c3, s3, th2d, u, v, r):
    """Directions of one fin in body axes and the element velocity w(s_bar) = a + s_bar b.

    R = Ry(th1) Rz(th2) Ry(th3) maps the rest pose (span (0, sigma, 0), normal z, chord -x)
    to the span e_s, normal n and chord c_hat (given the joint angles' cosines and sines). The
    element at s_bar moves relative to the water at (u, v, 0) + r z x (p + s_bar e_s) +
    s_bar (omega_fin x e_s), with omega_fin = th2d Ry(th1) z (the feathering rate is about e_s
    itself and moves no point of the span).
    """
    esx = -sigma * c1 * s2
    esy = sigma * c2
    esz = sigma * s1 * s2
    nx = c1 * s3 * c2 + s1 * c3
    ny = s3 * s2
    nz = -s1 * s3 * c2 + c1 * c3
    cx = -c1 * c3 * c2 + s1 * s3
    cy = -c3 * s2
    cz = s1 * c3 * c2 + c1 * s3
    px = P[XP] + 0.0 * sigma
    py = sigma * P[DP]
    ax = u - r * py
    ay = v + r * px
    az = 0.0 * u
    bx = -r * esy - th2d * c1 * esy
    by = r * esx + th2d * (c1 * esx - s1 * esz)
    bz = th2d * s1 * esy
    return esx, esy, esz, nx, ny, nz, cx, cy, cz, px, py, ax, ay, az, bx, by, bz


@kernel_inline
def element_loads(P, esx, esy, esz, nx, ny, nz, cx, cy, cz, px, py, ax, ay, az, bx, by, bz,
                  s_bar, weight, rs, rc, blades):
    """Force and moment of one blade element of length ``weight`` at ``s_bar`` (eqs 10-20).

    dF = -1/2 rho c ds [Cn |v_n| v_n n + Cs |v_s| v_s e_s + Cc |v_c| v_c c_hat], with
    Cn from eq 18 (or the smooth law), Cs |v| v = 1.328 sqrt(nu / l) sqrt(|v|) v
    (eqs 19-20, written so that v -> 0 gives 0), ``rs``/``rc`` = 1.328 sqrt(nu / l) for the
    spanwise and chordwise reference lengths. Returns (Fx, Fy, Fz, Mx, My, Mz, Fn, Fs, Fc,
    s Fn, s Fc): the scalar components are signed along n, e_s, c_hat (the force is minus
    them); the last two, times the fin's own rotation, give the power it puts into the water.
    The plate's added mass is the fin's, not the element's: see :func:`fin_added_mass`.
    """
    wx = ax + s_bar * bx
    wy = ay + s_bar * by
    wz = az + s_bar * bz
    vn = wx * nx + wy * ny + wz * nz
    vs = wx * esx + wy * esy + wz * esz
    vc = wx * cx + wy * cy + wz * cz
    an = np.abs(vn)
    cross2 = vs * vs + vc * vc
    w2 = an * an + cross2
    moving = w2 > 0.0
    safe_w2 = select(moving, w2, 1.0)
    sin_a = select(moving, an / np.sqrt(safe_w2), 0.0)       # eq 14 generalised
    cn_paper = select(an * an <= cross2, CN_LOW_SLOPE * sin_a, CN_HIGH)   # alpha <= pi/4
    cn_smooth = sin_a * (CN_HIGH + (CN_LOW_SLOPE - CN_HIGH) * (1.0 - sin_a * sin_a))
    cn = select(P[SMOOTH_CN] > 0.5, cn_smooth, cn_paper)

    q = 0.5 * P[RHO] * P[CHORD] * weight * blades * P[FORCE_SCALE]
    fn = q * cn * an * vn
    fs = q * P[FACES] * rs * np.sqrt(np.abs(vs)) * vs
    fc = q * P[FACES] * rc * np.sqrt(np.abs(vc)) * vc

    fx = -(fn * nx + fs * esx + fc * cx)
    fy = -(fn * ny + fs * esy + fc * cy)
    fz = -(fn * nz + fs * esz + fc * cz)
    rx = px + s_bar * esx
    ry = py + s_bar * esy
    rz = s_bar * esz
    mx = ry * fz - rz * fy
    my = rz * fx - rx * fz
    mz = rx * fy - ry * fx
    return fx, fy, fz, mx, my, mz, fn, fs, fc, s_bar * fn, s_bar * fc


@kernel_sum
def fin_loads_loop(P, S, W, RS, RC, esx, esy, esz, nx, ny, nz, cx, cy, cz, px, py, ax, ay, az,
                   bx, by, bz, blades):
    """Sum of :func:`element_loads` over the span (scalar form: a loop)."""
    fx = fy = fz = mx = my = mz = fn = fs = fc = sfn = sfc = 0.0
    for k in range(S.shape[0]):
        e = element_loads(P, esx, esy, esz, nx, ny, nz, cx, cy, cz, px, py, ax, ay, az, bx, by, bz,
                          S[k], W[k], RS[k], RC[k], blades)
        fx += e[0]
        fy += e[1]
        fz += e[2]
        mx += e[3]
        my += e[4]
        mz += e[5]
        fn += e[6]
        fs += e[7]
        fc += e[8]
        sfn += e[9]
        sfc += e[10]
    return fx, fy, fz, mx, my, mz, fn, fs, fc, sfn, sfc


def fin_loads_vector(P, S, W, RS, RC, esx, esy, esz, nx, ny, nz, cx, cy, cz, px, py, ax, ay, az,
                     bx, by, bz, blades):
    """Sum of :func:`element_loads` over the span (array form: the last axis is the element)."""
    e = element_loads(P, esx, esy, esz, nx, ny, nz, cx, cy, cz, px, py, ax, ay, az, bx, by, bz,
                      S, W, RS, RC, blades)
    return tuple(np.sum(x, axis=-1, keepdims=True) for x in e)


fin_loads = fin_loads_loop if BACKEND == "numba" else fin_loads_vector


@kernel_inline
def fin_added_mass(P, sigma, c1, s1, c3, s3, th2d, th2dd, th3d, esx, esy, esz, nx, ny, nz, px, py, k):
    """The plate's acceleration reaction, momentum-consistent: -d/dt(m_a v_n n) per element.

    With m_a = rho pi c^2 / 4 per unit span and v_n = s_bar q the normal speed of the element
    relative to the body (q = -sigma theta2_dot sin theta3: the fin's own motion; the body's is
    carried by the body's added mass), each element holds the fluid impulse p = m_a ds s_bar q n.
    Its force is -dp/dt = -m_a ds s_bar (q' n + q n'), n' = Omega x n (the plate turns), and
    its moment about the CG is -d/dt(r_e x p) = r_e x (-dp/dt) - v_rel x p (Kirchhoff's form:
    the couple of a plate turning in its own fluid). Over a cycle of any periodic gait both
    have zero mean, and the power the servos spend on them is dT/dt, T = 1/2 m_a int (s_bar q)^2:
    zero on average. The span integrals are exact: S1 = int s_bar ds, S2 = int s_bar^2 ds.
    ``k`` is m_a (0 when the extension is off) times the fin's force scale and blade switch.
    Returns (Fx, Fy, Fz, Mx, My, Mz, F along n, power).
    """
    # the fin's rotation relative to the body: the sweep about Ry(th1) z, the feathering about e_s
    ox = th2d * s1 + sigma * th3d * esx
    oy = sigma * th3d * esy
    oz = th2d * c1 + sigma * th3d * esz
    dnx = oy * nz - oz * ny
    dny = oz * nx - ox * nz
    dnz = ox * ny - oy * nx
    q = -sigma * th2d * s3
    qd = -sigma * (th2dd * s3 + th2d * th3d * c3)
    ax_ = qd * nx + q * dnx
    ay_ = qd * ny + q * dny
    az_ = qd * nz + q * dnz
    s1k = k * P[FIN_S1]
    s2k = k * P[FIN_S2]
    fx = -s1k * ax_
    fy = -s1k * ay_
    fz = -s1k * az_
    # the element's velocity per unit s_bar from the fin's own rotation: g = th2_dot Ry(th1) z x e_s
    gx = -th2d * c1 * esy
    gy = th2d * (c1 * esx - s1 * esz)
    gz = th2d * s1 * esy
    # moment: pivot x F + int s_bar e_s x (-m_a s_bar a) ds - int m_a s_bar^2 q (g x n) ds
    mx = py * fz - s2k * (esy * az_ - esz * ay_) - s2k * q * (gy * nz - gz * ny)
    my = -px * fz - s2k * (esz * ax_ - esx * az_) - s2k * q * (gz * nx - gx * nz)
    mz = px * fy - py * fx - s2k * (esx * ay_ - esy * ax_) - s2k * q * (gx * ny - gy * nx)
    return fx, fy, fz, mx, my, mz, -s1k * qd, s2k * q * qd


@kernel_inline
def fin_total(P, G, S, W, RS, RC, phase, seg, sigma, u, v, r):
    """Kinematics and loads of one fin: (th1, th2, th3, Fx, Fy, Fz, Mx, My, Mz, Fn, Fs, Fc, Fa,
    power). The power is what the fin puts into the water through its own motion relative to
    the body (the servos' work on the fluid), W."""
    th1, th2, th2d, th2dd, th3, th3d, stroking, c1, s1 = fin_kinematics(P, G, phase, seg, sigma)
    blades = select(P[IDLE_BLADES] > 0.5, 1.0, stroking)
    c2 = np.cos(th2)
    s2 = np.sin(th2)
    c3 = np.cos(th3)
    s3 = np.sin(th3)
    fr = fin_frame(P, sigma, c1, s1, c2, s2, c3, s3, th2d, u, v, r)
    ld = fin_loads(P, S, W, RS, RC, fr[0], fr[1], fr[2], fr[3], fr[4], fr[5], fr[6], fr[7], fr[8],
                   fr[9], fr[10], fr[11], fr[12], fr[13], fr[14], fr[15], fr[16], blades)
    am = fin_added_mass(P, sigma, c1, s1, c3, s3, th2d, th2dd, th3d, fr[0], fr[1], fr[2], fr[3], fr[4], fr[5],
                        fr[9], fr[10], P[FIN_AM] * blades * P[FORCE_SCALE])
    # drag power: -dF . v_rel = s_bar (Fn g.n + Fc g.c), g the element's speed per unit s_bar
    gx = -th2d * c1 * fr[1]
    gy = th2d * (c1 * fr[0] - s1 * fr[2])
    gz = th2d * s1 * fr[1]
    gn = gx * fr[3] + gy * fr[4] + gz * fr[5]
    gc = gx * fr[6] + gy * fr[7] + gz * fr[8]
    power = gn * ld[9] + gc * ld[10] + am[7]
    return (th1, th2, th3, ld[0] + am[0], ld[1] + am[1], ld[2] + am[2], ld[3] + am[3], ld[4] + am[4],
            ld[5] + am[5], ld[6], ld[7], ld[8], am[6], power)


# ------------------------------------------------------------------------------------------
# Body (eqs 2-4, 8-9) and the IMU
# ------------------------------------------------------------------------------------------
@kernel
def body_rates(P, X, Y, N, u, v, r, psi):
    """Planar Newton-Euler with added mass (eqs 2-4), optional drag and Munk moment, and the
    kinematics of eqs 8-9 written for velocities: returns (du, dv, dr, dx, dy, dpsi)."""
    xd = -P[DRAG_X] * u * np.abs(u)
    yd = -P[DRAG_Y] * v * np.abs(v)
    nd = -P[DRAG_N] * r * np.abs(r)
    du = (X + xd + P[MY] * v * r) / P[MX]
    dv = (Y + yd - P[MX] * u * r) / P[MY]
    dr = (N + nd - P[MUNK] * (P[MAY_ADDED] - P[MAX_ADDED]) * u * v) / P[IZ]
    cp = np.cos(psi)
    sp = np.sin(psi)
    return du, dv, dr, u * cp - v * sp, u * sp + v * cp, r


@kernel
def rates(P, G, S, W, RS, RC, phase, seg, u, v, r, psi):
    """State derivatives and the fins' body-axis force X at one instant."""
    lf = fin_total(P, G, S, W, RS, RC, phase, seg, 1.0, u, v, r)
    rf = fin_total(P, G, S, W, RS, RC, phase, seg, -1.0, u, v, r)
    X = lf[3] + rf[3]
    Y = lf[4] + rf[4]
    N = lf[8] + rf[8]
    d = body_rates(P, X, Y, N, u, v, r, psi)
    return d[0], d[1], d[2], d[3], d[4], d[5], X


@kernel
def imu(P, du, dv, dr, u, v, r):
    """What the accelerometer (specific force, z up: +g when level) and gyro read, body axes."""
    xi = P[IMU_X]
    yi = P[IMU_Y]
    fx = du - v * r - dr * yi - r * r * xi
    fy = dv + u * r + dr * xi - r * r * yi
    fz = P[GRAVITY] + 0.0 * u
    return fx, fy, fz, 0.0 * r, 0.0 * r, r


# ------------------------------------------------------------------------------------------
# Time stepping: fixed steps, split exactly at the stroke's phase boundaries
# ------------------------------------------------------------------------------------------
@kernel
def rk_step(P, G, S, W, RS, RC, method, seg, phase, h, u, v, r, x, y, psi):
    """One step of length h that stays inside segment ``seg``.

    Returns the new state and the force X and du/dt at the step's start.
    method 0: explicit Euler; 1: explicit midpoint (RK2); 2: classic RK4.
    """
    f = G[FREQ]
    k1 = rates(P, G, S, W, RS, RC, phase, seg, u, v, r, psi)
    if method == 0:
        return (u + h * k1[0], v + h * k1[1], r + h * k1[2], x + h * k1[3], y + h * k1[4],
                psi + h * k1[5], k1[6], k1[0])
    hh = 0.5 * h
    k2 = rates(P, G, S, W, RS, RC, phase + hh * f, seg, u + hh * k1[0], v + hh * k1[1],
               r + hh * k1[2], psi + hh * k1[5])
    if method == 1:
        return (u + h * k2[0], v + h * k2[1], r + h * k2[2], x + h * k2[3], y + h * k2[4],
                psi + h * k2[5], k1[6], k1[0])
    k3 = rates(P, G, S, W, RS, RC, phase + hh * f, seg, u + hh * k2[0], v + hh * k2[1],
               r + hh * k2[2], psi + hh * k2[5])
    k4 = rates(P, G, S, W, RS, RC, phase + h * f, seg, u + h * k3[0], v + h * k3[1],
               r + h * k3[2], psi + h * k3[5])
    s6 = h / 6.0
    return (u + s6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]),
            v + s6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]),
            r + s6 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2]),
            x + s6 * (k1[3] + 2 * k2[3] + 2 * k3[3] + k4[3]),
            y + s6 * (k1[4] + 2 * k2[4] + 2 * k3[4] + k4[4]),
            psi + s6 * (k1[5] + 2 * k2[5] + 2 * k3[5] + k4[5]),
            k1[6], k1[0])


@kernel
def substep(P, G, S, W, RS, RC, method, phase, h_left, u, v, r, x, y, psi, acc):
    """Advance by up to ``h_left``, stopping at the next phase boundary if it comes first.

    ``acc`` (the SUM_* slots) collects peak thrust and peak du/dt at every sub-step start
    and the mean speed per complete cycle. Returns (phase, h_left, u, v, r, x, y, psi).
    """
    seg = segment_of(G, phase)
    start, end = segment_bounds(G, seg)
    row = G[MODE] < 0.5
    t_to_end = select(row, (end - phase) / G[FREQ], h_left)
    # A boundary within BOUNDARY_TOL_S of the step's end counts as reached, so that rounding
    # in the accumulated phase never leaves a sliver of a segment (or a cycle unfinished).
    reach = row & (t_to_end <= h_left + BOUNDARY_TOL_S)
    h = select(t_to_end < h_left, t_to_end, h_left)
    s = rk_step(P, G, S, W, RS, RC, method, seg, phase, h, u, v, r, x, y, psi)
    new_phase = select(reach, end, phase + h * G[FREQ])
    wrapped = new_phase >= 1.0
    new_phase = select(wrapped, new_phase - 1.0, new_phase)
    started = reach & (seg < 0)          # the lag is over: the gait's first cycle begins now

    acc[SUM_PEAK_THRUST] = select(s[6] > acc[SUM_PEAK_THRUST], s[6], acc[SUM_PEAK_THRUST])
    acc[SUM_PEAK_ACCEL] = select(s[7] > acc[SUM_PEAK_ACCEL], s[7], acc[SUM_PEAK_ACCEL])
    speed0 = np.sqrt(u * u + v * v)
    speed1 = np.sqrt(s[0] * s[0] + s[1] * s[1])
    dist = acc[SUM_CYCLE_DIST] + 0.5 * h * (speed0 + speed1)
    time = acc[SUM_CYCLE_TIME] + h
    done = wrapped & row & (time > 0.0)
    acc[SUM_LAST_MEAN] = select(done, dist / select(time > 0.0, time, 1.0), acc[SUM_LAST_MEAN])
    acc[SUM_CYCLES] = acc[SUM_CYCLES] + select(done, 1.0, 0.0)
    acc[SUM_CYCLE_DIST] = select(done | started, 0.0, dist)
    acc[SUM_CYCLE_TIME] = select(done | started, 0.0, time)
    return new_phase, h_left - h, s[0], s[1], s[2], s[3], s[4], s[5]


@kernel
def advance(P, G, S, W, RS, RC, method, phase, duration, n_steps, u, v, r, x, y, psi, acc):
    """Advance by ``duration`` in ``n_steps`` equal steps, each split at phase boundaries."""
    h = duration / n_steps
    for _ in range(n_steps):
        h_left = h + 0.0 * u
        guard = 0
        while any_pending(h_left > 0.0) and guard < 64:
            phase, h_left, u, v, r, x, y, psi = substep(P, G, S, W, RS, RC, method, phase, h_left,
                                                        u, v, r, x, y, psi, acc)
            guard += 1
    return phase, u, v, r, x, y, psi


@kernel
def sample(P, G, S, W, RS, RC, t, phase, u, v, r, x, y, psi):
    """Every output channel (``model._layout.OUT_NAMES``) at one instant, as a tuple."""
    seg = segment_of(G, phase)
    lf = fin_total(P, G, S, W, RS, RC, phase, seg, 1.0, u, v, r)
    rf = fin_total(P, G, S, W, RS, RC, phase, seg, -1.0, u, v, r)
    X = lf[3] + rf[3]
    Y = lf[4] + rf[4]
    Z = lf[5] + rf[5]
    K = lf[6] + rf[6]
    M = lf[7] + rf[7]
    N = lf[8] + rf[8]
    d = body_rates(P, X, Y, N, u, v, r, psi)
    a = imu(P, d[0], d[1], d[2], u, v, r)
    t_ = t + 0.0 * u
    return (t_, phase + 0.0 * u,
            lf[1], -rf[1], -lf[2], -rf[2],
            lf[0], lf[1], lf[2], rf[0], rf[1], rf[2],
            X, Y, Z, K, M, N,
            lf[9], lf[10], lf[11], lf[12], rf[9], rf[10], rf[11], rf[12],
            d[0], d[1], d[2], X / P[MASS],
            u, v, r, x, y, psi,
            a[0], a[1], a[2], a[3], a[4], a[5],
            lf[3], lf[4], rf[3], rf[4],
            lf[13] + rf[13])


# ------------------------------------------------------------------------------------------
# Drivers: the scalar loop (numba) over a batch of members
# ------------------------------------------------------------------------------------------
@kernel
def write_sample(out, b, k, P, G, S, W, RS, RC, t, phase, u, v, r, x, y, psi):
    row = sample(P, G, S, W, RS, RC, t, phase, u, v, r, x, y, psi)
    for i in range(N_OUT):
        out[b, k, i] = row[i]


@kernel
def run_member(b, P, G, S, W, RS, RC, method, state, phase0, t0, dt, n_steps, every, out, acc):
    """Integrate member ``b`` for ``n_steps`` of ``dt`` from time ``t0``, writing a sample
    every ``every`` steps (the first at ``t0``)."""
    u = state[b, 0]
    v = state[b, 1]
    r = state[b, 2]
    x = state[b, 3]
    y = state[b, 4]
    psi = state[b, 5]
    phase = phase0[b]
    Pb = P[b]
    Gb = G[b]
    Sb = S[b]
    Wb = W[b]
    RSb = RS[b]
    RCb = RC[b]
    accb = acc[b]
    write_sample(out, b, 0, Pb, Gb, Sb, Wb, RSb, RCb, t0, phase, u, v, r, x, y, psi)
    for k in range(1, n_steps // every + 1):
        phase, u, v, r, x, y, psi = advance(Pb, Gb, Sb, Wb, RSb, RCb, method, phase, dt * every,
                                            every, u, v, r, x, y, psi, accb)
        write_sample(out, b, k, Pb, Gb, Sb, Wb, RSb, RCb, t0 + k * every * dt, phase, u, v, r, x, y, psi)
    state[b, 0] = u
    state[b, 1] = v
    state[b, 2] = r
    state[b, 3] = x
    state[b, 4] = y
    state[b, 5] = psi
    phase0[b] = phase


kernel_parallel = globals().get("kernel_parallel", kernel)
prange = globals().get("prange", range)


@kernel_parallel
def run_batch(P, G, S, W, RS, RC, method, state, phase0, t0, dt, n_steps, every, out, acc):
    """Every member of the batch, in parallel over the members (numba's prange)."""
    for b in prange(P.shape[0]):
        run_member(b, P, G, S, W, RS, RC, method, state, phase0, t0, dt, n_steps, every, out, acc)


# ------------------------------------------------------------------------------------------
# Drivers: a recorded schedule of commands, replayed for many parameter sets (calibration)
# ------------------------------------------------------------------------------------------
@kernel
def run_schedule_member(b, P, G, S, W, RS, RC, method, t_switch, times, state, dt, out, acc):
    """Member ``b`` through a schedule: motion ``G[j]`` is commanded at robot time
    ``t_switch[j]`` and the fins begin it the member's lag later (a gait at phase 0); the IMU
    and the speed are sampled at every ``times[i]``. ``out[b, i]``: accel x, accel y, yaw rate,
    speed. Steps are split exactly at every switch, so the result is smooth in the lag."""
    Pb = P[b]
    lag = Pb[LAG]
    Sb = S[b]
    Wb = W[b]
    RSb = RS[b]
    RCb = RC[b]
    accb = acc[b]
    u = state[b, 0]
    v = state[b, 1]
    r = state[b, 2]
    x = state[b, 3]
    y = state[b, 4]
    psi = state[b, 5]
    k = t_switch.shape[0]
    j = 0
    t = times[0]
    phase = 0.0
    for i in range(times.shape[0]):
        ti = times[i]
        while j + 1 < k and t_switch[j + 1] + lag <= ti:
            ts = t_switch[j + 1] + lag
            if ts > t:
                n = int(math.ceil((ts - t) / dt - 1e-9))
                phase, u, v, r, x, y, psi = advance(Pb, G[j], Sb, Wb, RSb, RCb, method, phase, ts - t, max(n, 1),
                                                    u, v, r, x, y, psi, accb)
                t = ts
                phase = 0.0
            else:                       # began before the first sample: where its cycle is now
                phase = ((t - ts) * G[j + 1][FREQ]) % 1.0
            j += 1
        if ti > t:
            n = int(math.ceil((ti - t) / dt - 1e-9))
            phase, u, v, r, x, y, psi = advance(Pb, G[j], Sb, Wb, RSb, RCb, method, phase, ti - t, max(n, 1),
                                                u, v, r, x, y, psi, accb)
            t = ti
        row = sample(Pb, G[j], Sb, Wb, RSb, RCb, t, phase, u, v, r, x, y, psi)
        out[b, i, 0] = row[O_IMU_AX]
        out[b, i, 1] = row[O_IMU_AY]
        out[b, i, 2] = row[O_IMU_GZ]
        out[b, i, 3] = math.sqrt(u * u + v * v)


@kernel_parallel
def run_schedule(P, G, S, W, RS, RC, method, t_switch, times, state, dt, out, acc):
    """Every member through the same schedule, in parallel over the members."""
    for b in prange(P.shape[0]):
        run_schedule_member(b, P, G, S, W, RS, RC, method, t_switch, times, state, dt, out, acc)
