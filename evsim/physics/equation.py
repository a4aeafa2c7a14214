"""How an equation of :mod:`evsim.physics` is compiled, and how arrays use it.

Every equation is written once, as a scalar function of floats in SI units,
and decorated with :func:`equation`: numba compiles it (machine code cached
beside the module), the compiled step kernel (:mod:`evsim.sim.kernel`) calls it
inside its loop, where LLVM inlines it, and Python calls the very same
function (the analytic check, the performance figures, the tests). With
``NUMBA_DISABLE_JIT=1`` it stays plain Python: the same code, slowly, for
debugging.

Where arrays are wanted, :func:`elementwise` applies an equation to each
element of its broadcast arguments. Nothing in evsim writes an equation a
second time in numpy.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np
from numba import njit

from evsim.errors import no_kernel_cache_error

F = TypeVar("F", bound=Callable[..., Any])


def _numba_array_support_without_blas() -> None:
    """Load numba's numpy support without it importing SciPy's BLAS (0.3-0.8 s a process).

    The first compiled function a process loads, even from the cache, makes numba
    import ``numba.np.arraymath``, which probes for BLAS by importing
    ``scipy.linalg.cython_blas``: all of ``scipy.linalg``, 0.3 s on a quiet 2-core
    machine and 0.8 s on a busy one, in every evsim command (issue 15: a process
    should start simulating at once). evsim's compiled code uses no BLAS (no
    ``np.dot``, ``@`` or ``np.linalg``), so the probe is answered "absent" for
    that one import: numba then leaves only its BLAS-backed functions unavailable
    in compiled code, and SciPy imports normally afterwards for whoever needs it
    (the calibration). numba's registries are loaded here once, as numba would.
    """
    import sys

    if "numba.np.arraymath" in sys.modules:
        return
    blas = "scipy.linalg.cython_blas"
    if blas in sys.modules:  # already paid for: nothing to save
        import numba.np.arraymath

        return
    sys.modules[blas] = None  # type: ignore[assignment]  # "import blas" raises ImportError
    try:
        import numba.np.arraymath  # noqa: F401
    finally:
        del sys.modules[blas]


_numba_array_support_without_blas()


def equation(fn: F) -> F:
    """Compile ``fn``, a scalar equation, with numba (cached); see the module docstring.

    Where numba can cache nowhere (no writable folder beside the package, in
    ``NUMBA_CACHE_DIR`` or the user's cache) this is an output error naming the fix.
    """
    try:
        return njit(cache=True, inline="always")(fn)  # type: ignore[no-any-return]
    except RuntimeError as e:
        if "cannot cache function" not in str(e):
            raise
        raise no_kernel_cache_error() from None


#: what :func:`elementwise` takes as one point, besides a 0-d array
_SCALARS = (float, int, np.floating, np.integer)


def _one_point(a: Any) -> bool:
    return isinstance(a, _SCALARS) or (isinstance(a, np.ndarray) and a.ndim == 0)


def elementwise(eq: Callable[..., Any], *args: Any, outputs: int = 1) -> Any:
    """``eq`` applied to every element of ``args`` broadcast together (numpy rules).

    Returns a float array of the broadcast shape, or a tuple of ``outputs``
    arrays for an equation that returns a tuple (floats, booleans as they come).
    Scalars in give 0-d arrays out. Cost: about a microsecond per element, for
    the figures, tables and checks that want arrays; runs use the kernel.
    """
    if all(_one_point(a) for a in args):  # one point: no arrays to broadcast
        if outputs == 1:
            return np.asarray(float(eq(*(float(a) for a in args))))
        return tuple(np.asarray(v) for v in eq(*(float(a) for a in args)))
    arrays = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in args))
    shape = arrays[0].shape if arrays else ()
    flat = [a.ravel() for a in arrays]
    n = flat[0].size if flat else 1
    if outputs == 1:
        out = np.empty(n)
        for i in range(n):
            out[i] = eq(*(float(a[i]) for a in flat))
        return out.reshape(shape)
    cols: list[list[Any]] = [[] for _ in range(outputs)]
    for i in range(n):
        values = eq(*(float(a[i]) for a in flat))
        for c, v in zip(cols, values, strict=True):
            c.append(v)
    return tuple(np.asarray(c).reshape(shape) for c in cols)
