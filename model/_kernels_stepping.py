"""The kernels' stepping: the physics (``_kernels_physics``) advanced in time by Runge-Kutta,
sub-steps split at the gait's segment boundaries; for one member in registers (the live
stepper, a single trajectory) and for a block of members in lanes (the drivers'
``_kernels_drivers``).

Rules for kernel code, the backends and the lanes: model/_kernel_env.py.
"""

import numpy as np

from model._kernel_env import any_pending, at, kernel, kernel_inline, lanes, n_rows, select
from model._kernels_physics import (
    body_rates,
    element_loads,
    element_velocity,
    fin_finish,
    fin_pose,
    fin_total,
    projections,
    segment_bounds,
    segment_of,
)
from model._layout import (
    FREQ,
    MODE,
    N_LOADS,
    N_RATE,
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

# What a Runge-Kutta stage finds in the block's scratch already (lane_rates)
KNOWN_NOTHING, KNOWN_KINEMATICS, KNOWN_ALL = 0, 1, 2
BOUNDARY_TOL_S = 1e-9  # see substep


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
