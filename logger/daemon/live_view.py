"""``[outputs].foxglove``: the daemon's live stream in the Foxglove app.

Every record the recorder writes (CAN frames, NMEA, fixes, diagnostics) and every matched
position (``/match/position``) goes to :class:`replay.foxglove_live.FoxgloveLiveSink`, the
Foxglove SDK's WebSocket server that ``trasse replay --to foxglove`` uses, on the topics the
recording has. It is a bonus like the matcher: it is fed from the recorder's hook, so a
record is only encoded while a client subscribes (the SDK keeps a bounded backlog per client
and drops the oldest, so a slow client never holds the recorder up), and a server that cannot
start is logged and the recording goes on.
"""

from __future__ import annotations

import logging
import threading
from typing import Any

log = logging.getLogger("trasse.daemon")


class LiveView:
    """The Foxglove server of the daemon, listening on ``address`` (host, port)."""

    def __init__(self, address: tuple[str, int]) -> None:
        # the SDK is imported only when the live view is configured
        from replay.foxglove_live import FoxgloveLiveSink, record_topic

        self._topic_of = record_topic
        host, port = address
        self.address = address
        self._sink = FoxgloveLiveSink(host, port, name="trasse daemon", announce=None)
        self._advertised: set[str] = set()
        self._lock = threading.Lock()  # the recorder's and the matcher's thread both offer
        shown = f"[{host}]" if ":" in host else host
        if host in ("0.0.0.0", "::"):
            log.warning("Foxglove live view on every interface (%s): anyone who can reach "
                        "this machine can watch the stream", host)
        log.info("Foxglove live view on ws://%s:%d", shown, self._sink.port)

    @property
    def port(self) -> int:
        return self._sink.port

    def offer(self, record: object) -> None:
        """A record to the clients. The first of each topic always goes (it advertises the
        channel a client subscribes to); later ones are encoded only while someone
        subscribes."""
        topic = self._topic_of(record)
        if topic is None or (topic in self._advertised and not self._sink.subscriptions):
            return
        with self._lock:
            self._sink.send(topic, record)
            self._advertised.add(topic)

    def close(self) -> None:
        self._sink.close()

    def status(self) -> dict[str, Any]:
        return {"listen": f"{self.address[0]}:{self.port}", "sent": self._sink.sent,
                "subscriptions": self._sink.subscriptions}
