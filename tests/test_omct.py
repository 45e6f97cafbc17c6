"""OMCT runner: fitted gain/phase of the cueing chain against the filters' analytic frequency response."""

import math

import numpy as np
import pytest

from motionbridge.config import load_config
from motionbridge.conventions import G0_MPS2
from motionbridge.cueing.filters import c3_highpass, tilt_lowpass
from motionbridge.cueing.limiter import StrokeGuard
from motionbridge.cueing.omct import CHANNELS, FREQUENCIES_RAD_S, cueing_factory, fit_sine, run_channel, settle_time_s
from motionbridge.cueing.params import params_from_config
from motionbridge.platform.geometry import servoflight

GEOM = servoflight()
PARAMS = params_from_config(load_config())
FREQS = (0.4, 2.5, 10.0)


def _describing_gain(scaling, amp):
    """Fundamental gain of eq 48's odd cubic for a sinusoid of amplitude amp (below saturation)."""
    _, c1, c2, c3 = scaling.coefficients
    return c1 + 8.0 / (3.0 * math.pi) * c2 * amp + 0.75 * c3 * amp**2


def _analytic(name, w):
    """Linear response of the filters, with the scaling's describing-function gain at the OMCT amplitude."""
    from motionbridge.cueing.omct import default_amplitude

    ch = {c.name: c for c in CHANNELS}[name]
    amp = default_amplitude(ch, w)
    s = 1j * w
    p, sc = PARAMS.c3, PARAMS.scaling
    tilt = tilt_lowpass(p.tilt.gain, p.tilt.omega_rad_s).frequency_response(w) * G0_MPS2

    def hp(c):
        f = getattr(p, c)
        return c3_highpass(f.gain, f.omega_hp_rad_s, f.omega_c_rad_s).frequency_response(w) * s**2

    if name == "pitch":  # Euler acceleration amp w^2 through pitch scaling; f_x = g sin(theta) through surge's
        return hp("pitch") * _describing_gain(sc.pitch, amp * w * w) + tilt * _describing_gain(sc.surge, G0_MPS2 * amp)
    if name == "yaw":
        return hp("yaw") * _describing_gain(sc.yaw, amp * w * w)
    if name == "surge_to_pitch":
        return tilt * _describing_gain(sc.surge, amp)
    return hp(name) * _describing_gain(getattr(sc, name), amp)


def test_frequencies_are_the_omct_set():
    assert len(FREQUENCIES_RAD_S) == 12
    assert math.isclose(FREQUENCIES_RAD_S[0], 0.1) and math.isclose(FREQUENCIES_RAD_S[-1], 10**1.2)


def test_fit_sine_recovers_amplitude_and_phase_with_drift():
    t = np.arange(0, 2 * math.pi / 1.3 * 3, 0.001)
    y = 0.7 * np.sin(1.3 * t + 0.4) + 0.2 + 0.05 * t
    f = fit_sine(t, y, 1.3)
    assert math.isclose(f.amplitude, 0.7, rel_tol=1e-9) and math.isclose(f.phase_rad, 0.4, abs_tol=1e-9)


@pytest.mark.parametrize("name", ["pitch", "surge", "heave", "yaw", "surge_to_pitch"])
def test_cueing_chain_matches_the_analytic_response(name):
    ch = {c.name: c for c in CHANNELS}[name]
    fac = cueing_factory(PARAMS, GEOM.neutral_pose, StrokeGuard(GEOM, PARAMS.limits.stroke_margin_m))
    r = run_channel(ch, fac, GEOM.neutral_pose, settle_time_s(PARAMS), FREQS, periods=1,
                    limited_count=lambda s: s.limited_ticks)
    H = [_analytic(name, w) for w in FREQS]
    assert np.all(r.limited == 0)
    for k, w in enumerate(FREQS):
        dt = min(0.02, max(1e-3, 0.005 / w))
        assert abs(r.gain[k] - abs(H[k])) <= 0.015 * abs(H[k]) + 1e-5, (w, r.gain[k], abs(H[k]))
        expected = math.degrees(np.angle(H[k])) - math.degrees(w * dt / 2)  # input held over each tick
        assert abs((r.phase_deg[k] - expected + 180) % 360 - 180) <= 0.5, (w, r.phase_deg[k], expected)


def test_rotation_to_translation_cross_channels_are_zero_for_c3():
    """Gravity is removed with the aircraft attitude: a pure rotation asks for no translation."""
    fac = cueing_factory(PARAMS, GEOM.neutral_pose, StrokeGuard(GEOM, PARAMS.limits.stroke_margin_m))
    ch = {c.name: c for c in CHANNELS}["pitch_to_surge"]
    r = run_channel(ch, fac, GEOM.neutral_pose, 2.0, (2.5,), periods=1)
    assert r.gain[0] < 1e-9 and math.isnan(r.phase_deg[0])
