"""Who may use the 3D viewer: Host, Origin and token checks on viser's HTTP and websocket handshake.

viser serves its page and its websocket on one port, with no checks of its own. In front of
both, `ViewerGuard.check` refuses:

- a `Host` that is not in `Settings.resolved_allowed_hosts()` (403): DNS rebinding, a page on
  evil.example whose name is re-pointed at this machine, reaches the port under its own name;
- a websocket handshake whose `Origin` names a host not in that list (403): a page on another
  site opening `ws://<viewer>/` to drive the shared scene or read it. No `Origin` is a script
  or a tracker, not a browser: allowed;
- when the app is bound to a non-loopback address and `ROBOCAL_API_TOKEN` is set, any request
  without the token (401): `?token=<token>` on the page's address (the dashboard adds it to
  its iframe), `Authorization: Bearer <token>`, or the cookie that an answer to `?token=` sets.
  viser's client drops the page's query from its websocket address, so in a browser the
  websocket and the page's assets are let in by the cookie, which holds an HMAC of the token,
  not the token (HttpOnly, SameSite=Strict).

Attaching it: viser 1.1.1 has no hook for its handshake. Its `WebsockServer` calls
`websockets.asyncio.server.serve(handler, …, process_request=<its static file server>)` on its
own thread while `viser.ViserServer(...)` starts. `start_guarded_viser` wraps that call for
the duration of the start (only calls whose handler is viser's; others pass untouched) and
puts the guard before viser's `process_request` (a documented websockets hook). When the
wrap did not happen (a viser that starts its server differently), the server is stopped and
an error raised: the viewer never runs unguarded. `VISER_VERSION` is what this was read
against; tests check that viser and its call still look like this.
"""

from __future__ import annotations

import hashlib
import hmac
import http
import inspect
import logging
import secrets
import threading
from collections.abc import Awaitable, Callable, Mapping
from dataclasses import dataclass
from http.cookies import CookieError, SimpleCookie
from typing import Any
from urllib.parse import parse_qs, urlsplit

import viser
import websockets.asyncio.server
from websockets.asyncio.server import ServerConnection
from websockets.datastructures import Headers
from websockets.http11 import Request, Response

from ..core.config import Settings

log = logging.getLogger("robocal.viewer")

VISER_VERSION = "1.1.1"
COOKIE_NAME = "robocal_viewer"
_COOKIE_KEY = b"robocal 3D viewer cookie v1"
_start_lock = threading.Lock()

ProcessRequest = Callable[[ServerConnection, Request], "Awaitable[Response | None] | Response | None"]


@dataclass(frozen=True)
class Refusal:
    """Why a request is refused: the HTTP status and a line for whoever reads the answer."""

    status: http.HTTPStatus
    reason: str


@dataclass(frozen=True)
class ViewerGuard:
    """The viewer's checks. `allowed_hosts`: lower-case names without port, None: any (no Host or
    Origin check). `token`: the API token when the viewer needs it, else None."""

    allowed_hosts: frozenset[str] | None = None
    token: str | None = None

    @classmethod
    def from_settings(cls, settings: Settings) -> ViewerGuard:
        """The settings' Host allow-list; the API token when it is set and the bind is not loopback."""
        token = None
        if settings.api_token is not None and not settings.is_loopback_bind():
            token = settings.api_token.get_secret_value()
        return cls(allowed_hosts=settings.resolved_allowed_hosts(), token=token)

    @property
    def cookie_value(self) -> str | None:
        """What the viewer's cookie holds when a token is needed: an HMAC of it (the token stays secret)."""
        if self.token is None:
            return None
        return hmac.new(_COOKIE_KEY, self.token.encode("utf-8"), hashlib.sha256).hexdigest()

    def check(self, path: str, headers: Headers | Mapping[str, str]) -> Refusal | None:
        """None when a request for `path` (with its query) with these headers may go on."""
        headers = headers if isinstance(headers, Headers) else Headers(headers)
        hosts = headers.get_all("Host")
        if len(hosts) != 1:
            return Refusal(http.HTTPStatus.BAD_REQUEST, f"expected one Host header, got {len(hosts)}")
        name = _host_name(hosts[0])
        if self.allowed_hosts is not None and name not in self.allowed_hosts:
            return Refusal(http.HTTPStatus.FORBIDDEN,
                           f"this 3D viewer does not answer to the host name {name!r}: "
                           "add it to ROBOCAL_ALLOWED_HOSTS if it is this machine's")
        if any(v.strip().lower() == "websocket" for v in headers.get_all("Upgrade")):
            origins = headers.get_all("Origin")
            if len(origins) > 1:
                return Refusal(http.HTTPStatus.FORBIDDEN, f"expected at most one Origin header, got {len(origins)}")
            if origins and self.allowed_hosts is not None and _origin_host(origins[0]) not in self.allowed_hosts:
                return Refusal(http.HTTPStatus.FORBIDDEN,
                               f"a page of {origins[0]!r} may not open the 3D viewer's websocket")
        if self.token is not None and not self._authorized(path, headers):
            return Refusal(http.HTTPStatus.UNAUTHORIZED,
                           "this 3D viewer needs the workbench's API token: open it from the dashboard with "
                           "the token entered, or add ?token=<ROBOCAL_API_TOKEN> to its address once")
        return None

    def process_request(self, inner: ProcessRequest | None) -> ProcessRequest:
        """A websockets `process_request` that checks first, then runs `inner` (viser's)."""

        async def guarded(connection: ServerConnection, request: Request) -> Response | None:
            refusal = self.check(request.path, request.headers)
            if refusal is not None:
                log.warning("3D viewer: refused %s from %s: %s", _url_path(request.path),
                            _peer(connection), refusal.reason)
                refused = connection.respond(refusal.status, refusal.reason + "\n")
                refused.headers["Cache-Control"] = "no-store"
                return refused
            response = inner(connection, request) if inner is not None else None
            if inspect.isawaitable(response):
                response = await response
            if response is not None and self.token is not None and self._match(_query_tokens(request.path)):
                response.headers["Set-Cookie"] = f"{COOKIE_NAME}={self.cookie_value}; Path=/; HttpOnly; SameSite=Strict"
                response.headers["Cache-Control"] = "no-store"
            return response

        return guarded

    # --- the token -------------------------------------------------------------------------
    def _authorized(self, path: str, headers: Headers) -> bool:
        scheme, _, given = ",".join(headers.get_all("Authorization")).partition(" ")
        if scheme.lower() == "bearer" and self._match([given.strip()]):
            return True
        if self._match(_query_tokens(path)):
            return True
        cookie = SimpleCookie()
        try:
            cookie.load("; ".join(headers.get_all("Cookie")))
        except CookieError:
            return False
        morsel = cookie.get(COOKIE_NAME)
        expected = self.cookie_value
        return morsel is not None and expected is not None and _same(morsel.value, expected)

    def _match(self, candidates: list[str]) -> bool:
        return self.token is not None and any(_same(c, self.token) for c in candidates)


def _same(given: str, expected: str) -> bool:
    # bytes: compare_digest refuses str with non-ASCII characters
    return secrets.compare_digest(given.encode("utf-8", "surrogateescape"), expected.encode("utf-8"))


def _query_tokens(path: str) -> list[str]:
    return parse_qs(urlsplit(path).query).get("token", [])


def _url_path(path: str) -> str:
    return urlsplit(path).path or "/"   # never log the query: it may hold the token


def _peer(connection: ServerConnection) -> str:
    try:
        return str(connection.remote_address[0])
    except (TypeError, IndexError, AttributeError):
        return "?"


def _host_name(value: str) -> str:
    """`host[:port]` of a Host header -> lower-case name without brackets ('' if unreadable)."""
    try:
        return (urlsplit(f"//{value.strip()}").hostname or "").lower()
    except ValueError:
        return ""


def _origin_host(origin: str) -> str | None:
    """The host name an `Origin` header names (None for 'null' or an unreadable one)."""
    try:
        parts = urlsplit(origin.strip())
    except ValueError:
        return None
    return parts.hostname if parts.scheme in ("http", "https") and parts.hostname else None


# --- attaching the guard to viser ---------------------------------------------------------
def is_viser_handler(handler: Any) -> bool:
    """True for the connection handler that viser's own server passes to websockets' `serve`."""
    return str(getattr(handler, "__module__", "")).startswith("viser.")


def start_guarded_viser(guard: ViewerGuard, *, host: str, port: int, label: str,
                        lock_timeout: float) -> viser.ViserServer:
    """`viser.ViserServer(host=, port=, label=)` with `guard` in front of its HTTP and websocket
    handshake. Call it from one thread at a time per start (starts are serialised here).

    Raises:
        RuntimeError: the guard could not be attached (the server is stopped first).
        TimeoutError: another start still holds the lock after `lock_timeout` s.
    """
    if viser.__version__ != VISER_VERSION:
        log.warning("3D viewer: viser %s installed, its access checks were written for %s",
                    viser.__version__, VISER_VERSION)
    if not _start_lock.acquire(timeout=lock_timeout):
        raise TimeoutError(f"another 3D viewer did not finish starting within {lock_timeout:.0f} s")
    module = websockets.asyncio.server
    original = module.serve
    attached: list[bool] = []

    def serve(handler: Any, *args: Any, **kwargs: Any) -> Any:
        if is_viser_handler(handler):
            kwargs["process_request"] = guard.process_request(kwargs.get("process_request"))
            attached.append(True)
        return original(handler, *args, **kwargs)

    module.serve = serve  # type: ignore[assignment, misc]  # patching websockets' `serve` class with a function
    try:
        server = viser.ViserServer(host=host, port=port, label=label, verbose=False)
    finally:
        module.serve = original  # type: ignore[misc]  # restoring it: mypy refuses any assignment to a class name
        _start_lock.release()
    if not attached:
        server.stop()
        raise RuntimeError(f"the 3D viewer's access checks could not be attached to viser {viser.__version__} "
                           f"(written for {VISER_VERSION}); it stays off rather than run unguarded")
    return server
