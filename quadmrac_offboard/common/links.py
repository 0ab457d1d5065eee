"""Connection strings, as pymavlink and MAVSDK users type them, parsed into one form.

pymavlink style: ``udpin:HOST:PORT`` (listen), ``udpout:HOST:PORT`` (send first),
``udp:HOST:PORT`` (pymavlink's alias of udpin), ``tcp:HOST:PORT`` (connect),
``tcpin:HOST:PORT`` (listen), ``/dev/ttyACM0,57600`` (serial; the baud is optional).
MAVSDK style: ``udpin://HOST:PORT``, ``udpout://HOST:PORT``, ``udp://[HOST]:PORT`` (listen,
as MAVSDK reads it), ``tcp://HOST:PORT`` (connect), ``tcpin://HOST:PORT`` (listen),
``serial:///dev/ttyACM0[:BAUD]``. An empty listening host means every interface.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Literal

LinkKind = Literal["udpin", "udpout", "tcp", "tcpin", "serial"]
DEFAULT_BAUD = 57600
_ALIASES: dict[str, LinkKind] = {
    "udpin": "udpin",
    "udp": "udpin",
    "udpout": "udpout",
    "tcp": "tcp",
    "tcpin": "tcpin",
    "serial": "serial",
}
LISTENS = ("udpin", "tcpin")
EXPECTED = (
    "udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT, /dev/ttyX[,BAUD], "
    "or MAVSDK's udpin://HOST:PORT, udp://:PORT, tcp://HOST:PORT, serial:///dev/ttyX[:BAUD]"
)


@dataclass(frozen=True)
class LinkSpec:
    """Where and how to talk MAVLink."""

    kind: LinkKind
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = DEFAULT_BAUD
    text: str = ""

    @property
    def listens(self) -> bool:
        return self.kind in LISTENS

    def __str__(self) -> str:
        if self.kind == "serial":
            return f"serial:{self.device},{self.baud}"
        return f"{self.kind}:{self.host}:{self.port}"


def _port(text: str, what: str, whole: str) -> int:
    if not text.isdigit() or not 0 < int(text) < 65536:
        raise ValueError(f"{what}: port {text!r} in {whole!r} is not 1-65535; expected {EXPECTED}")
    return int(text)


def _baud(text: str, what: str, whole: str) -> int:
    if not text.isdigit() or int(text) <= 0:
        raise ValueError(f"{what}: baud rate {text!r} in {whole!r} is not a positive integer")
    return int(text)


def parse_link(text: str, what: str = "--connect") -> LinkSpec:
    """A connection string of either style -> LinkSpec; ValueError naming ``what``."""
    t = text.strip()
    if not t:
        raise ValueError(f"{what}: empty; expected {EXPECTED}")
    if t.startswith("/") or t.upper().startswith("COM"):  # pymavlink serial: DEVICE[,BAUD]
        dev, _, baud = t.partition(",")
        return LinkSpec(
            "serial", device=dev, baud=_baud(baud, what, t) if baud else DEFAULT_BAUD, text=text
        )
    scheme, sep, rest = t.partition(":")
    kind = _ALIASES.get(scheme.lower())
    if not sep or kind is None:
        raise ValueError(f"{what}: {text!r} is not a connection string; expected {EXPECTED}")
    mavsdk = rest.startswith("//")
    if mavsdk:
        rest = rest[2:]
    if kind == "serial":
        dev, _, baud = rest.rpartition(":") if rest.count(":") else (rest, "", "")
        if not dev.startswith("/") and not dev.upper().startswith("COM"):
            dev, baud = rest, ""
        return LinkSpec(
            "serial", device=dev, baud=_baud(baud, what, t) if baud else DEFAULT_BAUD, text=text
        )
    host, sep, port = rest.rpartition(":")
    if not sep:
        raise ValueError(f"{what}: {text!r} has no port; expected {EXPECTED}")
    if not host:
        if kind not in LISTENS:
            raise ValueError(f"{what}: {text!r} sends or connects, so it needs a host")
        host = "0.0.0.0"
    return LinkSpec(kind, host=host, port=_port(port, what, t), text=text)


def is_link_string(text: str) -> bool:
    """Whether ``text`` is a connection string (a scheme, a device path) rather than a
    bare HOST:PORT."""
    t = text.strip()
    if t.startswith("/") or re.fullmatch(r"COM\d+(,\d+)?", t, re.IGNORECASE):
        return True
    scheme, sep, _ = t.partition(":")
    return bool(sep) and scheme.lower() in _ALIASES


def parse_hostport(text: str, what: str) -> tuple[str, int]:
    """'HOST:PORT' -> (host, port), with an error naming the flag."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"{what}: expected HOST:PORT, got {text!r}")
    return host, int(port)
