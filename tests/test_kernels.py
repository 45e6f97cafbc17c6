"""The compiled per-tick kernels give the numpy reference implementations' results."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from motionbridge.platform.forces import force_reference
from motionbridge.platform.geometry import servoflight
from motionbridge.platform.kinematics import cylinder_references
from motionbridge.platform.limits import TABLE1
from motionbridge.platform.tick import PlatformTick

GEOM = servoflight()
TICK = PlatformTick(GEOM)
N0 = GEOM.neutral_pose
_half = 0.6 * np.minimum(TABLE1.hi - N0, N0 - TABLE1.lo)
vec = st.tuples(*[st.floats(-1.0, 1.0) for _ in range(6)]).map(np.array)


@settings(max_examples=60, deadline=None)
@given(vec, vec, vec, vec, vec)
def test_compiled_references_and_forces_match_numpy(u, a, b, c, d):
    x = N0 + _half * u
    v1, v2, v3 = a * TABLE1.vel, b * TABLE1.acc, c * 20.0
    xm = x + 1e-3 * d
    fast, ref = TICK.references(x, v1, v2, v3), cylinder_references(GEOM, x, v1, v2, v3)
    for name in ("length_m", "length_d1", "length_d2", "length_d3", "stroke_m"):
        np.testing.assert_allclose(getattr(fast, name), getattr(ref, name), rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(fast.within_strokes, ref.within_strokes)
    ff, fr = TICK.forces(xm, x, v1, v2, v3), force_reference(GEOM, xm, x, v1, v2, v3)
    np.testing.assert_allclose(ff.distribution.force_n, fr.distribution.force_n, rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(ff.force_d1_n_s, fr.force_d1_n_s, rtol=1e-6, atol=1e-3)


def test_compiled_path_rejects_bad_input():
    z = np.zeros(6)
    with pytest.raises(ValueError, match="x_d2 must be 6 finite"):
        TICK.references(N0, z, [0, 0, np.inf, 0, 0, 0], z)
    with pytest.raises(ValueError, match="pose_meas"):
        TICK.forces([np.nan] * 6, N0, z, z, z)


@settings(max_examples=60, deadline=None)
@given(vec, vec)
def test_compiled_forward_kinematics_matches_numpy(u, d):
    from motionbridge.platform.kinematics import forward_kinematics, inverse_lengths

    x = N0 + 0.5 * _half * u
    q = inverse_lengths(GEOM, x)
    x0 = x - 1e-3 * d * TABLE1.vel
    fast, ref = TICK.forward_kinematics(q, x0), forward_kinematics(GEOM, q, x0)
    assert fast.ok and ref.ok and fast.iterations == ref.iterations
    np.testing.assert_allclose(fast.pose, ref.pose, atol=1e-12)


def test_compiled_forward_kinematics_reports_failures():
    from motionbridge.platform.kinematics import inverse_lengths

    q = inverse_lengths(GEOM, N0)
    bad = q.copy()
    bad[4] = 0.2
    res = TICK.forward_kinematics(bad, N0)
    assert not res.ok and res.pose is None and "length 4" in res.reason
    res = TICK.forward_kinematics(q, N0, cond_max=1.0)
    assert not res.ok and "singularity" in res.reason
    res = TICK.forward_kinematics(q + 0.3, N0, max_iter=1)
    assert not res.ok and "no convergence" in res.reason
