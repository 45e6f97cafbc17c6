"""Cueing filters and scaling against independent references (scipy.signal closed forms)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal

from motionbridge.conventions import G0_MPS2
from motionbridge.cueing.filters import (
    c3_highpass,
    classical_highpass2,
    classical_highpass3,
    classical_lowpass2,
    step_onset_s,
    tilt_lowpass,
)
from motionbridge.cueing.scaling import ChannelScaling

DT = 0.001


def _simulate(chain, u, dt=DT):
    d = chain.discretise(dt)
    z = np.zeros(chain.order)
    out = np.empty((len(u), 4))
    for k, uk in enumerate(u):
        out[k] = d.outputs(z, uk)
        z = d.advance(z, uk)
    return out


def _row_tf(chain, r):
    """Transfer function of derivative row r: s^r * position tf (scipy.signal, continuous)."""
    num = np.polymul(chain.num, [1.0] + [0.0] * r)
    return signal.lti(num, chain.den)


@pytest.mark.parametrize("chain", [
    c3_highpass(0.5, 1.2, 30.0),
    c3_highpass(0.3, 2.2, 25.0),
    tilt_lowpass(0.6, 2.0),
])
def test_c3_chains_match_continuous_step_response_in_every_row(chain):
    n = 4000
    out = _simulate(chain, np.ones(n))
    t = np.arange(n) * DT
    for r in range(4):
        _, y = signal.step(_row_tf(chain, r), T=t) if r < 3 else (None, None)
        if r == 3:
            # jerk = s^3 pos: relative degree 0; step response via impulse of s^2 pos plus the feedthrough
            num = np.polymul(chain.num, [1.0, 0.0, 0.0, 0.0])
            q, rem = np.polydiv(num, chain.den)
            _, y = signal.step(signal.lti(rem, chain.den), T=t)
            y = y + q[-1]
        scale = max(np.max(np.abs(y)), 1e-12)
        assert np.max(np.abs(out[:, r] - y)) <= 1e-6 * scale, f"row {r}"


def test_c3_printed_eq52_is_the_special_case_of_equal_poles():
    w = 1.7
    ch = c3_highpass(0.8, w, w)
    # acceleration tf = s^2 * position tf = k s^3 / (s + w)^4 with k = K w
    assert np.allclose(ch.den, [1.0, 4 * w, 6 * w**2, 4 * w**3, w**4])
    assert math.isclose(ch.num[0], 0.8 * w)


def test_frequency_response_matches_scipy_and_a_fitted_simulation():
    ch = c3_highpass(0.5, 1.0, 30.0)
    w = np.array([0.3, 1.0, 5.0])
    _, H = signal.freqs(ch.num, ch.den, worN=w)
    assert np.allclose(ch.frequency_response(w), H)
    # discrete simulation of a sinusoid, fitted after the transient: acceleration row vs s^2 H
    for wk, Hk in zip(w, H):
        period = 2 * math.pi / wk
        t_end = 25.0 + 2 * period
        n = int(round(t_end / DT))
        t = np.arange(n) * DT
        out = _simulate(ch, np.sin(wk * t))
        sel = t >= t_end - 2 * period
        M = np.column_stack([np.sin(wk * t[sel]), np.cos(wk * t[sel])])
        a, b = np.linalg.lstsq(M, out[sel, 2], rcond=None)[0]
        G = (-(wk**2)) * Hk
        assert abs(math.hypot(a, b) - abs(G)) <= 2e-3 * abs(G)
        lag = wk * DT / 2  # the input is held over each tick
        assert abs(math.atan2(b, a) - (np.angle(G) - lag)) <= 2e-3


def test_washout_returns_to_neutral_and_tilt_holds_eq53():
    n = 30000
    for ch in (c3_highpass(0.5, 1.2, 30.0), classical_highpass3(0.5, 1.2, 1.0, 0.3)):
        out = _simulate(ch, np.ones(n))
        assert abs(out[-1, 0]) < 1e-3 * np.max(np.abs(out[:, 0]))
        assert abs(out[-1, 1]) < 1e-3 * np.max(np.abs(out[:, 1]))
    for ch in (tilt_lowpass(0.6, 2.0), classical_lowpass2(0.6, 2.0, 1.0)):
        out = _simulate(ch, np.full(n, 2.0))
        assert math.isclose(out[-1, 0], 0.6 * 2.0 / G0_MPS2, rel_tol=1e-6)


def test_classical_filters_step_response_and_jump_in_acceleration():
    ch = classical_highpass2(0.5, 1.0, 1.0)
    n = 3000
    out = _simulate(ch, np.ones(n))
    t = np.arange(n) * DT
    # position = K/(s+1)^2 step: K (1 - e^-t (1 + t)); acceleration jumps to K at once
    assert np.allclose(out[:, 0], 0.5 * (1 - np.exp(-t) * (1 + t)), atol=1e-9)
    assert math.isclose(out[0, 2], 0.5)


def test_c3_acceleration_is_continuous_on_a_step_classical_is_not():
    n = 200
    u = np.r_[np.zeros(50), np.ones(n - 50)]
    c3 = _simulate(c3_highpass(0.5, 1.2, 30.0), u)
    cl = _simulate(classical_highpass3(0.5, 1.2, 1.0, 0.3), u)
    assert np.max(np.abs(np.diff(c3[:, 2]))) <= DT * np.max(np.abs(c3[:, 3])) * 1.01
    assert np.max(np.abs(np.diff(cl[:, 2]))) > 0.4


def test_step_onset_definition():
    t = np.arange(0, 2, 0.001)
    y = np.where(t >= 1.0, 1 - np.exp(-(t - 1.0) * 30.0), 0.0)
    assert math.isclose(step_onset_s(t, y, 1.0), math.log(2) / 30.0, abs_tol=1.5e-3)


# ---------------------------------------------------------------- scaling (eq 48, corrected)
@given(x=st.floats(-50, 50), rho=st.floats(1 / 3, 1.0), gain=st.floats(0.2, 3.0), xmax=st.floats(0.5, 20))
@settings(max_examples=200, deadline=None, derandomize=True)
def test_scaling_is_odd_monotone_and_saturates_smoothly(x, rho, gain, xmax):
    s = ChannelScaling(gain, xmax, rho * gain * xmax)
    assert s(-x) == -s(x)
    h = 1e-6 * xmax
    assert s(x + h) >= s(x) - 1e-12
    assert abs(s(x)) <= s.output_max + 1e-12
    c0, c1, c2, c3 = s.coefficients
    X = xmax
    assert c0 == 0.0
    assert math.isclose(c1 * X + c2 * X**2 + c3 * X**3, s.output_max, rel_tol=1e-9)
    assert abs(c1 + 2 * c2 * X + 3 * c3 * X**2) <= 1e-9 * max(1.0, c1)  # C1 join with the saturation


def test_scaling_small_signal_gain_and_bad_parameters():
    s = ChannelScaling(0.8, 5.0, 3.0)
    assert math.isclose(s(1e-6) / 1e-6, 0.8, rel_tol=1e-5)
    with pytest.raises(ValueError, match="output_max / \\(gain \\* input_max\\)"):
        ChannelScaling(1.0, 5.0, 6.0)
    with pytest.raises(ValueError, match="gain"):
        ChannelScaling(0.0, 5.0, 3.0)
