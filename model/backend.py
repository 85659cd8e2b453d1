"""Choose how the physics in ``model/_kernels.py`` runs: compiled by numba, or as numpy.

``kernels("numba")`` compiles the file with ``numba.njit(cache=True)`` (the machine code is
cached next to the source, so only the first run of a fresh install pays the compile);
``kernels("numpy")`` runs the same lines on arrays. ``kernels()`` picks numba when it can be
imported and ``FINTWIN_BACKEND`` is not ``numpy``. Both give the same numbers (tests check
it to 1e-12); numba is about a hundred times faster for one fish.
"""

from __future__ import annotations

import functools
import importlib.util
import os
import sys
import types
from pathlib import Path
from typing import Literal

import numpy as np

Backend = Literal["numba", "numpy"]
_SOURCE = Path(__file__).with_name("_kernels.py")


def available() -> tuple[Backend, ...]:
    try:
        import numba  # noqa: F401
    except ImportError:
        return ("numpy",)
    return ("numba", "numpy")


def default() -> Backend:
    wanted = os.environ.get("FINTWIN_BACKEND", "").strip().lower()
    if wanted == "numpy" or "numba" not in available():
        return "numpy"
    return "numba"


@functools.cache
def kernels(backend: Backend | None = None) -> types.ModuleType:
    backend = backend or default()
    name = f"model._kernels_{backend}"
    spec = importlib.util.spec_from_file_location(name, _SOURCE)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    if backend == "numba":
        import numba

        @numba.njit(cache=True)
        def select(cond, a, b):  # pragma: no cover - compiled
            return a if cond else b

        @numba.njit(cache=True)
        def any_pending(flag):  # pragma: no cover - compiled
            return flag

        injected = {"kernel": numba.njit(cache=True), "kernel_inline": numba.njit(cache=True, inline="always"),
                    "kernel_sum": numba.njit(cache=True, fastmath={"reassoc", "nsz", "contract"}),
                    "kernel_parallel": numba.njit(cache=True, parallel=True), "prange": numba.prange,
                    "select": select, "any_pending": any_pending}
    elif backend == "numpy":
        injected = {"kernel": lambda f: f, "kernel_sum": lambda f: f, "select": np.where, "any_pending": np.any}
    else:
        raise ValueError(f"unknown backend {backend!r}: use 'numba' or 'numpy'")
    vars(module).update(injected, BACKEND=backend)
    sys.modules[name] = module  # numba's cache finds compiled functions by module name
    spec.loader.exec_module(module)
    return module
