"""numba options shared by the compiled hot kernels.

``NO_NRT``: compile without numba's runtime (NRT). With it on, every array view a kernel makes
(``ws[0:9].reshape((3, 3))``, ``dst[:ns]``) and every array handed to an inner compiled function
takes and drops a reference on the array's ``MemInfo`` with an atomic instruction (``lock incq`` /
``lock decq``), which the refcount pruning pass removes only within simple blocks. In the engaged
1 kHz closed loop those atomics were about a tenth of the wall time (``perf record`` of the offline
loop, session 4, docs/performance.md); the plant's RHS alone runs 0.97 -> 0.81 us without them,
bit for bit the same. A kernel compiled with ``NO_NRT`` cannot allocate an array or return one
(numba refuses at compile time: "No implementation of function ... zeros"), so these kernels take
their scratch space as arguments; the functions they call compile under the same flags.
``_nrt`` is numba's own switch for this (``numba.core.options``), the one its developers use to
measure refcount overhead (numba issue 2350).
"""

from __future__ import annotations

NO_NRT = {"_nrt": False}

__all__ = ["NO_NRT"]
