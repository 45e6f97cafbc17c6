"""The dashboard's command path and the demo feed, without a browser."""

from __future__ import annotations

import pytest

from motionbridge.dashboard import Dashboard, DemoFeed, DemoParams
from motionbridge.platform.geometry import servoflight
from motionbridge.snapshot import Command, CommandQueue, SnapshotBox

GEOM = servoflight()
TOKEN = "a-valid-operator-token"


def run(feed: DemoFeed, seconds: float) -> None:
    for _ in range(int(round(seconds * feed.p.rate_hz))):
        feed.step()


def test_demo_supervisor_walks_the_states_and_refuses_out_of_order_commands():
    box, q = SnapshotBox(), CommandQueue()
    feed = DemoFeed(box, q, GEOM, params=DemoParams(raise_s=0.5, park_s=0.5))
    q.post(Command("engage"))  # not allowed while parked
    run(feed, 0.05)
    assert feed.state == "parked" and "engage refused in parked" in box.latest()[1].events[-1]
    q.post(Command("raise"))
    run(feed, 0.7)
    assert feed.state == "neutral"
    assert box.latest()[1].pose_meas[2] == pytest.approx(GEOM.neutral_pose[2], abs=2e-3)
    q.post(Command("engage"))
    run(feed, 1.5)
    assert feed.state == "engaged" and box.latest()[1].motion_fade == pytest.approx(1.0)
    q.post(Command("estop"))
    run(feed, 0.05)
    assert feed.state == "estop"
    q.post(Command("reset"))
    run(feed, 0.05)
    assert feed.state == "parked"


def test_demo_feed_checks_the_token_except_for_estop():
    box, q = SnapshotBox(), CommandQueue()
    feed = DemoFeed(box, q, GEOM, operator_token=TOKEN, initial_state="neutral")
    q.post(Command("engage", token="wrong"))
    q.post(Command("engage"))
    run(feed, 0.05)
    assert feed.state == "neutral" and len(feed.refused) == 2
    q.post(Command("estop"))
    run(feed, 0.05)
    assert feed.state == "estop"


def test_demo_latency_test_sees_an_added_delay():
    """The demo chain's delay grows by what is added to it (to the tick of the 1 ms test grid)."""
    box, q = SnapshotBox(), CommandQueue()
    base = DemoFeed(box, q, GEOM, seed=3).latency_test(5)
    slow = DemoFeed(box, q, GEOM, seed=3, params=DemoParams(chain_delay_s=0.020 + 0.030)).latency_test(5)
    for a, b in zip(base.delays_ms, slow.delays_ms):
        assert b - a == pytest.approx(30.0, abs=1.0)
    assert base.max_ms < base.limit_ms
    rep = base.last_report
    assert len(rep["t_ms"]) == len(rep["input"]) == len(rep["response_deg"])
    assert rep["response_onset_ms"] - rep["input_onset_ms"] == pytest.approx(rep["delay_ms"])


def test_dashboard_refuses_gated_commands_without_the_token_and_passes_estop():
    box, q = SnapshotBox(), CommandQueue()
    dash = Dashboard(box, q, GEOM, port=0, operator_token=TOKEN)
    for kind in ("raise", "engage", "park", "reset", "intensity", "algorithm", "stick", "latency_test"):
        assert dash._post(None, kind) is False
    assert q.drain() == []
    assert dash._post(None, "estop") is True
    (cmd,) = q.drain()
    assert cmd.kind == "estop" and cmd.client == "web"
    assert dash.stats().refused == 8 and dash.stats().posted == 1


def test_dashboard_without_token_posts_everything():
    box, q = SnapshotBox(), CommandQueue()
    dash = Dashboard(box, q, GEOM, port=0)
    assert dash._post(None, "engage") is True
    assert [c.kind for c in q.drain()] == ["engage"]
