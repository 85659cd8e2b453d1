"""The kernels' drivers: whole runs built on ``_kernels_stepping``: trajectories of a batch
(blocks of lanes, in parallel over the blocks), a recorded schedule of commands replayed for
many parameter sets (calibration), and each member to its periodic steady state (the gait lab).

Rules for kernel code, the backends and the lanes: model/_kernel_env.py.
"""

import math

import numpy as np

from model._kernel_env import any_pending, at, kernel, kernel_inline, kernel_parallel, lanes, member, prange, select
from model._kernels_physics import fin_finish, sample, sample_row, segment_of
from model._kernels_stepping import advance, advance_one, advance_own, get_loads, get_pose, lane_poses
from model._layout import (
    FREQ,
    LAG,
    LANES,
    N_OUT,
    N_Z,
    O_IMU_AX,
    O_IMU_AY,
    O_IMU_GZ,
    SUM_CYCLES,
    SUM_EDGE_R,
    SUM_EDGE_U,
    SUM_EDGE_V,
    SUM_LAST_END,
    SUM_LAST_MEAN,
    SUM_LAST_POWER,
    SUM_LAST_R,
    SUM_LAST_U,
    SUM_PREV_MEAN,
    Z_EVAL,
    Z_LOADS_L,
    Z_LOADS_R,
    Z_PHASE,
    Z_POSE_L,
    Z_POSE_R,
    Z_SEG,
    Z_STATE,
    Z_STEADY,
    Z_TMP,
)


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
