"""The matcher's last position, kept across restarts: a car wakes where it was parked.

A car parked in a garage has no GNSS when it starts, yet the matcher needs a start (§6.3,
the capture circle around the initial position). So the daemon keeps the last *decided*
matched position (the road was known) with its heading, edge, along-track σ and time in a
small JSON file, written when the daemon stops and, so that a power cut keeps a recent one,
at most every :data:`SAVE_INTERVAL_S` while it matches. At the next start without a
configured ``[matcher].start`` the matcher starts from it
(:func:`matcher.online.start.resume_start`): on the stored edge when that edge is still in the
map beside the stored position (:func:`matcher.online.start.edge_start_alternatives`), else
from every road of the capture circle, with a warning saying why.

The file is written atomically (:func:`vehicle.safe_output.atomic_path`: a new temporary
file, renamed over the old one, so a planted symlink is replaced, never followed) and
owner-only; it is read without following a link, only when it is a small plain file of the
daemon's own user, and anything wrong with it (damaged, foreign, another user's) is one
warning and a start without it, never a crash.
"""

from __future__ import annotations

import json
import logging
import math
import os
import stat
from pathlib import Path
from typing import Any

from vehicle.errors import TrasseError
from vehicle.records import MatchedPosition
from vehicle.safe_output import atomic_path

log = logging.getLogger("trasse.matcher")

FORMAT = "trasse-matcher-state"
VERSION = 1
#: while matching, the state is rewritten at most this often (s): a power cut loses at most
#: this much of the drive's end, and a flash card sees one small write per interval
SAVE_INTERVAL_S = 10.0
#: a state file is a few hundred bytes; anything much larger is not one
MAX_STATE_BYTES = 16 * 1024
STATE_MODE = 0o600  # where the car is parked: owner-only whatever the umask


def state_of(position: MatchedPosition, map_path: Path | None) -> dict[str, Any]:
    """The JSON object kept for ``position``."""
    return {
        "format": FORMAT, "version": VERSION, "t_ns": int(position.t_ns),
        "lat": float(position.lat), "lon": float(position.lon),
        "heading_deg": None if position.heading_deg is None else float(position.heading_deg),
        "edge_id": position.edge_id, "way_id": position.way_id,
        "along_sigma_m": float(position.along_sigma_m),
        "map": str(map_path) if map_path is not None else None,
    }


def save_state(path: Path, position: MatchedPosition, map_path: Path | None) -> None:
    """Write the state of ``position`` to ``path`` atomically, mode 0600; a failure raises
    :class:`TrasseError` or :class:`OSError` (the caller logs it: the recording goes on)."""
    text = json.dumps(state_of(position, map_path), allow_nan=False) + "\n"
    with atomic_path(path, what="matcher state", mode=STATE_MODE) as tmp:
        # atomic_path's temporary name (in a place of its own): never through a link
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_NOFOLLOW | os.O_CLOEXEC,
                     STATE_MODE)
        with open(fd, "w", encoding="utf-8") as f:
            f.write(text)


def _number(state: dict[str, Any], key: str, lo: float, hi: float,
            optional: bool = False) -> float | None:
    value = state.get(key)
    if value is None and optional:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value) or not lo <= value <= hi:
        raise ValueError(f"{key} is {value!r}")
    return float(value)


def load_state(path: Path) -> dict[str, Any] | None:
    """The state kept in ``path``, validated; None (with one warning unless the file is
    simply not there yet) when it is missing, a link, not ours, damaged or foreign."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC)
    except FileNotFoundError:
        return None
    except OSError as exc:
        why = "it is a symbolic link" if os.path.islink(path) else exc.strerror or str(exc)
        log.warning("matcher state %s ignored: %s", path, why)
        return None
    try:
        with open(fd, "rb") as f:
            st = os.fstat(f.fileno())
            if not stat.S_ISREG(st.st_mode):
                raise ValueError("not a regular file")
            if st.st_uid != os.geteuid():
                raise ValueError(f"it belongs to uid {st.st_uid}, not the daemon's user")
            data = f.read(MAX_STATE_BYTES + 1)
        if len(data) > MAX_STATE_BYTES:
            raise ValueError(f"larger than {MAX_STATE_BYTES} bytes")
        state = json.loads(data.decode("utf-8"))
        if not isinstance(state, dict) or state.get("format") != FORMAT:
            raise ValueError("not a trasse matcher state")
        if state.get("version") != VERSION:
            raise ValueError(f"version {state.get('version')!r}, this daemon reads {VERSION}")
        _number(state, "lat", -90.0, 90.0)
        _number(state, "lon", -180.0, 180.0)
        _number(state, "heading_deg", -360.0, 360.0, optional=True)
        _number(state, "along_sigma_m", 0.0, 1e6, optional=True)
        _number(state, "t_ns", 0, 2**63)
        for key in ("edge_id", "way_id"):  # ids: whole numbers or absent
            value = state.get(key)
            if value is not None and (isinstance(value, bool) or not isinstance(value, int)
                                      or value < 0):
                raise ValueError(f"{key} is {value!r}")
    except (OSError, ValueError, UnicodeDecodeError) as exc:  # JSONDecodeError is a ValueError
        log.warning("matcher state %s ignored: %s", path, exc)
        return None
    return state


def resume_fields(path: Path) -> dict[str, Any] | None:
    """The :class:`~matcher.online.engine.EngineConfig` fields that start the matcher from
    the state kept in ``path``; None when there is none to trust."""
    state = load_state(path)
    return None if state is None else resume_fields_of(state)


def resume_fields_of(state: dict[str, Any]) -> dict[str, Any]:
    """:func:`resume_fields` of a state already loaded (:func:`load_state`)."""
    from matcher.online.start import resume_start

    return resume_start(state["lat"], state["lon"], state.get("heading_deg"),
                        state.get("along_sigma_m"))


class StateKeeper:
    """Saves the newest decided position: at once the first time, then at most every
    :data:`SAVE_INTERVAL_S`, and on :meth:`flush` (stop, reload) whatever is newer."""

    def __init__(self, path: Path, map_path: Path | None) -> None:
        self.path, self.map_path = path, map_path
        self.saved_t_ns: int | None = None
        self.saves = 0
        self.last_error: str | None = None
        self._next_save = 0.0

    def offer(self, position: MatchedPosition | None, now: float, force: bool = False
              ) -> None:
        if position is None or position.t_ns == self.saved_t_ns:
            return
        if not force and now < self._next_save:
            return
        self._next_save = now + SAVE_INTERVAL_S
        try:
            save_state(self.path, position, self.map_path)
        except (TrasseError, OSError) as exc:
            message = str(exc) if isinstance(exc, TrasseError) else exc.strerror or str(exc)
            if message != self.last_error:  # once per distinct failure, not every 10 s
                log.warning("matcher state not saved to %s: %s", self.path, message)
            self.last_error = message
            return
        self.saved_t_ns, self.last_error = position.t_ns, None
        self.saves += 1
