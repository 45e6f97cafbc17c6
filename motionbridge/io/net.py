"""Addresses of the project's UDP links and servers: parsing "HOST:PORT" and the loopback rule (one copy,
for the motion link, FGNetFDM and the dashboard)."""

from __future__ import annotations

import ipaddress

from motionbridge.errors import UserError


def is_loopback(host: str) -> bool:
    """True if ``host`` (a numeric address or "localhost") is a loopback address. An unspecified
    address (0.0.0.0, ::) listens on every interface: not loopback."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False     # a name other than localhost: it may resolve anywhere


def parse_address(addr, default_port: int) -> tuple[str, int]:
    """("host", port) from "host:port", "[v6]:port", "host", a bare IPv6 address, or a (host, port) pair."""
    if isinstance(addr, tuple):
        return str(addr[0]), int(addr[1])
    text = str(addr)
    if text.startswith("["):
        host, _, rest = text[1:].partition("]")
        port = rest[1:] if rest.startswith(":") else ""
    elif text.count(":") == 1:
        host, _, port = text.partition(":")
    else:
        host, port = text, ""           # a name, an IPv4 address or a bare IPv6 address
    if not port:
        return host, default_port
    try:
        p = int(port)
    except ValueError:
        raise UserError(f"address {addr!r}: port {port!r} is not a number") from None
    if not 0 <= p <= 65535:
        raise UserError(f"address {addr!r}: port {p} out of 0..65535")
    return host, p
