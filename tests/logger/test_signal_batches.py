"""Signals decoded a batch at a time give exactly what cantools gives frame by frame."""

from __future__ import annotations

import json
import random

import cantools
import numpy as np
import pytest

from vehicle.can_signals import SignalDecoder
from vehicle.layout import CAN_ERROR_FRAME, CAN_EXTENDED, CAN_REMOTE
from vehicle.profile import load_profile
from vehicle.records import Diagnostic


def _per_frame(db, rows) -> list[tuple[int, dict]]:
    """(t_ns, CanSignals JSON object) of every row cantools decodes, frame by frame."""
    by_key = {(m.frame_id, bool(m.is_extended_frame)): m for m in db.messages}
    out = []
    for t_ns, arbitration_id, data, flags, _dlc, _src in rows:
        message = by_key.get((arbitration_id, bool(flags & CAN_EXTENDED)))
        if message is None or flags & (CAN_ERROR_FRAME | CAN_REMOTE):
            continue
        try:
            values = message.decode_simple(data, decode_choices=False)
        except Exception:
            continue
        out.append((t_ns, {"id": arbitration_id, "message": message.name, "signals": values}))
    return out


def _check(db, rows) -> list[Diagnostic]:
    decoder = SignalDecoder(None, ["b"], database=db)
    decoder.add_rows("b", rows)
    ((bus, messages, diagnostics),) = decoder.take() or [("b", [], [])]
    assert bus == "b"
    got = sorted(((t, json.loads(data)) for t, _publish, data in messages),
                 key=lambda item: item[0])
    expected = sorted(_per_frame(db, rows), key=lambda item: item[0])
    assert len(got) == len(expected)
    for (t_got, obj_got), (t_exp, obj_exp) in zip(got, expected, strict=True):
        assert t_got == t_exp and obj_got == obj_exp
        # same types too: an int stays an int, a float a float (JSON 12 vs 12.0)
        assert [type(v) for v in obj_got["signals"].values()] == \
            [type(v) for v in obj_exp["signals"].values()], obj_exp
    assert decoder.pending_rows == 0
    return diagnostics


def test_bench_dbc_batches_equal_cantools():
    db = load_profile().dbc
    rng = random.Random(22)
    ids = [m.frame_id for m in db.messages] + [0x300, 0x7FF]
    rows = []
    for i in range(20_000):
        data = rng.randbytes(rng.choice([8, 8, 8, 8, 3, 12]))  # some too short, some long
        flags = rng.choice([0] * 20 + [CAN_ERROR_FRAME, CAN_REMOTE, CAN_EXTENDED])
        rows.append((10_000 + i, rng.choice(ids), data, flags, len(data), 0))
    for p, payload in enumerate((bytes(8), b"\xff" * 8)):  # the extremes of every signal
        rows += [(50_000 + 10 * k + p, m.frame_id, payload, 0, 8, 0)
                 for k, m in enumerate(db.messages)]
    diagnostics = _check(db, rows)
    # frames too short for their message: reported once per id, not decoded
    assert diagnostics and all(d.kind == "undecodable_frame" for d in diagnostics)
    assert len({d.detail["id"] for d in diagnostics}) == len(diagnostics)


@pytest.mark.parametrize("dbc", ["_toyota_2017.dbc", "vw_mqb.dbc", "hyundai_2015_ccan.dbc",
                                 "tesla_model3_party.dbc"])
def test_real_dbcs_batches_equal_cantools(shared_data, dbc):
    """Real DBCs (multiplexed, float, big-endian signals: some through the columns, the
    rest through cantools) on random payloads of every message, and on the comma2k19 RAV4
    frames where they exist."""
    db = cantools.database.load_file(str(shared_data / "dbc" / dbc), strict=False)
    rng = random.Random(dbc)
    rows = []
    for k, message in enumerate(db.messages):
        flags = CAN_EXTENDED if message.is_extended_frame else 0
        for j in range(40):
            rows.append((k * 100 + j, message.frame_id, rng.randbytes(message.length), flags,
                         message.length, 0))
    segment = shared_data / "comma2k19" / "rav4_2018-08-02_segment40" / "CAN" / "raw_can"
    if dbc == "_toyota_2017.dbc" and segment.is_dir():
        address = np.load(segment / "address", allow_pickle=False)
        data = np.load(segment / "data", allow_pickle=False)
        t0 = 10_000_000
        rows += [(t0 + i, int(a), bytes(d).ljust(8, b"\0"), 0, 8, 0)
                 for i, (a, d) in enumerate(zip(address, data, strict=True))]
    _check(db, rows)
