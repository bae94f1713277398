"""Asking the running daemon over its status socket (the client half of :mod:`.status_server`).

The client trusts nothing it has not checked, since whoever answers on the socket decides
what ``trasse status`` prints: the socket's peer must be root or the caller's own user
(``SO_PEERCRED``: the kernel's word for who accepted the connection, which no socket file's
owner or mode can fake), the reply is capped in size (:data:`MAX_REPLY_BYTES`), and the
timeout bounds the whole exchange (connect, send, every byte of the reply), so a server that
never sends a newline, or trickles one byte at a time, cannot hold the client or fill its
memory.
"""

from __future__ import annotations

import json
import os
import socket
import struct
import time
from pathlib import Path
from typing import Any

from vehicle.errors import TrasseError

MAX_REPLY_BYTES = 1 << 20  # a real status is a few kB
_UCRED = struct.Struct("3i")  # struct ucred: pid, uid, gid


class StatusUnavailable(TrasseError):
    """No daemon answers on the socket (not running, wrong path, or no permission)."""


def peer_uid(sock: socket.socket) -> int:
    """The uid of the process at the other end of a connected Unix socket (Linux)."""
    _pid, uid, _gid = _UCRED.unpack(sock.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED,
                                                    _UCRED.size))
    return uid


def _check_peer(sock: socket.socket, path: str | Path, uid: int | None = None) -> None:
    uid = os.getuid() if uid is None else uid
    peer = peer_uid(sock)
    if peer not in (0, uid):
        raise StatusUnavailable(f"{path}: served by uid {peer}, neither root nor you (uid "
                                f"{uid}); not trusting its answer (a spoofed socket?)")


def request(path: str | Path, command: str = "status", timeout_s: float = 5.0,
            max_bytes: int = MAX_REPLY_BYTES) -> dict[str, Any]:
    """Send one request and return the daemon's reply object, within ``timeout_s`` in all."""
    deadline = time.monotonic() + timeout_s

    def left() -> float:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            raise TimeoutError
        return remaining

    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    reply = bytearray()
    try:
        sock.settimeout(left())
        try:
            sock.connect(str(path))
        except FileNotFoundError:
            raise StatusUnavailable(f"{path}: no daemon socket here (is `trasse daemon` "
                                    "running? give --socket)") from None
        except PermissionError:
            raise StatusUnavailable(f"{path}: permission denied (the socket is owner-only: "
                                    "run as the daemon's user)") from None
        except ConnectionRefusedError:
            raise StatusUnavailable(f"{path}: stale socket, no daemon is listening") from None
        except OSError as exc:
            if isinstance(exc, TimeoutError):
                raise
            raise StatusUnavailable(f"{path}: cannot connect: {exc.strerror or exc}") from None
        _check_peer(sock, path)
        sock.settimeout(left())
        sock.sendall(json.dumps({"command": command}).encode() + b"\n")
        while not reply.endswith(b"\n"):
            sock.settimeout(left())
            chunk = sock.recv(65536)
            if not chunk:
                break
            reply += chunk
            if len(reply) > max_bytes:
                raise StatusUnavailable(f"{path}: the reply exceeds {max_bytes} bytes; not "
                                        "a trasse daemon (stopped reading)")
    except TimeoutError:
        raise StatusUnavailable(f"{path}: no complete answer within {timeout_s} s") from None
    except OSError as exc:
        raise StatusUnavailable(f"{path}: {exc.strerror or exc}") from None
    finally:
        sock.close()
    try:
        answer = json.loads(bytes(reply))
    except ValueError:
        raise StatusUnavailable(f"{path}: the daemon sent an unreadable reply") from None
    if not isinstance(answer, dict):
        raise StatusUnavailable(f"{path}: the daemon sent an unreadable reply")
    if not answer.get("ok"):
        raise StatusUnavailable(f"{path}: {answer.get('error', 'request failed')}")
    return answer


def get_status(path: str | Path, timeout_s: float = 5.0) -> dict[str, Any]:
    """The daemon's status dict (see ``Daemon.status`` in :mod:`.service`)."""
    status = request(path, "status", timeout_s).get("status")
    if not isinstance(status, dict):
        raise StatusUnavailable(f"{path}: the daemon sent an unreadable reply")
    return status
