"""No monitor fires on a legitimate manoeuvre (issue 8): the shipped scripts flown engaged and the latency
test's full-aft pull at 150 KIAS, each through the whole runtime (offline, seeded, virtual CAN), end with
no fault and with margin on the valve monitor's residual. The valve-stuck scenario is still detected by
that monitor (``tests/test_faults.py``). Two processes (about a minute of wall time)."""

import multiprocessing as mp

import pytest

SCRIPTS = ("pull_aft", "pitch_doublet", "roll_30")


def _fly(name):
    from motionbridge.faults import fly_engaged

    r = fly_engaged(name, seed=1, channel=f"nofa-{name}")
    return name, r.faults, r.final_state, r.peak_residual_ratio, r.duration_s


def _latency(_):
    import numpy as np

    from motionbridge.commands.latency_test import measure
    from motionbridge.config import load_config
    from motionbridge.monitors import Monitors
    from motionbridge.supervisor import Supervisor

    faults, ratio = [], [0.0]
    fault, valves = Supervisor.fault, Monitors._valves

    def spy_fault(self, name, detail, t_s, open_loop=False):
        faults.append(f"{name}: {detail}")
        return fault(self, name, detail, t_s, open_loop=open_loop)

    def spy_valves(self, s, out, enabled, ev):
        valves(self, s, out, enabled, ev)
        ratio[0] = max(ratio[0], float(np.max(np.abs(self.last_residual) / self.last_residual_allowed)))

    Supervisor.fault, Monitors._valves = spy_fault, spy_valves
    probe = measure(load_config(), runs=1, live=False, threshold_deg=0.05, seed=1, channel="nofa-latency")
    return "latency_pull", tuple(faults), "done" if probe.done else "not done", ratio[0], None


@pytest.fixture(scope="module")
def flights():
    with mp.get_context("fork").Pool(2) as pool:
        jobs = [pool.apply_async(_latency, (None,))] + [pool.apply_async(_fly, (n,)) for n in SCRIPTS]
        return {r[0]: r for r in (j.get() for j in jobs)}


@pytest.mark.parametrize("name", SCRIPTS)
def test_scripted_manoeuvre_raises_no_fault(flights, name):
    _, faults, final, ratio, duration = flights[name]
    assert faults == ()
    assert final == "engaged"
    assert duration > 3.0
    assert 0.0 < ratio < 0.8  # the valve monitor's largest residual, as a fraction of what it allows


def test_latency_test_pull_raises_no_fault(flights):
    _, faults, done, ratio, _ = flights["latency_pull"]
    assert faults == (), faults
    assert done == "done"
    assert 0.0 < ratio < 0.8
