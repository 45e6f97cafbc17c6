"""Bus budget: worst-case frame lengths against a bit-level reference, loads from the DBC, can-budget."""

from __future__ import annotations

import json

import pytest
from hypothesis import given, settings, strategies as st

from motionbridge.cli import main
from motionbridge.io.budget import (
    bus_budget,
    classic_alternatives,
    classic_frame_bits,
    fd_crc_bits,
    fd_frame_bits,
    max_stuff_bits,
)
from motionbridge.io.buses import BusConfig
from motionbridge.io.messages import load_database, load_message_set


def stuff_count(bits) -> int:
    """Reference bit stuffing: a complementary bit after every 5 equal bits (stuff bits count in the run)."""
    n, run, last = 0, 0, None
    for b in bits:
        if b == last:
            run += 1
        else:
            run, last = 1, b
        if run == 5:
            n += 1
            last, run = 1 - b, 1  # the stuff bit starts a new run
    return n


def _bits(value: int, n: int) -> list[int]:
    return [(value >> (n - 1 - i)) & 1 for i in range(n)]


def fd_dynamic_region(frame_id: int, payload: bytes) -> tuple[list[int], list[int]]:
    """SOF..BRS (arbitration phase) and ESI..data (data phase) of a base-format CAN FD frame."""
    dlc = {0: 0, 1: 1, 2: 2, 3: 3, 4: 4, 5: 5, 6: 6, 7: 7, 8: 8, 12: 9, 16: 10, 20: 11, 24: 12, 32: 13, 48: 14,
           64: 15}[len(payload)]
    arb = [0] + _bits(frame_id, 11) + [0, 0, 1, 0, 1]  # SOF, id, RRS, IDE, FDF, res, BRS
    data = [0] + _bits(dlc, 4) + [b for byte in payload for b in _bits(byte, 8)]  # ESI, DLC, data
    return arb, data


def test_stuff_bound_is_attained_by_the_worst_pattern():
    for n in range(1, 200):
        worst = [0] * 5 + [1, 1, 1, 1, 0, 0, 0, 0] * 60  # after the first stuff bit, one every 4 bits
        assert stuff_count(worst[:n]) == max_stuff_bits(n)


@given(st.lists(st.integers(0, 1), min_size=0, max_size=300))
@settings(max_examples=300)
def test_stuff_bound_holds_for_any_bits(bits):
    assert stuff_count(bits) <= max_stuff_bits(len(bits))


def test_classic_worst_case_matches_davis_et_al():
    # Davis et al. 2007: 135 bits for 8 bytes (11-bit id), 160 for 8 bytes (29-bit id)
    assert classic_frame_bits(8).total_bits == 135
    assert classic_frame_bits(8, extended=True).total_bits == 160
    for n in range(9):
        g = 34
        assert classic_frame_bits(n).total_bits == g + 8 * n + 13 + (g + 8 * n - 1) // 4
    with pytest.raises(ValueError):
        classic_frame_bits(9)


@given(st.integers(0, 0x7FF), st.sampled_from([0, 8, 12, 16, 20, 24, 32, 48, 64]), st.data())
@settings(max_examples=200)
def test_fd_bound_covers_real_frames(fid, n, data):
    payload = bytes(data.draw(st.lists(st.integers(0, 255), min_size=n, max_size=n)))
    arb, dat = fd_dynamic_region(fid, payload)
    stuffed_arb = stuff_count(arb)
    stuffed_all = stuff_count(arb + dat)
    fb = fd_frame_bits(n)
    crc = fd_crc_bits(n)
    fixed = -(-(4 + crc) // 4)
    # the bound's nominal part: the arbitration bits with their stuff bits, then 13 trailing bits
    assert len(arb) + stuffed_arb + 13 <= fb.nominal_bits
    # the whole frame never exceeds the bound, and the data phase carries what the arbitration did not
    real_total = len(arb) + len(dat) + stuffed_all + 13 + 4 + crc + fixed
    assert real_total <= fb.total_bits
    # and the real frame's time at 1 / 5 Mbit/s never exceeds the bound's
    real_nominal = len(arb) + stuffed_arb + 13
    real_data = len(dat) + (stuffed_all - stuffed_arb) + 4 + crc + fixed
    assert real_nominal / 1e6 + real_data / 5e6 <= fb.time_s(1e6, 5e6) + 1e-15


def test_fd_frame_fields():
    for n, crc in ((8, 17), (16, 17), (20, 21), (64, 21)):
        assert fd_crc_bits(n) == crc
    fb = fd_frame_bits(64)
    assert fb.nominal_bits == 17 + 4 + 13
    assert fb.data_bits == 5 + 512 + ((17 + 5 + 512 - 1) // 4 - 4) + 4 + 21 + 7
    no_brs = fd_frame_bits(64, brs=False)
    assert no_brs.data_bits == 0 and no_brs.nominal_bits == fb.total_bits
    with pytest.raises(ValueError):
        fd_frame_bits(9)


def test_budget_of_the_shipped_dbc_is_under_the_limit_and_adds_up():
    cfg = BusConfig()
    b = bus_budget(load_message_set(), cfg, 1e-3)
    assert len(b.buses) == 1 and b.ok
    bus = b.buses[0]
    # independent sum from the cantools database itself
    busy = 0.0
    for m in load_database().messages:
        fb = fd_frame_bits(m.length)
        per_tick = 1.0 if not m.cycle_time else 1.0 / m.cycle_time
        busy += per_tick * (fb.nominal_bits / cfg.bitrate + fb.data_bits / cfg.data_bitrate)
    assert bus.load_percent == pytest.approx(100.0 * busy / 1e-3)
    assert bus.load_percent < 70.0
    # every tick carries a command frame and a sensor frame
    per = {m.name: m.per_tick for m in bus.messages}
    assert per["ValveCommand"] == 1.0 and per["Sensors"] == 1.0 and per["EStop"] == 1.0
    assert per["BridgeHeartbeat"] == pytest.approx(0.1)


def test_classic_can_at_1_mbit_cannot_carry_the_tick():
    for alt in classic_alternatives(1e-3):
        assert not alt.fits and alt.load_percent > 100.0


def test_can_budget_command(capsys):
    assert main(["can-budget", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["ok"] and data["buses"][0]["load_percent"] < 70
    assert main(["can-budget"]) == 0
    out = capsys.readouterr().out
    assert "Sensors" in out and "load" in out and "classic" in out


def test_can_budget_fails_over_the_limit(tmp_path, capsys):
    slow = tmp_path / "slow.toml"
    slow.write_text("[can]\ndata_bitrate = 1000000\n")  # no faster data phase: over 70 %
    assert main(["can-budget", "--config", str(slow), "--json"]) == 1
    data = json.loads(capsys.readouterr().out)
    assert not data["ok"] and data["buses"][0]["load_percent"] > 70


def test_can_budget_bad_dbc_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.dbc"
    bad.write_text("this is not a dbc\n")
    assert main(["can-budget", "--dbc", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("motionbridge: error:") and err.count("\n") == 1
    assert main(["can-budget", "--dbc", str(tmp_path / "missing.dbc")]) == 2
