"""The one NMEA sentence writer and the one pty writer, pinned against worked examples.

The two sentences are the textbook examples of NMEA 0183 (GGA and RMC of 23 March 1994,
12:35:19 UTC, 48°07.038' N 11°31.000' E) with their published checksums; the writer must
reproduce them field for field, and the framer's checksum must agree."""

from __future__ import annotations

import datetime as dt

import serial

from vehicle.nmea_framing import check_sentence, nmea_checksum
from vehicle.nmea_out import lat_field, lon_field, sentence, utc_fields
from vehicle.pty_port import RawPty

GGA = "$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47"
RMC = "$GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W*6A"
UTC_NS = int(dt.datetime(1994, 3, 23, 12, 35, 19, tzinfo=dt.UTC).timestamp()) * 10**9


def test_worked_examples_field_for_field() -> None:
    lat = lat_field(48 + 7.038 / 60, decimals=3)
    lon = lon_field(11 + 31.0 / 60, decimals=3)
    assert lat == ("4807.038", "N") and lon == ("01131.000", "E")
    assert utc_fields(UTC_NS + 990_000_000) == ("123519.99", "230394")  # truncated, not rounded
    hms = utc_fields(UTC_NS)[0].split(".")[0]
    assert sentence("GP", "GGA", (hms, *lat, *lon, "1", "08", "0.9", "545.4", "M", "46.9",
                                  "M", "", "")) == GGA
    assert sentence("GP", "RMC", (hms, "A", *lat, *lon, "022.4", "084.4", "230394", "003.1",
                                  "W")) == RMC
    assert nmea_checksum(GGA[1:-3]) == 0x47 and nmea_checksum(RMC[1:-3]) == 0x6A
    assert check_sentence(GGA) is None and check_sentence(RMC) is None
    assert check_sentence(GGA[:-2] + "48")[0] == "bad_checksum"


def test_coordinates_never_print_sixty_minutes() -> None:
    assert lat_field(-(47 + 59.9999996 / 60)) == ("4800.00000", "S")
    assert lon_field(-(8 + 59.9999996 / 60)) == ("00900.00000", "W")
    assert lon_field(179.5, decimals=6) == ("17930.000000", "E")


def test_pty_carries_sentences_to_a_pyserial_reader() -> None:
    pty = RawPty()
    try:
        with serial.Serial(pty.path, 9600, timeout=2) as port:
            assert pty.write((GGA + "\r\n" + RMC + "\r\n").encode())
            assert port.readline() == (GGA + "\r\n").encode()
            assert port.readline() == (RMC + "\r\n").encode()
        # nobody reads: the pty fills, write says so instead of blocking, a flush empties it
        chunk = b"x" * 4096
        writes = 0
        while pty.write(chunk):
            writes += 1
            assert writes < 10_000
        pty.flush_unread()
        assert pty.write(chunk)
    finally:
        pty.close()
