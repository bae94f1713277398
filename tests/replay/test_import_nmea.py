"""NMEA text logs (GENIVI/Continental MPL-2.0, gpsd BSD-2): raw sentences and fixes, times from
the receiver's UTC or from host-time prefixes; the GENIVI v4 log is an external oracle."""

from __future__ import annotations

import re
from datetime import UTC, datetime

import numpy as np
import pytest

from replay.importers import import_log
from replay.reader import iter_messages
from vehicle.nmea_framing import nmea_checksum
from vehicle.records import GnssFix, NmeaSentence


def _records(path):
    records = list(iter_messages(path))
    return ([r for r in records if isinstance(r, NmeaSentence)],
            [r for r in records if isinstance(r, GnssFix)])


@pytest.mark.shared
def test_plain_log_gets_receiver_utc_as_host_time(shared_data, tmp_path):
    src = shared_data / "genivi/munich-gps.nmea"
    out = tmp_path / "m.mcap"
    result = import_log("nmea", src, out)
    sentences, fixes = _records(out)
    lines = [ln for ln in src.read_text(errors="replace").splitlines() if ln.startswith("$")]
    # the receiver's clock steps back once (12:43:42 -> 12:43:41); host time holds there
    assert [p.split(": ", 1)[1][:23] for p in result.problems] == ["receiver time went back"]
    assert len(sentences) == len(lines) == result.counts["NMEA sentences"]
    assert [s.text for s in sentences] == lines  # every sentence, verbatim, in order
    assert len(fixes) > 1800 and all(f.utc_has_date for f in fixes)
    held = [f for f in fixes if f.t_ns != f.utc_ns]
    assert len(held) == 1 and held[0].t_ns - held[0].utc_ns == 10**9
    assert np.all(np.diff([f.t_ns for f in fixes]) >= 0)
    assert 1860 < (result.end_ns - result.start_ns) / 1e9 < 1870  # 31 minutes


@pytest.mark.shared
def test_fixes_agree_with_the_genivi_v4_oracle(shared_data, tmp_path):
    out = tmp_path / "z205.mcap"
    import_log("nmea", shared_data / "genivi/20100403_Z205_Switzerland_short.txt", out)
    _sentences, fixes = _records(out)
    oracle = []
    for line in (shared_data / "genivi/20100403_Z205_Switzerland_short.log").read_text(
            errors="replace").splitlines():
        if "$GVGNSPOS" in line:
            f = line.split("$GVGNSPOS,")[1].split(",")
            oracle.append((int(f[0]) // 1000, float(f[1]), float(f[2])))
    by_second: dict[int, list[GnssFix]] = {}
    for fix in fixes:
        by_second.setdefault(fix.utc_ns // 10**9 % 86400, []).append(fix)
    assert len(oracle) == 226
    for second, lat, lon in oracle:
        best = min(abs(f.lat - lat) + abs(f.lon - lon) for f in by_second[second])
        assert best < 2e-7  # the oracle prints 7 decimals


def test_prefixed_log_keeps_its_host_times(tmp_path):
    bodies = ["GPGGA,092750.000,5321.6802,N,00630.3372,W,1,8,1.03,61.7,M,55.2,M,,",
              "GPRMC,092750.000,A,5321.6802,N,00630.3372,W,0.02,31.66,280511,,,A",
              "GPGGA,092751.000,5321.6802,N,00630.3371,W,1,8,1.03,61.7,M,55.2,M,,",
              "GPRMC,092751.000,A,5321.6802,N,00630.3371,W,0.06,31.66,280511,,,A"]
    body = [f"${b}*{nmea_checksum(b):02X}" for b in bodies]
    stamps = ["(1306574870.123456)", "1306574870.223456", "[1306574871.123457]",
              "2011-05-28T09:27:51.223458Z"]
    src = tmp_path / "p.nmea"
    src.write_text("".join(f"{s} {b}\r\n" for s, b in zip(stamps, body, strict=True)))
    result = import_log("nmea", src, tmp_path / "p.mcap")
    sentences, fixes = _records(tmp_path / "p.mcap")
    assert [s.text for s in sentences] == body and not result.problems
    assert [s.t_ns for s in sentences] == [1306574870_123456000, 1306574870_223456000,
                                           1306574871_123457000, 1306574871_223458000]
    assert [f.t_ns for f in fixes] == [1306574870_123456000, 1306574871_123457000]
    utc = datetime(2011, 5, 28, 9, 27, 50, tzinfo=UTC).timestamp()
    assert fixes[0].utc_ns == round(utc) * 10**9


@pytest.mark.shared
def test_bad_sentence_is_named_and_neighbours_kept(shared_data, tmp_path):
    lines = (shared_data / "genivi/munich-gps.nmea").read_bytes().splitlines(keepends=True)
    broken = 40
    assert lines[broken - 1].startswith(b"$")
    lines[broken - 1] = re.sub(rb"\*[0-9A-F]{2}", b"*00", lines[broken - 1])
    src = tmp_path / "bad.nmea"
    src.write_bytes(b"".join(lines))
    good = import_log("nmea", shared_data / "genivi/munich-gps.nmea", tmp_path / "good.mcap")
    result = import_log("nmea", src, tmp_path / "bad.mcap")
    assert any(p.startswith(f"{src}:{broken}:") for p in result.problems)
    assert result.counts["NMEA sentences"] == good.counts["NMEA sentences"]  # kept, flagged
    assert abs(result.counts["fixes"] - good.counts["fixes"]) <= 1
