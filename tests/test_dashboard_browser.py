"""The operator dashboard in a real browser: Debian's chromium driven by Playwright (headless).

Needs ``apt-get install -y chromium`` (``/usr/bin/chromium``) and ``pip install playwright``; no
Playwright browser download. The page talks to a real :class:`Dashboard` on 127.0.0.1 (a free port),
fed by :class:`DemoFeed`, a tiny loop that applies the commands to a toy supervisor and publishes
snapshots through the same SnapshotBox/CommandQueue the runtime uses.

Clicks are dispatched as DOM click events (``dispatch_event``) rather than Playwright's ``click()``:
the latter waits for several animation frames to prove the button stable and hit-testable, and with
WebGL in software (SwiftShader) on two cores a frame of the 3D view takes up to seconds. The same
React handler runs either way.
"""

from __future__ import annotations

import io
import tempfile
import time
from dataclasses import dataclass

import matplotlib.image as mpimg
import numpy as np
import pytest
from playwright.sync_api import sync_playwright

from motionbridge.dashboard import Dashboard, DemoFeed, DemoParams
from motionbridge.dashboard.scene_math import pose_to_world
from motionbridge.platform.geometry import servoflight
from motionbridge.snapshot import CommandQueue, SnapshotBox

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-quic"]
TOKEN = "operator-token-for-tests"
FEED_HZ = 100.0
#: Console messages that are not errors of the page: none are filtered; only ``error``-type messages
#: and uncaught exceptions count (SwiftShader's "GPU stall due to ReadPixels" and three.js's
#: deprecation notice arrive as warnings, the "software WebGL" notice is a page element).
ERROR_TYPES = ("error",)


@dataclass
class Rig:
    box: SnapshotBox
    queue: CommandQueue
    geom: object
    dash: Dashboard
    feed: DemoFeed | None = None

    def restart_feed(self, state: str) -> DemoFeed:
        if self.feed is not None:
            self.feed.stop()
        self.queue.drain()
        self.feed = DemoFeed(self.box, self.queue, self.geom, operator_token=TOKEN, initial_state=state,
                             params=DemoParams(rate_hz=FEED_HZ, raise_s=1.0, park_s=1.0))
        self.feed.start()
        return self.feed


@pytest.fixture(scope="module")
def rig():
    box, q, geom = SnapshotBox(), CommandQueue(), servoflight()
    dash = Dashboard(box, q, geom, host="127.0.0.1", port=0, operator_token=TOKEN)
    r = Rig(box, q, geom, dash)
    r.restart_feed("parked")
    dash.start()
    yield r
    dash.stop()
    r.feed.stop()


@pytest.fixture(scope="module")
def browser():
    with sync_playwright() as p, tempfile.TemporaryDirectory() as profile:
        ctx = p.chromium.launch_persistent_context(profile, executable_path=CHROMIUM, headless=True,
                                                   args=CHROMIUM_ARGS, viewport={"width": 1280, "height": 720})
        yield ctx
        ctx.close()


@dataclass
class Page:
    page: object
    console: list


def open_page(browser, rig) -> Page:
    page = browser.new_page()
    console: list = []
    page.on("console", lambda m: console.append((m.type, m.text)))
    page.on("pageerror", lambda e: console.append(("pageerror", str(e))))
    page.goto(rig.dash.url)
    page.locator("[data-mb-state]").first.wait_for(timeout=20000)
    return Page(page, console)


@pytest.fixture(scope="module")
def main_page(browser, rig):
    p = open_page(browser, rig)
    yield p
    p.page.close()


def press(page, name: str) -> None:
    page.get_by_role("button", name=name, exact=True).dispatch_event("click")


def shown_state(page) -> str:
    return page.locator(".mb-state[data-mb-state]").first.get_attribute("data-mb-state")


def wait_state(page, state: str, timeout_s: float = 10.0) -> None:
    page.locator(f'.mb-state[data-mb-state="{state}"]').wait_for(timeout=timeout_s * 1000)


def type_token(page, token: str) -> None:
    field = page.get_by_text("Operator token", exact=True).locator("xpath=ancestor::div[.//input][1]").locator("input")
    field.first.fill(token)
    time.sleep(0.3)  # the value reaches the server as an update message


def canvas_png(page) -> np.ndarray:
    box = page.locator("canvas").first.bounding_box()
    return mpimg.imread(io.BytesIO(page.screenshot(clip=box)), format="png")[..., :3]


def wait_until(cond, timeout_s: float, what: str) -> None:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if cond():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


# ---------------------------------------------------------------- tests (in file order: one page)
def test_page_loads_with_no_console_errors(main_page, rig):
    time.sleep(2.0)  # let the scene, panels and charts arrive and render
    errors = [m for m in main_page.console if m[0] in ERROR_TYPES or m[0] == "pageerror"]
    assert errors == []
    assert shown_state(main_page.page) == "parked"
    assert rig.dash.stats().clients == 1


def test_canvas_renders_the_scene(main_page):
    img = canvas_png(main_page.page)
    grey = img.mean(axis=2)
    assert img.shape[0] > 300 and img.shape[1] > 300
    assert grey.std() > 0.03  # not blank
    colours = np.unique((img * 31).astype(np.uint8).reshape(-1, 3), axis=0)
    assert len(colours) > 40  # floor, frame, cylinders, cockpit: many shades, not a flat fill


def test_pose_in_the_scene_follows_the_platform(main_page, rig):
    page = main_page.page
    before = canvas_png(page)
    z_parked = rig.dash.plate_node_pose()[0][2]
    type_token(page, TOKEN)
    press(page, "Raise")
    page.get_by_role("button", name="Confirm raise").wait_for(timeout=10000)
    press(page, "Confirm raise")
    wait_state(page, "neutral")

    def node_matches_shown():
        snap = rig.dash.shown_snapshot()
        pos, wxyz = rig.dash.plate_node_pose()
        want = pose_to_world(snap.pose_meas)
        return np.allclose(pos, want.position_W_m, atol=1e-9) and np.allclose(wxyz, want.wxyz, atol=1e-9)

    wait_until(node_matches_shown, 3.0, "the plate node to show the published measured pose")
    wait_until(lambda: abs(rig.dash.plate_node_pose()[0][2] - 1.55) < 0.005, 3.0, "the plate at neutral height")
    assert z_parked == pytest.approx(1.25, abs=0.01)
    time.sleep(1.0)
    after = canvas_png(page)
    assert np.abs(after - before).mean() > 0.002  # the drawn platform moved up


def test_a_client_without_the_token_cannot_engage_but_can_estop(browser, rig, main_page):
    rig.restart_feed("neutral")
    wait_state(main_page.page, "neutral")
    other = open_page(browser, rig)
    try:
        refused0 = rig.dash.stats().refused
        press(other.page, "Engage")
        other.page.get_by_role("button", name="Confirm engage").wait_for(timeout=10000)
        press(other.page, "Confirm engage")
        wait_until(lambda: rig.dash.stats().refused == refused0 + 1, 10.0, "the dashboard to refuse")
        # (a software-rendering Chromium on a loaded 2-core machine has taken over 10 s to draw it)
        other.page.get_by_text("ENGAGE refused").first.wait_for(state="attached", timeout=30000)
        time.sleep(0.5)
        assert shown_state(other.page) == "neutral" and rig.feed.state == "neutral"
        assert not [c for c in rig.feed.applied if c.kind == "engage"]
        press(other.page, "E-STOP")  # open to every client, one click
        wait_state(other.page, "estop")
        wait_state(main_page.page, "estop")
    finally:
        other.page.close()


def test_engage_and_park_change_the_supervisor_state_on_the_page(main_page, rig):
    page = main_page.page
    rig.restart_feed("neutral")
    wait_state(page, "neutral")
    press(page, "Engage")
    page.get_by_role("button", name="Confirm engage").wait_for(timeout=10000)
    press(page, "Confirm engage")
    wait_state(page, "engaged")
    engage = [c for c in rig.feed.applied if c.kind == "engage"]
    assert len(engage) == 1 and engage[0].token == TOKEN and engage[0].client.startswith("web:")
    press(page, "Park")  # no confirmation for park
    wait_state(page, "parking")
    wait_state(page, "parked")


def test_latency_test_from_the_page_reports_a_delay_below_the_limit(main_page, rig):
    page = main_page.page
    press(page, "Run latency test")
    card = page.locator('[data-mb-delay="pass"]')
    card.wait_for(timeout=10000)
    max_ms = float(card.first.get_attribute("data-mb-max-ms"))
    assert 0.0 < max_ms < 150.0
    assert max_ms == pytest.approx(rig.box.latest()[1].delay.max_ms, abs=1e-3)  # the page shows the loop's figure
    assert page.get_by_text("PASS", exact=True).count() >= 1


def test_a_second_client_and_a_disconnect_do_not_disturb_the_feed(browser, main_page, rig):
    feed = rig.feed
    period = 1.0 / FEED_HZ

    def window(action) -> tuple[float, float]:
        feed.reset_stats()
        t0, n0 = time.perf_counter(), feed.stats().ticks
        action()
        dt, n = time.perf_counter() - t0, feed.stats().ticks - n0
        return feed.stats().interval_median_s, n / (dt / period)

    med1, share1 = window(lambda: time.sleep(2.0))
    frames0 = rig.dash.stats().frames

    def second_client_comes_and_goes():
        other = open_page(browser, rig)
        assert rig.dash.stats().clients == 2
        time.sleep(1.0)
        other.page.close()
        wait_until(lambda: rig.dash.stats().clients == 1, 5.0, "the disconnect to be seen")
        time.sleep(0.5)

    med2, share2 = window(second_client_comes_and_goes)
    # The feed shares its process (and the GIL) with the dashboard here, and the machine with a
    # software-rendering browser: judge the second client against the same run's baseline window.
    assert med1 == pytest.approx(period, rel=0.15) and med2 == pytest.approx(med1, rel=0.15)  # cadence unchanged
    assert share1 > 0.7 and share2 > 0.85 * share1  # the second client and its disconnect cost no ticks
    frames1 = rig.dash.stats().frames
    time.sleep(0.5)
    assert rig.dash.stats().frames > frames1 > frames0  # the page keeps being served
