"""``motionbridge fly``'s summary: ``ok`` means the manoeuvre did what its script is for.

The shipped takeoff lifts off and climbs; a gear retracted on the ground (the aircraft settles on its
belly), a touchdown beyond the gear's limit descent velocity, or a script's unmet expectation makes
``ok`` false, with the reason named."""

from pathlib import Path

import pytest

from motionbridge.commands.fly import fly, gear_limit_sink_mps, script_expectations, shipped_script
from motionbridge.config import load_config
from motionbridge.errors import UserError

CFG = load_config()


def test_the_shipped_takeoff_lifts_off_and_climbs():
    r = fly(CFG, "takeoff", start="runway")
    assert r["ok"], r["failures"]
    assert r["expect"] == {"liftoff_by_s": 35.0, "climb_ft": 250.0}
    assert r["liftoff_t_s"] is not None and r["liftoff_t_s"] <= 35.0
    assert r["climb_ft"] >= 250.0 and not r["final"]["on_wheels"]
    assert [e["event"] for e in r["events"]] == ["liftoff"]


def test_gear_retracted_on_the_ground_is_not_ok(tmp_path):
    """The gear comes up during the take-off run, before the aircraft lifts off (no rotation)."""
    script = tmp_path / "early_gear.csv"
    script.write_text("t_s,throttle,pitch,flaps,gear\n0,0,0,0,1\n1,1,0,0,1\n8,1,0,0,1\n8.1,1,0,0,0\n"
                      "20,1,0,0,0\n")
    r = fly(CFG, str(script), start="runway")
    assert not r["ok"]
    assert any(e["event"] == "gear_up_contact" for e in r["events"]), r["events"]
    assert any("touched the ground with the gear not down" in f for f in r["failures"]), r["failures"]


def test_a_dive_into_the_ground_is_a_hard_touchdown_and_not_ok(tmp_path):
    script = tmp_path / "dive.csv"
    script.write_text("t_s,pitch,throttle\n0,0,0\n2,-0.15,0\n90,-0.15,0\n")
    r = fly(CFG, str(script), start="approach", duration_s=90.0)
    assert not r["ok"]
    kinds = {e["event"] for e in r["events"]}
    assert "touchdown" in kinds and "hard_touchdown" in kinds, r["events"]
    assert r["max_touchdown_sink_fpm"] > r["gear_limit_sink_fpm"]
    assert any("beyond the gear's limit descent velocity" in f for f in r["failures"]), r["failures"]


def test_an_unmet_expectation_is_named(tmp_path):
    script = tmp_path / "taxi.csv"
    script.write_text("# expect: liftoff_by_s=10\nt_s,throttle\n0,0.2\n12,0.2\n")
    r = fly(CFG, str(script), start="runway")
    assert not r["ok"] and r["failures"] == ["the script expects lift-off by t=10 s; it lifted off never"]


@pytest.mark.parametrize("line, message", [("# expect: lift_by=3", "unknown expectation 'lift_by'"),
                                           ("# expect: climb_ft=high", "climb_ft needs a number")])
def test_a_bad_expectation_is_one_clear_error(tmp_path, line, message):
    script = tmp_path / "bad.csv"
    script.write_text(f"{line}\nt_s,throttle\n0,0.5\n")
    with pytest.raises(UserError, match=message):
        script_expectations(script)


def test_gear_limit_descent_velocity_follows_cs23_473():
    """V = 4.4 (W/S)^(1/4) ft/s, W/S in lbf/ft^2, clipped to [7, 10] ft/s. At the DA42's 1785 kg and
    16.29 m^2 (175.3 ft^2): W/S = 1785 * 2.20462 / 175.3 = 22.45 lbf/ft^2, V = 9.58 ft/s."""
    v_fps = gear_limit_sink_mps(1785.0, 16.29) / 0.3048
    assert v_fps == pytest.approx(4.4 * (1785.0 * 2.204623 / 175.34) ** 0.25, rel=1e-3)
    assert gear_limit_sink_mps(100.0, 16.29) / 0.3048 == pytest.approx(7.0)
    assert gear_limit_sink_mps(1e6, 16.29) / 0.3048 == pytest.approx(10.0)


def test_the_shipped_scripts_declare_what_they_are_for():
    assert script_expectations(Path(shipped_script("takeoff")))["liftoff_by_s"] > 0
