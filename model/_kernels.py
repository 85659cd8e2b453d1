"""The model's physics, written once and run two ways.

``model.backend`` executes this file twice: once with ``kernel = numba.njit`` (compiled,
cached), once with ``kernel`` the identity (numpy arrays). The same lines therefore give the
same numbers in both.

Every array the kernels read is laid out in lanes (``model._layout``, "Lanes"): the value of
slot ``s`` for member ``lane`` is ``X[at(s, lane)]``. Compiled, a block holds ``LANES`` members side by
side (``at(s, lane) = s * LANES + lane``) and every ``for lane in lanes(n)`` is a loop over consecutive
doubles that the compiler runs in SIMD registers, several fish at once; in numpy, ``lanes(n)``
yields one index, ``...``, and each line acts on the whole batch (``at(s, ...) = (s, ...)``).
The drivers keep a block's state, stage states and rates in scratch rows ``Z`` (``Z_*``).

Rules for code in this file: arithmetic and ``np`` ufuncs only (and :func:`sincos`, which
vectorises where libm's sine does not), ``select(c, a, b)`` instead of ``if`` on data, no
allocation in the compiled loops. Equation numbers are the paper's (docs/model.md).
"""

import math
from decimal import Decimal, localcontext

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
    LANES,
    MASS,
    MAX_ADDED,
    MAY_ADDED,
    MODE,
    MUNK,
    MX,
    MY,
    N_LOADS,
    N_OUT,
    N_RATE,
    N_Z,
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
    SUM_CYCLE_E,
    SUM_CYCLE_R,
    SUM_CYCLE_TIME,
    SUM_CYCLE_U,
    SUM_CYCLES,
    SUM_EDGE_R,
    SUM_EDGE_U,
    SUM_EDGE_V,
    SUM_LAST_END,
    SUM_LAST_MEAN,
    SUM_LAST_POWER,
    SUM_LAST_R,
    SUM_LAST_U,
    SUM_PEAK_ACCEL,
    SUM_PEAK_THRUST,
    SUM_PREV_MEAN,
    SUM_TIME,
    XP,
    Z_END,
    Z_EVAL,
    Z_H,
    Z_K1,
    Z_K2,
    Z_K3,
    Z_K4,
    Z_KIN,
    Z_LEFT,
    Z_LOADS_L,
    Z_LOADS_R,
    Z_NEW,
    Z_PHASE,
    Z_POSE_L,
    Z_POSE_R,
    Z_RATE,
    Z_REACH,
    Z_SEG,
    Z_STATE,
    Z_STEADY,
    Z_TMP,
)

# Injected by model.backend before this file runs; the fallbacks make it importable alone.
kernel = globals().get("kernel", lambda f: f)
kernel_inline = globals().get("kernel_inline", kernel)  # small hot kernels, inlined by numba
kernel_parallel = globals().get("kernel_parallel", kernel)
prange = globals().get("prange", range)
select = globals().get("select", np.where)
any_pending = globals().get("any_pending", np.any)
at = globals().get("at", lambda s, lane: (s, lane))
lanes = globals().get("lanes", lambda n: (Ellipsis,))
member = globals().get("member", lambda base, lane: slice(None))
n_rows = globals().get("n_rows", lambda X: X.shape[0])
BACKEND = globals().get("BACKEND", "numpy")

# What a Runge-Kutta stage finds in the block's scratch already (model._kernels.lane_rates)
KNOWN_NOTHING, KNOWN_KINEMATICS, KNOWN_ALL = 0, 1, 2

PI = math.pi
CN_LOW_SLOPE = 2.5  # eq 18: Cn = 2.5 sin(alpha) for alpha <= pi/4
CN_HIGH = 1.1  # eq 18: Cn = 1.1 otherwise
BLASIUS = 1.328  # eqs 19-20
BOUNDARY_TOL_S = 1e-9  # see substep


# ------------------------------------------------------------------------------------------
# Sine and cosine that vectorise
# ------------------------------------------------------------------------------------------
def _split_half_pi() -> tuple[float, float, float]:
    """pi/2 as three doubles whose sum is pi/2 to 1e-37, the first two with 33 significant
    bits, so that q * part is exact for |q| < 2^20 (Cody and Waite's reduction)."""
    with localcontext() as ctx:
        ctx.prec = 60
        rest = Decimal("1.57079632679489661923132169163975144209858469968755291048747")
        parts = []
        for _ in range(2):
            m, e = math.frexp(float(rest))
            part = math.ldexp(round(m * 2.0**33) / 2.0**33, e)
            parts.append(part)
            rest -= Decimal(part)
        return parts[0], parts[1], float(rest)


HALF_PI_1, HALF_PI_2, HALF_PI_3 = _split_half_pi()
TWO_OVER_PI = 2.0 / PI
# Taylor coefficients on [-pi/4, pi/4]: the first term left out is below 1e-19 there.
S3, S5, S7, S9, S11, S13, S15, S17 = (float((-1) ** k / math.factorial(2 * k + 1)) for k in range(1, 9))
C4, C6, C8, C10, C12, C14, C16, C18 = (float((-1) ** k / math.factorial(2 * k)) for k in range(2, 10))


@kernel_inline
def sincos(x):
    """(sin x, cos x) to about one ulp for |x| < 1e6 (and a little less beyond): x reduced by
    the nearest multiple q of pi/2, the two series on [-pi/4, pi/4], the quadrant by select.
    Branch-free, so the compiler runs it in SIMD lanes (libm's sin is a call it cannot)."""
    q = np.floor(x * TWO_OVER_PI + 0.5)
    y = ((x - q * HALF_PI_1) - q * HALF_PI_2) - q * HALF_PI_3
    z = y * y
    s = y + y * z * (S3 + z * (S5 + z * (S7 + z * (S9 + z * (S11 + z * (S13 + z * (S15 + z * S17)))))))
    c = 1.0 - 0.5 * z + z * z * (C4 + z * (C6 + z * (C8 + z * (C10 + z * (C12 + z * (C14 + z * (C16 + z * C18)))))))
    m = q - 4.0 * np.floor(q * 0.25)  # quadrant 0..3
    sin_x = select(m == 0.0, s, select(m == 1.0, c, select(m == 2.0, -s, -c)))
    cos_x = select(m == 0.0, c, select(m == 1.0, -s, select(m == 2.0, -c, s)))
    return sin_x, cos_x


# ------------------------------------------------------------------------------------------
# Gait kinematics (eq 27 and the smooth extension)
# ------------------------------------------------------------------------------------------
@kernel_inline
def segment_of(G, lane, phase):
    """Stroke segment at ``phase`` (right-continuous): 0 power, 1 idle, 2 recovery, 3 idle;
    -1 before the gait begins (a negative phase: the servos' lag, ``Servos.lag_s``).

    A zero-length idle is skipped, because its start and end coincide.
    """
    seg = (phase >= G[at(B1, lane)]) * 1.0 + (phase >= G[at(B2, lane)]) * 1.0 + (phase >= G[at(B3, lane)]) * 1.0
    return select(phase < 0.0, -1.0, seg)


@kernel_inline
def segment_bounds(G, lane, seg):
    b1 = G[at(B1, lane)]
    b2 = G[at(B2, lane)]
    b3 = G[at(B3, lane)]
    start = select(seg <= 0.0, 0.0, select(seg == 1.0, b1, select(seg == 2.0, b2, b3)))
    end = select(seg < 0.0, 0.0, select(seg == 0.0, b1, select(seg == 1.0, b2, select(seg == 2.0, b3, 1.0))))
    return start, end


@kernel_inline
def fin_kinematics(P, G, lane, phase, seg, sigma):
    """Joint angles of one fin ([Ry Rz Ry], radians) and their rates at ``phase``.

    Returns (theta1, theta2, theta2_dot, theta2_ddot, theta3, theta3_dot, stroking, cos theta1,
    sin theta1), with
    theta2 = sigma * gamma, theta3 = -beta (docs/model.md "Servos"; the sign of theta3 puts the
    plate normal at n = sin(b) e_p + cos(b) z), and ``stroking`` 1.0 in the power and
    recovery strokes, 0.0 in the idles and while a pose is held.
    Within ``seg`` the formulas are used as they are even at its end, so that a sub-step
    that ends on a boundary sees the segment it started in.
    """
    f = G[at(FREQ, lane)]
    start, end = segment_bounds(G, lane, seg)
    width = end - start
    has_width = width > 0.0
    safe_width = select(has_width, width, 1.0)
    x = select(has_width, (phase - start) / safe_width, 1.0)
    inv_t = select(has_width, f / safe_width, 0.0)  # 1 / segment duration, 1/s

    smooth = P[at(SMOOTH_STROKE, lane)] > 0.5
    sin_px, cos_px = sincos(PI * x)
    p = select(smooth, 0.5 - 0.5 * cos_px, x)
    pd = select(smooth, 0.5 * PI * inv_t * sin_px, inv_t)
    pdd = select(smooth, 0.5 * PI * PI * inv_t * inv_t * cos_px, 0.0)

    g0 = G[at(GAMMA0, lane)]
    dg = G[at(GAMMA1, lane)] - g0
    rel = select(seg == 0.0, dg * p, select(seg == 1.0, dg, select(seg == 2.0, dg * (1.0 - p), 0.0)))
    rel_d = select(seg == 0.0, dg * pd, select(seg == 2.0, -dg * pd, 0.0))
    rel_dd = select(seg == 0.0, dg * pdd, select(seg == 2.0, -dg * pdd, 0.0))

    bp = G[at(BETA_PWR, lane)]
    br = G[at(BETA_REC, lane)]
    beta_idle1 = select(smooth, bp + (br - bp) * p, br)  # instant in `paper`
    beta_idle2 = select(smooth, br + (bp - br) * p, bp)
    beta = select(seg <= 0.0, bp, select(seg == 1.0, beta_idle1, select(seg == 2.0, br, beta_idle2)))
    beta_d = select(smooth, select(seg == 1.0, (br - bp) * pd, select(seg == 3.0, (bp - br) * pd, 0.0)), 0.0)

    left = sigma > 0.0
    scale = select(left, G[at(SCALE_L, lane)], G[at(SCALE_R, lane)])
    hold = G[at(MODE, lane)] > 0.5  # held still (MODE_HOLD), or driven angle by angle (MODE_DIRECT)
    direct = G[at(MODE, lane)] > 1.5
    stroking = select(
        direct, G[at(DIRECT_BLADES, lane)], select(hold, 0.0, select((seg == 0.0) | (seg == 2.0), 1.0, 0.0))
    )

    th1 = select(hold, select(left, G[at(HOLD_L1, lane)], G[at(HOLD_R1, lane)]), G[at(PLANE, lane)])
    c1 = select(left, G[at(COS1_L, lane)], G[at(COS1_R, lane)])  # theta1's cosine and sine, packed with
    s1 = select(left, G[at(SIN1_L, lane)], G[at(SIN1_R, lane)])  # the motion
    th2 = select(hold, select(left, G[at(HOLD_L2, lane)], G[at(HOLD_R2, lane)]), sigma * (g0 + scale * rel))
    th2d = select(
        direct, select(left, G[at(RATE_L2, lane)], G[at(RATE_R2, lane)]), select(hold, 0.0, sigma * scale * rel_d)
    )
    th2dd = select(
        direct, select(left, G[at(ACC_L2, lane)], G[at(ACC_R2, lane)]), select(hold, 0.0, sigma * scale * rel_dd)
    )
    th3 = select(hold, select(left, G[at(HOLD_L3, lane)], G[at(HOLD_R3, lane)]), -beta)
    th3d = select(direct, select(left, G[at(RATE_L3, lane)], G[at(RATE_R3, lane)]), select(hold, 0.0, -beta_d))
    return th1, th2, th2d, th2dd, th3, th3d, stroking, c1, s1


# ------------------------------------------------------------------------------------------
# Blade elements (eqs 10-20 in vector form)
# ------------------------------------------------------------------------------------------
@kernel_inline
def fin_frame(P, lane, sigma, c1, s1, c2, s2, c3, s3, th2d, u, v, r):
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
    px = P[at(XP, lane)] + 0.0 * u
    py = sigma * P[at(DP, lane)] + 0.0 * u
    ax, ay, az, bx, by, bz = element_velocity(esx, esy, esz, px, py, th2d, c1, s1, u, v, r)
    return esx, esy, esz, nx, ny, nz, cx, cy, cz, px, py, ax, ay, az, bx, by, bz


@kernel_inline
def element_velocity(esx, esy, esz, px, py, th2d, c1, s1, u, v, r):
    """The element velocity w(s_bar) = a + s_bar b of :func:`fin_frame`: the one part of a
    fin's pose that depends on the body's state, not only on the time."""
    ax = u - r * py
    ay = v + r * px
    az = 0.0 * u
    bx = -r * esy - th2d * c1 * esy
    by = r * esx + th2d * (c1 * esx - s1 * esz)
    bz = th2d * s1 * esy
    return ax, ay, az, bx, by, bz


@kernel_inline
def projections(ax, ay, az, bx, by, bz, esx, esy, esz, nx, ny, nz, cx, cy, cz):
    """(a.n, b.n, a.e_s, b.e_s, a.c, b.c): see :func:`fin_pose`."""
    return (
        ax * nx + ay * ny + az * nz,
        bx * nx + by * ny + bz * nz,
        ax * esx + ay * esy + az * esz,
        bx * esx + by * esy + bz * esz,
        ax * cx + ay * cy + az * cz,
        bx * cx + by * cy + bz * cz,
    )


@kernel_inline
def fin_pose(P, G, lane, phase, seg, sigma, u, v, r):
    """Everything about one fin at one instant that does not depend on the blade element, as
    N_POSE values: (th1, th2, th2_dot, th2_ddot, th3, th3_dot, blades, cos th1, sin th1,
    cos th3, sin th3), e_s, n, c_hat and the pivot's (px, py) from :func:`fin_frame` (from
    index 11), then the element velocity's components along n, e_s and c_hat as
    w.n = a.n + s_bar b.n (and so on): (a.n, b.n, a.e_s, b.e_s, a.c, b.c) from index 22. The
    velocity is linear in s_bar, so its projections are made once per fin, not per element."""
    th1, th2, th2d, th2dd, th3, th3d, stroking, c1, s1 = fin_kinematics(P, G, lane, phase, seg, sigma)
    blades = select(P[at(IDLE_BLADES, lane)] > 0.5, 1.0, stroking)
    s2, c2 = sincos(th2)
    s3, c3 = sincos(th3)
    esx, esy, esz, nx, ny, nz, cx, cy, cz, px, py, ax, ay, az, bx, by, bz = fin_frame(
        P, lane, sigma, c1, s1, c2, s2, c3, s3, th2d, u, v, r
    )
    w = projections(ax, ay, az, bx, by, bz, esx, esy, esz, nx, ny, nz, cx, cy, cz)
    return (
        th1,
        th2,
        th2d,
        th2dd,
        th3,
        th3d,
        blades,
        c1,
        s1,
        c3,
        s3,
        esx,
        esy,
        esz,
        nx,
        ny,
        nz,
        cx,
        cy,
        cz,
        px,
        py,
        w[0],
        w[1],
        w[2],
        w[3],
        w[4],
        w[5],
    )


@kernel_inline
def element_loads(P, lane, an0, bn0, as0, bs0, ac0, bc0, s_bar, weight, rs, rc, blades):
    """The scalar loads of one blade element of length ``weight`` at ``s_bar`` (eqs 10-20).

    dF = -1/2 rho c ds [Cn |v_n| v_n n + Cs |v_s| v_s e_s + Cc |v_c| v_c c_hat], with
    Cn from eq 18 (or the smooth law), Cs |v| v = 1.328 sqrt(nu / lane) sqrt(|v|) v
    (eqs 19-20, written so that v -> 0 gives 0), ``rs``/``rc`` = 1.328 sqrt(nu / lane) for the
    spanwise and chordwise reference lengths; the element's velocity along n is
    an0 + s_bar bn0 (and so on, :func:`fin_pose`). Returns (Fn, Fs, Fc, s Fn, s Fc): the
    components signed along n, e_s, c_hat (the force is minus them), and the first and last
    times s_bar, which give the moment (:func:`fin_finish` sums the vectors once per fin)
    and, times the fin's own rotation, the power it puts into the water.
    The plate's added mass is the fin's, not the element's: see :func:`fin_added_mass`.
    """
    vn = an0 + s_bar * bn0
    vs = as0 + s_bar * bs0
    vc = ac0 + s_bar * bc0
    an = np.abs(vn)
    cross2 = vs * vs + vc * vc
    w2 = an * an + cross2
    moving = w2 > 0.0
    safe_w2 = select(moving, w2, 1.0)
    sin_a = select(moving, an / np.sqrt(safe_w2), 0.0)  # eq 14 generalised
    cn_paper = select(an * an <= cross2, CN_LOW_SLOPE * sin_a, CN_HIGH)  # alpha <= pi/4
    cn_smooth = sin_a * (CN_HIGH + (CN_LOW_SLOPE - CN_HIGH) * (1.0 - sin_a * sin_a))
    cn = select(P[at(SMOOTH_CN, lane)] > 0.5, cn_smooth, cn_paper)

    q = 0.5 * P[at(RHO, lane)] * P[at(CHORD, lane)] * weight * blades * P[at(FORCE_SCALE, lane)]
    fn = q * cn * an * vn
    fs = q * P[at(FACES, lane)] * rs * np.sqrt(np.abs(vs)) * vs
    fc = q * P[at(FACES, lane)] * rc * np.sqrt(np.abs(vc)) * vc
    return fn, fs, fc, s_bar * fn, s_bar * fc


@kernel_inline
def fin_loads(P, E, lane, pose):
    """Sum of :func:`element_loads` over the span of one member (the elements one by one).
    ``E`` holds, per element k, rows 4k..4k+3: s_bar, length, and the two friction factors."""
    fn = fs = fc = sfn = sfc = 0.0
    for k in range(n_rows(E) // 4):
        e = element_loads(
            P,
            lane,
            pose[22],
            pose[23],
            pose[24],
            pose[25],
            pose[26],
            pose[27],
            E[at(4 * k, lane)],
            E[at(4 * k + 1, lane)],
            E[at(4 * k + 2, lane)],
            E[at(4 * k + 3, lane)],
            pose[6],
        )
        fn += e[0]
        fs += e[1]
        fc += e[2]
        sfn += e[3]
        sfc += e[4]
    return fn, fs, fc, sfn, sfc


@kernel_inline
def fin_added_mass(P, lane, sigma, c1, s1, c3, s3, th2d, th2dd, th3d, esx, esy, esz, nx, ny, nz, px, py, k):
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
    s1k = k * P[at(FIN_S1, lane)]
    s2k = k * P[at(FIN_S2, lane)]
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
def fin_finish(P, lane, sigma, pose, ld):
    """One fin's totals from its pose and its summed element loads ``ld`` (:func:`fin_loads`):
    (th1, th2, th3, Fx, Fy, Fz, Mx, My, Mz, Fn, Fs, Fc, Fa, power). The drag is
    F = -(Fn n + Fs e_s + Fc c_hat), its moment about the CG, with the element at
    p + s_bar e_s, p x F + e_s x sum(s_bar dF) = p x F - e_s x (sFn n + sFc c_hat) (e_s x e_s = 0).
    The power is what the fin puts into the water through its own motion relative to the body
    (the servos' work on the fluid), W."""
    th2d = pose[2]
    c1 = pose[7]
    s1 = pose[8]
    esx = pose[11]
    esy = pose[12]
    esz = pose[13]
    nx = pose[14]
    ny = pose[15]
    nz = pose[16]
    cx = pose[17]
    cy = pose[18]
    cz = pose[19]
    px = pose[20]
    py = pose[21]
    fx = -(ld[0] * nx + ld[1] * esx + ld[2] * cx)
    fy = -(ld[0] * ny + ld[1] * esy + ld[2] * cy)
    fz = -(ld[0] * nz + ld[1] * esz + ld[2] * cz)
    hx = ld[3] * nx + ld[4] * cx
    hy = ld[3] * ny + ld[4] * cy
    hz = ld[3] * nz + ld[4] * cz
    mx = py * fz - (esy * hz - esz * hy)
    my = -px * fz - (esz * hx - esx * hz)
    mz = px * fy - py * fx - (esx * hy - esy * hx)
    am = fin_added_mass(
        P,
        lane,
        sigma,
        c1,
        s1,
        pose[9],
        pose[10],
        th2d,
        pose[3],
        pose[5],
        esx,
        esy,
        esz,
        pose[14],
        pose[15],
        pose[16],
        pose[20],
        pose[21],
        P[at(FIN_AM, lane)] * pose[6] * P[at(FORCE_SCALE, lane)],
    )
    # drag power: -dF . v_rel = s_bar (Fn g.n + Fc g.c), g the element's speed per unit s_bar
    gx = -th2d * c1 * esy
    gy = th2d * (c1 * esx - s1 * esz)
    gz = th2d * s1 * esy
    gn = gx * pose[14] + gy * pose[15] + gz * pose[16]
    gc = gx * pose[17] + gy * pose[18] + gz * pose[19]
    power = gn * ld[3] + gc * ld[4] + am[7]
    return (
        pose[0],
        pose[1],
        pose[4],
        fx + am[0],
        fy + am[1],
        fz + am[2],
        mx + am[3],
        my + am[4],
        mz + am[5],
        ld[0],
        ld[1],
        ld[2],
        am[6],
        power,
    )


@kernel_inline
def fin_total(P, G, E, lane, phase, seg, sigma, u, v, r):
    """Kinematics and loads of one fin at one instant (see :func:`fin_finish`)."""
    pose = fin_pose(P, G, lane, phase, seg, sigma, u, v, r)
    return fin_finish(P, lane, sigma, pose, fin_loads(P, E, lane, pose))


# ------------------------------------------------------------------------------------------
# Body (eqs 2-4, 8-9) and the IMU
# ------------------------------------------------------------------------------------------
@kernel_inline
def body_rates(P, lane, X, Y, N, u, v, r, psi):
    """Planar Newton-Euler with added mass (eqs 2-4), optional drag and Munk moment, and the
    kinematics of eqs 8-9 written for velocities: returns (du, dv, dr, dx, dy, dpsi)."""
    xd = -P[at(DRAG_X, lane)] * u * np.abs(u)
    yd = -P[at(DRAG_Y, lane)] * v * np.abs(v)
    nd = -P[at(DRAG_N, lane)] * r * np.abs(r)
    mx = P[at(MX, lane)]
    my = P[at(MY, lane)]
    du = (X + xd + my * v * r) / mx
    dv = (Y + yd - mx * u * r) / my
    dr = (N + nd - P[at(MUNK, lane)] * (P[at(MAY_ADDED, lane)] - P[at(MAX_ADDED, lane)]) * u * v) / P[at(IZ, lane)]
    sp, cp = sincos(psi)
    return du, dv, dr, u * cp - v * sp, u * sp + v * cp, r


@kernel_inline
def imu(P, lane, du, dv, dr, u, v, r):
    """What the accelerometer (specific force, z up: +g when level) and gyro read, body axes."""
    xi = P[at(IMU_X, lane)]
    yi = P[at(IMU_Y, lane)]
    fx = du - v * r - dr * yi - r * r * xi
    fy = dv + u * r + dr * xi - r * r * yi
    fz = P[at(GRAVITY, lane)] + 0.0 * u
    return fx, fy, fz, 0.0 * r, 0.0 * r, r


@kernel_inline
def sample_row(P, lane, t, phase, u, v, r, x, y, psi, lf, rf):
    """Every output channel (``model._layout.OUT_NAMES``) from both fins' totals."""
    X = lf[3] + rf[3]
    Y = lf[4] + rf[4]
    Z = lf[5] + rf[5]
    K = lf[6] + rf[6]
    M = lf[7] + rf[7]
    N = lf[8] + rf[8]
    d = body_rates(P, lane, X, Y, N, u, v, r, psi)
    a = imu(P, lane, d[0], d[1], d[2], u, v, r)
    t_ = t + 0.0 * u
    return (
        t_,
        phase + 0.0 * u,
        lf[1],
        -rf[1],
        -lf[2],
        -rf[2],
        lf[0],
        lf[1],
        lf[2],
        rf[0],
        rf[1],
        rf[2],
        X,
        Y,
        Z,
        K,
        M,
        N,
        lf[9],
        lf[10],
        lf[11],
        lf[12],
        rf[9],
        rf[10],
        rf[11],
        rf[12],
        d[0],
        d[1],
        d[2],
        X / P[at(MASS, lane)],
        u,
        v,
        r,
        x,
        y,
        psi,
        a[0],
        a[1],
        a[2],
        a[3],
        a[4],
        a[5],
        lf[3],
        lf[4],
        rf[3],
        rf[4],
        lf[13] + rf[13],
    )


@kernel
def sample(P, G, E, lane, t, phase, u, v, r, x, y, psi):
    """Every output channel at one instant, as a tuple (one member, its elements one by one)."""
    seg = segment_of(G, lane, phase)
    lf = fin_total(P, G, E, lane, phase, seg, 1.0, u, v, r)
    rf = fin_total(P, G, E, lane, phase, seg, -1.0, u, v, r)
    return sample_row(P, lane, t, phase, u, v, r, x, y, psi, lf, rf)


# ------------------------------------------------------------------------------------------
# One member, its state in registers: the live stepper, a single trajectory, a schedule
# ------------------------------------------------------------------------------------------
@kernel_inline
def rates(P, G, E, lane, phase, seg, u, v, r, psi):
    """The state's rates (du, dv, dr, dx, dy, dpsi), the force X and the fins' power."""
    lf = fin_total(P, G, E, lane, phase, seg, 1.0, u, v, r)
    rf = fin_total(P, G, E, lane, phase, seg, -1.0, u, v, r)
    X = lf[3] + rf[3]
    d = body_rates(P, lane, X, lf[4] + rf[4], lf[8] + rf[8], u, v, r, psi)
    return d[0], d[1], d[2], d[3], d[4], d[5], X, lf[13] + rf[13]


@kernel
def rk_step_one(P, G, E, method, lane, seg, phase, h, u, v, r, x, y, psi):
    """One step of length h inside segment ``seg``: the new state, then the force X and
    du/dt at the step's start and the fins' mean power over it (see :func:`rk_step`)."""
    f = G[at(FREQ, lane)]
    k1 = rates(P, G, E, lane, phase, seg, u, v, r, psi)
    if method == 0:
        return (
            u + h * k1[0],
            v + h * k1[1],
            r + h * k1[2],
            x + h * k1[3],
            y + h * k1[4],
            psi + h * k1[5],
            k1[6],
            k1[0],
            k1[7],
        )
    if method == 1:  # Heun: the second stage at the step's end
        k2 = rates(P, G, E, lane, phase + h * f, seg, u + h * k1[0], v + h * k1[1], r + h * k1[2], psi + h * k1[5])
        hh = 0.5 * h
        return (
            u + hh * (k1[0] + k2[0]),
            v + hh * (k1[1] + k2[1]),
            r + hh * (k1[2] + k2[2]),
            x + hh * (k1[3] + k2[3]),
            y + hh * (k1[4] + k2[4]),
            psi + hh * (k1[5] + k2[5]),
            k1[6],
            k1[0],
            0.5 * (k1[7] + k2[7]),
        )
    hh = 0.5 * h
    k2 = rates(P, G, E, lane, phase + hh * f, seg, u + hh * k1[0], v + hh * k1[1], r + hh * k1[2], psi + hh * k1[5])
    k3 = rates(P, G, E, lane, phase + hh * f, seg, u + hh * k2[0], v + hh * k2[1], r + hh * k2[2], psi + hh * k2[5])
    k4 = rates(P, G, E, lane, phase + h * f, seg, u + h * k3[0], v + h * k3[1], r + h * k3[2], psi + h * k3[5])
    s6 = h / 6.0
    return (
        u + s6 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
        v + s6 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
        r + s6 * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]),
        x + s6 * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3]),
        y + s6 * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4]),
        psi + s6 * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5]),
        k1[6],
        k1[0],
        quadrature(method, k1[7], k2[7], k3[7], k4[7]),
    )


@kernel
def advance_one(P, G, E, method, lane, phase, duration, n_steps, u, v, r, x, y, psi, acc):
    """One member by ``duration`` in ``n_steps`` equal steps, each split at the phase
    boundaries (the same sub-steps, in the same order, as :func:`advance` in lanes).
    Returns (phase, u, v, r, x, y, psi)."""
    h = duration / n_steps
    for _ in range(n_steps):
        h_left = h + 0.0 * u
        guard = 0
        while any_pending(h_left > 0.0) and guard < 64:
            seg, end, hs, reach = plan(G, lane, phase, h_left)
            s = rk_step_one(P, G, E, method, lane, seg, phase, hs, u, v, r, x, y, psi)
            phase = accumulate(G, lane, acc, phase, seg, end, hs, reach, u, v, r, s[0], s[1], s[2], s[6], s[7], s[8])
            h_left = h_left - hs
            u, v, r, x, y, psi = s[0], s[1], s[2], s[3], s[4], s[5]
            guard += 1
    return phase, u, v, r, x, y, psi


# ------------------------------------------------------------------------------------------
# A block of members in lanes: rates, a Runge-Kutta step, sub-steps split at the boundaries
#
# The block's scratch is one array of rows, Z (model._layout, "Z_*"). Every access names its
# row by a constant, so the compiler can prove that the lanes of a loop never touch the same
# element and runs them in SIMD; a stage's input and output therefore go through fixed rows
# (Z_TMP in, Z_RATE out) and are copied to and from the stage's own.
# ------------------------------------------------------------------------------------------
@kernel_inline
def put_pose(Z, row, lane, pose):
    """Store a pose (each value by name: a loop over a tuple would not vectorise)."""
    Z[at(row, lane)] = pose[0]
    Z[at(row + 1, lane)] = pose[1]
    Z[at(row + 2, lane)] = pose[2]
    Z[at(row + 3, lane)] = pose[3]
    Z[at(row + 4, lane)] = pose[4]
    Z[at(row + 5, lane)] = pose[5]
    Z[at(row + 6, lane)] = pose[6]
    Z[at(row + 7, lane)] = pose[7]
    Z[at(row + 8, lane)] = pose[8]
    Z[at(row + 9, lane)] = pose[9]
    Z[at(row + 10, lane)] = pose[10]
    Z[at(row + 11, lane)] = pose[11]
    Z[at(row + 12, lane)] = pose[12]
    Z[at(row + 13, lane)] = pose[13]
    Z[at(row + 14, lane)] = pose[14]
    Z[at(row + 15, lane)] = pose[15]
    Z[at(row + 16, lane)] = pose[16]
    Z[at(row + 17, lane)] = pose[17]
    Z[at(row + 18, lane)] = pose[18]
    Z[at(row + 19, lane)] = pose[19]
    Z[at(row + 20, lane)] = pose[20]
    Z[at(row + 21, lane)] = pose[21]
    Z[at(row + 22, lane)] = pose[22]
    Z[at(row + 23, lane)] = pose[23]
    Z[at(row + 24, lane)] = pose[24]
    Z[at(row + 25, lane)] = pose[25]
    Z[at(row + 26, lane)] = pose[26]
    Z[at(row + 27, lane)] = pose[27]


@kernel_inline
def get_pose(Z, row, lane):
    return (
        Z[at(row, lane)],
        Z[at(row + 1, lane)],
        Z[at(row + 2, lane)],
        Z[at(row + 3, lane)],
        Z[at(row + 4, lane)],
        Z[at(row + 5, lane)],
        Z[at(row + 6, lane)],
        Z[at(row + 7, lane)],
        Z[at(row + 8, lane)],
        Z[at(row + 9, lane)],
        Z[at(row + 10, lane)],
        Z[at(row + 11, lane)],
        Z[at(row + 12, lane)],
        Z[at(row + 13, lane)],
        Z[at(row + 14, lane)],
        Z[at(row + 15, lane)],
        Z[at(row + 16, lane)],
        Z[at(row + 17, lane)],
        Z[at(row + 18, lane)],
        Z[at(row + 19, lane)],
        Z[at(row + 20, lane)],
        Z[at(row + 21, lane)],
        Z[at(row + 22, lane)],
        Z[at(row + 23, lane)],
        Z[at(row + 24, lane)],
        Z[at(row + 25, lane)],
        Z[at(row + 26, lane)],
        Z[at(row + 27, lane)],
    )


@kernel_inline
def get_loads(Z, row, lane):
    return (Z[at(row, lane)], Z[at(row + 1, lane)], Z[at(row + 2, lane)], Z[at(row + 3, lane)], Z[at(row + 4, lane)])


@kernel_inline
def element_of(P, E, Z, pose, k, lane):
    """:func:`element_loads` of element ``k`` of the fin whose pose is in rows ``pose``.."""
    return element_loads(
        P,
        lane,
        Z[at(pose + 22, lane)],
        Z[at(pose + 23, lane)],
        Z[at(pose + 24, lane)],
        Z[at(pose + 25, lane)],
        Z[at(pose + 26, lane)],
        Z[at(pose + 27, lane)],
        E[at(4 * k, lane)],
        E[at(4 * k + 1, lane)],
        E[at(4 * k + 2, lane)],
        E[at(4 * k + 3, lane)],
        Z[at(pose + 6, lane)],
    )


@kernel
def lane_loads(P, E, n, Z):
    """Rows Z_LOADS_L.. and Z_LOADS_R.. = :func:`fin_loads` of both fins' poses, every lane:
    the element loop outside, the lanes inside (in SIMD)."""
    for lane in lanes(n):
        zero = 0.0 * Z[at(Z_POSE_L, lane)]
        for j in range(N_LOADS):
            Z[at(Z_LOADS_L + j, lane)] = zero
            Z[at(Z_LOADS_R + j, lane)] = zero
    for k in range(n_rows(E) // 4):
        for lane in lanes(n):
            e = element_of(P, E, Z, Z_POSE_L, k, lane)
            Z[at(Z_LOADS_L, lane)] += e[0]
            Z[at(Z_LOADS_L + 1, lane)] += e[1]
            Z[at(Z_LOADS_L + 2, lane)] += e[2]
            Z[at(Z_LOADS_L + 3, lane)] += e[3]
            Z[at(Z_LOADS_L + 4, lane)] += e[4]
            e = element_of(P, E, Z, Z_POSE_R, k, lane)
            Z[at(Z_LOADS_R, lane)] += e[0]
            Z[at(Z_LOADS_R + 1, lane)] += e[1]
            Z[at(Z_LOADS_R + 2, lane)] += e[2]
            Z[at(Z_LOADS_R + 3, lane)] += e[3]
            Z[at(Z_LOADS_R + 4, lane)] += e[4]


@kernel_inline
def put_velocity(Z, row, lane, u, v, r):
    """Rows 22.. of the pose in rows ``row``.. (the element velocity's projections) from its
    rows 0..21 (the fin's kinematics and frame, which depend on the time only) and the body
    state (u, v, r)."""
    a = element_velocity(
        Z[at(row + 11, lane)],
        Z[at(row + 12, lane)],
        Z[at(row + 13, lane)],
        Z[at(row + 20, lane)],
        Z[at(row + 21, lane)],
        Z[at(row + 2, lane)],
        Z[at(row + 7, lane)],
        Z[at(row + 8, lane)],
        u,
        v,
        r,
    )
    w = projections(
        a[0],
        a[1],
        a[2],
        a[3],
        a[4],
        a[5],
        Z[at(row + 11, lane)],
        Z[at(row + 12, lane)],
        Z[at(row + 13, lane)],
        Z[at(row + 14, lane)],
        Z[at(row + 15, lane)],
        Z[at(row + 16, lane)],
        Z[at(row + 17, lane)],
        Z[at(row + 18, lane)],
        Z[at(row + 19, lane)],
    )
    Z[at(row + 22, lane)] = w[0]
    Z[at(row + 23, lane)] = w[1]
    Z[at(row + 24, lane)] = w[2]
    Z[at(row + 25, lane)] = w[3]
    Z[at(row + 26, lane)] = w[4]
    Z[at(row + 27, lane)] = w[5]


@kernel
def lane_poses(P, G, E, n, Z, kinematics):
    """Both fins' poses (rows Z_POSE_L.., Z_POSE_R..) and summed element loads (Z_LOADS_L..,
    Z_LOADS_R..) at phase Z_EVAL in segment Z_SEG, body state rows Z_TMP.., every lane.
    ``kinematics`` False: the poses' rows 0..21 (which depend on the time only) hold that
    phase's already, and only the state's part is made again."""
    for lane in lanes(n):
        u = Z[at(Z_TMP, lane)]
        v = Z[at(Z_TMP + 1, lane)]
        r = Z[at(Z_TMP + 2, lane)]
        if kinematics:
            ph = Z[at(Z_EVAL, lane)]
            seg = Z[at(Z_SEG, lane)]
            put_pose(Z, Z_POSE_L, lane, fin_pose(P, G, lane, ph, seg, 1.0, u, v, r))
            put_pose(Z, Z_POSE_R, lane, fin_pose(P, G, lane, ph, seg, -1.0, u, v, r))
        else:
            put_velocity(Z, Z_POSE_L, lane, u, v, r)
            put_velocity(Z, Z_POSE_R, lane, u, v, r)
    lane_loads(P, E, n, Z)


@kernel
def lane_rates(P, G, E, n, Z, known):
    """Rows Z_RATE.. (N_RATE) = the rates of the body state in rows Z_TMP.. (u v r x y psi) at
    phase Z_EVAL in segment Z_SEG, then the force X and the fins' power, every lane. What Z
    holds already (``known``): KNOWN_NOTHING; KNOWN_KINEMATICS, the poses' time-only rows of
    that phase (the last stage of the step before ended there); KNOWN_ALL, the poses and loads
    of that phase and state (:func:`write_samples` made them), which are not made again."""
    if known != KNOWN_ALL:
        lane_poses(P, G, E, n, Z, known == KNOWN_NOTHING)
    for lane in lanes(n):
        u = Z[at(Z_TMP, lane)]
        v = Z[at(Z_TMP + 1, lane)]
        r = Z[at(Z_TMP + 2, lane)]
        psi = Z[at(Z_TMP + 5, lane)]
        lf = fin_finish(P, lane, 1.0, get_pose(Z, Z_POSE_L, lane), get_loads(Z, Z_LOADS_L, lane))
        rf = fin_finish(P, lane, -1.0, get_pose(Z, Z_POSE_R, lane), get_loads(Z, Z_LOADS_R, lane))
        X = lf[3] + rf[3]
        d = body_rates(P, lane, X, lf[4] + rf[4], lf[8] + rf[8], u, v, r, psi)
        Z[at(Z_RATE, lane)] = d[0]
        Z[at(Z_RATE + 1, lane)] = d[1]
        Z[at(Z_RATE + 2, lane)] = d[2]
        Z[at(Z_RATE + 3, lane)] = d[3]
        Z[at(Z_RATE + 4, lane)] = d[4]
        Z[at(Z_RATE + 5, lane)] = d[5]
        Z[at(Z_RATE + 6, lane)] = X
        Z[at(Z_RATE + 7, lane)] = lf[13] + rf[13]


@kernel_inline
def stage(P, G, E, n, Z, k_row, frac, into, known):
    """One Runge-Kutta stage: the state Z_TMP = state + frac h k (rows ``k_row``) at phase
    Z_EVAL = phase + frac h f, and its rates copied to rows ``into`` (``known``: see
    :func:`lane_rates`)."""
    for lane in lanes(n):
        Z[at(Z_EVAL, lane)] = Z[at(Z_PHASE, lane)] + frac * Z[at(Z_H, lane)] * G[at(FREQ, lane)]
    for i in range(6):  # the lanes innermost, as everywhere: a loop the compiler runs in SIMD
        for lane in lanes(n):
            Z[at(Z_TMP + i, lane)] = Z[at(Z_STATE + i, lane)] + frac * Z[at(Z_H, lane)] * Z[at(k_row + i, lane)]
    lane_rates(P, G, E, n, Z, known)
    for i in range(N_RATE):
        for lane in lanes(n):
            Z[at(into + i, lane)] = Z[at(Z_RATE + i, lane)]


@kernel
def rk_step(P, G, E, method, n, Z, primed):
    """One step of length Z_H (per lane) that stays inside segment Z_SEG, from rows Z_STATE to
    rows Z_NEW; the rates of each stage stay in Z_K1.. (the force X and du/dt at the step's
    start are Z_K1's). method 0: explicit Euler; 1: Heun's (RK2, the explicit trapezoid); 2:
    classic RK4. ``primed``: the poses and loads of the step's start are in Z already.

    Heun's and RK4's last stage is at the step's end, where the next step starts: unless a
    lane's step ended on its segment's end (the next runs by another law), the fins' kinematics
    made for that stage (every pose row but the velocity's) are the next first stage's, and
    row Z_KIN says so (:func:`substep` judges it on the phase and segment the lane is at);
    when it says so for every lane of the block, the first stage makes only the rest."""
    known = KNOWN_ALL if primed else KNOWN_NOTHING
    if not primed:
        stale = False
        for lane in lanes(n):
            stale = stale | (Z[at(Z_KIN, lane)] < 0.5)
        if not any_pending(stale):
            known = KNOWN_KINEMATICS
    stage(P, G, E, n, Z, Z_K1, 0.0, Z_K1, known)
    if method == 0:
        for i in range(6):
            for lane in lanes(n):
                Z[at(Z_NEW + i, lane)] = Z[at(Z_STATE + i, lane)] + Z[at(Z_H, lane)] * Z[at(Z_K1 + i, lane)]
        return
    if method == 1:  # Heun: the second stage at the step's end
        stage(P, G, E, n, Z, Z_K1, 1.0, Z_K2, KNOWN_NOTHING)
        for i in range(6):
            for lane in lanes(n):
                Z[at(Z_NEW + i, lane)] = Z[at(Z_STATE + i, lane)] + 0.5 * Z[at(Z_H, lane)] * (
                    Z[at(Z_K1 + i, lane)] + Z[at(Z_K2 + i, lane)]
                )
        return
    stage(P, G, E, n, Z, Z_K1, 0.5, Z_K2, KNOWN_NOTHING)
    stage(P, G, E, n, Z, Z_K2, 0.5, Z_K3, KNOWN_NOTHING)
    stage(P, G, E, n, Z, Z_K3, 1.0, Z_K4, KNOWN_NOTHING)
    for i in range(6):
        for lane in lanes(n):
            Z[at(Z_NEW + i, lane)] = Z[at(Z_STATE + i, lane)] + Z[at(Z_H, lane)] / 6.0 * (
                Z[at(Z_K1 + i, lane)]
                + 2.0 * Z[at(Z_K2 + i, lane)]
                + 2.0 * Z[at(Z_K3 + i, lane)]
                + Z[at(Z_K4 + i, lane)]
            )


@kernel_inline
def plan(G, lane, phase, h_left):
    """The next sub-step from ``phase`` with ``h_left`` of the step to go: it stops at the
    segment's end if that comes first. Returns (segment, its end, the sub-step's length,
    whether it reaches the end)."""
    seg = segment_of(G, lane, phase)
    start, end = segment_bounds(G, lane, seg)
    row = G[at(MODE, lane)] < 0.5
    t_to_end = select(row, (end - phase) / G[at(FREQ, lane)], h_left)
    # A boundary within BOUNDARY_TOL_S of the step's end counts as reached, so that rounding
    # in the accumulated phase never leaves a sliver of a segment (or a cycle unfinished).
    reach = row & (t_to_end <= h_left + BOUNDARY_TOL_S)
    return seg, end, select(t_to_end < h_left, t_to_end, h_left), reach


@kernel_inline
def accumulate(G, lane, acc, phase, seg, end, h, reach, u0, v0, r0, u1, v1, r1, x0, du0, power):
    """Book a sub-step of length ``h`` from ``phase`` (state (u0, v0, r0) to (u1, v1, r1), the
    force X and du/dt ``x0``, ``du0`` at its start, the fins' mean power over it) into ``acc``
    (the SUM_* slots): peak thrust and peak du/dt at every sub-step start and, per complete
    cycle, the means of speed, u, r and power (the trapezoid for the state; the power comes
    with the method's own weights). Returns the phase at the sub-step's end."""
    row = G[at(MODE, lane)] < 0.5
    new_phase = select(reach, end, phase + h * G[at(FREQ, lane)])
    wrapped = new_phase >= 1.0
    new_phase = select(wrapped, new_phase - 1.0, new_phase)
    started = reach & (seg < 0.0)  # the lag is over: the gait's first cycle begins now
    acc[at(SUM_PEAK_THRUST, lane)] = select(x0 > acc[at(SUM_PEAK_THRUST, lane)], x0, acc[at(SUM_PEAK_THRUST, lane)])
    acc[at(SUM_PEAK_ACCEL, lane)] = select(du0 > acc[at(SUM_PEAK_ACCEL, lane)], du0, acc[at(SUM_PEAK_ACCEL, lane)])
    dist = acc[at(SUM_CYCLE_DIST, lane)] + 0.5 * h * (np.sqrt(u0 * u0 + v0 * v0) + np.sqrt(u1 * u1 + v1 * v1))
    time = acc[at(SUM_CYCLE_TIME, lane)] + h
    along = acc[at(SUM_CYCLE_U, lane)] + 0.5 * h * (u0 + u1)
    turn = acc[at(SUM_CYCLE_R, lane)] + 0.5 * h * (r0 + r1)
    energy = acc[at(SUM_CYCLE_E, lane)] + h * power
    total = acc[at(SUM_TIME, lane)] + h
    done = wrapped & row & (time > 0.0)
    safe_time = select(time > 0.0, time, 1.0)
    acc[at(SUM_PREV_MEAN, lane)] = select(done, acc[at(SUM_LAST_MEAN, lane)], acc[at(SUM_PREV_MEAN, lane)])
    acc[at(SUM_LAST_MEAN, lane)] = select(done, dist / safe_time, acc[at(SUM_LAST_MEAN, lane)])
    acc[at(SUM_LAST_U, lane)] = select(done, along / safe_time, acc[at(SUM_LAST_U, lane)])
    acc[at(SUM_LAST_R, lane)] = select(done, turn / safe_time, acc[at(SUM_LAST_R, lane)])
    acc[at(SUM_LAST_POWER, lane)] = select(done, energy / safe_time, acc[at(SUM_LAST_POWER, lane)])
    acc[at(SUM_LAST_END, lane)] = select(done, total, acc[at(SUM_LAST_END, lane)])
    acc[at(SUM_CYCLES, lane)] = acc[at(SUM_CYCLES, lane)] + select(done, 1.0, 0.0)
    acc[at(SUM_EDGE_U, lane)] = select(done, u1, acc[at(SUM_EDGE_U, lane)])
    acc[at(SUM_EDGE_V, lane)] = select(done, v1, acc[at(SUM_EDGE_V, lane)])
    acc[at(SUM_EDGE_R, lane)] = select(done, r1, acc[at(SUM_EDGE_R, lane)])
    restart = done | started
    acc[at(SUM_CYCLE_DIST, lane)] = select(restart, 0.0, dist)
    acc[at(SUM_CYCLE_TIME, lane)] = select(restart, 0.0, time)
    acc[at(SUM_CYCLE_U, lane)] = select(restart, 0.0, along)
    acc[at(SUM_CYCLE_R, lane)] = select(restart, 0.0, turn)
    acc[at(SUM_CYCLE_E, lane)] = select(restart, 0.0, energy)
    acc[at(SUM_TIME, lane)] = total
    return new_phase


@kernel_inline
def quadrature(method, p1, p2, p3, p4):
    """The fins' mean power over a step, with the weights of the step's own method."""
    return select(method == 0, p1, select(method == 1, 0.5 * (p1 + p2), (p1 + 2.0 * p2 + 2.0 * p3 + p4) / 6.0))


@kernel
def substep(P, G, E, method, n, Z, acc, primed):
    """Advance every lane by up to its Z_LEFT, stopping at its next phase boundary if that comes
    first (a lane with nothing left steps by 0), booking each sub-step in ``acc`` (``primed``:
    see :func:`rk_step`)."""
    for lane in lanes(n):
        pl = plan(G, lane, Z[at(Z_PHASE, lane)], Z[at(Z_LEFT, lane)])
        Z[at(Z_SEG, lane)] = pl[0]
        Z[at(Z_END, lane)] = pl[1]
        Z[at(Z_H, lane)] = pl[2]
        Z[at(Z_REACH, lane)] = select(pl[3], 1.0, 0.0)
    rk_step(P, G, E, method, n, Z, primed)
    for lane in lanes(n):
        h = Z[at(Z_H, lane)]
        power = quadrature(
            method, Z[at(Z_K1 + 7, lane)], Z[at(Z_K2 + 7, lane)], Z[at(Z_K3 + 7, lane)], Z[at(Z_K4 + 7, lane)]
        )
        Z[at(Z_PHASE, lane)] = accumulate(
            G,
            lane,
            acc,
            Z[at(Z_PHASE, lane)],
            Z[at(Z_SEG, lane)],
            Z[at(Z_END, lane)],
            h,
            Z[at(Z_REACH, lane)] > 0.5,
            Z[at(Z_STATE, lane)],
            Z[at(Z_STATE + 1, lane)],
            Z[at(Z_STATE + 2, lane)],
            Z[at(Z_NEW, lane)],
            Z[at(Z_NEW + 1, lane)],
            Z[at(Z_NEW + 2, lane)],
            Z[at(Z_K1 + 6, lane)],
            Z[at(Z_K1, lane)],
            power,
        )
        Z[at(Z_LEFT, lane)] = Z[at(Z_LEFT, lane)] - h
        # the last stage's kinematics are the next first stage's if it ran at the phase the
        # lane is at now, in the segment it is in (not so after a boundary, nor after Euler)
        new_phase = Z[at(Z_PHASE, lane)]
        same = (Z[at(Z_EVAL, lane)] == new_phase) & (segment_of(G, lane, new_phase) == Z[at(Z_SEG, lane)])
        Z[at(Z_KIN, lane)] = select((method > 0) & same, 1.0, 0.0)
    for i in range(6):
        for lane in lanes(n):
            Z[at(Z_STATE + i, lane)] = Z[at(Z_NEW + i, lane)]


@kernel
def finish_step(P, G, E, method, n, Z, acc, primed):
    """Advance every lane by its Z_LEFT, in sub-steps split at the phase boundaries of its own
    gait (``primed``: see :func:`rk_step`)."""
    guard = 0
    pending = True
    while pending and guard < 64:
        substep(P, G, E, method, n, Z, acc, primed and guard == 0)
        guard += 1
        flag = False
        for lane in lanes(n):
            flag = flag | (Z[at(Z_LEFT, lane)] > 0.0)
        pending = any_pending(flag)


@kernel
def advance(P, G, E, method, n, Z, acc, duration, n_steps, primed):
    """Advance every lane by ``duration`` in ``n_steps`` equal steps, each split at the phase
    boundaries of its own gait (``primed``: the first step's start was just sampled, and its
    poses and loads are in Z)."""
    h = duration / n_steps
    for i in range(n_steps):
        for lane in lanes(n):
            Z[at(Z_LEFT, lane)] = h + 0.0 * Z[at(Z_PHASE, lane)]
        finish_step(P, G, E, method, n, Z, acc, primed and i == 0)


@kernel
def advance_own(P, G, E, method, n, Z, acc):
    """Advance every lane by one step of its own length (row Z_STEADY + 9)."""
    for lane in lanes(n):
        Z[at(Z_LEFT, lane)] = Z[at(Z_STEADY + 9, lane)]
    finish_step(P, G, E, method, n, Z, acc, False)


# ------------------------------------------------------------------------------------------
# Drivers: trajectories of a batch (blocks of lanes, in parallel over the blocks)
# ------------------------------------------------------------------------------------------
@kernel
def load_state(n, Z, state, phase0, base):
    for lane in lanes(n):
        b = member(base, lane)
        for i in range(6):
            Z[at(Z_STATE + i, lane)] = state[b, i]
        Z[at(Z_PHASE, lane)] = phase0[b]


@kernel
def store_state(n, Z, state, phase0, base):
    for lane in lanes(n):
        b = member(base, lane)
        for i in range(6):
            state[b, i] = Z[at(Z_STATE + i, lane)]
        phase0[b] = Z[at(Z_PHASE, lane)]


@kernel
def write_samples(P, G, E, n, Z, t, out, base, k):
    """Sample ``k`` of every lane into ``out[b, k]``: the poses and element loads in lanes (as
    a stage does), then each lane's channels (:func:`sample_row`). They are the poses and
    loads the next step's first stage needs, so :func:`run_block` starts it ``primed``."""
    for lane in lanes(n):
        phase = Z[at(Z_PHASE, lane)]
        Z[at(Z_EVAL, lane)] = phase
        Z[at(Z_SEG, lane)] = segment_of(G, lane, phase)
        for i in range(6):
            Z[at(Z_TMP + i, lane)] = Z[at(Z_STATE + i, lane)]
    lane_poses(P, G, E, n, Z, True)
    for lane in lanes(n):
        lf = fin_finish(P, lane, 1.0, get_pose(Z, Z_POSE_L, lane), get_loads(Z, Z_LOADS_L, lane))
        rf = fin_finish(P, lane, -1.0, get_pose(Z, Z_POSE_R, lane), get_loads(Z, Z_LOADS_R, lane))
        row = sample_row(
            P,
            lane,
            t,
            Z[at(Z_PHASE, lane)],
            Z[at(Z_STATE, lane)],
            Z[at(Z_STATE + 1, lane)],
            Z[at(Z_STATE + 2, lane)],
            Z[at(Z_STATE + 3, lane)],
            Z[at(Z_STATE + 4, lane)],
            Z[at(Z_STATE + 5, lane)],
            lf,
            rf,
        )
        b = member(base, lane)
        for i in range(N_OUT):
            out[b, k, i] = row[i]


@kernel
def advance_single(P, G, E, method, Z, acc, duration, n_steps):
    """:func:`advance_one` for a block of one member, its state in Z's rows."""
    for lane in lanes(1):
        s = advance_one(
            P,
            G,
            E,
            method,
            lane,
            Z[at(Z_PHASE, lane)],
            duration,
            n_steps,
            Z[at(Z_STATE, lane)],
            Z[at(Z_STATE + 1, lane)],
            Z[at(Z_STATE + 2, lane)],
            Z[at(Z_STATE + 3, lane)],
            Z[at(Z_STATE + 4, lane)],
            Z[at(Z_STATE + 5, lane)],
            acc,
        )
        Z[at(Z_PHASE, lane)] = s[0]
        for i in range(6):
            Z[at(Z_STATE + i, lane)] = s[i + 1]


@kernel
def run_block(P, G, E, method, n, Z, acc, state, phase0, base, t0, dt, n_steps, every, out):
    """Integrate the ``n`` members of one block (members ``base``.. of ``state``, ``phase0``
    and ``out``) for ``n_steps`` of ``dt`` from time ``t0``, writing a sample every ``every``
    steps (the first at ``t0``). A block of one runs in registers, more in lanes."""
    load_state(n, Z, state, phase0, base)
    write_samples(P, G, E, n, Z, t0, out, base, 0)
    for k in range(1, n_steps // every + 1):
        if n == 1:
            advance_single(P, G, E, method, Z, acc, dt * every, every)
        else:
            advance(P, G, E, method, n, Z, acc, dt * every, every, True)  # the sample's poses start it
        write_samples(P, G, E, n, Z, t0 + k * every * dt, out, base, k)
    store_state(n, Z, state, phase0, base)


@kernel_inline
def new_scratch():
    return np.zeros(N_Z * LANES)


@kernel_parallel
def run_batch(P, G, E, method, counts, per_block, state, phase0, t0, dt, n_steps, every, out, acc):
    """Every block of the batch (``P[blk]``, ...: one block each), in parallel over the blocks."""
    for blk in prange(P.shape[0]):
        run_block(
            P[blk],
            G[blk],
            E[blk],
            method,
            counts[blk],
            new_scratch(),
            acc[blk],
            state,
            phase0,
            blk * per_block,
            t0,
            dt,
            n_steps,
            every,
            out,
        )


# ------------------------------------------------------------------------------------------
# Drivers: a recorded schedule of commands, replayed for many parameter sets (calibration)
# ------------------------------------------------------------------------------------------
@kernel
def run_schedule_member(b, P, G, E, method, t_switch, times, state, dt, out, acc):
    """Member ``b`` (lane 0 of its block) through a schedule: motion ``G[j]`` is commanded at
    robot time ``t_switch[j]`` and the fins begin it the member's lag later (a gait at phase 0);
    the IMU and the speed are sampled at every ``times[i]``. ``out[b, i]``: accel x, accel y,
    yaw rate, speed. Steps are split exactly at every switch, so the result is smooth in the
    lag."""
    Pb = P[b]
    Eb = E[b]
    accb = acc[b]
    lag = Pb[at(LAG, 0)]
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
                m = int(math.ceil((ts - t) / dt - 1e-9))
                phase, u, v, r, x, y, psi = advance_one(
                    Pb, G[j], Eb, method, 0, phase, ts - t, max(m, 1), u, v, r, x, y, psi, accb
                )
                t = ts
                phase = 0.0
            else:  # began before the first sample: where its cycle is now
                phase = ((t - ts) * G[j + 1][at(FREQ, 0)]) % 1.0
            j += 1
        if ti > t:
            m = int(math.ceil((ti - t) / dt - 1e-9))
            phase, u, v, r, x, y, psi = advance_one(
                Pb, G[j], Eb, method, 0, phase, ti - t, max(m, 1), u, v, r, x, y, psi, accb
            )
            t = ti
        row = sample(Pb, G[j], Eb, 0, t, phase, u, v, r, x, y, psi)
        out[b, i, 0] = row[O_IMU_AX]
        out[b, i, 1] = row[O_IMU_AY]
        out[b, i, 2] = row[O_IMU_GZ]
        out[b, i, 3] = math.sqrt(u * u + v * v)


@kernel_parallel
def run_schedule(P, G, E, method, t_switch, times, state, dt, out, acc):
    """Every member (one block each, lane 0) through the same schedule, in parallel."""
    for b in prange(P.shape[0]):
        run_schedule_member(b, P, G, E, method, t_switch, times, state, dt, out, acc)


# ------------------------------------------------------------------------------------------
# Drivers: each member to its periodic steady state (the gait lab)
# ------------------------------------------------------------------------------------------
@kernel_inline
def aitken(x0, x1, x2):
    """The correction Aitken's delta-squared adds to x2, the third of a sequence converging
    geometrically (x2 + d2 rho / (1 - rho), rho = d2 / d1), or 0 when the sequence does not
    look like one (it oscillates, stalls, or converges too slowly to extrapolate safely)."""
    d1 = x1 - x0
    d2 = x2 - x1
    rho = d2 / select(np.abs(d1) > 1e-15, d1, np.inf)
    return select((rho > 0.0) & (rho < 0.98), d2 * rho / (1.0 - rho), 0.0)


@kernel
def tick(n, Z, acc):
    """Count a step in every lane; whether any lane has a cycle end or its last step to look at
    (:func:`steady_check` is needed only then)."""
    flag = False
    for lane in lanes(n):
        steps = Z[at(Z_STEADY + 10, lane)] + 1.0
        Z[at(Z_STEADY + 10, lane)] = steps
        flag = flag | (acc[at(SUM_CYCLES, lane)] > Z[at(Z_STEADY, lane)]) | (steps >= Z[at(Z_STEADY + 11, lane)])
    return any_pending(flag)


@kernel
def steady_check(n, Z, acc, out, who, tol, min_cycles):
    """After a step, for every lane that has just completed a cycle: if the cycle's mean speed
    is within ``tol`` (relative) of its limit, and so are the sway and the yaw rate at the
    cycle's end (relative to the speed, and to the yaw rate or 0.01 rad/s), as their last
    changes tell (a change d shrinking
    by rho per cycle leaves d / (1 - rho) to go; rho from the state at the last three cycle
    ends; two cycles after the last extrapolation, at least ``min_cycles`` in all), the lane
    is steady. If not, it jumps to the limit of those three states (Steffensen's acceleration
    of the cycle map: the transient of a slow fish then takes a few cycles, not a hundred). A
    lane that is steady, or has run its steps, writes its metrics to ``out[who[lane]]``: the
    means of speed, u, r and the fins' power over its last cycle, 1.0 if steady, the time of
    that cycle's end, the cycles run, the last relative change and the state (u, v, r) at the
    cycle's end. Returns whether any lane is still running.

    Rows Z_STEADY..: cycles seen, done, cycles since the last jump, the state at the last
    cycle end (or where the jump landed) and at the one before (u v r, u v r), the lane's step
    (s), the steps run and the steps allowed."""
    flag = False
    for lane in lanes(n):
        final = Z[at(Z_STEADY + 10, lane)] >= Z[at(Z_STEADY + 11, lane)]
        cycles = acc[at(SUM_CYCLES, lane)]
        fresh = cycles > Z[at(Z_STEADY, lane)]
        done = Z[at(Z_STEADY + 1, lane)] > 0.5
        since = Z[at(Z_STEADY + 2, lane)] + select(fresh, 1.0, 0.0)
        eu = acc[at(SUM_EDGE_U, lane)]
        ev = acc[at(SUM_EDGE_V, lane)]
        er = acc[at(SUM_EDGE_R, lane)]
        h1u = Z[at(Z_STEADY + 3, lane)]
        h2u = Z[at(Z_STEADY + 6, lane)]
        # the rate at which the transient dies, cycle to cycle, from the state at three ends
        raw = (eu - h1u) / select(np.abs(h1u - h2u) > 1e-15, h1u - h2u, np.inf)
        rho = select(raw > 0.0, select(raw < 0.99, raw, 0.99), 0.0)
        last = acc[at(SUM_LAST_MEAN, lane)]
        scale = select(np.abs(last) > 1e-9, np.abs(last), 1e-9)
        # how far the mean still is from its limit, if its change goes on shrinking by rho; a
        # sequence that turned back (an extrapolation overshot) says nothing yet, unless it has
        # stopped moving altogether
        delta = np.abs(last - acc[at(SUM_PREV_MEAN, lane)])
        known = (raw > 0.0) | (delta < 0.01 * tol * scale)
        change = select((cycles >= 2.0) & (since >= 2.0) & known, delta / (1.0 - rho) / scale, np.inf)
        # the sway and the yaw rate at the cycle's end must have settled too: a turning fish
        # whose yaw rate still decays can have a speed that creeps for a hundred cycles (two
        # time scales), and its speed alone would look settled long before it is
        h1v = Z[at(Z_STEADY + 4, lane)]
        h1r = Z[at(Z_STEADY + 5, lane)]
        raw_v = (ev - h1v) / select(
            np.abs(h1v - Z[at(Z_STEADY + 7, lane)]) > 1e-15, h1v - Z[at(Z_STEADY + 7, lane)], np.inf
        )
        raw_r = (er - h1r) / select(
            np.abs(h1r - Z[at(Z_STEADY + 8, lane)]) > 1e-15, h1r - Z[at(Z_STEADY + 8, lane)], np.inf
        )
        rho_v = select(raw_v > 0.0, select(raw_v < 0.99, raw_v, 0.99), 0.0)
        rho_r = select(raw_r > 0.0, select(raw_r < 0.99, raw_r, 0.99), 0.0)
        scale_r = select(np.abs(er) > 0.01, np.abs(er), 0.01)
        side = np.abs(ev - h1v) / (1.0 - rho_v) / scale + np.abs(er - h1r) / (1.0 - rho_r) / scale_r
        steady = fresh & (cycles >= min_cycles) & (change < tol) & (side < tol)
        finish = select(done, False, steady | final)
        b = who[lane]
        out[b, 0] = select(finish, last, out[b, 0])
        out[b, 1] = select(finish, acc[at(SUM_LAST_U, lane)], out[b, 1])
        out[b, 2] = select(finish, acc[at(SUM_LAST_R, lane)], out[b, 2])
        out[b, 3] = select(finish, acc[at(SUM_LAST_POWER, lane)], out[b, 3])
        out[b, 4] = select(finish, select(steady, 1.0, 0.0), out[b, 4])
        out[b, 5] = select(finish, acc[at(SUM_LAST_END, lane)], out[b, 5])
        out[b, 6] = select(finish, cycles, out[b, 6])
        out[b, 7] = select(finish, change, out[b, 7])
        out[b, 8] = select(finish, eu, out[b, 8])
        out[b, 9] = select(finish, ev, out[b, 9])
        out[b, 10] = select(finish, er, out[b, 10])
        over = done | finish

        # jump only in the asymptotic regime, where u, v and r die at one rate (one slow mode):
        # with two modes still alive the extrapolation of each alone overshoots
        still_v = np.abs(ev - h1v) > 1e-9
        still_r = np.abs(er - h1r) > 1e-9
        one_mode = select(still_v, np.abs(raw_v - raw) < 0.05, True) & select(still_r, np.abs(raw_r - raw) < 0.05, True)
        jump = fresh & (since >= 2.0) & one_mode & select(over, False, True)
        du = select(jump, aitken(h2u, h1u, eu), 0.0)
        dv = select(jump, aitken(Z[at(Z_STEADY + 7, lane)], Z[at(Z_STEADY + 4, lane)], ev), 0.0)
        dr = select(jump, aitken(Z[at(Z_STEADY + 8, lane)], Z[at(Z_STEADY + 5, lane)], er), 0.0)
        Z[at(Z_STATE, lane)] = Z[at(Z_STATE, lane)] + du
        Z[at(Z_STATE + 1, lane)] = Z[at(Z_STATE + 1, lane)] + dv
        Z[at(Z_STATE + 2, lane)] = Z[at(Z_STATE + 2, lane)] + dr
        # the history: the two cycle ends before the next (after a jump: where it landed)
        Z[at(Z_STEADY + 6, lane)] = select(fresh, h1u, h2u)
        Z[at(Z_STEADY + 7, lane)] = select(fresh, Z[at(Z_STEADY + 4, lane)], Z[at(Z_STEADY + 7, lane)])
        Z[at(Z_STEADY + 8, lane)] = select(fresh, Z[at(Z_STEADY + 5, lane)], Z[at(Z_STEADY + 8, lane)])
        Z[at(Z_STEADY + 3, lane)] = select(fresh, eu + du, h1u)
        Z[at(Z_STEADY + 4, lane)] = select(fresh, ev + dv, Z[at(Z_STEADY + 4, lane)])
        Z[at(Z_STEADY + 5, lane)] = select(fresh, er + dr, Z[at(Z_STEADY + 5, lane)])
        Z[at(Z_STEADY + 2, lane)] = select(jump, 0.0, since)
        Z[at(Z_STEADY + 1, lane)] = select(over, 1.0, 0.0)
        Z[at(Z_STEADY, lane)] = cycles
        flag = flag | select(over, False, True)
    return any_pending(flag)


@kernel
def run_steady_block(P, G, E, method, n, Z, acc, state, phase0, limit, dt, tol, min_cycles, out):
    """Swim the ``n`` members of a block, member b in steps of ``dt[b]``, until each has reached
    its periodic steady state (:func:`steady_check`) or run its ``limit`` of steps; ``out[b]``
    gets each member's metrics (the form for numpy: every member in one block)."""
    load_state(n, Z, state, phase0, 0)
    who = np.arange(state.shape[0])
    for lane in lanes(n):
        Z[at(Z_STEADY + 9, lane)] = dt[who[lane]]
        Z[at(Z_STEADY + 11, lane)] = limit[who[lane]]
        for i in range(3):
            Z[at(Z_STEADY + 3 + i, lane)] = Z[at(Z_STATE + i, lane)]
    running = True
    while running:
        advance_own(P, G, E, method, n, Z, acc)
        if tick(n, Z, acc):
            running = steady_check(n, Z, acc, out, who, tol, min_cycles)


@kernel
def load_lane(Pb, Gb, Eb, accb, Z, who, lane, m, P, G, E, acc, state, phase0, limit, dt):
    """Put member ``m`` (rows of P, G, E, acc, state, phase0, its limit and step) into ``lane``
    of a block."""
    for s in range(P.shape[1]):
        Pb[at(s, lane)] = P[m, s]
    for s in range(G.shape[1]):
        Gb[at(s, lane)] = G[m, s]
    for s in range(E.shape[1]):
        Eb[at(s, lane)] = E[m, s]
    for s in range(acc.shape[1]):
        accb[at(s, lane)] = acc[m, s]
    for s in range(N_Z):
        Z[at(s, lane)] = 0.0
    for i in range(6):
        Z[at(Z_STATE + i, lane)] = state[m, i]
    Z[at(Z_PHASE, lane)] = phase0[m]
    for i in range(3):
        Z[at(Z_STEADY + 3 + i, lane)] = state[m, i]
    Z[at(Z_STEADY + 9, lane)] = dt[m]
    Z[at(Z_STEADY + 11, lane)] = limit[m]
    who[lane] = m


@kernel
def steady_queue(c, P, G, E, method, chunks, state, phase0, limit, dt, tol, min_cycles, out, acc):
    """Queue ``c`` of :func:`run_steady`: members c, c + chunks, ... through one block of lanes."""
    size = P.shape[0]
    Pb = np.zeros(P.shape[1] * LANES)
    Gb = np.zeros(G.shape[1] * LANES)
    Eb = np.zeros(E.shape[1] * LANES)
    accb = np.zeros(acc.shape[1] * LANES)
    Z = new_scratch()
    who = np.zeros(LANES, dtype=np.int64)
    busy = np.zeros(LANES, dtype=np.bool_)
    nxt = np.int64(c)  # (prange hands out unsigned indices: uint64 + int64 would be a float)
    step = np.int64(chunks)
    n = 0
    while n < LANES and nxt < size:
        load_lane(Pb, Gb, Eb, accb, Z, who, n, nxt, P, G, E, acc, state, phase0, limit, dt)
        busy[n] = True
        nxt += step
        n += 1
    live = n
    while live > 0:
        advance_own(Pb, Gb, Eb, method, n, Z, accb)
        if not tick(n, Z, accb):
            continue
        steady_check(n, Z, accb, out, who, tol, min_cycles)
        for lane in range(n):
            if busy[lane] and Z[at(Z_STEADY + 1, lane)] > 0.5:
                if nxt < size:
                    load_lane(Pb, Gb, Eb, accb, Z, who, lane, nxt, P, G, E, acc, state, phase0, limit, dt)
                    nxt += step
                else:
                    busy[lane] = False
                    live -= 1


@kernel_parallel
def run_steady(P, G, E, method, chunks, state, phase0, limit, dt, tol, min_cycles, out, acc):
    """Every member (rows of P, G, E, acc) to its steady state, member b in steps of ``dt[b]``
    and at most ``limit[b]`` of them: ``chunks`` queues in parallel
    (members c, c + chunks, ...), each a block of LANES lanes; a lane that finishes takes the
    queue's next member at once, so no lane waits for the slowest of its block."""
    for c in prange(chunks):
        steady_queue(c, P, G, E, method, chunks, state, phase0, limit, dt, tol, min_cycles, out, acc)
