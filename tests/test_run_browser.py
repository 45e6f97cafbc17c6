"""The real thing in a browser: `motionbridge run` as shipped (the host, the motion computer with the plant
over the virtual bus, the dashboard, each in its own process, the real-time settings) driven from headless
chromium: raise at start-up, engage, a latency test from the page, park, and no fault (no overrun) on the
way. The dashboard tests of tests/test_dashboard_browser.py use a synthetic feed; this one the loop."""

import socket
import subprocess
import sys
import tempfile
import threading
import time

import pytest
from playwright.sync_api import sync_playwright

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-quic"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def running(tmp_path):
    # the embedded default as the operator starts it: host, motion computer and dashboard processes, the
    # shipped settings (real-time where this machine grants it), a headless Chromium on the page
    port = _free_port()
    proc = subprocess.Popen([sys.executable, "-m", "motionbridge", "run", "--port", str(port), "--channel", "rb",
                             "--duration", "400"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    threading.Thread(target=lambda: [lines.append(l) for l in proc.stdout], daemon=True).start()
    t_end = time.monotonic() + 90
    while not any("dashboard on http" in l for l in lines):
        assert proc.poll() is None and time.monotonic() < t_end, "".join(lines[-30:])
        time.sleep(0.1)
    yield port, proc, lines
    if proc.poll() is None:
        proc.send_signal(2)  # Ctrl-C: park, then exit
        try:
            proc.wait(90)
        except subprocess.TimeoutExpired:
            proc.kill()


def _state(page) -> str:
    return page.locator(".mb-state[data-mb-state]").first.get_attribute("data-mb-state")


def _wait_state(page, state, timeout_s):
    page.locator(f'.mb-state[data-mb-state="{state}"]').wait_for(timeout=timeout_s * 1000)


def _press(page, name):
    page.get_by_role("button", name=name, exact=True).dispatch_event("click")


def test_operator_drives_the_real_loop_from_the_page(running):
    port, proc, lines = running
    with sync_playwright() as p, tempfile.TemporaryDirectory() as profile:
        ctx = p.chromium.launch_persistent_context(profile, executable_path=CHROMIUM, headless=True, args=ARGS,
                                                   viewport={"width": 1280, "height": 720})
        page = ctx.new_page()
        errors = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(f"http://127.0.0.1:{port}")
        page.locator("[data-mb-state]").first.wait_for(timeout=30000)
        try:
            _wait_state(page, "neutral", 60)  # start-up raised the platform
        except Exception as exc:  # the loop's own status lines say why
            raise AssertionError(f"not raised to neutral: {exc}\n" + "".join(lines[-25:])) from None
        _press(page, "Engage")
        page.get_by_role("button", name="Confirm engage").wait_for(timeout=15000)
        _press(page, "Confirm engage")
        _wait_state(page, "engaged", 30)
        # one run of each style: the slider to its minimum
        sliders = page.get_by_role("slider")
        for i in range(sliders.count()):
            label = sliders.nth(i).get_attribute("aria-valuenow")
            if label == "5":
                sliders.nth(i).focus()
                sliders.nth(i).press("Home")
                break
        time.sleep(0.5)
        _press(page, "Run latency test")
        card = page.locator('[data-mb-delay="pass"]')
        try:
            card.wait_for(timeout=120000)
        except Exception as exc:  # the loop's own status lines say why
            raise AssertionError(f"no passing latency test on the page: {exc}\n" + "".join(lines[-25:])) from None
        max_ms = float(card.first.get_attribute("data-mb-max-ms"))
        assert 0.0 < max_ms < 150.0
        _press(page, "Park")
        _wait_state(page, "parked", 60)
        assert errors == []
        ctx.close()
    proc.send_signal(2)
    proc.wait(60)
    out = "".join(lines)
    assert "exit in state parked" in out, out[-3000:]
    assert "faults: none" in out, out[-3000:]  # no overrun fault (nor any other) with the page open
