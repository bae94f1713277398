"""Moved to :mod:`vehicle.nmea_decode`; this name stays only while ``benchmarks/matcher_drives.py``
still imports it from here (an edit in flight on another branch). To be removed."""

from vehicle.nmea_decode import FixAssembler, decode_sentences

__all__ = ["FixAssembler", "decode_sentences"]
