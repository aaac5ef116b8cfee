"""The compiled cores' numba options: :func:`core`.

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
allocate or return arrays (``sim.kernel.unpack``, the loop entry points, the batch helpers) stay
ordinary ``@njit`` functions and call the cores.
"""

from __future__ import annotations

from numba import njit

__all__ = ["CORE_OPTIONS", "core"]

#: numba options of a compiled core (module docstring)
CORE_OPTIONS = {"cache": True, "nogil": True, "_nrt": False}


def core(fn=None, **options):
    """``numba.njit`` with :data:`CORE_OPTIONS` (and any extra ``options``, e.g. ``inline``):
    ``@core`` or ``@core(error_model="numpy")``."""
    opts = {**CORE_OPTIONS, **options}
    if fn is None:
        return lambda f: njit(**opts)(f)
    return njit(**opts)(fn)
