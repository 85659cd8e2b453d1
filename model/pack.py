"""From parameter dataclasses to the packed float arrays the kernels read."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from model import _layout as L
from model.body import body_constants
from model.params import FishParams, Gait


@dataclass(frozen=True)
class Nodes:
    """Quadrature over the span: element positions s_bar (m), lengths (m) and the friction
    factors 1.328 sqrt(nu / l) for spanwise (l = s_bar) and chordwise flow."""

    s_bar_m: np.ndarray
    weight_m: np.ndarray
    friction_span: np.ndarray
    friction_chord: np.ndarray

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        return self.s_bar_m, self.weight_m, self.friction_span, self.friction_chord


def nodes(params: FishParams) -> Nodes:
    """Gauss-Legendre (default) or equal midpoint elements (the paper's sum) on [L - S, L]."""
    fin, num = params.fin, params.numerics
    lo, hi = fin.root_m, fin.pivot_to_tip_m
    n = num.n_elements
    if num.quadrature == "gauss":
        x, w = np.polynomial.legendre.leggauss(n)
    else:
        x = (np.arange(n) + 0.5) / n * 2.0 - 1.0
        w = np.full(n, 2.0 / n)
    s = 0.5 * (hi - lo) * x + 0.5 * (hi + lo)
    ds = 0.5 * (hi - lo) * w
    nu = params.fluid.kinematic_viscosity_m2_s
    rs = 1.328 * np.sqrt(nu / s)
    chord_len = fin.chord_m if params.options.chord_friction else s
    rc = 1.328 * np.sqrt(nu / chord_len) * np.ones_like(s)
    return Nodes(*(np.ascontiguousarray(a, dtype=np.float64) for a in (s, ds, rs, rc)))


def pack_params(params: FishParams) -> np.ndarray:
    bc = body_constants(params)
    opt = params.options
    P = np.zeros(L.N_P)
    P[L.RHO] = params.fluid.density_kg_m3
    P[L.CHORD] = params.fin.chord_m
    P[L.FORCE_SCALE] = params.fin.force_scale
    P[L.XP] = params.fin.pivot_x_m
    P[L.DP] = params.fin.pivot_lateral_m
    P[L.MX] = bc.surge_mass_kg
    P[L.MY] = bc.sway_mass_kg
    P[L.IZ] = bc.yaw_inertia_total_kg_m2
    P[L.MAX_ADDED] = bc.added_mass_x_kg
    P[L.MAY_ADDED] = bc.added_mass_y_kg
    P[L.DRAG_X] = bc.drag_x_kg_m
    P[L.DRAG_Y] = bc.drag_y_kg_m
    P[L.DRAG_N] = bc.drag_n_kg_m2
    P[L.IMU_X], P[L.IMU_Y], P[L.IMU_Z] = params.body.imu_position_m
    P[L.GRAVITY] = params.fluid.gravity_m_s2
    P[L.FIN_AM] = params.fluid.density_kg_m3 * math.pi * params.fin.chord_m**2 / 4.0 if opt.fin_added_mass else 0.0
    P[L.FACES] = 2.0 if opt.chord_friction else 1.0
    P[L.MUNK] = float(opt.munk_moment)
    P[L.SMOOTH_STROKE] = float(opt.smooth_stroke)
    P[L.IDLE_BLADES] = float(opt.idle_blade_elements)
    P[L.SMOOTH_CN] = float(opt.smooth_cn)
    P[L.MASS] = bc.mass_kg
    lo, hi = params.fin.root_m, params.fin.pivot_to_tip_m
    P[L.FIN_S1] = (hi**2 - lo**2) / 2.0
    P[L.FIN_S2] = (hi**3 - lo**3) / 3.0
    P[L.LAG] = params.servos.lag_s
    return P


def pack_gait(gait: Gait) -> np.ndarray:
    G = np.zeros(L.N_G)
    G[L.MODE] = L.MODE_ROW
    G[L.FREQ] = gait.freq_hz
    G[L.B1], G[L.B2], G[L.B3] = gait.boundaries()
    G[L.GAMMA0] = gait.gamma0_rad
    G[L.GAMMA1] = gait.gamma1_rad
    G[L.BETA_PWR] = gait.beta_pwr_rad
    G[L.BETA_REC] = gait.beta_rec_rad
    G[L.SCALE_L] = gait.scale_left
    G[L.SCALE_R] = gait.scale_right
    G[L.PLANE] = gait.stroke_plane_rad
    G[L.COS1_L] = G[L.COS1_R] = math.cos(gait.stroke_plane_rad)
    G[L.SIN1_L] = G[L.SIN1_R] = math.sin(gait.stroke_plane_rad)
    return G


def pack_direct(
    joint_angles_rad: Sequence[Any],
    rates_rad_s: Sequence[Any] = (0.0,) * 6,
    theta2_accel_rad_s2: Sequence[Any] = (0.0, 0.0),
    blades: Any = 1.0,
) -> np.ndarray:
    """Fins driven angle by angle: six joint angles (L1 L2 L3 R1 R2 R3), their rates, and the
    sweep joints' accelerations (L2, R2); ``blades`` 0 for an idle (no force in ``paper``).
    Any of them may be arrays (a batch of instants)."""
    G = np.zeros((L.N_G, *np.broadcast(*joint_angles_rad, *rates_rad_s, *theta2_accel_rad_s2, blades).shape))
    G[L.MODE] = L.MODE_DIRECT
    G[L.FREQ] = 1.0
    G[L.B1] = G[L.B2] = G[L.B3] = 1.0
    for slot, a in zip(range(L.HOLD_L1, L.HOLD_R3 + 1), joint_angles_rad, strict=True):
        G[slot] = a
    G[L.RATE_L2], G[L.RATE_L3] = rates_rad_s[1], rates_rad_s[2]
    G[L.RATE_R2], G[L.RATE_R3] = rates_rad_s[4], rates_rad_s[5]
    G[L.ACC_L2], G[L.ACC_R2] = theta2_accel_rad_s2
    G[L.DIRECT_BLADES] = blades
    G[L.COS1_L], G[L.SIN1_L] = np.cos(joint_angles_rad[0]), np.sin(joint_angles_rad[0])
    G[L.COS1_R], G[L.SIN1_R] = np.cos(joint_angles_rad[3]), np.sin(joint_angles_rad[3])
    return G


def pack_hold(joint_angles_rad: Sequence[float]) -> np.ndarray:
    """Fins held still at six joint angles (L1 L2 L3 R1 R2 R3, radians)."""
    if len(joint_angles_rad) != 6:
        raise ValueError("a held pose needs six joint angles")
    G = np.zeros(L.N_G)
    G[L.MODE] = L.MODE_HOLD
    G[L.FREQ] = 1.0
    G[L.B1] = G[L.B2] = G[L.B3] = 1.0
    G[L.HOLD_L1 : L.HOLD_R3 + 1] = joint_angles_rad
    G[L.COS1_L], G[L.SIN1_L] = math.cos(joint_angles_rad[0]), math.sin(joint_angles_rad[0])
    G[L.COS1_R], G[L.SIN1_R] = math.cos(joint_angles_rad[3]), math.sin(joint_angles_rad[3])
    return G


def pack_members(gaits: Sequence[Gait], params: Sequence[FishParams]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The rows P (parameters), G (gaits) and E (blade elements) of a batch's members, each
    model object packed once (a map of 4,096 gaits of one profile packs it once; by identity,
    since a FishParams hashes by walking every field: equal objects made apart, as along a
    parameter axis, are packed each)."""
    packed: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for p in params:
        if id(p) not in packed:
            packed[id(p)] = (pack_params(p), pack_elements(p))
    P = np.array([packed[id(p)][0] for p in params])
    G = np.array([pack_gait(g) for g in gaits])
    E = np.array([packed[id(p)][1] for p in params])
    return P, G, E


def pack_elements(params: FishParams) -> np.ndarray:
    """The span's quadrature for the kernels: per element k, rows 4k..4k+3 hold s_bar, the
    element's length and the two friction factors (see :class:`Nodes`)."""
    return np.ascontiguousarray(np.stack(nodes(params).arrays(), axis=1).reshape(-1))


# --- lanes: the layout the kernels read (model/_layout.py, "Lanes") ---------------------------
def block_size(size: int, threads: int | None = None) -> int:
    """Members per block: full blocks of LANES when there are enough to keep every thread
    busy, fewer (so that every thread gets a block) when there are not."""
    threads = threads or _threads()
    return max(1, min(L.LANES, -(-size // threads)))


def _threads() -> int:
    try:
        import numba

        return int(numba.get_num_threads())
    except ImportError:  # pragma: no cover - numba is a dependency
        return 1


def laned(rows: np.ndarray, backend: str, per_block: int = L.LANES) -> np.ndarray:
    """Member rows (members, slots) in the kernels' layout: for numba, (blocks, slots * LANES),
    ``per_block`` members to a block (the unused lanes repeat the block's last member, so every
    lane holds a valid fish); for numpy, (slots, members)."""
    rows = np.asarray(rows, dtype=np.float64)
    if backend != "numba":
        return np.ascontiguousarray(rows.T)
    size, slots = rows.shape
    blocks = -(-size // per_block)
    index = np.minimum(np.arange(blocks * per_block), size - 1).reshape(blocks, per_block)
    lane = np.minimum(np.arange(L.LANES), per_block - 1)
    out = rows[index[:, lane]]  # (blocks, LANES, slots)
    return np.ascontiguousarray(out.transpose(0, 2, 1).reshape(blocks, slots * L.LANES))


def unlaned(arr: np.ndarray, backend: str, size: int, per_block: int = L.LANES) -> np.ndarray:
    """The inverse of :func:`laned`: (members, slots)."""
    if backend != "numba":
        return np.ascontiguousarray(arr.T)
    blocks = arr.shape[0]
    cube = arr.reshape(blocks, -1, L.LANES)[:, :, :per_block]  # (blocks, slots, per_block)
    return np.ascontiguousarray(cube.transpose(0, 2, 1).reshape(blocks * per_block, -1)[:size])


def block_counts(size: int, per_block: int) -> np.ndarray:
    """Members in each block (the last may be short)."""
    blocks = -(-size // per_block)
    return np.minimum(per_block, size - per_block * np.arange(blocks)).astype(np.int64)


def one(vector: np.ndarray, backend: str) -> np.ndarray:
    """One member's slots in the layout of a block of its own: lane 0 (numba, with ``at(s, 0)``),
    or the vector itself (numpy, with ``at(s, ...)``)."""
    out = laned(np.asarray(vector, dtype=np.float64)[None, :], backend, 1)
    return out[0] if backend == "numba" else np.ascontiguousarray(out[:, 0])


def scratch(backend: str, size: int | None = None) -> np.ndarray:
    """The zeroed scratch rows Z of one block (numba), or of ``size`` members (numpy; one, as a
    vector, when ``size`` is None)."""
    if backend == "numba":
        return np.zeros(L.N_Z * L.LANES)
    return np.zeros(L.N_Z) if size is None else np.zeros((L.N_Z, size))


def rows_of(Z: np.ndarray) -> np.ndarray:
    """A (rows, lanes) view of scratch rows: ``view[i, 0]`` is row i of lane 0."""
    return Z.reshape(L.N_Z, -1)
