"""Connection strings of ``sim serve`` (pymavlink's and MAVProxy's forms) taken apart."""

from __future__ import annotations

import re

from sim_backend.firmware.endpoints.base import DEFAULT_BAUD, EndpointError

_NET_SCHEMES = {  # mavutil's "udp:" listens, like udpin
    "udpin": "udpin",
    "udp": "udpin",
    "udpout": "udpout",
    "tcpin": "tcpin",
    "tcp": "tcp",
}
_WINDOWS_PORT = re.compile(r"COM\d+", re.IGNORECASE)


def parse_url(url: str) -> tuple[str | int, ...]:
    """Split a connection string into ``(kind, ...)``; ports and baud rates are ints.

    ``("udpin" | "udpout" | "tcpin" | "tcp", host, port)``, ``("serial", path, baud)`` or
    ``("pipe",)``. Raises :class:`EndpointError` for anything malformed.
    """
    text = url.strip()
    if text == "pipe:" or text == "pipe":
        return ("pipe",)
    if text.startswith("serial:"):
        return _parse_serial(url, text[len("serial:") :], colon_baud=True)
    if text.startswith("/") or _WINDOWS_PORT.fullmatch(text.split(",")[0]):
        return _parse_serial(url, text, colon_baud=False)
    scheme, sep, rest = text.partition(":")
    if not sep:
        raise EndpointError(f"{url}: malformed URL, expected SCHEME:HOST:PORT or a device path")
    if scheme not in _NET_SCHEMES:
        raise EndpointError(
            f"{url}: unknown scheme {scheme!r} "
            "(expected udpin, udpout, tcpin, tcp, serial, pipe or a device path)"
        )
    kind = _NET_SCHEMES[scheme]
    host, port = _parse_host_port(url, rest, listen=kind in ("udpin", "tcpin"))
    return (kind, host, port)


def _parse_host_port(url: str, rest: str, listen: bool) -> tuple[str, int]:
    host, sep, port_text = rest.rpartition(":")
    if not sep:
        raise EndpointError(f"{url}: malformed URL, expected HOST:PORT after the scheme")
    host = host.strip("[]")  # [::1]:14550
    if not host:
        if not listen:
            raise EndpointError(f"{url}: missing host")
        host = "0.0.0.0"
    if not port_text.isdigit():
        raise EndpointError(f"{url}: port {port_text!r} is not a number")
    port = int(port_text)
    low = 0 if listen else 1  # port 0 = any free port, only meaningful when binding
    if not low <= port <= 65535:
        raise EndpointError(f"{url}: port {port} out of range {low}-65535")
    return host, port


def _parse_serial(url: str, text: str, colon_baud: bool) -> tuple[str, str, int]:
    path, baud_text = text, ""
    if "," in text:
        path, _, baud_text = text.rpartition(",")
    elif colon_baud and ":" in text:
        head, _, tail = text.rpartition(":")
        if tail.isdigit():
            path, baud_text = head, tail
    if not path:
        raise EndpointError(f"{url}: missing serial device path")
    if not baud_text:
        return ("serial", path, DEFAULT_BAUD)
    if not baud_text.isdigit() or int(baud_text) <= 0:
        raise EndpointError(f"{url}: baud rate {baud_text!r} is not a positive integer")
    return ("serial", path, int(baud_text))
