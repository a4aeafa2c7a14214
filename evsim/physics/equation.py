"""How evsim's compiled code is built and loaded, and how arrays use an equation.

Every equation is written once, as a scalar function of floats in SI units,
and decorated with :func:`equation`; the step kernel's functions
(:mod:`evsim.sim.kernel`) are decorated with :func:`compiled` and their
signature. The kernel calls the equations inside its loop, where LLVM inlines
them, and Python calls the very same functions (the analytic check, the
performance figures, the tests). The compiled code comes one of two ways:

- **ahead of time** (a wheel install: ``pip install .``). The wheel build
  compiles the kernel's functions, with the equations they inline, into the
  extension module ``evsim._compiled`` (numba's ``pycc``,
  :mod:`evsim.sim.aot`), beside a digest of the sources it was built from.
  When that digest matches the sources here, the kernel's functions are the
  module's and numba is never imported: a process starts simulating as soon
  as numpy and evsim are imported (issue 15). Equations called from Python
  are then the plain Python functions, the same source.
- **just in time**, everywhere else (an editable install, an edited source, a
  module built by another numba, ``EVSIM_JIT=1``): numba compiles each
  function on first use and caches the machine code beside the module.

With ``NUMBA_DISABLE_JIT=1`` everything stays plain Python: the same code,
slowly, for debugging (the compiled module is not used either).

Where arrays are wanted, :func:`elementwise` applies an equation to each
element of its broadcast arguments. Nothing in evsim writes an equation a
second time in numpy.
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from evsim.errors import no_kernel_cache_error

F = TypeVar("F", bound=Callable[..., Any])

_PACKAGE = Path(__file__).resolve().parents[1]
#: the ahead-of-time module's name, and the sidecar that says what it was built from
AOT_MODULE = "evsim._compiled"
AOT_MANIFEST = _PACKAGE / "_compiled.json"


@functools.cache
def source_digest() -> str:
    """SHA-256 over the sources the compiled code is made of.

    The kernel (``sim/kernel.py``), every equation it inlines (``physics/*.py``)
    and the constants: a change to any of them makes compiled code built from
    the old ones stale (numba's cache is keyed on this too, ``evsim.sim._cache``).
    """
    h = hashlib.sha256()
    paths = [
        *sorted((_PACKAGE / "physics").glob("*.py")),
        _PACKAGE / "constants.py",
        _PACKAGE / "sim" / "kernel.py",
    ]
    for path in paths:
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def cpu_flags() -> set[str]:
    """This CPU's instruction-set features as Linux lists them (``/proc/cpuinfo``); empty elsewhere.

    The ahead-of-time module is compiled for the CPU of the machine that builds
    it (on Linux; generic code elsewhere), and its manifest lists that CPU's
    features: a module carried to a CPU without one of them would stop at an
    illegal instruction, so it is not used there.
    """
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                if line.startswith("flags"):
                    return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


def _flag(name: str) -> bool:
    return os.environ.get(name, "").strip() not in ("", "0")


def _load_aot() -> tuple[Any, str]:
    """The ahead-of-time module if it may be used here, and why it is or is not (``evsim --version``)."""
    if _flag("NUMBA_DISABLE_JIT"):
        return None, "NUMBA_DISABLE_JIT is set: plain Python"
    if _flag("EVSIM_JIT"):
        return None, "EVSIM_JIT is set: numba compiles just in time"
    if not AOT_MANIFEST.exists():
        return None, (
            "no ahead-of-time module (an editable install, or a wheel built without a C "
            "compiler): numba compiles just in time"
        )
    try:
        manifest = json.loads(AOT_MANIFEST.read_text(encoding="utf-8"))
        if not isinstance(manifest, dict):
            raise ValueError("not a JSON object")
    except (OSError, ValueError) as e:
        return None, f"{AOT_MANIFEST} is unreadable ({e}): numba compiles just in time"
    if manifest.get("digest") != source_digest():
        return (
            None,
            "the ahead-of-time module is older than the sources: numba compiles just in time",
        )
    missing = sorted(set(manifest.get("cpu_flags") or ()) - cpu_flags())
    if missing:  # built for the CPU of the machine that built it, not this one
        return None, (
            "the ahead-of-time module was built for a CPU with features this one lacks "
            f"({', '.join(missing[:6])}): numba compiles just in time"
        )
    try:
        module = importlib.import_module(AOT_MODULE)
    except ImportError as e:  # built for another Python or machine
        return None, f"the ahead-of-time module does not load ({e}): numba compiles just in time"
    return (
        module,
        f"ahead-of-time module built {manifest.get('built', '?')} (numba {manifest.get('numba', '?')})",
    )


_AOT, COMPILED_CODE = _load_aot()
#: where the compiled code comes from: "aot" (the extension module), "jit" (numba) or "python"
MODE = "aot" if _AOT is not None else ("python" if _flag("NUMBA_DISABLE_JIT") else "jit")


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


if MODE != "aot":
    _numba_array_support_without_blas()


def _njit(fn: F, signature: str | None = None, **options: Any) -> F:
    """numba's ``njit`` with ``cache=True`` (for ``signature`` only, if given); a cache that can
    be written nowhere is an output error."""
    from numba import njit  # lazy: a process on the ahead-of-time module never imports numba

    try:
        if signature is None:
            return njit(cache=True, **options)(fn)  # type: ignore[no-any-return]
        return njit(signature, cache=True, **options)(fn)  # type: ignore[no-any-return]
    except RuntimeError as e:
        if "cannot cache function" not in str(e):
            raise
        raise no_kernel_cache_error() from None


def equation(fn: F) -> F:
    """Compile ``fn``, a scalar equation, with numba (cached, inlined where it is called).

    On the ahead-of-time module, ``fn`` itself: the kernel has it compiled in,
    and Python calls the same source (see the module docstring). Where numba can
    cache nowhere (no writable folder beside the package, in ``NUMBA_CACHE_DIR``
    or the user's cache) this is an output error naming the fix.
    """
    if MODE == "aot":
        return fn
    return _njit(fn, inline="always")


@dataclass(frozen=True)
class Compiled:
    """One of the kernel's compiled functions, as :mod:`evsim.sim.aot` builds it."""

    name: str
    py_func: Callable[..., Any]
    #: numba signature (types of :mod:`numba.core.types` by name); None: only called by compiled code
    signature: str | None
    nogil: bool


#: the kernel's functions by name, in the order they were defined
COMPILED: dict[str, Compiled] = {}


def compiled(signature: str | None = None, *, nogil: bool = False) -> Callable[[F], F]:
    """Decorate one of the step kernel's functions: compiled with numba's numpy error model.

    ``signature`` (numba's string form, for example ``"float64(float64[::1])"``)
    is the only one it is compiled for: an argument of another type (a strided,
    read-only or integer array) is a ``TypeError``, never a second compilation.
    A function without one is only called by other compiled functions. ``nogil``
    releases the GIL while it runs (the batch engine's threads).

    On the ahead-of-time module the function is the module's, behind a check of
    its arguments that keeps the same promise (:func:`_checked`).
    """

    def wrap(fn: F) -> F:
        COMPILED[fn.__name__] = Compiled(fn.__name__, fn, signature, nogil)
        if MODE == "aot":
            if signature is None:
                return fn  # inlined into the module's functions; Python never calls it
            return _checked(fn, getattr(_AOT, fn.__name__), signature)
        return _njit(fn, signature, error_model="numpy", nogil=nogil)

    return wrap


#: what :func:`elementwise` takes as one point (besides a 0-d array), and what a compiled
#: function's float64 argument may be
_SCALARS = (float, int, np.floating, np.integer)
#: numba's scalar type names in signatures -> what an argument must be (never a bool)
_SCALAR_TYPES = {"float64": _SCALARS, "int64": (int, np.integer)}
_ARRAY_DTYPES = {"float64": np.float64, "boolean": np.bool_, "int8": np.int8, "int64": np.int64}


def _argument_kinds(signature: str) -> list[Any]:
    """The argument types of a signature string, parsed without numba.

    Each is ``("array", dtype, ndim)``, ``("tuple", n, kind)``, ``("scalar", name)``.
    Only the forms the kernel's signatures use are understood; anything else is
    a ``ValueError`` at import, not a silent pass.
    """
    # the arguments' parentheses: after the result's, which a Tuple result has of its own
    opening = signature.index(")(") + 1 if signature.startswith("Tuple(") else signature.index("(")
    args = signature[opening + 1 : -1]
    depth, start = 0, 0
    parts: list[str] = []
    for i, ch in enumerate(args):
        if ch in "([":
            depth += 1
        elif ch in ")]":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append(args[start:i].strip())
            start = i + 1
    parts.append(args[start:].strip())

    def kind(text: str) -> Any:
        if text.startswith("UniTuple("):
            inner, n = text[len("UniTuple(") : -1].rsplit(",", 1)
            return ("tuple", int(n), kind(inner.strip()))
        if "[" in text:
            name, dims = text.split("[", 1)
            if not dims.endswith("::1]"):
                raise ValueError(
                    f"{signature}: only C-contiguous arrays are understood, not {text}"
                )
            return ("array", _ARRAY_DTYPES[name], dims.count(":") - 1)
        if text == "boolean":
            return ("scalar", "boolean")
        if text in _SCALAR_TYPES:
            return ("scalar", text)
        raise ValueError(f"{signature}: argument type {text!r} is not understood")

    return [kind(p) for p in parts if p]


def _argument_error(name: str, i: int, value: Any, want: Any) -> TypeError:
    return TypeError(
        f"{name}: argument {i} is {type(value).__name__} "
        f"{getattr(value, 'dtype', '')}{getattr(value, 'shape', '')}, the compiled signature wants {want}"
    )


def _describe(want: Any) -> str:
    """What an argument of kind ``want`` (:func:`_argument_kinds`) must be, in words."""
    if want[0] == "array":
        return (
            f"a writable, aligned, C-contiguous {np.dtype(want[1])} array of {want[2]} dimension(s)"
        )
    if want[0] == "tuple":
        return f"a tuple of {want[1]}, each {_describe(want[2])}"
    return "a bool" if want[1] == "boolean" else f"a {want[1]} (not a bool)"


def _accepts(want: Any) -> Callable[[Any], bool]:
    """Whether an argument is of kind ``want`` (:func:`_argument_kinds`), as one predicate."""
    if want[0] == "array":
        dtype, ndim = np.dtype(want[1]), want[2]
        # flags.carray: C-contiguous, aligned and writeable
        return lambda v: (
            isinstance(v, np.ndarray) and v.dtype == dtype and v.ndim == ndim and v.flags.carray
        )
    if want[0] == "tuple":
        n, inner = want[1], _accepts(want[2])
        return lambda v: isinstance(v, tuple) and len(v) == n and all(inner(x) for x in v)
    if want[1] == "boolean":
        return lambda v: isinstance(v, bool | np.bool_)
    types = _SCALAR_TYPES[want[1]]
    return lambda v: isinstance(v, types) and not isinstance(v, bool | np.bool_)


def _checked(fn: Callable[..., Any], native: Callable[..., Any], signature: str) -> Any:
    """``native`` behind a check that every argument has the signature's exact type.

    numba's dispatcher refuses an argument of another type; the extension
    module's entry point would reinterpret it (a strided array read as a
    contiguous one), so the check is done here: a few microseconds a call.
    """
    kinds = _argument_kinds(signature)
    name = fn.__name__
    tests = [_accepts(want) for want in kinds]

    def call(*args: Any) -> Any:
        if len(args) != len(kinds):
            raise TypeError(f"{name} takes {len(kinds)} arguments, {len(args)} given")
        for i, (test, value) in enumerate(zip(tests, args, strict=True)):
            if not test(value):
                raise _argument_error(name, i, value, _describe(kinds[i]))
        return native(*args)

    call.__name__ = name
    call.__doc__ = fn.__doc__
    call.__wrapped__ = fn  # type: ignore[attr-defined]
    call.__unchecked__ = native  # type: ignore[attr-defined]
    return call


def unchecked(fn: F) -> F:
    """A compiled function without the ahead-of-time module's argument check (:func:`_checked`).

    For the engine's own calls on its hot path only (three per run, 50-100 us of
    checks on a 0.5 ms run): the arrays it passes are copies it made contiguous,
    writable and float64 itself (``evsim.sim.engine._plain``, ``Packed``), and the
    same calls run against numba's explicit signatures, which refuse any other
    type, in every test run just in time. Just in time, ``fn`` itself.
    """
    return getattr(fn, "__unchecked__", fn)  # type: ignore[no-any-return]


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
    shape = arrays[0].shape
    points = zip(*(a.ravel().tolist() for a in arrays), strict=True)  # Python floats
    if outputs == 1:
        return np.array([eq(*x) for x in points], dtype=float).reshape(shape)
    cols: list[list[Any]] = [[] for _ in range(outputs)]
    for x in points:
        for c, v in zip(cols, eq(*x), strict=True):
            c.append(v)
    return tuple(np.asarray(c).reshape(shape) for c in cols)
