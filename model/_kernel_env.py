"""What the kernels' code runs with: the decorators and lane helpers of the numpy backend.

The model's physics is written once, in three files (``_kernels_physics``: the forces and the
IMU; ``_kernels_stepping``: a step in time; ``_kernels_drivers``: whole runs), and run two ways.
``model.backend`` executes the three, in that order, once for each backend: for numba it binds
``model._kernel_env`` (and each part, for the next one's imports) to its own module while they
load, with ``kernel = numba.njit`` (compiled, cached) and the lane helpers below compiled; for
numpy it is this module as it is, and ``kernel`` the identity. The same lines therefore give
the same numbers in both. Imported alone, the three files are the numpy backend.

Every array the kernels read is laid out in lanes (``model._layout``, "Lanes"): the value of
slot ``s`` for member ``lane`` is ``X[at(s, lane)]``. Compiled, a block holds ``LANES`` members
side by side (``at(s, lane) = s * LANES + lane``) and every ``for lane in lanes(n)`` is a loop
over consecutive doubles that the compiler runs in SIMD registers, several fish at once; in
numpy, ``lanes(n)`` yields one index, ``...``, and each line acts on the whole batch
(``at(s, ...) = (s, ...)``). The drivers keep a block's state, stage states and rates in scratch
rows ``Z`` (``Z_*``).

Rules for code in the kernels' files: arithmetic and ``np`` ufuncs only (and
``_kernels_physics.sincos``, which vectorises where libm's sine does not), ``select(c, a, b)``
instead of ``if`` on data, no allocation in the compiled loops, names from these helpers, the
other parts and ``model._layout`` only. Equation numbers are the paper's (docs/model.md).
"""

from typing import Any

import numpy as np

BACKEND = "numpy"


def kernel(f: Any) -> Any:
    """A kernel (compiled by numba, cached; here as it is)."""
    return f


# typed Any: the kernels' code is typed by numba when it compiles (a lane is an int there and
# the whole batch here), not by mypy
kernel_inline: Any = kernel  # small hot kernels, inlined by numba
kernel_parallel: Any = kernel  # a kernel whose prange loops numba runs on every core
prange: Any = range
select: Any = np.where  # select(c, a, b): c ? a : b, lane by lane
any_pending: Any = np.any  # whether any lane's flag is set


def at(slot: int, lane: Any) -> tuple[int, Any]:
    """Where slot ``slot`` of member ``lane`` is in a lanes array."""
    return (slot, lane)


def lanes(n: int) -> tuple[Any, ...]:
    """The lanes of a block of ``n`` members (here: the whole batch at once)."""
    return (Ellipsis,)


def member(base: int, lane: Any) -> slice:
    """Member ``lane`` of the block that starts at ``base`` (here: all of them)."""
    return slice(None)


def n_rows(X: Any) -> int:
    """The number of members in a lanes array."""
    return int(X.shape[0])
