"""The kernels' physics: the gait's kinematics (eq 27), the fins' blade elements (eqs 10-20),
the body's rates (eqs 2-4, 8-9) and the IMU, for one member in a lane.

Rules for kernel code, the backends and the lanes: model/_kernel_env.py.
Equation numbers are the paper's (docs/model.md). Stepping them in time: ``_kernels_stepping``.
"""

import math
from decimal import Decimal, localcontext

import numpy as np

from model._kernel_env import at, kernel, kernel_inline, n_rows, select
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
    MASS,
    MAX_ADDED,
    MAY_ADDED,
    MODE,
    MUNK,
    MX,
    MY,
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
    XP,
)

PI = math.pi
CN_LOW_SLOPE = 2.5  # eq 18: Cn = 2.5 sin(alpha) for alpha <= pi/4
CN_HIGH = 1.1  # eq 18: Cn = 1.1 otherwise
BLASIUS = 1.328  # eqs 19-20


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
