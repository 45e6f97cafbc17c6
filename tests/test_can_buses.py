"""Bus configuration and the bus factory (virtual exercised; socketcan's checks on canned kernel output)."""

from __future__ import annotations

import json
import time

import can
import pytest

from motionbridge.config import ConfigError, load_config
from motionbridge.io.buses import (
    BusConfig,
    BusError,
    check_remote_url,
    fd_frame,
    open_bus,
    parse_ip_link_json,
    send_fd_frame,
    socketcan_setup_command,
    timing_mismatches,
)


def test_defaults_from_config():
    cfg = BusConfig.from_config(load_config())
    assert cfg == BusConfig()
    assert (cfg.kind, cfg.fd, cfg.bitrate, cfg.data_bitrate) == ("virtual", True, 1_000_000, 5_000_000)
    bt = cfg.bit_timing()
    assert bt.nom_bitrate == 1_000_000 and bt.data_bitrate == 5_000_000
    assert bt.nom_sample_point == pytest.approx(80.0) and bt.data_sample_point == pytest.approx(75.0)


def test_bad_config_names_the_field(tmp_path):
    from motionbridge.io.bridge_port import BridgePortParams
    from motionbridge.io.plant_node import NodeParams

    for text, field, parse in (
            ('[can]\nkind = "udp_multicast"\n', "can.kind", BusConfig.from_config),
            ("[can]\nbitrate = 2000000\n", "bitrate", BusConfig.from_config),
            ("[can]\nsample_point = 0.3\n", "sample_point", BusConfig.from_config),
            ("[can]\nfd = false\n", "fd", BusConfig.from_config),
            ("[can.node]\ncommand_timeout_s = 0.0\n", "command_timeout_s", NodeParams.from_config),
            ("[can.node]\nresume_frames = 0\n", "resume_frames", NodeParams.from_config),
            ("[can.bridge]\nsensor_timeout_s = -1.0\n", "sensor_timeout_s", BridgePortParams.from_config)):
        p = tmp_path / "c.toml"
        p.write_text(text)
        with pytest.raises(ConfigError, match=field):
            parse(load_config(p))


def test_unrealisable_bit_timing_is_rejected():
    with pytest.raises(ValueError, match="bit timing"):
        BusConfig(f_clock_hz=10_000_000, data_bitrate=8_000_000)


def test_udp_multicast_is_refused():
    with pytest.raises(ValueError, match="udp_multicast"):
        open_bus("udp_multicast", "239.0.0.1")
    with pytest.raises(ValueError):
        BusConfig(kind="udp_multicast")


@pytest.mark.parametrize("url", ["ws://127.0.0.1:5000/", "ws://localhost:1/", "ws://[::1]:80/", "127.0.0.2:9"])
def test_loopback_urls_accepted(url):
    check_remote_url(url)


@pytest.mark.parametrize("url", ["ws://10.0.0.1:5000/", "ws://example.com:80/", "http://127.0.0.1:80/",
                                 "ws://127.0.0.1/", "ws://0.0.0.0:5000/"])
def test_non_loopback_or_bad_urls_refused(url):
    with pytest.raises(ValueError):
        check_remote_url(url)


def test_virtual_buses_carry_fd_frames():
    a, b = open_bus("virtual", "test-buses"), open_bus("virtual", "test-buses")
    try:
        a.send(can.Message(arbitration_id=0x30, data=bytes(range(64)), is_fd=True, bitrate_switch=True,
                           is_extended_id=False))
        m = b.recv(1.0)
        assert m is not None and m.is_fd and bytes(m.data) == bytes(range(64))
        assert a.recv(0.0) is None  # a bus does not hear itself
    finally:
        a.shutdown()
        b.shutdown()


_SLOTS = [n for n in can.Message.__slots__ if n != "__weakref__"]


def test_fd_frame_is_the_constructors_frame():
    data = bytearray(range(48))
    a = fd_frame(0x123, data)
    b = can.Message(arbitration_id=0x123, data=data, is_fd=True, bitrate_switch=True, is_extended_id=False)
    assert type(a) is can.Message and a.data is data
    assert {n: getattr(a, n) for n in _SLOTS} == {n: getattr(b, n) for n in _SLOTS}
    c = fd_frame(0x124, b"\x01\x02")  # bytes: copied into a bytearray, as the constructor does
    d = can.Message(arbitration_id=0x124, data=b"\x01\x02", is_fd=True, bitrate_switch=True, is_extended_id=False)
    assert type(c.data) is bytearray and {n: getattr(c, n) for n in _SLOTS} == {n: getattr(d, n) for n in _SLOTS}


def test_the_in_process_bus_is_python_cans_virtual_bus_and_each_receiver_gets_its_own_frame():
    """open_bus("virtual") is a python-can VirtualBus on the channel: frames cross to and from
    python-can's own bus object in both directions; every receiver gets its own frame and payload,
    stamped, with ``channel`` and ``is_rx`` set; a closed bus refuses to send; ``receive_own_messages``."""
    from can.interfaces.virtual import VirtualBus

    a, b = open_bus("virtual", "test-copy"), open_bus("virtual", "test-copy")
    plain = VirtualBus(channel="test-copy", protocol=can.CanProtocol.CAN_FD)
    try:
        assert isinstance(a, VirtualBus)
        payload = bytearray(b"\x01\x02\x03")
        t0 = time.time()
        send_fd_frame(a, 0x31, payload)
        m, p = b.recv(0.0), plain.recv(1.0)
        assert m is not None and p is not None and m is not p and m.data is not p.data and m.data is not payload
        payload[0] = 9  # the sender's buffer is its own
        for f in (m, p):
            assert bytes(f.data) == b"\x01\x02\x03" and f.arbitration_id == 0x31 and f.dlc == 3
            assert f.is_fd and f.bitrate_switch and not f.is_extended_id and not f.is_remote_frame
            assert f.is_rx and f.channel == "test-copy" and abs(f.timestamp - t0) < 5.0
        assert a.recv(0.0) is None  # not to itself
        plain.send(fd_frame(0x32, bytearray(2)))  # python-can's own sender reaches ours
        assert b.recv(0.0).arbitration_id == 0x32 and b.recv(0.0) is None and b.recv(0.01) is None
    finally:
        for bus in (a, b, plain):
            bus.shutdown()
    with pytest.raises(can.CanOperationError):
        send_fd_frame(a, 0x33, bytearray(2))
    own = open_bus("virtual", "test-send-own")
    own.receive_own_messages = True  # (python-can's option: the sender's own queue gets a copy too)
    try:
        send_fd_frame(own, 0x34, bytearray(b"\x05"))
        m = own.recv(0.0)
        assert m is not None and m.arbitration_id == 0x34 and not m.is_rx and bytes(m.data) == b"\x05"
    finally:
        own.shutdown()


def test_a_blocked_reader_in_another_thread_is_woken_by_a_send():
    import threading

    a, b = open_bus("virtual", "test-wake"), open_bus("virtual", "test-wake")
    got = []
    try:
        reader = threading.Thread(target=lambda: got.append(b.recv(5.0)))
        reader.start()
        time.sleep(0.05)  # the reader waits on the queue's condition
        a.send(fd_frame(0x50, bytearray(b"\x07")))
        reader.join(5.0)
        assert not reader.is_alive() and got and got[0].arbitration_id == 0x50 and bytes(got[0].data) == b"\x07"
    finally:
        a.shutdown()
        b.shutdown()


def test_the_non_blocking_poll_keeps_filters_and_refuses_a_closed_bus():
    a, b = open_bus("virtual", "test-poll"), open_bus("virtual", "test-poll")
    try:
        b.set_filters([{"can_id": 0x40, "can_mask": 0x7FF, "extended": False}])
        a.send(fd_frame(0x41, bytearray(1)))
        a.send(fd_frame(0x40, bytearray(1)))
        # python-can's own filtered path: a poll takes one frame, 0x41 is dropped, the next poll has 0x40
        assert b.recv(0.0) is None
        assert b.recv(0.0).arbitration_id == 0x40
        assert b.recv(0.0) is None
    finally:
        a.shutdown()
        b.shutdown()
    with pytest.raises(can.CanOperationError):
        b.recv(0.0)


_IP_LINK = [{
    "ifname": "can0", "flags": ["NOARP", "UP", "LOWER_UP", "ECHO"], "operstate": "UP",
    "linkinfo": {"info_kind": "can", "info_data": {
        "ctrlmode": ["FD"], "state": "ERROR-ACTIVE",
        "bittiming": {"bitrate": 1000000, "sample_point": "0.800", "tq": 12, "prop_seg": 31},
        "data_bittiming": {"bitrate": 5000000, "sample_point": "0.750", "tq": 12}}}}]
_IP_JSON = json.dumps(_IP_LINK)


def test_socketcan_link_check_on_kernel_output():
    link = parse_ip_link_json(_IP_JSON)
    assert link.up and link.fd and link.bitrate == 1_000_000 and link.data_sample_point == pytest.approx(0.75)
    assert timing_mismatches(link, BusConfig()) == []
    wrong = timing_mismatches(link, BusConfig(data_bitrate=2_000_000))
    assert wrong == ["dbitrate 5000000 != 2000000"]
    down_link = [dict(_IP_LINK[0], flags=["NOARP", "ECHO"], operstate="DOWN")]
    down = parse_ip_link_json(json.dumps(down_link))
    assert "link is down" in timing_mismatches(down, BusConfig())
    with pytest.raises(BusError):
        parse_ip_link_json("not json")


def test_socketcan_setup_command_carries_the_timing():
    cmd = socketcan_setup_command(BusConfig(), "can1")
    assert "can1" in cmd and "bitrate 1000000" in cmd and "dbitrate 5000000" in cmd
    assert "sample-point 0.8" in cmd and "dsample-point 0.75" in cmd and "fd on" in cmd


def test_socketcan_missing_interface_is_a_bus_error():
    with pytest.raises(BusError):
        open_bus("socketcan", "mbnosuchcan0")
