"""The compiled kernel's cache knows what it inlines: an edited equation recompiles it.

numba keys a cached function on its own source file only. The step kernel
(:mod:`evsim.sim.kernel`) compiles the equations of :mod:`evsim.physics` into
itself, so an edit to ``physics/road_load.py`` would leave a stale kernel in
the cache, still computing the old equation. :func:`install` puts a locator in
front of numba's own for the functions of ``evsim/sim/kernel.py``: it stores
the cache where numba's first applicable locator would (beside the package,
in ``NUMBA_CACHE_DIR`` or in the user's cache) and adds to the kernel file's
stamp a digest of every source the kernel depends on (the physics modules and
the constants). A change to any of them invalidates the cached kernel.

This uses numba's cache-locator classes (``numba.core.caching``), an internal
but long-stable interface; ``tests/integration/test_equations_live_once.py``
holds the behaviour.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from numba.core import caching

from evsim.physics.equation import source_digest

#: numba's cache implementation base (CacheImpl since 0.59, _CacheImpl before)
_IMPL = getattr(caching, "CacheImpl", None) or caching._CacheImpl
_KERNEL = (Path(__file__).resolve().parents[1] / "sim" / "kernel.py").resolve()


class _KernelLocator(caching._CacheLocator):  # type: ignore[misc]
    """numba's own locator for the kernel's file, with the dependency digest in its stamp."""

    _digest: str = ""

    def __init__(self, inner: Any) -> None:
        self._inner = inner

    def ensure_cache_path(self) -> None:
        self._inner.ensure_cache_path()

    def get_cache_path(self) -> str:
        return str(self._inner.get_cache_path())

    def get_source_stamp(self) -> Any:
        return (self._inner.get_source_stamp(), self._digest)

    def get_disambiguator(self) -> str:
        return str(self._inner.get_disambiguator())

    @classmethod
    def from_function(cls, py_func: Any, py_file: str) -> _KernelLocator | None:
        if Path(py_file).resolve() != _KERNEL:
            return None
        for base in _IMPL._locator_classes:
            if base is cls:
                continue
            inner = base.from_function(py_func, py_file)
            if inner is not None:
                return cls(inner)
        return None


def install() -> None:
    """Put the kernel's locator first (once per process), with the current digest."""
    _KernelLocator._digest = source_digest()
    classes = _IMPL._locator_classes
    if _KernelLocator not in classes:
        classes.insert(0, _KernelLocator)
