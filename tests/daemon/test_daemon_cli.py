"""The daemon refuses a bad configuration (naming the key); `trasse status` without a daemon."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def trasse(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "trasse", *args], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=60)


def test_wrong_key_refuses_to_start(tmp_path):
    config = tmp_path / "daemon.toml"
    config.write_text('[recording]\noutput = "rec"\nrotate_byte = 1000000\n'
                      '[sources]\nnmea = ["/dev/ttyUSB0"]\n')
    result = trasse("daemon", "--config", str(config))
    assert result.returncode == 2
    assert "[recording].rotate_byte: unknown key" in result.stderr
    assert str(config) in result.stderr
    assert "Traceback" not in result.stderr
    assert not (tmp_path / "rec").exists()  # refused before touching anything


def test_bad_profile_refuses_to_start(tmp_path):
    config = tmp_path / "daemon.toml"
    config.write_text('[recording]\noutput = "rec"\nprofile = "car.toml"\n'
                      '[sources]\nnmea = ["/dev/ttyUSB0"]\n')
    (tmp_path / "car.toml").write_text(
        '[vehicle]\nname = "x"\n[geometry]\nhalf_track_m = -1\nwheelbase_m = 2.6\n'
        'tyre_circumference_m = 1.9\npulses_per_revolution = 96\n')
    result = trasse("daemon", "--config", str(config))
    assert result.returncode == 2
    assert "car.toml: [geometry].half_track_m: must be > 0" in result.stderr
    assert "stopped" not in result.stderr


def test_check_accepts_the_example():
    result = trasse("daemon", "--check", "--config", "logger/daemon/example.toml")
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip().endswith("example.toml: OK")


def test_start_is_checked_as_a_config_error(tmp_path):
    from vehicle.town import town_xy_to_lonlat, write_town

    town = write_town(tmp_path / "town.osm")
    config = tmp_path / "daemon.toml"
    base = (f'[recording]\noutput = "rec"\n[sources]\nnmea = ["/dev/ttyUSB0"]\n'
            f'[matcher]\nenabled = true\nmap = "{town}"\n')
    config.write_text(base + 'start = "48.78,north"\n')
    result = trasse("daemon", "--config", str(config))
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert f"{config}: [matcher].start: '48.78,north': LAT, LON and RADIUS_M must be numbers" \
        in result.stderr
    lon, lat = town_xy_to_lonlat(300.0, 0.0)
    config.write_text(base + f'start = "{lon},{lat},30"\n')  # LAT and LON swapped
    result = trasse("daemon", "--check", "--config", str(config))
    assert result.returncode == 2 and "[matcher].start: " in result.stderr
    assert "outside the map" in result.stderr
    config.write_text(base + f'start = "{lat},{lon},30"\n')
    result = trasse("daemon", "--check", "--config", str(config))
    assert result.returncode == 0, result.stderr


def test_status_without_daemon(tmp_path):
    result = trasse("status", "--socket", str(tmp_path / "none.sock"))
    assert result.returncode == 1
    assert "no daemon socket" in result.stderr


def test_status_lines_name_every_part():
    from logger.daemon.cli_status import format_status

    status = {
        "daemon": {"pid": 42, "state": "running", "uptime_s": 3725.0, "config": "/etc/d.toml",
                   "reloads": 1, "supervisor_tick_age_s": 0.1},
        "recorder": {"current_file": "/rec/a.mcap", "bytes_written": 2_500_000,
                     "files": ["/rec/0.mcap", "/rec/a.mcap"],
                     "buses": {"chassis": {"state": "active", "frames_per_s": 4999.5,
                                           "frames": 10, "drops": 3, "errors": 0}},
                     "ports": {"/dev/ttyUSB0": {"connected": False, "quality": "DGPS",
                                                "fixes": 5, "sentences": 11, "bad": 1}}},
        "disk": {"directory": "/rec", "free_bytes": 12_300_000_000,
                 "threshold_bytes": 512_000_000, "deleted_files": 4},
        "trigger": {"mode": "moving", "active": True, "last_value": 8.2,
                    "discarded_idle_files": 2},
        "foxglove": {"listen": "127.0.0.1:8765", "subscriptions": 2, "sent": 40},
        "matcher": {"enabled": True, "state": "running", "method": "auto", "matched": 7,
                    "dropped": 0, "errors": 1, "last_error": "boom",
                    "start": [48.1, 11.5, 20.0], "resumed": True,
                    "last_position": {"lat": 48.1, "lon": 11.5, "way_id": 9, "s_m": 12.0,
                                      "along_sigma_m": 0.3, "decided": True, "p": 0.0,
                                      "method": "heading"}},
    }
    text = "\n".join(format_status(status))
    assert "up 1 h 02 min" in text and "2 files" in text and "2.5 MB written" in text
    assert "12.3 GB free" in text and "retention deleted 4 files" in text
    assert "chassis" in text and "4999.5 frames/s" in text and "3 drops" in text
    assert "DISCONNECTED" in text and "fix DGPS" in text
    assert "moving: ACTIVE" in text
    assert "last error: boom" in text and "48.1000000, 11.5000000  way 9" in text
    assert "start    48.1000000, 11.5000000 within 20 m (the last matched position)" in text
    assert "foxglove ws://127.0.0.1:8765: 2 subscriptions, 40 messages sent" in text
    assert "WARNING" not in text
    status["daemon"]["supervisor_tick_age_s"] = 40
    assert "WARNING  supervisor loop silent for 40 s" in "\n".join(format_status(status))
    status["matcher_state"] = {"file": "/s.json", "saves": 0, "error": "/s.json: read-only"}
    assert ("WARNING  last position not kept (/s.json: read-only)"
            in "\n".join(format_status(status)))
    status["disk"] |= {"short_bytes": 2_000_000, "protected_files": 3}
    assert ("WARNING  disk 2.0 MB short and nothing left to delete but the current drive "
            "(3 files, kept)") in "\n".join(format_status(status))
