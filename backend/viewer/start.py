"""Starting the 3D viewer: bind viser behind its guard, build the handle, or run without it."""

from __future__ import annotations

import logging
import socket
import threading
from typing import Any

import viser
from sqlalchemy.orm import Session, sessionmaker

from ..core.config import Settings
from .guard import ViewerGuard, start_guarded_viser
from .server import ViewerHandle, url_host

log = logging.getLogger("robocal.viewer")

START_TIMEOUT_S = 15.0


def _can_bind(host: str) -> OSError | None:
    """None when `host` is an address of this machine (checked on an ephemeral port)."""
    try:
        infos = socket.getaddrinfo(host or None, 0, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
        family, kind, proto, _, addr = infos[0]
        with socket.socket(family, kind, proto) as sock:
            sock.bind(addr)
    except OSError as exc:
        return exc
    return None


def _start_viser(host: str, port: int, timeout: float, guard: ViewerGuard) -> viser.ViserServer:
    """`viser.ViserServer(host, port)` behind `guard`, in a helper thread: viser's start waits
    forever when its port search fails without an OSError, so give up after `timeout` seconds."""
    box: dict[str, Any] = {}

    def start() -> None:
        try:
            box["server"] = start_guarded_viser(guard, host=host, port=port, label="robocal 3D view",
                                                lock_timeout=timeout)
        except BaseException as exc:  # noqa: BLE001 — reported to the caller
            box["error"] = exc

    thread = threading.Thread(target=start, name="robocal-viewer-start", daemon=True)
    thread.start()
    thread.join(timeout)
    if "error" in box:
        raise box["error"]
    if "server" not in box:
        raise TimeoutError(f"viser did not start on {host}:{port} within {timeout:.0f} s")
    server: viser.ViserServer = box["server"]
    return server


def start_viewer(*, settings: Settings, factory: sessionmaker[Session], start_timeout: float = START_TIMEOUT_S,
                 guard: ViewerGuard | None = None) -> ViewerHandle | None:
    """Start the 3D viewer on `settings.host` / `settings.viewer_port` (next free port if
    taken), behind `guard` (default `ViewerGuard.from_settings(settings)`). Returns None,
    logged, when it cannot start: the app runs without it."""
    guard = guard or ViewerGuard.from_settings(settings)
    host, port = settings.host, settings.viewer_port
    problem = _can_bind(host)
    if problem is not None:
        log.error("3D viewer not started: cannot bind %s (%s); the app runs without it", host, problem)
        return None
    try:
        server = _start_viser(host, port, start_timeout, guard)
    except Exception as exc:  # noqa: BLE001 — whatever stops viser, the app runs without its 3D view
        log.error("3D viewer not started on %s:%s (%s); the app runs without it", host, port, exc)
        return None
    try:
        handle = ViewerHandle(server, factory=factory, settings=settings, token_required=guard.token is not None)
    except Exception:
        log.exception("3D viewer not started: building its GUI failed; the app runs without it")
        server.stop()
        return None
    if port and handle.port != port:
        log.warning("3D viewer: port %d is taken, viser took %d instead", port, handle.port)
    log.info("3D viewer at http://%s:%d/%s", url_host(host), handle.port,
             " (asks for the API token: ?token=…)" if handle.token_required else "")
    return handle
