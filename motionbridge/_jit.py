"""numba options and one intrinsic shared by the compiled hot kernels.

``NO_NRT``: compile without numba's runtime (NRT). With it on, every array view a kernel makes
(``ws[0:9].reshape((3, 3))``, ``dst[:ns]``) and every array handed to an inner compiled function
takes and drops a reference on the array's ``MemInfo`` with an atomic instruction (``lock incq`` /
``lock decq``), which the refcount pruning pass removes only within simple blocks. In the engaged
1 kHz closed loop those atomics were about a tenth of the wall time (``perf record`` of the offline
loop, session 4, docs/performance.md); the plant's RHS alone ran 0.97 -> 0.81 us without them.
A kernel compiled with ``NO_NRT`` cannot allocate an array or return one (numba refuses at compile
time: "No implementation of function ... zeros"), so these kernels take their scratch space as
arguments; the functions they call compile under the same flags. ``_nrt`` is numba's own switch for
this (``numba.core.options``), the one its developers use to measure refcount overhead (numba
issue 2350).

``dot_into(a, b, out)``: ``np.dot(a, b, out)`` without its return value. numba's ``np.dot`` with an
``out`` returns ``out``, and returning an array needs NRT; this intrinsic emits the very lowering of
``np.dot(a, b, out)`` (``numba.np.linalg.dot_3_vm`` / ``dot_3_mm``: the same BLAS ``gemv``/``gemm``
call with the same arguments, so the same bits, tested) and drops the returned reference when NRT is
on. Arrays must be C- or F-contiguous (as numba's own would copy an 'A' array, which allocates).
"""

from __future__ import annotations

import os

import numpy as np
from numba import config, types
from numba.core.errors import TypingError
from numba.extending import intrinsic
from numba.np import linalg as _la

NO_NRT = {"_nrt": False}


@intrinsic
def _dot_into(typingctx, a, b, out):
    """``np.dot(a, b, out)`` (matrix-vector or matrix-matrix, float64), nothing returned."""
    if not (isinstance(a, types.Array) and isinstance(b, types.Array) and isinstance(out, types.Array)):
        raise TypingError("dot_into(a, b, out) takes three arrays")
    if not (a.dtype == b.dtype == out.dtype) or a.dtype not in (types.float64, types.float32):
        raise TypingError(f"dot_into() arguments must all have the same float dtype, got {(a, b, out)}")
    if {a.ndim, b.ndim} not in ({2}, {1, 2}) or any(t.layout not in "CF" for t in (a, b, out)):
        raise TypingError(f"dot_into() needs contiguous matrix-vector or matrix-matrix arrays, got {(a, b, out)}")
    mm = a.ndim == 2 and b.ndim == 2
    if not out.mutable or out.ndim != (2 if mm else 1) or (mm and out.layout != "C"):
        raise TypingError(f"dot_into() needs a writable out of the product's shape (C-ordered for a matrix), "
                          f"got {out}")

    def codegen(context, builder, sig, args):
        _la.ensure_blas()
        inner = out(a, b, out)  # the signature of np.dot(a, b, out)'s own lowering
        if a.ndim == 2 and b.ndim == 2:
            res = _la.dot_3_mm(context, builder, inner, args)
        else:
            res = _la.dot_3_vm(context, builder, inner, args)
        if context.enable_nrt:  # (np.dot returned a new reference to out: dropped here)
            context.nrt.decref(builder, out, res)
        return context.get_dummy_value()

    return types.none(a, b, out), codegen


if config.DISABLE_JIT:  # (numba's debugging mode: the kernels run as Python, and so does this)
    def dot_into(a, b, out):
        np.dot(a, b, out)
else:
    dot_into = _dot_into


# ---------------------------------------------------------------- a disk cache that sees the callees' files
# numba's cache (``cache=True``) stamps a function's cached code with its own source file only: a kernel
# that calls kernels of other files keeps its stale copy of them after they change (numba's documented
# limitation, "Cache invalidation"). ``cache_with(own_file, *dependency_files)`` registers the
# dependencies of the kernels defined in ``own_file`` and returns the ``cache`` option for them: their
# locator is numba's usual one (in-tree ``__pycache__``, else the user-wide cache directory), and their
# stamp is numba's own stamp (a hash of the file) together with the hashes of the dependency files, so
# any change of either compiles them afresh. If numba's cache internals are not where this expects them
# (another numba release), the option is ``False``: compiled once per process instead, never stale.
_DEPENDENCIES: dict[str, tuple[str, ...]] = {}


def _dependency_locator_class():
    from numba.core import caching

    class DependencyStampLocator(caching._CacheLocator):
        """numba's own locator for the function, its source stamp extended by the dependencies' hashes."""

        def __init__(self, inner, dependencies: tuple[str, ...]) -> None:
            self._inner = inner
            self._dependencies = dependencies
            self._py_file = getattr(inner, "_py_file", None)  # (numba reads it on its "cannot cache" path)

        def ensure_cache_path(self):
            return self._inner.ensure_cache_path()

        def get_cache_path(self):
            return self._inner.get_cache_path()

        def get_disambiguator(self):
            return self._inner.get_disambiguator()

        def get_source_stamp(self):
            hashes = []
            for path in self._dependencies:
                st = os.stat(path)
                hashes.append(caching._hash_source_file(path, st.st_mtime, st.st_size))
            return (self._inner.get_source_stamp(), tuple(hashes))

        @classmethod
        def from_function(cls, py_func, py_file):
            deps = _DEPENDENCIES.get(os.path.abspath(py_file))
            if deps is None:
                return None  # (not one of ours: numba's own locators decide)
            if not all(os.path.isfile(d) for d in deps):
                return None  # (a dependency not a file on disk, e.g. in a zip: no stamp to add; numba decides)
            for other in caching.CacheImpl._locator_classes:
                if other is not cls:
                    inner = other.from_function(py_func, py_file)
                    if inner is not None:
                        return cls(inner, deps)
            return None

    return DependencyStampLocator


_LOCATOR = None


def cache_with(own_file: str, *dependency_files: str) -> bool:
    """The ``cache`` option for kernels of ``own_file`` that call kernels of ``dependency_files`` (see above)."""
    global _LOCATOR
    if getattr(config, "CACHE_LOCATOR_CLASSES", None):
        return False  # (numba then uses only the locators named there, not ours: no disk cache, never stale)
    try:
        from numba.core import caching

        if _LOCATOR is None:
            _LOCATOR = _dependency_locator_class()
        classes = caching.CacheImpl._locator_classes
        caching._hash_source_file  # noqa: B018 (its presence is checked here, used by the locator)
    except (ImportError, AttributeError):
        return False
    if _LOCATOR not in classes:
        classes.insert(0, _LOCATOR)
    _DEPENDENCIES[os.path.abspath(own_file)] = tuple(os.path.abspath(f) for f in dependency_files)
    return True


def entry_point(dispatcher, args: tuple):
    """``(fn, signature)``: the compiled entry point of ``dispatcher`` for the numba types of ``args``
    (compiled or loaded now if needed), and those types. Calling ``fn`` skips the dispatcher's
    resolution of the argument types (about 80 ns an argument: 2.4 us for 30, against 0.5-1 us),
    so it is ONLY for arguments whose numba types are those of ``signature`` by construction (the
    caller's own buffers, of fixed dtype, dimensions and layout): nothing checks them. If numba has
    no such entry point (another release), ``(dispatcher, signature)``; under NUMBA_DISABLE_JIT,
    ``(dispatcher, None)``."""
    typeof = getattr(dispatcher, "typeof_pyval", None)
    if typeof is None:  # (NUMBA_DISABLE_JIT: the kernel is its Python function)
        return dispatcher, None
    sig = tuple(typeof(a) for a in args)
    try:
        dispatcher.compile(sig)
        return dispatcher.overloads[sig].entry_point, sig
    except (AttributeError, KeyError, TypeError):
        return dispatcher, sig


__all__ = ["NO_NRT", "dot_into", "cache_with", "entry_point"]
