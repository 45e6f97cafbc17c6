"""Who may move the platform (issue 8 section 5): loopback by default, an operator token off loopback,
and in a real browser (Debian's chromium, Playwright) a client without the token can watch but can
neither raise, engage nor park, while e-stop stays open to it."""

from __future__ import annotations

import tempfile
import time

import pytest

from motionbridge.commands.run import _check_host
from motionbridge.dashboard import Dashboard, DemoFeed, DemoParams
from motionbridge.errors import UserError
from motionbridge.platform.geometry import servoflight
from motionbridge.snapshot import CommandQueue, SnapshotBox

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-quic"]
TOKEN = "token-of-the-operator"


def test_binding_beyond_loopback_needs_a_token():
    box, q, geom = SnapshotBox(), CommandQueue(), servoflight()
    with pytest.raises(ValueError, match="needs an operator token"):
        Dashboard(box, q, geom, host="0.0.0.0", port=0)
    Dashboard(box, q, geom, host="127.0.0.1", port=0)  # the default needs none
    with pytest.raises(UserError, match="--operator-token"):
        _check_host("0.0.0.0", None)
    _check_host("0.0.0.0", TOKEN)
    _check_host("127.0.0.1", None)


def test_the_runtime_refuses_operator_commands_without_the_token():
    from motionbridge.config import load_config
    from motionbridge.runtime import Bridge
    from motionbridge.snapshot import Command
    from motionbridge.supervisor import State

    b = Bridge(load_config(), channel="tok-rt", operator_token=TOKEN)
    try:
        b.run_offline(0.4)
        assert b.supervisor.state is State.PARKED
        for kind in ("raise", "engage", "park", "reset"):
            assert "token" in b.apply_command(Command(kind, token=None), b.t_s)
        assert b.supervisor.state is State.PARKED
        assert b.apply_command(Command("estop"), b.t_s) is None
        assert b.supervisor.state is State.ESTOP
    finally:
        b.close()


@pytest.fixture(scope="module")
def rig():
    box, q, geom = SnapshotBox(), CommandQueue(), servoflight()
    dash = Dashboard(box, q, geom, host="127.0.0.1", port=0, operator_token=TOKEN)
    feed = DemoFeed(box, q, geom, operator_token=TOKEN, initial_state="parked",
                    params=DemoParams(rate_hz=100.0, raise_s=1.0, park_s=1.0))
    feed.start()
    dash.start()
    yield dash, feed
    dash.stop()
    feed.stop()


def _press(page, name):
    page.get_by_role("button", name=name, exact=True).dispatch_event("click")


def _wait(cond, timeout_s, what):
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if cond():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def test_a_browser_client_without_the_token_cannot_raise_and_can_estop(rig):
    from playwright.sync_api import sync_playwright

    dash, feed = rig
    with sync_playwright() as p, tempfile.TemporaryDirectory() as profile:
        ctx = p.chromium.launch_persistent_context(profile, executable_path=CHROMIUM, headless=True, args=ARGS,
                                                   viewport={"width": 1280, "height": 720})
        try:
            page = ctx.new_page()
            page.goto(dash.url)
            page.locator('.mb-state[data-mb-state="parked"]').wait_for(timeout=30000)  # it may watch
            refused0 = dash.stats().refused
            _press(page, "Raise")
            page.get_by_role("button", name="Confirm raise").wait_for(timeout=10000)
            _press(page, "Confirm raise")
            _wait(lambda: dash.stats().refused == refused0 + 1, 10.0, "the dashboard to refuse the raise")
            time.sleep(0.5)
            assert feed.state == "parked"
            assert not [c for c in feed.applied if c.kind in ("raise", "engage", "park")]
            _press(page, "E-STOP")
            page.locator('.mb-state[data-mb-state="estop"]').wait_for(timeout=10000)
            assert feed.state == "estop"
        finally:
            ctx.close()
