"""The cueing tick's safeguards and API against independent expectations: counters, rejected inputs
(step and step_block), stroke braking, a fade reversed mid-way, a singular pitch, the frame transforms
and the first-order hold; the same code without the JIT."""

import json
import math
import os
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from motionbridge.config import load_config
from motionbridge.conventions import G0_MPS2, T_euler, T_euler_d1, R_from_euler
from motionbridge.cueing import CueingInput, MotionCueing, blend, params_from_config
from motionbridge.cueing.frames import euler_rate_transform, euler_rate_transform_d1, rotation
from motionbridge.cueing.limiter import StrokeGuard
from motionbridge.platform.geometry import servoflight
from motionbridge.platform.kinematics import cylinder_references

GEOM = servoflight()
PARAMS = params_from_config(load_config())
LEVEL_F = np.array([0.0, 0.0, -G0_MPS2])
FIELDS = ("x", "x_d1", "x_d2", "x_d3")


def _cueing(params=PARAMS, engaged=True, guard=True):
    g = StrokeGuard(GEOM, params.limits.stroke_margin_m) if guard else None
    return MotionCueing(params, GEOM.neutral_pose, g, engaged=engaged)


def _aggressive(seed, n, amp, hold):
    rng = np.random.default_rng(seed)
    rep = lambda a: np.repeat(a, hold, axis=0)[:n]  # noqa: E731
    f = rep(rng.normal(0, amp, (n // hold + 1, 3))) + LEVEL_F
    w = rep(rng.normal(0, amp / 10, (n // hold + 1, 3)))
    w1 = rep(rng.normal(0, amp, (n // hold + 1, 3)))
    e = np.clip(rep(rng.normal(0, 0.5, (n // hold + 1, 3))), -1.2, 1.2)
    return np.stack([f, w, w1, e], axis=1)  # (n, 4, 3) blocks


def _rows(refs):
    return np.array([np.concatenate([r.x, r.x_d1, r.x_d2, r.x_d3]) for r in refs])


def _c3_and_strokes(out, dt):
    """x, x', x'' are the integrals of the reported jerk; every cylinder inside its stroke."""
    j = out[:-1, 18:24]
    assert np.all(np.isfinite(out))
    assert np.allclose(np.diff(out[:, 12:18], axis=0), dt * j, atol=1e-9)
    for row in out[::20]:
        assert cylinder_references(GEOM, row[:6], row[6:12], row[12:18], row[18:24]).ok


def test_counters_count_ticks_limiting_and_nothing_at_rest():
    m = _cueing()
    for _ in range(300):
        m.step(CueingInput.level())
    c = m.counters
    assert c.ticks == 300 and c.any_limited == 0 and c.workspace_limited == [0] * 6
    assert c.tilt_rate_limited == [0, 0] and c.stroke_braking == 0 and c.infeasible == 0
    blocks = _aggressive(3, 3000, 60.0, 20)
    for b in blocks:
        m.step_block(b)
    c = m.counters
    assert c.ticks == 3300
    # any_limited counts ticks with at least one workspace axis acting: at least the busiest axis'
    # count, at most their sum and the ticks
    assert max(c.workspace_limited) <= c.any_limited <= min(sum(c.workspace_limited), c.ticks)
    assert c.any_limited > 0 and sum(c.tilt_rate_limited) > 0 and c.infeasible == 0
    d = c.as_dict()
    assert d["ticks"] == 3300 and d["workspace_limited_ticks"] == c.any_limited
    assert list(d["workspace_limited"]) == ["surge", "sway", "heave", "roll", "pitch", "yaw"]


def test_the_tilt_rate_limit_holds_the_tilt_rate():
    """A 4 m/s^2 surge step asks for a tilt of ~14 deg within the tilt filter's time constant: the
    tilt rate stays at its configured bound (plus the pitch high-pass, here zero) and the counter sees it."""
    m = _cueing()
    f = LEVEL_F + np.array([4.0, 0.0, 0.0])
    refs = [m.step(f_pilot_B_mps2=f, omega_B_radps=np.zeros(3), omega_d1_B_radps2=np.zeros(3),
                   euler_rad=np.zeros(3)) for _ in range(3000)]
    rate = np.array([r.x_d1[4] for r in refs])
    assert np.max(np.abs(rate)) <= PARAMS.tilt_limits.rate_max_rad_s + 1e-6
    assert m.counters.tilt_rate_limited[1] > 0


@pytest.mark.parametrize("path", ["step", "step_block"])
def test_rejected_inputs_hold_the_last_reference_and_change_nothing(path):
    m, twin = _cueing(), _cueing()
    blocks = _aggressive(2, 400, 10.0, 25)
    for b in blocks[:200]:
        m.step_block(b)
        twin.step_block(b)
    good = blocks[200]
    bads = [("f_pilot_B_mps2", 0, [np.nan, 0.0, 1.0], "f_pilot_B_mps2 must be finite"),
            ("omega_B_radps", 1, [0.0, np.inf, 0.0], "omega_B_radps must be finite"),
            ("euler_rad", 3, [np.inf, 0.0, 0.0], "euler_rad must be finite"),
            ("omega_d1_B_radps2", 2, [0.0, 0.0, -np.inf], "omega_d1_B_radps2 must be finite")]
    for name, row, bad, match in bads:
        last = m.last_reference
        with pytest.raises(ValueError, match=match) as exc:
            if path == "step":
                kw = dict(zip(("f_pilot_B_mps2", "omega_B_radps", "omega_d1_B_radps2", "euler_rad"), good))
                m.step(**{**kw, name: np.array(bad)})
            else:
                b = good.copy()
                b[row] = bad
                m.step_block(b)
        assert str(exc.value).startswith("cueing input rejected, holding the last reference: ")
        assert m.last_reference is last
    with pytest.raises(ValueError, match=r"shape \(4, 3\)"):
        m.step_block(np.zeros((3, 3)))
    assert m.counters.rejected_inputs == 5 and m.counters.ticks == 200
    # nothing changed: the rest of the run equals the twin's, which never saw the bad inputs
    for b in blocks[200:]:
        a, c = m.step_block(b), twin.step_block(b)
        for n in FIELDS:
            assert np.array_equal(getattr(a, n), getattr(c, n))


def test_step_block_is_step_of_the_block_and_leaves_the_buffer_alone():
    a, b = _cueing(), _cueing()
    buf = np.empty((4, 3))
    for blk in _aggressive(7, 600, 20.0, 40):
        buf[:] = blk
        before = buf.copy()
        x = a.step_block(buf)
        assert np.array_equal(buf, before)
        y = b.step(CueingInput(*blk))
        for n in FIELDS:
            assert np.array_equal(getattr(x, n), getattr(y, n))
    # a float32 or list block takes the checked path with the same result
    blk = _aggressive(8, 1, 5.0, 1)[0]
    x = a.step_block(blk.astype(np.float32).tolist())
    y = b.step(CueingInput(*blk.astype(np.float32)))
    assert np.array_equal(x.x, y.x)


def test_stroke_braking_keeps_the_cylinders_inside_their_strokes():
    """The classical washout under 6 g random steps drives the reference into the stroke guard's
    braking mode; the reference stays C3 (to the classical washout's acceleration steps) and inside."""
    m = _cueing(replace(PARAMS, algorithm="classical"))
    out = _rows([m.step_block(b) for b in _aggressive(0, 3000, 30.0, 60)])
    assert m.counters.stroke_braking > 0
    assert m.counters.infeasible == 0
    _c3_and_strokes(out, PARAMS.dt_s)


def test_a_fade_reversed_midway_stays_c3_and_ends_at_neutral():
    m = _cueing(engaged=False)
    blocks = _aggressive(21, 6000, 3.0, 100)
    refs = []
    gains = []
    for k, b in enumerate(blocks):
        if k == 500:
            m.engage(1.5)
        elif k == 1300:  # reversed half-way through the fade
            m.disengage(1.0)
        elif k == 1800:
            m.engage(0.7)
        elif k == 4000:
            m.disengage(1.2)
        gains.append(m.fade_gain)
        refs.append(m.step_block(b))
    # faded out, the tilt returns at its rate limit: wait for it in level flight
    refs += [m.step(CueingInput.level()) for _ in range(8000)]
    out = _rows(refs)
    _c3_and_strokes(out, PARAMS.dt_s)
    g = np.array(gains)
    assert np.all(g[:500] == 0.0) and 0.0 < g[1300] < 1.0 and g[-1] == 0.0 and m.fade_gain == 0.0
    assert np.max(np.abs(np.diff(g))) < 0.01  # the gain itself has no step at the reversals
    assert np.max(np.abs(out[:500, :6] - GEOM.neutral_pose)) < 1e-12
    assert np.max(np.abs(out[2500:4000, :6] - GEOM.neutral_pose)) > 1e-3  # motion while engaged
    assert np.allclose(out[-1, :6], GEOM.neutral_pose, atol=1e-6) and np.allclose(out[-1, 6:], 0.0, atol=1e-5)


def test_a_singular_platform_pitch_is_rejected_and_changes_nothing():
    m = _cueing()
    s = m.state[0]
    s.ref[0, 4] = math.pi / 2 - m.neutral[4]  # a corrupted state: the platform at 90 deg pitch
    before = m.state.copy()
    with pytest.raises(ValueError, match="singular at pitch"):
        m.step(CueingInput.level())
    assert m.state.tobytes() == before.tobytes()
    assert m.counters.rejected_inputs == 1 and m.counters.ticks == 0


def test_a_non_finite_reference_is_refused():
    m = _cueing()
    m.state[0].ref[1, 0] = np.inf  # a corrupted state: infinite surge velocity
    with pytest.raises(ValueError, match="PoseReference.x_d1"):
        m.step(CueingInput.level())


def test_references_are_read_only_and_fresh():
    m = _cueing()
    a = m.step(CueingInput.level())
    b = m.step(CueingInput.level())
    for n in FIELDS:
        x = getattr(a, n)
        assert x.shape == (6,) and x.dtype == np.float64 and not x.flags.writeable
        assert not np.shares_memory(x, getattr(b, n))
    assert m.last_reference is b


def test_blend_is_the_first_order_hold():
    rng = np.random.default_rng(4)
    b0, b1 = rng.normal(0, 10, (4, 3)), rng.normal(0, 10, (4, 3))
    out = np.empty((4, 3))
    for a in (0.0, 0.25, 0.5, 1.0):
        blend(b0, b1, a, out)
        assert np.allclose(out, b0 + a * (b1 - b0), rtol=0, atol=1e-12)
    blend(b0, b1, 0.0, out)
    assert np.array_equal(out, b0)
    blend(b0, b1, 1.0, out)
    assert np.array_equal(out, b1)


def test_frame_transforms_are_the_conventions_and_T_d1_is_the_derivative_of_T():
    rng = np.random.default_rng(5)
    for _ in range(50):
        beta = rng.uniform(-1.2, 1.2, 3)
        rate = rng.normal(0, 1, 3)
        assert np.allclose(rotation(*beta), R_from_euler(beta), atol=1e-15)
        assert np.allclose(euler_rate_transform(beta[0], beta[1]), T_euler(beta), atol=1e-13)
        assert np.allclose(euler_rate_transform_d1(beta[0], beta[1], rate[0], rate[1]), T_euler_d1(beta, rate),
                           atol=1e-12)
        h = 1e-6
        fd = (T_euler(beta + h * rate) - T_euler(beta - h * rate)) / (2 * h)
        assert np.allclose(euler_rate_transform_d1(beta[0], beta[1], rate[0], rate[1]), fd, atol=1e-6)


def test_the_same_code_runs_without_the_jit():
    """NUMBA_DISABLE_JIT=1: the tick's functions run as Python and give the compiled references."""
    blocks = _aggressive(9, 60, 20.0, 10)
    m = _cueing()
    jit = _rows([m.step_block(b) for b in blocks])
    code = ("import json, sys, numpy as np\n"
            "from tests.test_cueing_behaviour import _cueing, _aggressive, _rows\n"
            "m = _cueing()\n"
            "print(json.dumps(_rows([m.step_block(b) for b in _aggressive(9, 60, 20.0, 10)]).tolist()))\n")
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=root,
                         timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    py = np.array(json.loads(res.stdout.strip().splitlines()[-1]))
    assert np.allclose(py, jit, rtol=1e-9, atol=1e-9)
