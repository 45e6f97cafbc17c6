"""Test-suite settings: property tests are derandomized so every run (and CI) sees the same examples."""

from hypothesis import HealthCheck, settings

settings.register_profile(
    "motionbridge", derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile("motionbridge")
