"""The daemon answers "what are you doing?" on a local Unix socket (JSON lines).

Protocol (one request per connection, so ``socat`` or ``nc -U`` can speak it too): the client
sends one JSON object on one line, ``{"command": "status"}`` (or ``"ping"``), and reads one
line back, ``{"ok": true, "status": {...}}`` or ``{"ok": false, "error": "..."}``.

Security: the status tells where the car is, so the socket is owner-only: created with mode
0600 (umask set before ``bind``, so it is never briefly wider) inside a directory of mode 0700
that the daemon creates, or that must already be private (systemd's ``RuntimeDirectory=`` with
``RuntimeDirectoryMode=0700``). No network listener exists unless ``[status].listen`` names one.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import socket
import socketserver
import stat
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from vehicle.errors import TrasseError

log = logging.getLogger("trasse.status")

MAX_REQUEST_BYTES = 64 * 1024
REQUEST_TIMEOUT_S = 5.0


class StatusSocketError(TrasseError):
    """The status socket cannot be created safely."""


def private_dir(directory: Path, *, group_may_read: bool = False) -> None:
    """Create ``directory`` with mode 0700, or check that an existing one is ours and private.

    Private means: a real directory (not a symlink to one), owned by this user, that nobody
    else may write (so nobody can plant or swap a link or socket in it) and, unless
    ``group_may_read`` (a reader such as gpsd in the daemon's group), nobody else may enter.
    The check runs after creating too: a directory someone made first in between is caught.
    """
    if not os.path.lexists(directory):
        old = os.umask(0o077)
        try:
            directory.mkdir(mode=0o700, parents=True, exist_ok=True)
        except OSError as exc:
            raise StatusSocketError(f"cannot create {directory}: {exc.strerror or exc}"
                                    ) from None
        finally:
            os.umask(old)
    st = os.lstat(directory)
    if stat.S_ISLNK(st.st_mode):
        raise StatusSocketError(f"{directory} is a symlink; the daemon only creates its "
                                "sockets and links in a real directory of its own")
    if not stat.S_ISDIR(st.st_mode):
        raise StatusSocketError(f"{directory} is not a directory")
    if st.st_uid != os.geteuid():
        raise StatusSocketError(f"{directory} belongs to uid {st.st_uid}, not to us "
                                f"(uid {os.geteuid()})")
    if st.st_mode & (0o022 if group_may_read else 0o077):
        raise StatusSocketError(
            f"{directory} has mode {stat.S_IMODE(st.st_mode):04o}; it must be private "
            f"({'0750' if group_may_read else '0700'}): use a directory of its own, e.g. "
            "/run/trasse")


def remove_stale_socket(path: Path) -> None:
    """Unlink a socket left by a crashed daemon; refuse when a live daemon answers on it."""
    if not path.exists() and not path.is_symlink():
        return
    if not stat.S_ISSOCK(path.lstat().st_mode):
        raise StatusSocketError(f"{path} exists and is not a socket; not replacing it")
    probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    probe.settimeout(1.0)
    try:
        probe.connect(str(path))
    except (ConnectionRefusedError, FileNotFoundError):
        path.unlink(missing_ok=True)
        return
    except OSError as exc:
        raise StatusSocketError(f"{path}: cannot check for a running daemon: {exc}") from None
    finally:
        probe.close()
    raise StatusSocketError(f"another daemon is already answering on {path}")


def _handler(answer: Callable[[dict[str, Any]], dict[str, Any]]) -> type:
    class Handler(socketserver.StreamRequestHandler):
        timeout = REQUEST_TIMEOUT_S

        def handle(self) -> None:
            try:
                line = self.rfile.readline(MAX_REQUEST_BYTES)
                request = json.loads(line or b"{}")
                if not isinstance(request, dict):
                    raise ValueError("request must be a JSON object")
                reply = answer(request)
            except (ValueError, UnicodeDecodeError) as exc:
                reply = {"ok": False, "error": f"bad request: {exc}"}
            except TimeoutError:
                return
            except Exception as exc:  # a broken status provider must not kill the server
                log.exception("status request failed")
                reply = {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
            with contextlib.suppress(OSError):
                self.wfile.write(json.dumps(reply, default=str).encode() + b"\n")

    return Handler


class _UnixServer(socketserver.ThreadingMixIn, socketserver.UnixStreamServer):
    daemon_threads = True

    def server_bind(self) -> None:
        old = os.umask(0o177)  # the socket node is born 0600
        try:
            super().server_bind()
        finally:
            os.umask(old)
        os.chmod(self.server_address, 0o600)


class _TcpServer(socketserver.ThreadingMixIn, socketserver.TCPServer):
    daemon_threads = True
    allow_reuse_address = True


class StatusServer:
    """Serves ``status()`` (a dict) to local clients until :meth:`close`."""

    def __init__(self, path: Path, status: Callable[[], dict[str, Any]],
                 listen: tuple[str, int] | None = None) -> None:
        self.path = path
        self._status = status
        private_dir(path.parent)
        remove_stale_socket(path)
        handler = _handler(self._answer)
        self._servers: list[socketserver.BaseServer] = [_UnixServer(str(path), handler)]
        if listen is not None:
            family = socket.AF_INET6 if ":" in listen[0] else socket.AF_INET
            tcp = type("_Tcp", (_TcpServer,), {"address_family": family})(listen, handler)
            self._servers.append(tcp)
            log.warning("status also served on TCP %s:%d without authentication "
                        "([status].listen)", *listen)
        self._threads = [threading.Thread(target=s.serve_forever, kwargs={"poll_interval": 0.5},
                                          name=f"status-{i}", daemon=True)
                         for i, s in enumerate(self._servers)]
        for t in self._threads:
            t.start()

    @property
    def tcp_address(self) -> tuple[str, int] | None:
        return self._servers[1].server_address[:2] if len(self._servers) > 1 else None

    def _answer(self, request: dict[str, Any]) -> dict[str, Any]:
        command = request.get("command", "status")
        if command == "ping":
            return {"ok": True, "pid": os.getpid()}
        if command == "status":
            return {"ok": True, "status": self._status()}
        return {"ok": False, "error": f"unknown command {command!r} (status, ping)"}

    def close(self) -> None:
        for server in self._servers:
            server.shutdown()
            server.server_close()
        for t in self._threads:
            t.join(timeout=2)
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()
