"""The package's numba options and disk cache: :func:`jit` and :func:`core`.

A numba function that takes arrays, slices them or passes them on keeps each array's reference
count up to date: every view it makes and every array it hands to another compiled function costs
an atomic increment and decrement of the array's count (``NRT_incref`` / ``NRT_decref``). In the
flight loop those pairs were the largest single cost after MuJoCo itself: a ``perf`` profile of a
flight showed ~18 % of all samples in the two atomic instructions, and compiling the per-step
cores without them took the compiled loop from 7.0 to 4.3 us per physics step (measured in one
process, same flight, same numbers).

:func:`core` compiles a function without numba's reference counting (numba's ``_nrt=False``
option). That is safe for the functions it is used on because they follow two rules, checked by
``tests/test_jit.py``:

* they allocate nothing (no ``np.empty``, ``np.zeros``, ``np.interp``, ``.copy()``, ...; a caller
  passes scratch arrays in), so nothing they make needs freeing;
* they return no array (scalars, tuples of scalars or nothing), so a reference-counted caller
  never receives a reference it did not own.

Every array they see belongs to a caller that is reference counted (a Python object or a
reference-counted compiled function), which keeps it alive for the whole call. Functions that
allocate or return arrays (``sim.kernel.unpack``, the loop entry points, the batch helpers) are
reference counted (:func:`jit`) and call the cores.

Caching: every compiled function of the package is cached on disk (numba's ``cache=True``), and
:func:`jit` / :func:`core` stamp each cache entry with a fingerprint of *all* the package's
sources, not only of the file that defines the function. numba's own stamp covers that one file,
yet a cached function holds the machine code of everything it calls and the values of the
module-level constants it reads: after an edit of ``sim/effects/induced_flow.py`` the cached flight
loop of ``sim/loop.py`` would otherwise keep flying the old flow model, without a word. With the
package fingerprint any edit anywhere in the package recompiles the cached functions on their
next use (numba overwrites the stale entries).
"""

from __future__ import annotations

import functools
import hashlib
import pathlib

from numba import njit
from numba.core.caching import (
    CompileResultCacheImpl,
    FunctionCache,
    InTreeCacheLocator,
    UserProvidedCacheLocator,
    UserWideCacheLocator,
)

__all__ = ["CORE_OPTIONS", "core", "jit", "package_fingerprint"]

#: numba options of every compiled function of the package (cached, releases the GIL)
JIT_OPTIONS = {"cache": True, "nogil": True}
#: numba options of a compiled core (module docstring)
CORE_OPTIONS = {**JIT_OPTIONS, "_nrt": False}


def _package_root(py_file: str) -> pathlib.Path:
    """The top-level package directory holding ``py_file`` (its own folder if not in a package)."""
    here = pathlib.Path(py_file).resolve().parent
    root = here
    while (root / "__init__.py").is_file() and (root.parent / "__init__.py").is_file():
        root = root.parent
    return root


@functools.cache
def package_fingerprint(root: pathlib.Path) -> str:
    """SHA-256 over the relative paths and contents of every ``*.py`` file under ``root``."""
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root)
        if any(part == "__pycache__" or part.startswith(".") for part in rel.parts):
            continue
        h.update(str(rel).encode())
        h.update(b"\0")
        h.update(hashlib.sha256(path.read_bytes()).digest())
    return h.hexdigest()


class _PackageStamp:
    """Locator mixin: numba's stamp of the defining file plus the fingerprint of its package."""

    def get_source_stamp(self):
        return (super().get_source_stamp(), package_fingerprint(_package_root(self._py_file)))


class _UserProvidedLocator(_PackageStamp, UserProvidedCacheLocator):
    pass


class _InTreeLocator(_PackageStamp, InTreeCacheLocator):
    pass


class _UserWideLocator(_PackageStamp, UserWideCacheLocator):
    pass


class _PackageCacheImpl(CompileResultCacheImpl):
    _locator_classes = [_UserProvidedLocator, _InTreeLocator, _UserWideLocator]


class _PackageFunctionCache(FunctionCache):
    _impl_class = _PackageCacheImpl


def _compile(fn, opts):
    cache = opts.pop("cache", False)
    dispatcher = njit(**opts)(fn)
    if cache:
        # what numba's ``cache=True`` does (Dispatcher.enable_caching), with the package stamp
        dispatcher._cache = _PackageFunctionCache(dispatcher.py_func)
    return dispatcher


def jit(fn=None, **options):
    """``numba.njit`` with :data:`JIT_OPTIONS` (and any extra ``options``), its disk cache stamped
    with the package's sources (module docstring): ``@jit`` or ``@jit(inline="always")``."""
    opts = {**JIT_OPTIONS, **options}
    if fn is None:
        return lambda f: _compile(f, dict(opts))
    return _compile(fn, opts)


def core(fn=None, **options):
    """:func:`jit` with :data:`CORE_OPTIONS` (no reference counting; module docstring):
    ``@core`` or ``@core(error_model="numpy")``."""
    return jit(fn, **{**CORE_OPTIONS, **options})
