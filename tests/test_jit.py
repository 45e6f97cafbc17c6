"""motionbridge._jit: dot_into is np.dot(a, b, out) bit for bit, with and without numba's runtime, and it
leaves the reference counts balanced."""

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from numba import njit
from numba.core.errors import TypingError

from motionbridge._jit import NO_NRT, dot_into


@njit(**NO_NRT)
def _into_no_nrt(a, b, out):
    dot_into(a, b, out)


@njit
def _into_nrt(a, b, out):
    dot_into(a, b, out)


@njit
def _np_dot(a, b, out):
    np.dot(a, b, out)


@pytest.mark.parametrize("shape_a, shape_b, transpose_b", [((32, 45), (45,), False), ((3, 3), (3,), False),
                                                           ((7, 3), (3, 3), True), ((5, 4), (4, 6), False)])
def test_dot_into_is_np_dot_bit_for_bit(shape_a, shape_b, transpose_b):
    rng = np.random.default_rng(sum(shape_a))
    a = rng.standard_normal(shape_a)
    b = rng.standard_normal(shape_b)
    if transpose_b:
        b = np.ascontiguousarray(b).T  # an F-contiguous operand, as R.T in the stroke guard
    n_out = (shape_a[0],) if b.ndim == 1 else (shape_a[0], b.shape[1])
    outs = [np.empty(n_out) for _ in range(3)]
    _into_no_nrt(a, b, outs[0])
    _into_nrt(a, b, outs[1])
    _np_dot(a, b, outs[2])
    assert outs[0].tobytes() == outs[1].tobytes() == outs[2].tobytes()
    np.testing.assert_allclose(outs[0], a @ b, rtol=1e-13, atol=1e-13)


def test_dot_into_refuses_what_it_cannot_do_without_allocating():
    with pytest.raises(TypingError, match="contiguous"):
        _into_no_nrt(np.ones((4, 6))[:, ::2], np.ones(3), np.empty(4))  # an 'A' array: np.dot would copy it
    with pytest.raises(TypingError, match="dtype"):
        _into_no_nrt(np.ones((2, 2)), np.ones(2, dtype=np.float32), np.empty(2))
    with pytest.raises(TypingError, match="dtype"):
        _into_no_nrt(np.ones((2, 2), dtype=np.int64), np.ones(2, dtype=np.int64), np.empty(2, dtype=np.int64))
    with pytest.raises(TypingError, match="writable out"):
        _into_no_nrt(np.ones((2, 2)), np.ones(2), np.frombuffer(bytes(16)))  # read-only: never written
    with pytest.raises(TypingError, match="writable out"):
        _into_no_nrt(np.ones((2, 2)), np.ones((2, 2)), np.empty((2, 2), order="F"))  # BLAS's C-ordered out


def test_dot_into_under_the_runtime_leaves_reference_counts_balanced():
    """In a kernel compiled with NRT, np.dot's returned reference is dropped: every MemInfo allocated is
    freed (numba's allocation statistics, which must be switched on before numba is imported)."""
    code = textwrap.dedent("""
        import numpy as np
        from numba import njit
        from numba.core.runtime import rtsys
        from motionbridge._jit import dot_into

        @njit
        def f(a, x, out):
            t = np.empty(out.shape[0])
            dot_into(a, x, t)
            out[:] = t

        a, x, o = np.ones((4, 5)), np.ones(5), np.empty(4)
        f(a, x, o)
        s0 = rtsys.get_allocation_stats()
        for _ in range(500):
            f(a, x, o)
        s1 = rtsys.get_allocation_stats()
        print(s1.mi_alloc - s0.mi_alloc, s1.mi_free - s0.mi_free, float(o.sum()))
    """)
    env = dict(os.environ, NUMBA_NRT_STATS="1")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 0, out.stderr
    alloc, free, total = out.stdout.split()
    assert int(alloc) >= 500 and int(alloc) == int(free) and float(total) == 20.0
