"""The one bus-spec parser of the logger, the daemon config, replay's CAN sink and the simulator."""

from __future__ import annotations

import pytest

from replay.sinks import open_sink
from vehicle.can_spec import DEFAULT_RCVBUF, parse_can_spec
from vehicle.errors import TrasseError


def test_spec_syntax():
    spec = parse_can_spec("udp_multicast:239.74.163.2,port=43113,name=chassis,fd=false")
    assert (spec.interface, spec.channel, spec.name) == ("udp_multicast", "239.74.163.2",
                                                         "chassis")
    assert spec.kwargs == {"port": 43113, "fd": False} and spec.named
    assert spec.rcvbuf == DEFAULT_RCVBUF
    spec = parse_can_spec("socketcan:can0,bitrate=500000,rcvbuf=0x100000")
    assert spec.name == "can0" and spec.kwargs == {"bitrate": 500000} and spec.rcvbuf == 1 << 20
    assert not spec.named
    assert parse_can_spec("virtual:bench").kwargs == {}


@pytest.mark.parametrize("bad, why", [
    ("can0", "--can 'can0': expected INTERFACE:CHANNEL"),
    ("socketcan:", "expected INTERFACE:CHANNEL"),
    ("nope:can0", "unknown python-can interface 'nope'"),
    ("socketcan:can0,bitrate", "option 'bitrate' is not key=value"),
    ("socketcan:can0,rcvbuf=-1", "rcvbuf must be a byte count"),
    ("socketcan:can0,rcvbuf=yes", "rcvbuf must be a byte count"),
])
def test_bad_specs_say_what_is_wrong(bad, why):
    with pytest.raises(TrasseError, match=why):
        parse_can_spec(bad)


def test_the_sink_names_its_own_flag_and_scheme():
    with pytest.raises(TrasseError, match=r"--to 'can:virtual': expected can:INTERFACE:CHANNEL"):
        parse_can_spec("virtual", option="--to", scheme="can:")
    with pytest.raises(TrasseError, match="unknown python-can interface 'nope'"):
        open_sink("can:nope:x")


def test_the_sink_sends_only_the_named_bus():
    """``name=`` picks the recorded bus to send; without it every bus goes out."""
    named = open_sink("can:virtual:trasse-spec-test,name=chassis")
    every = open_sink("can:virtual:trasse-spec-test")
    try:
        assert named.only_bus == "chassis" and every.only_bus is None
    finally:
        named.close()
        every.close()
