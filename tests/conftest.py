"""Test-suite settings: property tests are derandomized so every run (and CI) sees the same examples."""

from hypothesis import HealthCheck, settings

settings.register_profile(
    "motionbridge", derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile("motionbridge")


import os  # noqa: E402

import pytest  # noqa: E402


@pytest.fixture(autouse=True)
def _the_test_process_stays_at_normal_priority():
    """A command run in this process (``cli.main([...])``) that took its real-time settings would leave the
    whole test run at SCHED_FIFO with its memory locked (the browser and timing tests then starve): such
    a call must pass ``--no-realtime``. This fails the test that did it, and puts the process back."""
    yield
    if os.sched_getscheduler(0) != os.SCHED_OTHER:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        pytest.fail("this test left the test process at a real-time policy (a command run without --no-realtime)")
