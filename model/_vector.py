"""Calling the numpy form of the kernels on arrays of any shape (flattened to a batch)."""

from __future__ import annotations

import types

import numpy as np

from model._typing import FloatArray
from model.backend import kernels
from model.pack import pack_elements, pack_params
from model.params import FishParams


def flat(*arrays: object) -> tuple[tuple[int, ...], list[np.ndarray]]:
    """Broadcast to one shape and flatten each to a (B, 1) column."""
    b = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in arrays))
    shape = b[0].shape
    return shape, [x.reshape(-1, 1) for x in b]


def packed(
    params: FishParams, packed_gait: np.ndarray | None = None
) -> tuple[types.ModuleType, FloatArray, FloatArray | None, FloatArray]:
    """(K, P, G, E) for the numpy kernels (called with the lane ``...``), P, G and E shaped
    (N, 1, 1) so that they broadcast against (B, 1) columns."""
    K = kernels("numpy")
    P = pack_params(params)[:, None, None]
    G = None if packed_gait is None else packed_gait[:, None, None]
    return K, P, G, pack_elements(params)[:, None, None]


def unflat(shape: tuple[int, ...], x: np.ndarray) -> np.ndarray:
    return np.broadcast_to(np.asarray(x, dtype=np.float64), (int(np.prod(shape)), 1)).reshape(shape)
