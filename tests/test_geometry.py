"""Platform geometry: the shipped layout, its validation, custom layouts from the configuration."""

import dataclasses
import tomllib
from importlib import resources

import numpy as np
import pytest

from motionbridge.config import ConfigError, load_config
from motionbridge.experiments.workspace import run_workspace
from motionbridge.platform.geometry import PlatformGeometry, ServoFlightLayout, geometry_from_config, servoflight
from motionbridge.platform.limits import TABLE1


def test_shipped_toml_matches_the_documented_dataclass_defaults():
    text = (resources.files("motionbridge") / "defaults" / "platform.toml").read_text()
    table = tomllib.loads(text)["platform"]["servoflight"]
    defaults = ServoFlightLayout()
    for f in dataclasses.fields(ServoFlightLayout):
        value = table[f.name]
        assert (tuple(value) if isinstance(value, list) else value) == getattr(defaults, f.name), f.name


def test_paper_cylinder_forces_at_8_bar():
    g = servoflight()
    push = g.max_push_force_n(8e5)
    assert push[0] == pytest.approx(2494, abs=1)  # FACTS: 63 mm at 8 bar (the paper prints 2441 N)
    assert push[6] == pytest.approx(9817, abs=1)  # 125 mm at 8 bar, as the paper prints


def test_every_table1_single_axis_limit_is_reachable():
    data = run_workspace(servoflight(), samples=200)
    assert data["ok"], data
    for row in data["axes"]:
        assert row["reachable_min"] <= row["table1_min"] + 1e-9 and row["reachable_max"] >= row["table1_max"] - 1e-9
    assert data["worst_condition_number"] < data["condition_limit"]
    for c in data["cylinders"]:
        assert c["length_limit_min_m"] <= c["length_used_min_m"] and c["length_used_max_m"] <= c["length_limit_max_m"]


def test_a_platform_too_small_for_table1_fails_the_workspace_check():
    g = servoflight(ServoFlightLayout(outer_stroke_m=0.8, mid_stroke_m=0.7, neutral_height_m=1.5))
    data = run_workspace(g, samples=50)
    assert not data["ok"]
    assert not all(row["ok"] for row in data["axes"])


@pytest.mark.parametrize(
    "change, needle",
    [
        ({"mass_kg": -1.0}, "mass_kg must be in"),
        ({"bore_m": np.array([0.063] * 6 + [0.0])}, "bore_m must be positive"),
        ({"rod_m": np.array([0.07] * 7)}, "rod_m must be smaller"),
        ({"neutral_pose": np.array([0, 0, -3.0, 0, 0, 0])}, "neutral_pose puts cylinder"),
        ({"inertia_cg_C_kgm2": -np.eye(3)}, "positive definite"),
        ({"top_joints_C_m": np.zeros((5, 3))}, "top_joints_C_m must have shape"),
    ],
)
def test_bad_geometry_is_rejected_with_the_field_named(change, needle):
    g = servoflight()
    fields = {f.name: getattr(g, f.name) for f in dataclasses.fields(PlatformGeometry)}
    with pytest.raises(ValueError, match=needle):
        PlatformGeometry(**{**fields, **change})


def test_custom_6_6_layout_from_config(tmp_path):
    g = servoflight()
    f = tmp_path / "custom.toml"
    rows = lambda a: "[" + ", ".join("[" + ", ".join(repr(float(v)) for v in r) + "]" for r in a) + "]"  # noqa: E731
    vec = lambda a: "[" + ", ".join(repr(float(v)) for v in a) + "]"  # noqa: E731
    f.write_text(
        "[platform]\nlayout = 'custom'\n[platform.custom]\n"
        f"base_joints_B_m = {rows(g.base_joints_B_m * 1.1)}\n"
        f"top_joints_C_m = {rows(g.top_joints_C_m)}\n"
        f"mid_base_B_m = {vec(g.mid_base_B_m)}\nmid_top_C_m = {vec(g.mid_top_C_m)}\n"
        f"retracted_length_m = {vec(g.retracted_length_m)}\nstroke_m = {vec(g.stroke_m)}\n"
        f"bore_m = {vec(g.bore_m)}\nrod_m = {vec(g.rod_m)}\nmass_kg = 600.0\n"
        f"cg_C_m = {vec(g.cg_C_m)}\ninertia_cg_C_kgm2 = {rows(g.inertia_cg_C_kgm2)}\n"
        f"neutral_pose = {vec(g.neutral_pose)}\n"
    )
    custom = geometry_from_config(load_config(f))
    assert custom.name == "custom" and custom.mass_kg == 600.0
    np.testing.assert_allclose(custom.base_joints_B_m, g.base_joints_B_m * 1.1)


def test_custom_layout_errors_name_the_field(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text("[platform]\nlayout = 'custom'\n[platform.custom]\nmass_kg = 1.0\n")
    with pytest.raises(ConfigError, match=r"platform\.custom\.base_joints_B_m: required"):
        geometry_from_config(load_config(f))
    f.write_text("[platform]\nlayout = 'hexapod'\n")
    with pytest.raises(ConfigError, match="platform.layout: must be"):
        geometry_from_config(load_config(f))
    f.write_text("[platform.servoflight]\nouter_stroke_m = -1.0\n")
    with pytest.raises(ConfigError, match=r"platform\.servoflight: outer_stroke_m must be in"):
        geometry_from_config(load_config(f))


def test_table1_is_converted_to_z_down():
    assert TABLE1.lo[2] == pytest.approx(-1.85) and TABLE1.hi[2] == pytest.approx(-1.2)
    assert np.degrees(TABLE1.hi[4]) == pytest.approx(25.0)
