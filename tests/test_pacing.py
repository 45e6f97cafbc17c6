"""motionbridge.pacing: the paced loops' wait for an absolute deadline."""

from __future__ import annotations

import time

import motionbridge.pacing as pacing


def test_wait_until_never_returns_before_its_deadline():
    for ahead_ns in (0, 200_000, 1_000_000, 3_500_000):
        deadline = time.perf_counter_ns() + ahead_ns
        pacing.wait_until(deadline)
        assert time.perf_counter_ns() >= deadline


def test_a_past_deadline_returns_without_waiting_or_yielding(monkeypatch):
    calls = []
    monkeypatch.setattr(pacing, "yield_cpu", lambda: calls.append(1))
    pacing.wait_until(time.perf_counter_ns() - 1_000_000)
    assert calls == []


def test_the_spin_yields_the_processor(monkeypatch):
    calls = []
    monkeypatch.setattr(pacing, "yield_cpu", lambda: calls.append(1))
    pacing.wait_until(time.perf_counter_ns() + 1_000_000)  # below SLEEP_MIN_NS: spun all the way
    assert len(calls) > 0
