"""Daemon configuration: the shipped example is valid, and every error names the key."""

from __future__ import annotations

from pathlib import Path

import pytest

from logger.daemon.config import ConfigError, load_config, parse_config

EXAMPLE = Path(__file__).resolve().parents[2] / "logger" / "daemon" / "example.toml"

MINIMAL = """
[recording]
output = "rec"
[sources]
can = ["udp_multicast:239.0.0.1"]
nmea = ["/dev/ttyUSB0:38400"]
"""


def parse(text: str, tmp_path: Path):
    return parse_config(text, tmp_path / "daemon.toml")


def test_example_config_is_valid_and_documented():
    config = load_config(EXAMPLE)
    assert config.sources.can == ("socketcan:can0",)
    assert config.sources.nmea == ("/dev/ttyUSB0:38400",)
    assert config.recording.output == Path("/var/lib/trasse/recordings")
    assert config.matcher.enabled is False
    assert config.status.listen is None
    # every key the parser knows appears in the example (documented key by key)
    text = EXAMPLE.read_text()
    for key in ("output", "profile", "rotate_bytes", "rotate_seconds", "flush_interval_s",
                "can", "nmea", "min_free_bytes", "min_free_percent", "max_total_bytes",
                "check_interval_s", "mode", "min_speed_mps", "speed_source", "hold_s", "pre_s",
                "message", "signal", "min", "max", "socket", "listen", "enabled", "map",
                "method", "queue_size", "engine", "nmea_pty", "nmea_talker", "json_socket",
                "json_file", "level", "watchdog", "umask", "window_m", "lane_offset_m",
                "fix_mode", "start", "state_file", "resume", "foxglove",
                "foxglove_allow_any_address"):
        assert f"\n{key} =" in text or f"\n# {key} =" in text, key


def test_minimal_config_defaults(tmp_path):
    config = parse(MINIMAL, tmp_path)
    assert config.recording.output == (tmp_path / "rec").resolve()
    assert config.recording.rotate_bytes == 256 * 1024 * 1024
    assert config.trigger.mode == "always"
    assert config.retention.max_total_bytes is None


@pytest.mark.parametrize(("text", "named"), [
    (MINIMAL + "[retention]\nmin_free_byte = 5\n", "[retention].min_free_byte: unknown key"),
    (MINIMAL + "[retention]\nmin_free_bytes = -1\n", "[retention].min_free_bytes: must be"),
    (MINIMAL + "[recording]\n", "not valid TOML"),
    (MINIMAL.replace("udp_multicast:239.0.0.1", "nosuchbus:0"), "[sources].can[0]: "),
    (MINIMAL.replace("udp_multicast:239.0.0.1", "socketcan"), "[sources].can[0]: "),
    (MINIMAL.replace("/dev/ttyUSB0:38400", "/dev/ttyUSB0:10"), "[sources].nmea[0]: "),
    (MINIMAL.replace('"/dev/ttyUSB0:38400"', '"/dev/ttyUSB0:38400", "/tmp/ttyUSB0"'),
     "[sources].nmea[1]: would share the topic /nmea/ttyUSB0/raw with nmea[0]"),
    (MINIMAL + "[trigger]\nmode = \"sometimes\"\n", "[trigger].mode: must be one of"),
    (MINIMAL + "[trigger]\nmode = \"signal\"\nsignal = \"X\"\nmin = 1\n",
     "[trigger].message: is required"),
    (MINIMAL + "[trigger]\nmin = 1\n", "[trigger].min: only applies"),
    (MINIMAL + "[matcher]\nenabled = true\n", "[matcher].map: is required"),
    (MINIMAL + "[matcher]\nenabled = 1\n", "[matcher].enabled: must be true or false"),
    (MINIMAL + "[outputs]\njson_file = \"m.jsonl\"\n", "[outputs].json_file: "),
    (MINIMAL + "[status]\nlisten = \"8765\"\n", "[status].listen: must be HOST:PORT"),
    (MINIMAL + "[stauts]\n", "[stauts]: unknown section"),
    ("[sources]\ncan = [\"virtual:x\"]\n", "[recording].output: is required"),
    ("[recording]\noutput = \"r\"\n", "[sources].can: name at least one"),
])
def test_errors_name_the_key(tmp_path, text, named):
    with pytest.raises(ConfigError) as err:
        parse(text, tmp_path)
    assert named in str(err.value)
    assert str(tmp_path / "daemon.toml") in str(err.value)


def test_missing_file_is_reported(tmp_path):
    with pytest.raises(ConfigError, match="cannot read configuration"):
        load_config(tmp_path / "absent.toml")
