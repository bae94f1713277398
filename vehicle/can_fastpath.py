"""Fast extraction of a few DBC signals from one message's payload (the decoder's hot path).

:meth:`cantools.database.can.Message.decode` unpacks and scales *every* signal of a message
through bitstruct and builds a dict of all of them (1.5-3 µs a frame, the largest share of
the profile decoder's time); the matcher needs 1-9 of them at 50 Hz per message and wants to
run three orders of magnitude faster than real time. Neither cantools nor bitstruct offers a
"these signals only" decoder, so this module compiles one from cantools' own signal
definitions (start bit, length, byte order, signedness, scale, offset) into shifts and masks
on the payload read once as an integer.

Bit numbering is cantools': a little-endian (Intel) signal occupies bits ``start ..
start+length-1`` of the payload read as a little-endian integer; a big-endian (Motorola)
signal's ``start`` is its most significant bit in sawtooth numbering, converted to the
MSB-first network position ``8·(start // 8) + 7 − start % 8`` of the payload read as a
big-endian integer. Scaling is ``raw * scale + offset`` with cantools' scale and offset (as
ints where cantools keeps the value an int), so values and their types are identical.

Anything this module does not support (multiplexed or container messages, float signals,
signals outside the payload) makes :func:`compile_extractor` return ``None`` and the caller
keeps using cantools. Every compiled signal is checked against cantools on a set of payloads
before it is used, so a DBC quirk cannot silently change decoded values.
:func:`message_fields` is that compiled and checked form of a whole message, plain numbers
that :mod:`vehicle.dbc_tables` keeps on disk, so a DBC is compiled (and cantools imported)
once, not in every process; :meth:`SignalExtractor.of` builds an extractor from them.
"""

from __future__ import annotations

import random
from collections.abc import Iterable
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["FieldSpec", "SignalExtractor", "compile_extractor", "message_fields"]

_SELF_CHECK_PAYLOADS = 64  # random payloads compared against cantools per compiled message
# one signal: (name, shift, mask, sign bit or 0 when unsigned, scale, offset)
_Field = tuple[str, int, int, int, Any, Any]
#: one compiled and checked signal: (big endian?, its field, the column form agrees too?)
FieldSpec = tuple[bool, _Field, bool]


class SignalExtractor:
    """Decode a fixed set of signals of one non-multiplexed message: ``extractor(data)``.

    Returns ``{signal name: scaled value}`` like ``message.decode(data, decode_choices=False,
    scaling=True)`` restricted to those names. ``data`` must hold at least the message's
    length in bytes (the caller checks it; excess bytes are ignored, as cantools does).
    """

    __slots__ = ("_big", "_little", "length", "vectorised")

    def __init__(self, length: int, little: list[_Field], big: list[_Field]) -> None:
        self.length = length
        self._little = tuple(little)
        self._big = tuple(big)
        # the column form needs the payload in one u64 and raw values that fit an int64
        self.vectorised = length <= 8 and all(f[2] < 1 << 62 for f in (*little, *big))

    @classmethod
    def of(cls, length: int, fields: dict[str, FieldSpec] | None, names: Iterable[str]
           ) -> SignalExtractor | None:
        """The extractor of ``names`` from a message's :func:`message_fields`, or ``None``
        when one of them is not there (the message or the signal is cantools' to decode)."""
        if fields is None:
            return None
        little: list[_Field] = []
        big: list[_Field] = []
        columns_agree = True
        for name in dict.fromkeys(names):
            spec = fields.get(name)
            if spec is None:
                return None
            (big if spec[0] else little).append(spec[1])
            columns_agree = columns_agree and spec[2]
        extractor = cls(length, little, big)
        extractor.vectorised = extractor.vectorised and columns_agree
        return extractor

    def columns(self, data8: NDArray[np.uint8]) -> dict[str, NDArray[np.float64]]:
        """The signals of many payloads at once: ``data8`` is (frames, 8) bytes, each row a
        payload's first 8 bytes zero-padded. Values are those of :meth:`__call__` as float64
        (the callers convert with ``float``/``round``/``int``, all exact below 2**53).
        Only when :attr:`vectorised`."""
        rows = np.ascontiguousarray(data8[:, :8])
        out: dict[str, NDArray[np.float64]] = {}
        if self._little:
            word = rows.view("<u8").ravel()
            for name, shift, mask, sign_bit, scale, offset in self._little:
                out[name] = _scaled(word, shift, mask, sign_bit, scale, offset)
        if self._big:
            # the payload's first ``length`` bytes as a big-endian integer
            word = rows.view(">u8").ravel() >> np.uint64(8 * (8 - self.length))
            for name, shift, mask, sign_bit, scale, offset in self._big:
                out[name] = _scaled(word, shift, mask, sign_bit, scale, offset)
        return out

    def __call__(self, data: bytes) -> dict[str, Any]:
        payload = data[:self.length]
        out: dict[str, Any] = {}
        if self._little:
            word = int.from_bytes(payload, "little")
            for name, shift, mask, sign_bit, scale, offset in self._little:
                raw = ((word >> shift) & mask ^ sign_bit) - sign_bit  # two's complement
                out[name] = raw * scale + offset
        if self._big:
            word = int.from_bytes(payload, "big")
            for name, shift, mask, sign_bit, scale, offset in self._big:
                raw = ((word >> shift) & mask ^ sign_bit) - sign_bit
                out[name] = raw * scale + offset
        return out


def _scaled(word: NDArray[np.uint64], shift: int, mask: int, sign_bit: int, scale: Any,
            offset: Any) -> NDArray[np.float64]:
    """One signal of every word: the integer steps of :meth:`SignalExtractor.__call__`, then
    ``raw * scale + offset`` in float64 (the same IEEE operations as on Python floats)."""
    raw = ((word >> np.uint64(shift)) & np.uint64(mask)).astype(np.int64)
    if sign_bit:
        raw = (raw ^ sign_bit) - sign_bit  # two's complement
    if isinstance(scale, int) and isinstance(offset, int):
        return (raw * scale + offset).astype(np.float64)
    return raw.astype(np.float64) * scale + offset


def _field(signal: Any, length_bytes: int) -> tuple[bool, _Field] | None:
    """(big endian?, field) of one signal, or ``None`` if it is not a plain integer signal."""
    conversion = signal.conversion
    if conversion.is_float or signal.length < 1 or signal.multiplexer_ids:
        return None
    total = 8 * length_bytes
    mask = (1 << signal.length) - 1
    sign_bit = 1 << (signal.length - 1) if signal.is_signed else 0
    if signal.byte_order == "little_endian":
        big, shift = False, signal.start
        if signal.start < 0 or signal.start + signal.length > total:
            return None
    elif signal.byte_order == "big_endian":
        network_start = 8 * (signal.start // 8) + 7 - signal.start % 8
        big, shift = True, total - network_start - signal.length
        if network_start < 0 or shift < 0:
            return None
    else:
        return None
    scale, offset = conversion.scale, conversion.offset
    if isinstance(conversion.raw_to_scaled(0, False), int):
        # cantools keeps integer raw values ints (e.g. its identity conversion, whose scale and
        # offset read 1.0 and 0.0): scale with ints too so the values keep their type
        if scale != int(scale) or offset != int(offset):
            return None
        scale, offset = int(scale), int(offset)
    return big, (signal.name, shift, mask, sign_bit, scale, offset)


def _payloads(length: int) -> list[bytes]:
    """Edge payloads plus seeded random ones (deterministic, so a failure is reproducible)."""
    rng = random.Random(length)
    fixed = [bytes(length), b"\xff" * length, b"\x55" * length, b"\xaa" * length]
    return fixed + [rng.randbytes(length) for _ in range(_SELF_CHECK_PAYLOADS)]


def _same(a: Any, b: Any) -> bool:
    return type(a) is type(b) and a == b


def message_fields(message: Any) -> dict[str, FieldSpec] | None:
    """Every signal of ``message`` (a cantools Message) that this module decodes exactly as
    cantools does on the self-check payloads: name → (big endian?, field, column form agrees
    too?). ``None`` for a message it does not decode (multiplexed, container, empty, or one
    cantools cannot decode either); a signal it does not support is left out."""
    if message.is_multiplexed() or message.is_container or message.length < 1:
        return None
    specs = {s.name: spec for s in message.signals
             if (spec := _field(s, message.length)) is not None}
    payloads = _payloads(message.length)
    try:  # cantools cannot decode it either: let cantools report such frames
        references = [message.decode(data, decode_choices=False, scaling=True)
                      for data in payloads]
    except Exception:
        return None
    extractor = SignalExtractor.of(message.length, {n: (*spec, True) for n, spec in
                                                    specs.items()}, specs)
    assert extractor is not None
    good = set(specs)
    for data, reference in zip(payloads, references, strict=True):
        got = extractor(data)
        good -= {n for n in good if not _same(got[n], reference.get(n))}
    # the column form (payload in one u64, raw values that fit an int64) must agree with the
    # checked scalar one
    columns_good = {n for n in good if specs[n][1][2] < 1 << 62} if message.length <= 8 \
        else set()
    if columns_good:
        rows = np.zeros((len(payloads), 8), np.uint8)
        for k, data in enumerate(payloads):
            rows[k, :len(data)] = np.frombuffer(data, np.uint8)
        columns = SignalExtractor.of(message.length, {n: (*specs[n], True) for n in
                                                      columns_good}, columns_good)
        assert columns is not None
        values = columns.columns(rows)
        for k, data in enumerate(payloads):
            got = extractor(data)
            columns_good -= {n for n in columns_good if float(got[n]) != values[n][k]}
    return {name: (big, field, name in columns_good) for name, (big, field) in specs.items()
            if name in good}


def compile_extractor(message: Any, names: Iterable[str]) -> SignalExtractor | None:
    """An extractor of ``names`` from ``message`` (a cantools Message), or ``None`` to use
    cantools (unsupported message or signal, or a disagreement with cantools on the
    self-check payloads)."""
    return SignalExtractor.of(message.length, message_fields(message), names)
