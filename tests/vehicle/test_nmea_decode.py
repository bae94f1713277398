"""NMEA -> GnssFix: one fix per epoch, DGPS/RTK quality, correction age, station, speed, date."""

from __future__ import annotations

import datetime as dt

import pytest

from vehicle.nmea_decode import KNOT_MPS, FixAssembler, decode_sentences
from vehicle.nmea_framing import frame_bytes, nmea_checksum
from vehicle.records import FixQuality, NmeaSentence


def _s(body: str, t_ns: int = 0) -> NmeaSentence:
    """A sentence with a correct checksum from its body (between '$' and '*')."""
    return NmeaSentence(t_ns, "gps", f"${body}*{nmea_checksum(body):02X}")


def _epoch(tod: str, qual: int = 1, *, age: str = "", station: str = "", date: str = "130415",
           rmc_mode: str = "A", t_ns: int = 0) -> list[NmeaSentence]:
    return [
        _s(f"GPGGA,{tod},4404.1306,N,12118.8515,W,{qual},10,0.98,1127.7,M,-19.6,M,{age},"
           f"{station}", t_ns),
        _s("GPGSA,A,3,20,16,09,03,07,10,23,19,27,30,,,1.64,0.98,1.31", t_ns + 1),
        _s(f"GPRMC,{tod},A,4404.1306,N,12118.8515,W,10.5,225.97,{date},,,{rmc_mode}", t_ns + 2),
    ]


def test_real_dgps_capture_mt3339(shared_data):
    """gpsd capture mt3339.log (Adafruit MT3339, DGPS fixes; gpsd regression suite, BSD-2)."""
    data = (shared_data / "gpsd" / "mt3339.log").read_bytes()
    sentences = [r for r in frame_bytes(data, "mt3339") if isinstance(r, NmeaSentence)]
    fixes = decode_sentences(sentences, "mt3339")
    assert len(fixes) == 30  # one per GGA epoch, 202640 .. 202709
    first = fixes[0]
    assert first.quality == FixQuality.DGPS and first.quality.is_corrected
    assert first.lat == pytest.approx(44 + 4.1306 / 60, abs=1e-12)
    assert first.lon == pytest.approx(-(121 + 18.8515 / 60), abs=1e-12)
    assert first.correction_age_s == 0.0 and first.station_id == "0000"
    assert first.satellites == 10 and first.hdop == 0.98 and first.altitude_m == 1127.7
    assert first.mode == 3
    assert first.speed_mps == pytest.approx(0.03 * KNOT_MPS) and first.course_deg == 225.97
    assert first.utc_has_date
    assert first.utc_ns == int(dt.datetime(2015, 4, 13, 20, 26, 40,
                                           tzinfo=dt.UTC).timestamp()) * 1_000_000_000
    assert [f.utc_ns for f in fixes] == sorted(f.utc_ns for f in fixes)


def test_rtk_quality_correction_age_and_station():
    fixes = decode_sentences(_epoch("101500.00", 4, age="1.2", station="0123")
                             + _epoch("101501.00", 5, age="2.2", station="0123"), "gps")
    assert [f.quality for f in fixes] == [FixQuality.RTK_FIXED, FixQuality.RTK_FLOAT]
    assert fixes[0].correction_age_s == 1.2 and fixes[0].station_id == "0123"
    assert fixes[1].correction_age_s == 2.2


def test_one_fix_per_epoch_merged_from_all_sentences_with_host_time_of_first():
    sentences = [*_epoch("101500.00", 2, age="3", station="7", t_ns=1000),
                 _s("GPVTG,225.97,T,,M,10.5,N,19.4,K,D", 1003)]
    (fix,) = decode_sentences(sentences, "gps")
    assert fix.t_ns == 1000
    assert fix.quality == FixQuality.DGPS and fix.mode == 3 and fix.hdop == 0.98
    assert fix.speed_mps == pytest.approx(10.5 * KNOT_MPS)


def test_fix_is_emitted_at_the_learned_cycle_end_not_an_epoch_later():
    assembler = FixAssembler("gps")
    emitted_after = []
    for i in range(5):
        for sentence in _epoch(f"1015{i:02d}.00"):
            if assembler.feed(sentence):
                emitted_after.append((i, sentence.text[3:6]))
    # epochs 0, 1 close when the next GGA arrives; after two RMC-ended epochs, RMC closes them
    assert emitted_after == [(1, "GGA"), (2, "GGA"), (2, "RMC"), (3, "RMC"), (4, "RMC")]
    assert assembler.flush() == []
    assert assembler.fixes == 5


def test_rmc_only_receiver_takes_quality_from_the_faa_mode():
    fixes = decode_sentences([
        _s("GPRMC,101500.00,A,4404.1306,N,12118.8515,W,0.0,,130415,,,D"),
        _s("GPRMC,101501.00,A,4404.1306,N,12118.8515,W,0.0,,130415,,,A"),
        _s("GPRMC,101502.00,V,,,,,,,130415,,,N"),
    ], "gps")
    assert [f.quality for f in fixes] == [FixQuality.DGPS, FixQuality.GPS]
    assert fixes[0].mode == 2  # no GSA, no altitude: a 2D fix as far as we can tell


def test_no_fix_epochs_give_no_fix_but_update_quality():
    assembler = FixAssembler("gps")
    out = []
    for sentence in [_s("GPGGA,,,,,,0,00,99.99,,,,,,"), _s("GPRMC,,V,,,,,,,,,,N"),
                     _s("GPGGA,101500.00,,,,,0,00,99.99,,,,,,")]:
        out += assembler.feed(sentence)
    out += assembler.flush()
    assert out == [] and assembler.quality == FixQuality.INVALID


def test_bad_checksum_sentence_is_not_decoded():
    good = _epoch("101500.00", 1)
    broken = NmeaSentence(0, "gps", good[0].text[:-2] + "00")
    assembler = FixAssembler("gps")
    assert assembler.feed(broken) == [] and assembler.rejected == 1
    fixes = decode_sentences([broken, *good[1:]], "gps")
    assert len(fixes) == 1 and fixes[0].altitude_m is None  # position from RMC instead


def test_date_carries_over_midnight_for_gga_only_epochs():
    fixes = decode_sentences([
        *_epoch("235959.00", date="311224"),
        _s("GPGGA,000000.00,4404.1306,N,12118.8515,W,1,10,0.98,1127.7,M,-19.6,M,,")], "gps")
    assert [dt.datetime.fromtimestamp(f.utc_ns / 1e9, dt.UTC) for f in fixes] == [
        dt.datetime(2024, 12, 31, 23, 59, 59, tzinfo=dt.UTC),
        dt.datetime(2025, 1, 1, tzinfo=dt.UTC)]
    assert all(f.utc_has_date for f in fixes)


def test_time_of_day_only_until_a_date_is_seen():
    (fix,) = decode_sentences([_s("GPGGA,010203.50,4404.1306,N,12118.8515,W,1,10,0.98,1.0,M,"
                                  "-19.6,M,,")], "gps")
    assert not fix.utc_has_date and fix.utc_ns == (3723 * 1_000_000_000 + 500_000_000)


def test_varying_sentence_order_never_gives_two_fixes_for_one_epoch():
    """Like gpsd's gp-320fw capture: GLL ends some epochs, GSV others (cycle end guessed
    wrong must not split an epoch)."""
    sentences = []
    for i in range(8):
        tod = f"1645{i:02d}.99"
        sentences += [
            _s(f"GPRMC,{tod},A,4808.9985,N,01135.0869,E,001.0,010.0,280319,003.0,E,A"),
            _s("GPVTG,010.0,T,357.0,M,001.0,N,0001.9,K,A"),
            _s(f"GPGGA,{tod},4808.9985,N,01135.0869,E,1,04,01.3,00462.7,M,0046.2,M,,"),
            _s("GPGSA,A,3,,21,,,,06,18,,05,,,,02.3,01.3,01.9"),
            _s("GPGSV,2,1,08,17,77,041,16,21,76,137,47,09,47,236,17,04,37,056,"),
            _s("GPGSV,2,2,08,12,32,298,,06,29,277,47,18,20,143,47,08,15,173,"),
        ]
        if i in (2, 5, 6):
            sentences.append(_s(f"GPGLL,4808.9985,N,01135.0869,E,{tod},A,A"))
    fixes = decode_sentences(sentences, "gps")
    assert [f.utc_ns % 86_400_000_000_000 // 10_000_000 for f in fixes] == [
        (16 * 3600 + 45 * 60 + i) * 100 + 99 for i in range(8)]
    assert all(f.speed_mps == pytest.approx(KNOT_MPS) and f.mode == 3 for f in fixes)


def test_agrees_with_genivi_decoded_positions(shared_data):
    """GENIVI log-replayer (MPL-2.0): a real SiRF III drive (Continental) with the original
    NMEA as comments and GENIVI's own decoding as $GVGNSPOS lines - an external oracle."""
    lines = (shared_data / "genivi" / "20100403_Z205_Switzerland_short.log").read_text(
        ).splitlines()
    nmea = "".join(line[1:] + "\r\n" for line in lines if line.startswith("#$"))
    oracle = [line.split("$GVGNSPOS,")[1].split(",") for line in lines if "$GVGNSPOS," in line]
    sentences = [r for r in frame_bytes(nmea.encode(), "z205") if isinstance(r, NmeaSentence)]
    ours = {(round(f.lat, 7), round(f.lon, 7)): f for f in decode_sentences(sentences, "z205")}
    assert len(oracle) == 226
    for fields in oracle:
        fix = ours[(float(fields[1]), float(fields[2]))]  # every GENIVI position is ours too
        if float(fields[5]):
            assert fix.speed_mps == pytest.approx(float(fields[5]), abs=0.006)
        if float(fields[7]):
            assert fix.course_deg == pytest.approx(float(fields[7]), abs=1e-9)
        if fix.altitude_m is not None:  # (GENIVI carries GGA's altitude on into RMC epochs)
            assert fix.altitude_m == pytest.approx(float(fields[3]))
