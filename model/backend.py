"""Choose how the model's kernels run: compiled by numba, or as numpy.

The kernels are three files run in order, each importing from the ones before it:
``_kernels_physics`` (the forces and the IMU), ``_kernels_stepping`` (a step in time) and
``_kernels_drivers`` (whole runs); what they run with is ``_kernel_env`` (rules there).
``kernels("numba")`` compiles them with ``numba.njit(cache=True)`` (the machine code is
cached next to the source, so only the first run of a fresh install pays the compile), its
lane loops over blocks of ``LANES`` members in SIMD; ``kernels("numpy")`` runs the same lines
on arrays, the whole batch at once. ``kernels()`` picks numba when it can be
imported and ``FINTWIN_BACKEND`` is not ``numpy``. Both give the same numbers (tests check
it to 1e-12); numba is about a hundred times faster for one fish.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib.util
import inspect
import os
import sys
import threading
import types
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, Literal, TypeVar, cast

from model._layout import LANES
from model._typing import FloatArray

_F = TypeVar("_F", bound=Callable[..., Any])
Backend = Literal["numba", "numpy"]
_HERE = Path(__file__).resolve()
PARTS = ("_kernels_physics", "_kernels_stepping", "_kernels_drivers")  # in the order they load
_SOURCES = tuple(_HERE.with_name(f"{part}.py") for part in PARTS)
_ENV = "model._kernel_env"
# What the compiled kernels are made of: their three files, the slots and constants they read
# from _layout.py, the numpy helpers of _kernel_env.py and the compiled ones this file makes.
# numba keys a function's cache on its own file alone, so an edit of the others would run stale
# machine code (a kernel inlines the others'); the locators below key every kernel's cache on
# all of them, and that of a function elsewhere that calls them (:func:`jit_with_kernels`) on
# its own file and all of them.
_MADE_OF = (*_SOURCES, _HERE.with_name("_layout.py"), _HERE.with_name("_kernel_env.py"), _HERE)
_CALLERS: set[Path] = {Path(__file__).resolve()}  # and the helpers injected below
_LOCK = threading.RLock()  # loading the kernels, and numba's setting while it is changed
_LOADED: dict[str, types.ModuleType] = {}


def source_stamp(path: Path = _SOURCES[0]) -> bytes:
    """The digest the numba cache of the functions in ``path`` is keyed on: the kernels' files
    (``_MADE_OF``), and ``path`` itself when it is another file."""
    digest = hashlib.sha256()
    for part in _MADE_OF + (() if path in _MADE_OF else (path,)):
        digest.update(part.read_bytes())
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


def _select_instruction() -> Callable[..., Any]:
    """``select(cond, a, b)`` as LLVM's own ``select`` instruction: no branch, so a loop of them
    stays one basic block (the compiler can vectorise it and prune the reference counts of the
    arrays it reads), where ``a if cond else b`` would be a branch."""
    from numba.core import types
    from numba.extending import intrinsic

    @intrinsic
    def select(typingctx: Any, cond: Any, a: Any, b: Any) -> Any:
        result = typingctx.unify_types(a, b)
        if result is None:
            return None
        if isinstance(result, types.Literal):
            result = result.literal_type

        def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
            c = context.cast(builder, args[0], signature.args[0], types.boolean)
            x = context.cast(builder, args[1], signature.args[1], result)
            y = context.cast(builder, args[2], signature.args[2], result)
            return builder.select(c, x, y)

        return result(cond, a, b), codegen

    return select


class _KernelsStamp:
    """Mixed into numba's cache locators: for the kernels' file and the files of
    :func:`jit_with_kernels`, the stamp of :func:`source_stamp`; other files pass on to
    numba's own locators."""

    _py_file: str

    def get_source_stamp(self) -> bytes:
        return source_stamp(Path(self._py_file).resolve())

    @classmethod
    def from_function(cls, py_func: Callable[..., Any], py_file: str) -> Any:
        path = Path(py_file).resolve()
        if path not in _SOURCES and path not in _CALLERS:
            return None
        return super().from_function(py_func, py_file)  # type: ignore[misc]


NUMBA_LOCATORS = (
    "UserProvidedCacheLocator",
    "InTreeCacheLocator",
    "UserWideCacheLocator",
    "IPythonCacheLocator",
    "ZipCacheLocator",
)  # numba's own, in its order


def _locators() -> str:
    """The value of numba's ``NUMBA_CACHE_LOCATOR_CLASSES`` while cached functions of ours are
    decorated: numba's own three for source files (the user's ``NUMBA_CACHE_DIR``, else
    ``__pycache__``, else the user-wide directory) with our stamp, then all of numba's own
    unchanged, for any other function decorated meanwhile."""
    from numba.core import caching

    names = []
    for base_name in NUMBA_LOCATORS[:3]:
        name = f"Kernels{base_name}"
        if name not in globals():
            globals()[name] = type(name, (_KernelsStamp, getattr(caching, base_name)), {"__module__": __name__})
        names.append(f"{__name__}.{name}")
    names += [f"numba.core.caching.{n}" for n in NUMBA_LOCATORS if hasattr(caching, n)]
    return ",".join(names)


@contextlib.contextmanager
def _stamped() -> Iterator[None]:
    """While cached functions of ours are decorated: numba's locator setting (read then) names
    our locators. Without the setting (an older numba), or when the user has set it, numba's
    own key stays: the function's own file."""
    from numba.core import config

    with _LOCK:
        settings = vars(config)
        chosen = settings.get("CACHE_LOCATOR_CLASSES")
        if chosen is None or chosen:
            why = (
                "this numba has no NUMBA_CACHE_LOCATOR_CLASSES"
                if chosen is None
                else "NUMBA_CACHE_LOCATOR_CLASSES is set"
            )
            warnings.warn(
                f"numba's cache of the model's kernels is keyed on each function's own file here ({why}): "
                "after an edit of model/_layout.py or model/backend.py, delete model/__pycache__",
                stacklevel=3,
            )
            yield
            return
        settings["CACHE_LOCATOR_CLASSES"] = _locators()
        try:
            yield
        finally:
            settings["CACHE_LOCATOR_CLASSES"] = chosen


def jit_with_kernels(fn: _F) -> _F:
    """``numba.njit(cache=True)`` for a function outside the kernels' files that calls them:
    its cache is keyed on its own file and everything the kernels are made of."""
    import numba

    _CALLERS.add(Path(inspect.getfile(fn)).resolve())
    with _stamped():
        return cast(_F, numba.njit(cache=True)(fn))


def kernels(backend: Backend | None = None) -> types.ModuleType:
    """The kernels, compiled by numba or as numpy (``None``: :func:`default`); loaded once per
    process and backend."""
    backend = backend or default()
    loaded = _LOADED.get(backend)  # every Stepper and simulate asks: no lock once loaded
    if loaded is not None:
        return loaded
    with _LOCK:
        if backend not in _LOADED:
            _LOADED[backend] = _load(backend)
        return _LOADED[backend]


def _load(backend: Backend) -> types.ModuleType:
    """The three parts run in order under names of this backend's own (numba's cache finds a
    compiled function by its module's name), each bound for the next one's imports, with
    ``_kernel_env`` bound to the backend's helpers, all while the lock is held; the names put
    back after. One module holds what the three define."""
    if backend not in ("numba", "numpy"):
        raise ValueError(f"unknown backend {backend!r}: use 'numba' or 'numpy'")
    env = _numba_env() if backend == "numba" else importlib.import_module(_ENV)
    out = types.ModuleType(f"model._kernels_{backend}", "The model's kernels, run by this backend.")
    bound = [_ENV, *(f"model.{part}" for part in PARTS)]
    saved = {name: sys.modules.get(name) for name in bound}
    sys.modules[_ENV] = env
    try:
        for part, path in zip(PARTS, _SOURCES, strict=True):
            name = f"model.{part}_{backend}"
            spec = importlib.util.spec_from_file_location(name, path)
            assert spec is not None and spec.loader is not None
            module = importlib.util.module_from_spec(spec)
            sys.modules[name] = sys.modules[f"model.{part}"] = module
            with _stamped() if backend == "numba" else contextlib.nullcontext():
                spec.loader.exec_module(module)
            vars(out).update((k, v) for k, v in vars(module).items() if not k.startswith("__"))
    finally:
        for name, was in saved.items():
            if was is None:
                sys.modules.pop(name, None)
            else:
                sys.modules[name] = was
    out.BACKEND = backend  # type: ignore[attr-defined]
    return out


def _numba_env() -> types.ModuleType:
    """``_kernel_env`` for numba: its decorators numba's, its lane helpers compiled (one lane at
    a time, ``LANES`` side by side in a block)."""
    import numba

    jit = functools.partial(numba.njit, cache=True, error_model="numpy")
    inline = functools.partial(jit, inline="always")

    @inline
    def any_pending(flag: bool) -> bool:  # pragma: no cover - compiled
        return flag

    @inline
    def at(slot: int, lane: int) -> int:  # pragma: no cover - compiled
        return slot * LANES + lane

    @inline
    def lanes(n: int) -> range:  # pragma: no cover - compiled
        return range(n)

    @inline
    def member(base: int, lane: int) -> int:  # pragma: no cover - compiled
        return base + lane

    @inline
    def n_rows(X: FloatArray) -> int:  # pragma: no cover - compiled
        rows: int = X.shape[0] // LANES
        return rows

    env = types.ModuleType(f"{_ENV}_numba")
    vars(env).update(
        BACKEND="numba",
        kernel=jit(),
        kernel_inline=inline(),
        kernel_parallel=jit(parallel=True),
        prange=numba.prange,
        select=_select_instruction(),
        any_pending=any_pending,
        at=at,
        lanes=lanes,
        member=member,
        n_rows=n_rows,
    )
    return env
