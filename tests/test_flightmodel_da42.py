"""The DA42 model against published figures (aircraft/DA42/README.md lists each one and its source).

Each check is within 10 % of the cited figure, at the mass the figure refers to:
* stall, flaps UP, 1785 kg: 64 KIAS; stall, flaps LDG (gear down), 1785 kg: 57 KIAS
  (DA42 AFM airspeed-indicator markings: lower end of the green and white arcs);
* cruise at 85 % power, 5000 ft, 1700 kg: 165-170 KTAS (Plane & Pilot, Aug 2005), taken as 167.5;
* rate of climb at maximum continuous power (100 %), sea level, 88 KIAS (Vy), 1700 kg: 1280 ft/min.
"""

from __future__ import annotations

import pytest

from motionbridge.conventions import FPM_TO_MPS, KT_TO_MPS
from motionbridge.flightmodel import FlightModelParams
from motionbridge.flightmodel.performance import climb_rate_at_power, level_speed_at_power, stall_speed

EMPTY_KG = 1251.0
FUEL_KG = (54.43, 54.43)   # the model's default fuel (2 x 120 lb)


def payload_for(mass_kg: float):
    """Pilot and co-pilot 80 kg each, the rest on the rear seats, to reach ``mass_kg``."""
    rest = mass_kg - EMPTY_KG - sum(FUEL_KG) - 160.0
    assert rest >= 0.0
    return (80.0, 80.0, rest / 2, rest / 2, 0.0, 0.0)


P = FlightModelParams()


@pytest.mark.parametrize("flaps, published_kias", [(0, 64.0), (2, 57.0)])
def test_stall_speed_within_10_percent(flaps, published_kias):
    r = stall_speed(P, flaps, payload_kg=payload_for(1785.0), fuel_kg=FUEL_KG)
    assert r.mass_kg == pytest.approx(1785.0, abs=0.5)
    kias = r.stall_ias_mps / KT_TO_MPS
    assert abs(kias - published_kias) <= 0.10 * published_kias, kias


def test_cruise_tas_at_85_percent_within_10_percent():
    r = level_speed_at_power(P, 5000 * 0.3048, 0.85, payload_kg=payload_for(1700.0), fuel_kg=FUEL_KG)
    assert r.throttle == pytest.approx(0.85, abs=0.003)
    ktas = r.tas_mps / KT_TO_MPS
    assert abs(ktas - 167.5) <= 0.10 * 167.5, ktas
    assert abs(ktas - 172.0) <= 0.10 * 172.0, ktas   # the general "cruise 172 KTAS" figure too


def test_climb_rate_at_max_continuous_power_within_10_percent():
    r = climb_rate_at_power(P, 0.0, 88.0 * KT_TO_MPS, 0.999, payload_kg=payload_for(1700.0),
                            fuel_kg=FUEL_KG, terrain_elevation_m=-300.0)
    fpm = r.climb_rate_mps / FPM_TO_MPS
    assert abs(fpm - 1280.0) <= 0.10 * 1280.0, fpm


def test_more_mass_stalls_faster_and_flaps_lower_the_stall():
    light = stall_speed(P, 0, payload_kg=payload_for(1550.0), fuel_kg=FUEL_KG).stall_ias_mps
    heavy = stall_speed(P, 0, payload_kg=payload_for(1785.0), fuel_kg=FUEL_KG).stall_ias_mps
    ldg = stall_speed(P, 2, payload_kg=payload_for(1785.0), fuel_kg=FUEL_KG).stall_ias_mps
    # lift ~ V^2: Vs scales with sqrt(mass) to within the dynamic-entry error
    assert heavy / light == pytest.approx((1785.0 / 1550.0) ** 0.5, rel=0.04)
    assert ldg < heavy
