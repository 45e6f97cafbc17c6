"""The command line: help, JSON output, one-line errors for user mistakes."""

import json
import subprocess
import sys

from motionbridge.cli import main


def _run(*args):
    return subprocess.run([sys.executable, "-m", "motionbridge", *args], capture_output=True, text=True, timeout=300)


def test_help_lists_the_subcommands():
    r = _run("--help")
    assert r.returncode == 0
    for name in ("experiment", "bench"):
        assert name in r.stdout


def test_workspace_json(capsys):
    assert main(["experiment", "workspace", "--json", "--samples", "100"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["ok"] is True and isinstance(data["worst_condition_number"], float)
    assert [a["axis"] for a in data["axes"]] == ["x", "y", "z", "roll", "pitch", "yaw"]
    for a in data["axes"]:
        assert set(a) >= {"axis", "table1_min", "table1_max", "reachable_min", "reachable_max", "ok"}
    heave = data["axes"][2]
    assert (heave["table1_min"], heave["table1_max"]) == (1.2, 1.85)  # height above the floor, as Table 1


def test_workspace_exits_nonzero_when_out_of_reach(tmp_path, capsys):
    f = tmp_path / "small.toml"
    f.write_text("[platform.servoflight]\nouter_stroke_m = 0.8\nmid_stroke_m = 0.7\nneutral_height_m = 1.5\n")
    assert main(["experiment", "workspace", "--json", "--samples", "20", "--config", str(f)]) == 1
    assert json.loads(capsys.readouterr().out)["ok"] is False


def test_user_mistakes_are_one_line_without_traceback(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text("[platform.servoflight]\nmass_kg = 'heavy'\n")
    r = _run("experiment", "workspace", "--config", str(f))
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "Traceback" not in r.stderr
    assert "platform.servoflight.mass_kg: must be a number" in r.stderr
    r = _run("experiment", "workspace", "--config", str(tmp_path / "missing.toml"))
    assert r.returncode == 2 and "cannot read" in r.stderr and "Traceback" not in r.stderr


def test_bench_quick_json(capsys):
    assert main(["bench", "--quick", "--json", "--stages"]) == 0
    data = json.loads(capsys.readouterr().out)
    for key in ("references_us_median", "references_us_p99", "forward_kinematics_us_median"):
        assert data[key] > 0
    assert data["closed_loop_state"] == "engaged"
    st = data["stage_us"]
    top = ("operator_commands", "flight_model", "cueing_input", "cueing", "receive", "supervisor", "trusted_readings",
           "servo", "monitors", "valve_override", "send", "node", "snapshot")
    assert all(st[k]["per_tick"] > 0 and st[k]["p50"] > 0 for k in top + ("node_read_bus", "plant", "tick"))
    # the stages are disjoint parts of the tick (the plant and the node's bus reading inside the node)
    assert sum(st[k]["per_tick"] for k in top) <= st["tick"]["per_tick"]
    assert st["plant"]["per_tick"] + st["node_read_bus"]["per_tick"] <= st["node"]["per_tick"]
