"""The one ``INTERFACE:CHANNEL[,key=value…]`` syntax that names a python-can bus.

The logger's ``--can``, the daemon config's ``can = [...]``, replay's ``--to can:…`` sink and
the simulator's ``--can`` all name a bus the same way, so they share this parser (it sits in
``vehicle/``, below every one of them). ``name=`` names the recorded bus, ``rcvbuf=`` sizes the
receiving socket's buffer; every other key goes to ``can.Bus`` as a keyword argument.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import Any

import can

from vehicle.errors import UsageError

#: socket receive buffer asked for (bytes): absorbs scheduling hiccups of the writer at
#: tens of thousands of frames per second; the kernel caps it at net.core.rmem_max unless
#: the process may force it (CAP_NET_ADMIN).
DEFAULT_RCVBUF = 8 * 1024 * 1024


def _value(text: str) -> Any:
    low = text.lower()
    if low in ("true", "yes", "on"):
        return True
    if low in ("false", "no", "off"):
        return False
    for convert in (lambda s: int(s, 0), float):
        try:
            return convert(text)
        except ValueError:
            pass
    return text


@dataclass(frozen=True)
class CanSpec:
    """A parsed bus spec: ``name`` is the bus's name in a recording (default: the channel)."""

    text: str
    interface: str
    channel: str
    name: str
    rcvbuf: int = DEFAULT_RCVBUF
    kwargs: dict[str, Any] = field(default_factory=dict)
    #: whether ``name=`` was given (replay sends only that recorded bus's frames then)
    named: bool = False


def parse_can_spec(text: str, *, option: str = "--can", scheme: str = "") -> CanSpec:
    """Parse one bus spec; errors name the argument (``option``, e.g. ``--to``, and the
    ``scheme`` prefix the user typed before the spec, e.g. ``can:``) and what is wrong."""
    arg = f"{option} {scheme + text!r}"
    head, _, options = text.partition(",")
    interface, sep, channel = head.partition(":")
    if not sep or not interface or not channel:
        raise UsageError(f"{arg}: expected {scheme}INTERFACE:CHANNEL[,key=value...], e.g. "
                          f"{scheme}socketcan:can0, {scheme}udp_multicast:239.74.163.2 or "
                          f"{scheme}virtual:bench")
    if interface not in can.VALID_INTERFACES:
        raise UsageError(f"{arg}: unknown python-can interface {interface!r} "
                          f"(known: {', '.join(sorted(can.VALID_INTERFACES))})")
    kwargs: dict[str, Any] = {}
    for item in filter(None, options.split(",")):
        key, eq, value = item.partition("=")
        if not eq or not key.strip():
            raise UsageError(f"{arg}: option {item!r} is not key=value")
        kwargs[key.strip()] = _value(value.strip())
    named = "name" in kwargs
    name = str(kwargs.pop("name", channel))
    rcvbuf = kwargs.pop("rcvbuf", DEFAULT_RCVBUF)
    if isinstance(rcvbuf, bool) or not isinstance(rcvbuf, int) or rcvbuf < 0:
        raise UsageError(f"{arg}: rcvbuf must be a byte count, not {rcvbuf!r}")
    return CanSpec(text, interface, channel, name, rcvbuf, kwargs, named)


#: what python-can's ``can.Bus`` raises for a bus that cannot be opened: its own errors, a
#: system error, a bad value, a missing backend, and a value of the wrong type
#: (``udp_multicast``: ``port=1.5`` is a ``TypeError``, ``hop_limit=x`` a ``struct.error``)
BUS_OPEN_ERRORS = (can.CanError, OSError, ValueError, ImportError, TypeError, struct.error)


def open_bus(spec: CanSpec) -> can.BusABC:
    """``can.Bus`` for ``spec``; any failure to open it is one :class:`TrasseError` line."""
    from vehicle.errors import TrasseError

    try:
        return can.Bus(interface=spec.interface, channel=spec.channel, **spec.kwargs)
    except BUS_OPEN_ERRORS as exc:
        raise TrasseError(f"cannot open CAN bus {spec.interface}:{spec.channel}: "
                          f"{exc}") from exc
