"""One CAN bus through python-can: an explicit receive loop that reports what it could not get.

python-can's ``Notifier`` hides failures in a background thread; the logger needs them as
data. This loop (one thread per bus) calls ``bus.recv`` itself (python-can's udp_multicast
bench bus: its socket, see :meth:`CanSource._udp_receiver`), stamps host time at once and
appends one tuple per frame to a list that goes to the writer as a :class:`CanBatch` every
few milliseconds: nothing else happens per frame here. Every problem becomes a
:class:`~vehicle.records.Diagnostic` on ``/diagnostics``:

* drops: the kernel counters of the socket or interface, where the interface has them
  (``udp_multicast``: the socket's ``drops`` in ``/proc/net/udp``; ``socketcan``: the
  interface's ``rx_dropped``/``rx_over_errors``/``rx_fifo_errors`` in sysfs);
* error frames (counted, summarised), error-passive and bus-off (SocketCAN error classes);
* the interface going away (``recv`` raises, e.g. ``ENETDOWN``): closed, reopened every
  ``retry_s`` until it is back, with the gap recorded. A bus missing at start is retried
  the same way; the recorder keeps recording everything else meanwhile.
"""

from __future__ import annotations

import contextlib
import os
import socket
import struct
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can
from can.interfaces.udp_multicast.utils import unpack_message

from logger import _udprecv  # the udp_multicast receive loop, compiled (pip install builds it)
from logger.source_thread import SourceThread
from vehicle.can_spec import CanSpec, open_bus
from vehicle.clock import HostClock
from vehicle.errors import TrasseError
from vehicle.layout import (
    CAN_BRS,
    CAN_ERROR_FRAME,
    CAN_ESI,
    CAN_EXTENDED,
    CAN_FD,
    CAN_REMOTE,
)
from vehicle.records import CanFrame

_RECV_BATCH = 64  # datagrams per recvmmsg call

# SocketCAN error classes (linux/can/error.h), in the error frame's CAN id
CAN_ERR_TX_TIMEOUT = 0x001
CAN_ERR_LOSTARB = 0x002
CAN_ERR_CRTL = 0x004
CAN_ERR_PROT = 0x008
CAN_ERR_TRX = 0x010
CAN_ERR_ACK = 0x020
CAN_ERR_BUSOFF = 0x040
CAN_ERR_BUSERROR = 0x080
CAN_ERR_RESTARTED = 0x100
_ERR_CLASS_NAMES = {
    CAN_ERR_TX_TIMEOUT: "tx_timeout", CAN_ERR_LOSTARB: "lost_arbitration",
    CAN_ERR_CRTL: "controller", CAN_ERR_PROT: "protocol", CAN_ERR_TRX: "transceiver",
    CAN_ERR_ACK: "no_ack", CAN_ERR_BUSOFF: "bus_off", CAN_ERR_BUSERROR: "bus_error",
    CAN_ERR_RESTARTED: "restarted",
}
# data[1] of a controller error: which error counters crossed a limit
_CRTL_PASSIVE = 0x10 | 0x20
_CRTL_WARNING = 0x04 | 0x08
_CRTL_ACTIVE = 0x40


#: one received frame as the writer takes it: (host time ns, CAN id, payload, flag bits of
#: :mod:`vehicle.layout`, the protobuf dlc (payload bytes for FD), interface time ns or 0)
CanRow = tuple[int, int, bytes, int, int, int]


class CanBatch:
    """The frames one bus received since the last hand-off, oldest first.

    One queue item per batch instead of per frame: the receive thread only appends to a
    list, and the writer encodes and decodes signals per batch (vectorised where it can).
    """

    __slots__ = ("bus", "rows")

    def __init__(self, bus: str, rows: list[CanRow]) -> None:
        self.bus = bus
        self.rows = rows

    def frames(self) -> list[CanFrame]:
        """The rows as records (for consumers of records; the recorder's hook)."""
        bus = self.bus
        return [CanFrame(t, bus, arb, data, bool(flags & CAN_EXTENDED),
                         None if dlc == len(data) else dlc, bool(flags & CAN_FD),
                         bool(flags & CAN_BRS), bool(flags & CAN_ESI),
                         bool(flags & CAN_ERROR_FRAME), bool(flags & CAN_REMOTE), src or None)
                for t, arb, data, flags, dlc, src in self.rows]


# --------------------------------------------------------------------------- drop counters


def _udp_socket_drops(inode: int) -> int | None:
    """Cumulative kernel drops of the UDP socket with this inode (``/proc/net/udp[6]``)."""
    for table in ("/proc/net/udp", "/proc/net/udp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            fields = line.split()
            if len(fields) >= 13 and fields[9] == str(inode):
                return int(fields[12])
    return None


def _interface_drops(channel: str) -> int | None:
    """Cumulative receive drops/overruns of a network interface (SocketCAN) from sysfs."""
    base = Path("/sys/class/net") / channel / "statistics"
    total, seen = 0, False
    for name in ("rx_dropped", "rx_over_errors", "rx_fifo_errors"):
        try:
            total += int((base / name).read_text())
            seen = True
        except (OSError, ValueError):
            pass
    return total if seen else None


def _bus_socket(bus: can.BusABC) -> socket.socket | None:
    """A duplicate of the bus's socket for options and counters (closing it leaves the bus)."""
    try:
        fd = bus.fileno()
    except (NotImplementedError, AttributeError, OSError):
        return None
    if not isinstance(fd, int) or fd < 0:
        return None
    try:
        return socket.socket(fileno=os.dup(fd))
    except OSError:
        return None


def _grow_receive_buffer(sock: socket.socket, size: int) -> int:
    so_rcvbufforce = getattr(socket, "SO_RCVBUFFORCE", 33)
    for option in (so_rcvbufforce, socket.SO_RCVBUF):
        try:
            sock.setsockopt(socket.SOL_SOCKET, option, size)
            break
        except OSError:
            continue
    return sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)


def _is_udp_multicast(bus: can.BusABC) -> bool:
    from can.interfaces.udp_multicast import UdpMulticastBus

    return type(bus) is UdpMulticastBus and getattr(
        getattr(bus, "_multicast", None), "timestamp_nanosecond", False)


def _row(msg: can.Message, t_ns: int, source_ts_ns: int) -> CanRow:
    """The row of a python-can message received at host time ``t_ns``."""
    flags = ((CAN_EXTENDED if msg.is_extended_id else 0) | (CAN_FD if msg.is_fd else 0)
             | (CAN_BRS if msg.bitrate_switch else 0)
             | (CAN_ESI if msg.error_state_indicator else 0)
             | (CAN_ERROR_FRAME if msg.is_error_frame else 0)
             | (CAN_REMOTE if msg.is_remote_frame else 0))
    return (t_ns, msg.arbitration_id, bytes(msg.data), flags, msg.dlc, source_ts_ns)


# --------------------------------------------------------------------------- source


class CanSource(SourceThread):
    """Receive one bus in its own thread and hand every frame and diagnostic to ``sink``."""

    kind = "can"

    def __init__(self, spec: CanSpec, clock: HostClock, sink: Callable[[object], None], *,
                 retry_s: float = 1.0, poll_s: float = 0.5, recv_timeout_s: float = 0.1,
                 backlog: Callable[[], int] | None = None, max_backlog: int = 200_000
                 ) -> None:
        self.spec = spec
        # Back-pressure: when the writer falls this far behind, stop receiving for a moment
        # so that the kernel buffer fills and drops are counted there, instead of memory
        # growing without bound.
        self.backlog = backlog
        self.max_backlog = max_backlog
        super().__init__(f"can:{spec.name}", clock, sink)
        self.name = spec.name
        self.retry_s = retry_s
        self.poll_s = poll_s
        self.recv_timeout_s = recv_timeout_s
        self.frames = 0
        self.errors = 0
        self.drops = 0
        self.undecodable = 0
        self.fallback_decoded = 0  # datagrams the compiled decoder left to python-can
        self.fd_skipped = 0
        self.handoff_s = 0.005  # a batch at least this often: the writer's latency
        self.handoff_rows = 256
        self.coalesce_s = 0.001  # udp_multicast: pause after a short batch (see _udp_receiver)
        self.frames_per_s = 0.0
        self.state = "connecting"
        self.rcvbuf: int | None = None

    # ----------------------------------------------------------------- control

    def status(self) -> dict[str, Any]:
        return {"spec": self.spec.text, "frames": self.frames,
                "frames_per_s": round(self.frames_per_s, 1), "errors": self.errors,
                "drops": self.drops, "undecodable": self.undecodable,
                "fallback_decoded": self.fallback_decoded, "fd_skipped": self.fd_skipped,
                "state": self.state, "connected": self.connected}

    # ----------------------------------------------------------------- loop

    def _run(self) -> None:
        while not self._stop.is_set():
            bus = self._open()
            if bus is None:
                self._stop.wait(self.retry_s)
                continue
            try:
                self._receive(bus)
            finally:
                with contextlib.suppress(Exception):
                    bus.shutdown()
                self.connected = False
            self._stop.wait(self.retry_s)  # lost: do not hammer a failing interface
        self.state = "stopped"

    def _open(self) -> can.BusABC | None:
        try:
            bus = open_bus(self.spec)
        except TrasseError as exc:
            self.state = "unavailable"
            if not self._reported_unavailable:
                self._reported_unavailable = True
                self._lost_at_ns = self._lost_at_ns or self.clock.now_ns()
                cause = exc.__cause__ or exc
                self._diag("unavailable", f"{exc}; retrying every {self.retry_s:g} s",
                           error=str(cause))
            return None
        self.connected = True
        self.state = "active"
        return bus

    def _confirm(self) -> None:
        """The first receive after (re)opening worked: the bus is really back."""
        if self._lost_at_ns is not None:
            now = self.clock.now_ns()
            gap_s = (now - self._lost_at_ns) / 1e9
            self._diag("reconnected", f"bus back after {gap_s:.1f} s; frames in the gap "
                       f"were not received", gap_start_ns=self._lost_at_ns, gap_end_ns=now,
                       gap_s=gap_s)
            self._lost_at_ns = None
        self._reported_unavailable = False

    def _receive(self, bus: can.BusABC) -> None:
        sock = _bus_socket(bus)
        drops_read: Callable[[], int | None] = lambda: None  # noqa: E731
        if sock is not None:
            if self.spec.rcvbuf:
                self.rcvbuf = _grow_receive_buffer(sock, self.spec.rcvbuf)
            else:
                self.rcvbuf = sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
            if sock.family in (socket.AF_INET, socket.AF_INET6):
                inode = os.fstat(sock.fileno()).st_ino
                drops_read = lambda: _udp_socket_drops(inode)  # noqa: E731
            elif self.spec.interface == "socketcan":
                drops_read = lambda: _interface_drops(self.spec.channel)  # noqa: E731
        drops_base = drops_read()
        receive = self._generic_receiver(bus)
        if sock is not None and _is_udp_multicast(bus) and "can_filters" not in self.spec.kwargs:
            receive = self._udp_receiver(bus, sock)
        try:
            self._loop(receive, bus, drops_read, drops_base)
        finally:
            if sock is not None:
                sock.close()

    def _generic_receiver(self, bus: can.BusABC) -> Callable[[list[CanRow]], bool]:
        """Any python-can bus: ``bus.recv``, one :class:`can.Message` a frame."""
        recv, now_ns, timeout = bus.recv, self.clock.now_ns, self.recv_timeout_s

        def receive(rows: list[CanRow]) -> bool:
            msg = recv(timeout)
            if msg is None:
                return False
            t_ns = now_ns()
            rows.append(_row(msg, t_ns, round(msg.timestamp * 1e9) if msg.timestamp else 0))
            return True

        return receive

    def _udp_receiver(self, bus: can.BusABC, sock: socket.socket
                      ) -> Callable[[list[CanRow]], bool]:
        """python-can's udp_multicast datagrams read from its socket directly, in batches.

        ``bus.recv`` waits in ``select``, then builds a validated :class:`can.Message` from
        keyword arguments, one system call and one object a frame; python-can has no cheaper
        receive. ``logger/_udprecv.c`` drains the socket with ``recvmmsg`` and decodes
        python-can's datagram format (:func:`can.interfaces.udp_multicast.utils.pack_message`)
        straight into rows, accepting only what python-can's ``Message(check=True)`` accepts;
        any other datagram goes to :meth:`_fallback`, python-can's own decoding, and is
        counted. The wait is the socket's kernel timeout, not ``select``.
        """
        sock.settimeout(None)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVTIMEO,
                        struct.pack("@ll", int(self.recv_timeout_s),
                                    int(self.recv_timeout_s % 1 * 1e6)))
        # python-can's datagrams are under 300 bytes (64-byte FD payload); a longer one is
        # cut (MSG_TRUNC) and counted as undecodable, as python-can's 4096 would not
        size = min(1024, getattr(getattr(bus, "_multicast", None), "max_buffer", 4096))
        receiver = _udprecv.Receiver(sock.fileno(), size, _RECV_BATCH)
        to_host = self.clock.anchor_wall_ns - self.clock.anchor_monotonic_ns  # HostClock.now_ns
        fd_allowed = bus.protocol == can.CanProtocol.CAN_FD
        fallback = self._fallback(size, fd_allowed)
        burst, take, sleep = self.handoff_rows, receiver.receive, time.sleep
        coalesce_s, few = self.coalesce_s, _RECV_BATCH // 2

        def receive(rows: list[CanRow]) -> bool:
            """Wait for a datagram, then take what else is queued (up to a batch) without
            waiting: one call per burst, not per frame."""
            got, fd_skipped = take(rows, max(1, burst - len(rows)), True, to_host, fd_allowed,
                                   fallback)
            if fd_skipped:
                self._fd_skipped(fd_skipped)
            if 0 < got < few and coalesce_s:
                # a short batch: let a few more datagrams queue before the next wake-up (one
                # per datagram costs more CPU than decoding it); the kernel stamps each
                # (source_ts_ns) and the default buffer holds several milliseconds of them
                sleep(coalesce_s)
            return got != 0

        return receive

    def _fallback(self, size: int, fd_allowed: bool
                  ) -> Callable[[bytes, int, int, bool], CanRow | None]:
        """python-can's own decoding of a datagram the compiled decoder did not take (another
        shape, or a frame python-can may reject): a row, or None (counted, reported once)."""

        def fallback(datagram: bytes, t_ns: int, source_ts: int, truncated: bool
                     ) -> CanRow | None:
            if truncated:
                self._undecodable(datagram, ValueError(f"longer than {size} bytes"))
                return None
            try:
                msg = unpack_message(datagram, replace={"timestamp": source_ts / 1e9},
                                     check=True)
            except Exception as exc:  # python-can raises TypeError, ValueError, msgpack's
                self._undecodable(datagram, exc)
                return None
            if msg.is_fd and not fd_allowed:
                self._fd_skipped(1)
                return None
            self.fallback_decoded += 1
            if self.fallback_decoded == 1:
                self._diag("fallback_decoded", "a datagram of a shape the compiled decoder "
                           "does not take was decoded by python-can; later ones only counted",
                           data=datagram[:64].hex())
            return _row(msg, t_ns, source_ts)

        return fallback

    def _fd_skipped(self, count: int) -> None:
        """CAN FD frames on a bus opened without ``fd=True``: python-can does not deliver
        them; counted and reported once."""
        if not self.fd_skipped:
            self._diag("fd_frames_skipped", "CAN FD frames on a classic bus are not recorded "
                       "(open the bus with fd=True); later ones only counted")
        self.fd_skipped += count

    def _undecodable(self, datagram: bytes, exc: BaseException) -> None:
        self.undecodable += 1
        if self.undecodable == 1:
            self._diag("undecodable_datagram", f"a datagram is not a python-can frame "
                       f"({exc}); skipped, later ones only counted", error=str(exc),
                       data=datagram[:64].hex())

    def _loop(self, receive: Callable[[list[CanRow]], bool], bus: can.BusABC,
              drops_read: Callable[[], int | None], drops_base: int | None) -> None:
        """Receive into a list of rows, handed to the sink as one :class:`CanBatch` every
        ``handoff_s`` or ``handoff_rows``: per frame nothing but receive and append."""
        sink, name = self.sink, self.name
        stop = self._stop.is_set
        monotonic = time.monotonic
        handoff_s, handoff_rows = self.handoff_s, self.handoff_rows
        next_poll = monotonic() + self.poll_s
        next_handoff = monotonic() + handoff_s
        rate_t, rate_n = monotonic(), self.frames
        pending_errors: dict[str, int] = {}
        confirmed = False
        rows: list[CanRow] = []
        try:
            while not stop():
                try:
                    got = receive(rows)
                except (can.CanError, OSError, ValueError) as exc:
                    self._lost(exc)
                    return
                if not confirmed:
                    self._confirm()
                    confirmed = True
                now = monotonic()
                if rows and (now >= next_handoff or len(rows) >= handoff_rows or not got):
                    rows = self._hand_off(rows, sink, name, pending_errors)
                    next_handoff = now + handoff_s
                if now >= next_poll:
                    next_poll = now + self.poll_s
                    if now - rate_t >= 1.0:
                        self.frames_per_s = (self.frames - rate_n) / (now - rate_t)
                        rate_t, rate_n = now, self.frames
                    drops_base = self._poll(bus, drops_read, drops_base, pending_errors)
        finally:
            if rows:
                self._hand_off(rows, sink, name, pending_errors)
            self._poll(bus, drops_read, drops_base, pending_errors)

    def _hand_off(self, rows: list[CanRow], sink: Callable[[object], None], name: str,
                  pending_errors: dict[str, int]) -> list[CanRow]:
        """Give ``rows`` to the writer (after its back-pressure wait); a new empty list."""
        for row in rows:
            if row[3] & CAN_ERROR_FRAME:
                self._error_frame(row[1], row[2], pending_errors)
        backlog = self.backlog
        if backlog is not None:
            # Back-pressure: when the writer falls this far behind, stop receiving for a
            # moment so that the kernel buffer fills and drops are counted there, instead
            # of memory growing without bound.
            while backlog() > self.max_backlog and not self._stop.is_set():
                time.sleep(0.005)
        self.frames += len(rows)
        sink(CanBatch(name, rows))
        return []

    def _lost(self, exc: BaseException) -> None:
        self.connected = False
        self.state = "down"
        self._reported_unavailable = True  # the reopen attempts need not repeat it
        if self._lost_at_ns is not None:
            return  # reopened but never worked: still the same outage, already reported
        self._lost_at_ns = self.clock.now_ns()
        self._diag("interface_down", f"receive failed: {exc}; reopening every "
                   f"{self.retry_s:g} s", error=str(exc))

    def _poll(self, bus: can.BusABC, drops_read: Callable[[], int | None],
              drops_base: int | None, pending_errors: dict[str, int]) -> int | None:
        count = drops_read()
        if count is not None and drops_base is not None and count > drops_base:
            lost = count - drops_base
            self.drops += lost
            self._diag("dropped", f"{lost} frames dropped by the kernel (total {self.drops})",
                       count=lost, total=self.drops)
        if pending_errors:
            total = sum(pending_errors.values())
            self._diag("error_frames", f"{total} error frames "
                       f"({', '.join(f'{k} {v}' for k, v in sorted(pending_errors.items()))})",
                       count=total, classes=dict(pending_errors))
            pending_errors.clear()
        return count if count is not None else drops_base

    def _error_frame(self, classes: int, data: bytes, pending: dict[str, int]) -> None:
        """Classify a SocketCAN error frame (``classes``: its CAN id); state changes are
        reported at once."""
        self.errors += 1
        for bit, label in _ERR_CLASS_NAMES.items():
            if classes & bit:
                pending[label] = pending.get(label, 0) + 1
        new_state = self.state
        if classes & CAN_ERR_BUSOFF:
            new_state = "bus_off"
        elif classes & CAN_ERR_RESTARTED:
            new_state = "active"
        elif classes & CAN_ERR_CRTL and len(data) > 1:
            ctrl = data[1]
            if ctrl & _CRTL_PASSIVE:
                new_state = "error_passive"
            elif ctrl & _CRTL_WARNING:
                new_state = "error_warning"
            elif ctrl & _CRTL_ACTIVE:
                new_state = "active"
        if new_state != self.state:
            old, self.state = self.state, new_state
            self._diag(new_state if new_state != "active" else "bus_recovered",
                       f"bus state {old} -> {new_state}", previous=old, state=new_state,
                       error_class=classes, data=data.hex())
