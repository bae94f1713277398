"""A real udp_multicast bus recorded with signal decoding on, read back by the stock mcap
reader: every raw frame there, and every mapped frame's signals exactly as cantools decodes
that frame."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from logger.recorder import Recorder
from tools.bench_traffic import expected_frame, frame_sequence
from vehicle.profile import load_profile

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_udp_multicast_recording_has_exact_signals(private_netns, tmp_path):
    out = tmp_path / "signals.mcap"
    group = "udp_multicast:239.74.163.26,port=43126"
    profile = load_profile()
    recorder = Recorder([f"{group},name={profile.can.bus}"], [], out, profile=profile)
    recorder.start()
    try:
        assert recorder.wait_connected()
        subprocess.run([sys.executable, "-m", "tools.bench_traffic", "--can", group,
                        "--rate", "5000", "--duration", "1.2"], cwd=REPO, check=True,
                       capture_output=True, timeout=60)
        deadline = time.monotonic() + 20
        while recorder.status()["buses"][profile.can.bus]["frames"] < 6000:
            assert time.monotonic() < deadline, recorder.status()
            time.sleep(0.05)
    finally:
        recorder.stop()
    assert recorder.status()["buses"][profile.can.bus]["drops"] == 0

    raw: dict[int, tuple[int, bytes]] = {}  # log time -> (id, data)
    signals: dict[int, dict] = {}
    with open(out, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message in reader.iter_messages():
            if channel.topic == f"/can/{profile.can.bus}/raw":
                pb = DecoderFactory().decoder_for(channel.message_encoding, schema)(message.data)
                raw[message.log_time] = (pb.id, bytes(pb.data))
            elif channel.topic == f"/can/{profile.can.bus}/signals":
                assert schema.name == "trasse.CanSignals"
                signals[message.log_time] = json.loads(message.data)
    seqs = sorted(frame_sequence(data) for _id, data in raw.values())
    assert seqs == list(range(6000))
    assert all(expected_frame(frame_sequence(d))[0] == i for i, d in raw.values())

    db = profile.dbc
    by_id = {m.frame_id: m for m in db.messages}
    mapped = {t: v for t, v in raw.items() if v[0] in by_id}
    assert len(mapped) == sum(1 for i in range(6000) if expected_frame(i)[0] in by_id)
    assert set(signals) == set(mapped)  # one signals message per mapped frame, its log time
    for t, (arbitration_id, data) in mapped.items():
        message = by_id[arbitration_id]
        assert signals[t] == {"id": arbitration_id, "message": message.name,
                              "signals": message.decode_simple(data, decode_choices=False)}
