"""The valve node's common tick in one compiled call (:meth:`motionbridge.io.plant_node.PlantNode.tick`).

The common tick of an ACTIVE node is: one valid ValveCommand (mode ENABLE, no isolation bit, no reset)
arrives, the plant steps one tick with its command, the Sensors frame goes out. Done as three
compiled calls with their Python around them (``FrameChecker.check``, ``Plant.step``,
``Codec.encode_sensors_si``), their glue cost about as much as the plant's own integration.
:func:`node_tick_fast` composes the same three kernels (nothing of theirs is re-implemented):

1. :func:`~motionbridge.io.messages._k_check` on the frame, exactly as ``FrameChecker.check`` calls it;
2. if the frame is anything but an accepted plain ENABLE command (a drop, mode SAFE, an isolation
   or reset bit, a full pool, ...), the four words the check commits are restored and it returns
   ``TICK_DECLINED``: nothing changed, and the node runs its general path on the same frame;
3. otherwise the command is copied from the checker's pool row into ``u`` and
   :func:`~motionbridge.platform._plant_kernel.plant_tick` runs on the plant's own arguments
   (:meth:`~motionbridge.platform.plant.Plant.tick_with` hands them over and commits the result);
4. then :func:`~motionbridge.io.messages._k_enc_sn` encodes the readings into ``out``.

``out_i`` (int64, 4) returns the accepted frame's counter, the frames lost before it, its pool row and
the encoder's status (-1 if it did not run). The result equals the general path's to the bit
(``tests/test_node_fast.py`` runs both on the same frames).

Cached on disk with the plant's and the codec's kernel files in its stamp (:func:`motionbridge._jit.cache_with`):
numba's ``cache=True`` alone would keep a stale copy of their kernels after an edit of theirs.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from motionbridge import _jit
from motionbridge._jit import NO_NRT
from motionbridge.io import messages as _messages
from motionbridge.io.messages import (
    _CK_OK,
    _M_BCUR,
    _M_FCUR,
    _M_FPOOL,
    _M_SLOTS,
    _S_LAST,
    _S_TMO,
    _SW,
    _k_check,
    _k_enc_sn,
)
from motionbridge.platform import _plant_kernel
from motionbridge.platform._plant_kernel import N_CYL, RK4_OK, TICK_DECLINED, plant_tick

N_OUT_I = 4
OUT_COUNTER, OUT_LOST, OUT_ROW, OUT_ENCODE = 0, 1, 2, 3


@njit(cache=_jit.cache_with(__file__, _plant_kernel.__file__, _messages.__file__, _jit.__file__), **NO_NRT)
def node_tick_fast(src, dst, u, sat, C, delay, n, P, G, base, top, iso_target, noise, stroke, p1, p2, flags, scratch,
                   data, slot, cmem, out_i, mode_enable, safe, iso, sn_counter, state, node_tick, tab, out):
    """See the module docstring. The first 18 arguments are ``plant_tick``'s (``u`` is overwritten
    with the frame's command); ``data``/``slot``/``cmem``: ``_k_check``'s; ``mode_enable``: the raw
    value of VC_Mode ENABLE; ``safe`` .. ``tab``, ``out``: ``_k_enc_sn``'s (``cmd_echo`` is the frame's
    counter, ``supply_low`` the readings' flag). Returns (plant_tick's status, the supply reading) or
    (TICK_DECLINED, 0.0)."""
    s = cmem[_M_SLOTS] + slot * _SW
    last, tmo, fcur, bcur = cmem[s + _S_LAST], cmem[s + _S_TMO], cmem[_M_FCUR], cmem[_M_BCUR]
    st, lost, c, fr, br, x0, x1, x2, x3, fx = _k_check(data, slot, cmem)
    if st != _CK_OK or x0 != mode_enable or x1 != 0 or x2:
        # what _k_check commits (counter, timed-out flag, pool cursors) as it was: the general path
        # checks this frame again and decides it as if this call had not happened
        cmem[s + _S_LAST] = last
        cmem[s + _S_TMO] = tmo
        cmem[_M_FCUR] = fcur
        cmem[_M_BCUR] = bcur
        return TICK_DECLINED, 0.0
    mf = cmem.view(np.float64)
    f0 = cmem[_M_FPOOL] + fr * N_CYL  # = FrameChecker._FR[fr], the command's row in the pool
    for i in range(N_CYL):
        u[i] = mf[f0 + i]
    out_i[0] = c
    out_i[1] = lost
    out_i[2] = fr
    out_i[3] = -1
    ok, ps = plant_tick(src, dst, u, sat, C, delay, n, P, G, base, top, iso_target, noise, stroke, p1, p2, flags,
                        scratch)
    if ok != RK4_OK:
        return ok, ps
    out_i[3] = _k_enc_sn(stroke, p1, p2, ps, flags[0:N_CYL], flags[N_CYL:2 * N_CYL], sat, safe, iso, sn_counter, c,
                         state, 1 if flags[2 * N_CYL] else 0, node_tick, tab, out)
    return ok, ps
