"""The shipped Foxglove layout: the file is what the generator makes, every panel of the tree is
configured, and every topic and signal path it shows exists in a real recording (a simulated
bench drive decoded with the bench profile) or in the layout's schemas."""

from __future__ import annotations

import json
import re

import pytest

from replay.decode import decode_recording
from replay.reader import iter_timed
from trasse.cli import main
from vehicle import layout
from vehicle.foxglove_layout import build_layout, layout_json, layout_text
from vehicle.profile import PROFILES_DIR, load_profile

_PATH = re.compile(r'^(?P<topic>/[^{.]+)(?:\{message=="(?P<message>[^"]+)"\})?\.(?P<field>.+)$')


def _leaves(node):
    if isinstance(node, str):
        return [node]
    return _leaves(node["first"]) + _leaves(node["second"])


def test_shipped_file_is_the_generated_layout():
    assert layout_text() == layout_json()
    shipped = json.loads(layout_text())
    assert set(shipped) >= {"configById", "layout", "globalVariables", "playbackConfig"}
    assert sorted(_leaves(shipped["layout"])) == sorted(shipped["configById"])
    kinds = {panel.split("!")[0] for panel in shipped["configById"]}
    assert kinds == {"map", "Plot", "RawMessages"}


def _paths(cfg: dict) -> list[str]:
    return [p["value"] for p in cfg.get("paths", [])]


def test_every_topic_is_a_layout_topic():
    panels = build_layout()["configById"]
    topics = set(panels["map!trasse"]["topicColors"]) | {panels["map!trasse"]["followTopic"],
                                                          panels["RawMessages!match"]["topicPath"]}
    for cfg in panels.values():
        topics |= {_PATH.match(p)["topic"] for p in _paths(cfg)}
    assert all(layout.topic_kind(t) != "other" for t in topics), topics
    assert {layout.MATCH_FIX_TOPIC, layout.TRUTH_FIX_TOPIC, layout.MATCH_ROUTE_TOPIC} <= topics


@pytest.fixture(scope="module")
def decoded_sim(tmp_path_factory):
    folder = tmp_path_factory.mktemp("layout")
    assert main(["simulate", "--duration", "8", "--seed", "2", "-o", str(folder / "s.mcap")]) == 0
    decode_recording(folder / "s.mcap", folder / "d.mcap", load_profile(), quiet=True)
    return folder / "d.mcap"


def test_bench_plot_paths_resolve_in_a_decoded_recording(decoded_sim):
    messages: dict[tuple[str, str | None], dict] = {}
    for _t, topic, record in iter_timed(decoded_sim):
        if isinstance(record, tuple):
            obj = record[1]
            messages.setdefault((topic, obj.get("message")), obj)
        else:
            messages.setdefault((topic, None), record)
    panels = build_layout()["configById"]
    plotted = [p for cfg in panels.values() for p in _paths(cfg)]
    resolved = 0
    for path in plotted:
        m = _PATH.match(path)
        if m["topic"].startswith("/can/"):
            obj = messages[(m["topic"], m["message"])]  # the DBC message is on this topic
            assert m["field"].split(".")[-1] in obj["signals"]
            resolved += 1
        elif m["topic"] == layout.TRUTH_POSE_TOPIC:
            assert hasattr(messages[(m["topic"], None)], m["field"])
            resolved += 1
        elif m["topic"] == layout.MATCH_POSITION_TOPIC:
            assert m["field"] in layout.JSON_SCHEMAS["trasse.MatchedPosition"]["properties"]
    assert resolved == 4 + 1 + 1 + 1  # pulse counters, speed, yaw rate, true speed


def test_a_wheel_speed_car_gets_its_own_signals():
    rav4 = load_profile(PROFILES_DIR / "toyota_rav4.toml", check_dbc=False)
    panels = build_layout(rav4)["configById"]
    assert "Plot!pulses" not in panels
    speeds = _paths(panels["Plot!speeds"])
    assert '/can/0/signals{message=="WHEEL_SPEEDS"}.signals.WHEEL_SPEED_FL' in speeds
    assert _paths(panels["Plot!yaw"])[0] == '/can/0/signals{message=="KINEMATICS"}.signals.YAW_RATE'
