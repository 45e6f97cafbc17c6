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


__all__ = ["NO_NRT", "dot_into"]
