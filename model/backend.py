"""Choose how the physics in ``model/_kernels.py`` runs: compiled by numba, or as numpy.

``kernels("numba")`` compiles the file with ``numba.njit(cache=True)`` (the machine code is
cached next to the source, so only the first run of a fresh install pays the compile), its
lane loops over blocks of ``LANES`` members in SIMD; ``kernels("numpy")`` runs the same lines
on arrays, the whole batch at once. ``kernels()`` picks numba when it can be
imported and ``FINTWIN_BACKEND`` is not ``numpy``. Both give the same numbers (tests check
it to 1e-12); numba is about a hundred times faster for one fish.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.util
import os
import sys
import types
from pathlib import Path
from typing import Literal

import numpy as np

from model._layout import LANES

Backend = Literal["numba", "numpy"]
_SOURCE = Path(__file__).with_name("_kernels.py")
# What the compiled kernels are made of: their source, the slots and constants they read from
# _layout.py, and the helpers this file injects. numba keys its cache on the first alone, so
# an edit of the others would run stale machine code; the locators below key it on all three.
_MADE_OF = (_SOURCE, _SOURCE.with_name("_layout.py"), Path(__file__))


def source_stamp() -> bytes:
    """The digest the kernels' numba cache is keyed on (see ``_MADE_OF``)."""
    digest = hashlib.sha256()
    for path in _MADE_OF:
        digest.update(path.read_bytes())
    return digest.digest()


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


def _select_instruction():
    """``select(cond, a, b)`` as LLVM's own ``select`` instruction: no branch, so a loop of them
    stays one basic block (the compiler can vectorise it and prune the reference counts of the
    arrays it reads), where ``a if cond else b`` would be a branch."""
    from numba.core import types
    from numba.extending import intrinsic

    @intrinsic
    def select(typingctx, cond, a, b):
        result = typingctx.unify_types(a, b)
        if result is None:
            return None
        if isinstance(result, types.Literal):
            result = result.literal_type

        def codegen(context, builder, signature, args):
            c = context.cast(builder, args[0], signature.args[0], types.boolean)
            x = context.cast(builder, args[1], signature.args[1], result)
            y = context.cast(builder, args[2], signature.args[2], result)
            return builder.select(c, x, y)

        return result(cond, a, b), codegen

    return select


class _KernelsStamp:
    """Mixed into numba's cache locators: only for the kernels' file, stamped by all it is made of."""

    def get_source_stamp(self) -> bytes:
        return source_stamp()

    @classmethod
    def from_function(cls, py_func, py_file):
        if Path(py_file).resolve() != _SOURCE.resolve():
            return None
        return super().from_function(py_func, py_file)  # type: ignore[misc]


def _locators() -> str:
    """numba's cache locators (``NUMBA_CACHE_LOCATOR_CLASSES``) for the kernels: numba's own
    (the user's ``NUMBA_CACHE_DIR``, else ``__pycache__``, else the user-wide directory), each
    with the stamp of :func:`source_stamp` instead of the kernels' file's alone."""
    from numba.core import caching

    names = []
    for base in (caching.UserProvidedCacheLocator, caching.InTreeCacheLocator, caching.UserWideCacheLocator):
        name = f"Kernels{base.__name__}"
        if name not in globals():
            globals()[name] = type(name, (_KernelsStamp, base), {"__module__": __name__})
        names.append(f"{__name__}.{name}")
    return ",".join(names)


@functools.cache
def kernels(backend: Backend | None = None) -> types.ModuleType:
    backend = backend or default()
    name = f"model._kernels_{backend}"
    spec = importlib.util.spec_from_file_location(name, _SOURCE)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    if backend == "numba":
        import numba

        jit = functools.partial(numba.njit, cache=True, error_model="numpy")
        inline = functools.partial(jit, inline="always")
        select = _select_instruction()

        @inline
        def any_pending(flag):  # pragma: no cover - compiled
            return flag

        @inline
        def at(slot, lane):  # pragma: no cover - compiled
            return slot * LANES + lane

        @inline
        def lanes(n):  # pragma: no cover - compiled
            return range(n)

        @inline
        def member(base, lane):  # pragma: no cover - compiled
            return base + lane

        @inline
        def n_rows(X):  # pragma: no cover - compiled
            return X.shape[0] // LANES

        injected = {"kernel": jit(), "kernel_inline": inline(), "kernel_parallel": jit(parallel=True),
                    "prange": numba.prange, "select": select, "any_pending": any_pending, "at": at,
                    "lanes": lanes, "member": member, "n_rows": n_rows}
    elif backend == "numpy":
        injected = {"kernel": lambda f: f, "kernel_inline": lambda f: f, "kernel_parallel": lambda f: f,
                    "prange": range, "select": np.where, "any_pending": np.any,
                    "at": lambda slot, lane: (slot, lane), "lanes": lambda n: (Ellipsis,),
                    "member": lambda base, lane: slice(None), "n_rows": lambda X: X.shape[0]}
    else:
        raise ValueError(f"unknown backend {backend!r}: use 'numba' or 'numpy'")
    vars(module).update(injected, BACKEND=backend)
    sys.modules[name] = module  # numba's cache finds compiled functions by module name
    if backend != "numba":
        spec.loader.exec_module(module)
        return module
    from numba.core import config

    settings = vars(config)          # numba's settings module; read as each kernel is decorated
    chosen = settings.get("CACHE_LOCATOR_CLASSES")           # absent in an older numba: its own locators
    if chosen is not None and not chosen:
        settings["CACHE_LOCATOR_CLASSES"] = _locators()
    try:
        spec.loader.exec_module(module)
    finally:
        if chosen is not None:
            settings["CACHE_LOCATOR_CLASSES"] = chosen
    return module
