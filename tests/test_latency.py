"""The transport-delay test: delays below the limit, and an artificial extra lag shows up in full."""

import copy

import numpy as np
import pytest

from motionbridge.commands.latency_test import measure
from motionbridge.config import load_config
from motionbridge.latency import LIMIT_MS, passes


@pytest.fixture(scope="module")
def baseline():
    return measure(load_config(), runs=1, live=False, threshold_deg=0.05, seed=1, channel="lat-base")


def test_both_styles_are_below_the_limit(baseline):
    styles = sorted(r.style for r in baseline.results)
    assert styles == ["pilot", "regulatory"]
    assert passes(baseline.results, LIMIT_MS)
    for r in baseline.results:
        assert r.flight_model_ms >= 0 and r.cueing_ms >= 0
        assert abs(r.flight_model_ms + r.cueing_ms + r.platform_ms - r.delay_ms) < 1e-6


def test_a_known_added_delay_shows_up_within_two_ticks(baseline):
    """20 ticks of extra reference delay add 20 ms to the measured delay, within two ticks: the crossing
    of the 0.05 deg threshold by the encoder-measured pitch is resolved to a tick and moves by a tick
    with the platform's residual motion at that moment (seen: +19 and +18 ms for the pilot style across
    a change of the plant's RHS at the rounding level, +20 ms for the regulatory style)."""
    cfg = copy.deepcopy(load_config())
    cfg["runtime"]["extra_reference_delay_ticks"] = 20
    delayed = measure(cfg, runs=1, live=False, threshold_deg=0.05, seed=1, channel="lat-delayed")
    for style in ("pilot", "regulatory"):
        d0 = next(r.delay_ms for r in baseline.results if r.style == style)
        d1 = next(r.delay_ms for r in delayed.results if r.style == style)
        assert d1 - d0 == pytest.approx(20.0, abs=2.0 + 1e-6), style  # two ticks (plus rounding of the stamps)
