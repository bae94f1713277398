"""NMEA framing: every good sentence out, every bad byte reported, host time at the first byte."""

from __future__ import annotations

import base64
import struct

import pytest

from vehicle.nmea_framing import NmeaFramer, check_sentence, frame_bytes, nmea_checksum
from vehicle.records import Diagnostic, NmeaSentence

GGA = "$GPGGA,202640.000,4404.1306,N,12118.8515,W,2,10,0.98,1127.7,M,-19.6,M,0000,0000*6C"
RMC = "$GPRMC,202640.000,A,4404.1306,N,12118.8515,W,0.03,225.97,130415,,,D*73"


def _ubx(cls: int, msg_id: int, payload: bytes) -> bytes:
    body = bytes([cls, msg_id]) + struct.pack("<H", len(payload)) + payload
    ck_a = ck_b = 0
    for b in body:
        ck_a = (ck_a + b) & 0xFF
        ck_b = (ck_b + ck_a) & 0xFF
    return b"\xb5\x62" + body + bytes([ck_a, ck_b])


def _split(records):
    return ([r for r in records if isinstance(r, NmeaSentence)],
            [r for r in records if isinstance(r, Diagnostic)])


def test_checksum_of_a_real_sentence():
    assert nmea_checksum(GGA[1:GGA.index("*")]) == 0x6C
    assert check_sentence(GGA) is None
    assert check_sentence(GGA[:-2] + "00")[0] == "bad_checksum"
    assert check_sentence("$G,1,2*00")[0] == "malformed"
    assert check_sentence("$GPGGA,1,2") is None  # no checksum: accepted like gpsd


@pytest.mark.parametrize("end", [b"\r\n", b"\n", b"\r", b"\n\r"])
def test_every_line_terminator(end):
    sentences, diags = _split(frame_bytes((GGA + "\r\n").encode().replace(b"\r\n", end) * 3
                                          + RMC.encode() + end, "p"))
    assert [s.text for s in sentences] == [GGA, GGA, GGA, RMC]
    assert diags == []


def test_nul_bytes_between_and_inside_sentences_are_ignored():
    data = b"\x00\x00" + GGA.encode()[:20] + b"\x00" + GGA.encode()[20:] + b"\r\n\x00" \
        + RMC.encode() + b"\r\n"
    sentences, diags = _split(frame_bytes(data, "p"))
    assert [s.text for s in sentences] == [GGA, RMC]
    assert diags == []


def test_binary_frames_with_dollar_inside_do_not_make_false_sentences():
    ubx = _ubx(0x01, 0x07, b"$GPGGA,fake*00\r\n" + bytes(range(40)))
    data = GGA.encode() + b"\r\n" + ubx + RMC.encode() + b"\r\n"
    sentences, diags = _split(frame_bytes(data, "p"))
    assert [s.text for s in sentences] == [GGA, RMC]
    assert len(diags) == 1 and diags[0].kind == "binary_data"
    assert diags[0].detail["frames"] == {"ubx": 1}
    assert base64.b64decode(diags[0].detail["data_base64"]) == ubx  # raw bytes kept


def test_unknown_noise_is_reported_with_its_bytes_and_good_data_around_survives():
    noise = bytes([0x81, 0xFE, 0x24, 0x90, 0x10])  # contains a '$' then a non-ASCII byte
    data = GGA.encode() + b"\r\n" + noise + RMC.encode() + b"\r\n"
    sentences, diags = _split(frame_bytes(data, "p"))
    assert [s.text for s in sentences] == [GGA, RMC]
    assert [d.kind for d in diags] == ["binary_data"]
    assert base64.b64decode(diags[0].detail["data_base64"]) == noise


def test_bad_checksum_is_kept_raw_and_diagnosed():
    bad = GGA[:-2] + "00"
    sentences, diags = _split(frame_bytes((bad + "\r\n" + RMC + "\r\n").encode(), "/dev/ttyX"))
    assert [s.text for s in sentences] == [bad, RMC]
    assert [d.kind for d in diags] == ["bad_checksum"]
    assert diags[0].detail["text"] == bad
    assert diags[0].source == "nmea:/dev/ttyX"
    assert "*00 does not match computed *6C" in diags[0].message


def test_line_interrupted_by_the_next_sentence():
    data = (GGA[:30] + RMC + "\r\n").encode()
    sentences, diags = _split(frame_bytes(data, "p"))
    assert [s.text for s in sentences] == [RMC]
    assert [(d.kind, d.detail["text"]) for d in diags] == [("truncated", GGA[:30])]


def test_partial_lines_across_reads_and_host_time_of_first_byte():
    framer = NmeaFramer("p", byte_time_ns=1000)
    line = (GGA + "\r\n").encode()
    out = framer.feed(line[:10], 5_000_000)
    assert out == []
    out = framer.feed(line[10:] + b"\x00\x00" + RMC.encode()[:5], 9_000_000)
    assert [(r.text, r.t_ns) for r in out] == [(GGA, 5_000_000)]
    out = framer.feed(RMC.encode()[5:] + b"\r\n", 20_000_000)
    # RMC's '$' was byte len(line) - 10 + 2 of the second read
    assert [(r.text, r.t_ns) for r in out] == [(RMC, 9_000_000 + (len(line) - 10 + 2) * 1000)]


def test_byte_by_byte_feeding_gives_the_same_as_one_read():
    ubx = _ubx(0x01, 0x07, bytes(range(60)))
    data = b"\x00" + GGA.encode() + b"\r\n" + ubx + (GGA[:-2] + "11\n").encode() + RMC.encode() \
        + b"\n$GPGSA,A,3,"
    whole = frame_bytes(data, "p")
    framer = NmeaFramer("p")
    pieces = []
    for i in range(len(data)):
        pieces.extend(framer.feed(data[i:i + 1], 0))
    pieces.extend(framer.flush())
    assert pieces == whole
    assert [getattr(r, "kind", "sentence") for r in whole] == [
        "sentence", "binary_data", "sentence", "bad_checksum", "sentence", "incomplete"]


def test_flush_reports_a_line_cut_off_by_an_unplug():
    framer = NmeaFramer("p")
    assert framer.feed(b"$GPGGA,2026", 7) == []
    (diag,) = framer.flush()
    assert diag.kind == "incomplete" and diag.detail["text"] == "$GPGGA,2026" and diag.t_ns == 7
    assert framer.flush() == []


def test_overlong_line_is_reported_not_waited_for_forever():
    data = b"$GPTXT," + b"A" * 2000 + b"\r\n" + RMC.encode() + b"\r\n"
    sentences, diags = _split(frame_bytes(data, "p"))
    assert [s.text for s in sentences] == [RMC]
    assert diags[0].kind == "too_long"


def test_real_sirf_binary_capture_is_recognised(shared_data):
    """gpsd regression capture sirfstarv.log: SiRF binary only, no NMEA (gpsd, BSD-2)."""
    data = (shared_data / "gpsd" / "sirfstarv.log").read_bytes()
    sentences, diags = _split(frame_bytes(data, "sirf"))
    assert sentences == []
    assert {d.kind for d in diags} == {"binary_data"}
    assert sum(d.detail["frames"].get("sirf", 0) for d in diags) > 100
    # only the '#' header comment is unrecognised; the frames themselves are all framed
    header = data[:data.index(b"\xa0\xa2")]
    assert sum(d.detail["unrecognised_bytes"] for d in diags) <= len(header)
    kept = b"".join(base64.b64decode(d.detail["data_base64"]) for d in diags)
    assert len(kept) >= 0.99 * (len(data) - len(header))  # only padding between frames skipped
