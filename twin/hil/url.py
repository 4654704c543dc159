"""Controller addresses: ``shm://NAME`` and ``udp://HOST:PORT``, checked before anything starts."""
from __future__ import annotations

import ipaddress
import re
from dataclasses import dataclass

from twin.errors import InputError

#: a shared-memory name: letters, digits, '-', '_', '.', at most 64 characters (becomes /dev/shm/amb-hil-NAME)
_SHM_NAME = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")


@dataclass(frozen=True)
class Url:
    """A parsed controller address."""
    scheme: str      # "shm" or "udp"
    name: str = ""   # shm: the segment's name
    host: str = ""   # udp: IPv4 address
    port: int = 0    # udp: 1..65535

    def __str__(self) -> str:
        return f"shm://{self.name}" if self.scheme == "shm" else f"udp://{self.host}:{self.port}"

    @property
    def loopback(self) -> bool:
        return self.scheme == "shm" or ipaddress.ip_address(self.host).is_loopback


def parse_url(text: str, option: str = "--controller") -> Url:
    """Parse ``shm://NAME`` or ``udp://HOST:PORT`` (HOST an IPv4 address or ``localhost``).

    Raises
    ------
    InputError
        Naming the option, the value and what is allowed: an unknown scheme, a missing or
        malformed shm name, a missing host, a port outside 1..65535.
    """
    m = re.match(r"^([A-Za-z][A-Za-z0-9+.-]*)://(.*)$", text or "")
    if not m:
        raise InputError(option, text, "expected shm://NAME or udp://HOST:PORT")
    scheme, rest = m.group(1).lower(), m.group(2)
    if scheme == "shm":
        if not rest:
            raise InputError(option, text, "shm:// needs a name (shm://NAME; letters, digits, - _ .)")
        if not _SHM_NAME.match(rest):
            raise InputError(option, text, "a shm name is 1-64 letters, digits, '-', '_' or '.'")
        return Url("shm", name=rest)
    if scheme == "udp":
        host, sep, port = rest.rpartition(":")
        if not sep or not host:
            raise InputError(option, text, "udp:// needs HOST:PORT, e.g. udp://127.0.0.1:47000")
        if not port.isdigit() or not 1 <= int(port) <= 65535:
            raise InputError(option, text, f"port {port!r} is outside 1..65535")
        if host == "localhost":
            host = "127.0.0.1"
        try:
            ipaddress.IPv4Address(host)
        except ValueError:
            raise InputError(option, text, f"host {host!r} is not an IPv4 address (or localhost)") from None
        return Url("udp", host=host, port=int(port))
    raise InputError(option, text, f"unknown scheme {scheme!r}; use shm://NAME or udp://HOST:PORT")
