"""Bus configuration and the bus factory (virtual exercised; socketcan's checks on canned kernel output)."""

from __future__ import annotations

import json

import can
import pytest

from motionbridge.config import ConfigError, load_config
from motionbridge.io.buses import (
    BusConfig,
    BusError,
    check_remote_url,
    open_bus,
    parse_ip_link_json,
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
