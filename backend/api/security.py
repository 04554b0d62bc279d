"""The request guard in front of every route: Host allow-list and same-origin writes.

* **Host** (DNS rebinding): a page on evil.example whose name is re-pointed at 127.0.0.1
  reaches this server with `Host: evil.example`. Only the names in
  `Settings.resolved_allowed_hosts()` are answered; any other gets 400.
* **Cross-site writes** (CSRF): without a token (the `make start` default), a form on
  another site could post an upload or cancel a job through the engineer's browser. A
  browser names the page that sent a request in `Origin` (and `Sec-Fetch-Site`); a write
  whose origin is not this server's own is refused with 403. Scripts and trackers send
  neither header and are not affected; with a token, writes also need the token.

A plain ASGI middleware (not `BaseHTTPMiddleware`): uploads keep streaming through it.
"""

from __future__ import annotations

import json
from urllib.parse import urlsplit

from starlette.types import ASGIApp, Receive, Scope, Send

from ..core.config import Settings

UNSAFE_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})
_DEFAULT_PORTS = {"http": 80, "https": 443}


def split_host(value: str) -> tuple[str, int | None]:
    """`host[:port]` of a Host header → (lower-case name without brackets, port or None)."""
    try:
        parts = urlsplit(f"//{value.strip()}")
        return (parts.hostname or "").lower(), parts.port
    except ValueError:  # a port that is not a number, an unbalanced bracket
        return "", None


def origin_netloc(origin: str) -> tuple[str, int | None] | None:
    """(name, port) of an `Origin` header, the scheme's default port made explicit; None if unreadable."""
    try:
        parts = urlsplit(origin.strip())
        if parts.scheme not in _DEFAULT_PORTS or not parts.hostname:
            return None
        return parts.hostname.lower(), parts.port or _DEFAULT_PORTS[parts.scheme]
    except ValueError:
        return None


def same_origin(origin: str, host_header: str, scheme: str) -> bool:
    """True when `origin` names the server that `host_header` reached (scheme's default port applied)."""
    sender = origin_netloc(origin)
    if sender is None:
        return False
    name, port = split_host(host_header)
    return sender == (name, port or _DEFAULT_PORTS.get(scheme, 80))


class RequestGuard:
    """Refuse unknown Host names (400) and writes sent by another site's page (403)."""

    def __init__(self, app: ASGIApp, settings: Settings) -> None:
        self.app = app
        self.allowed = settings.resolved_allowed_hosts()

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", [])}
        host = headers.get("host", "")
        refusal = self.refusal(scope, headers, host)
        if refusal is None:
            await self.app(scope, receive, send)
            return
        if scope["type"] == "websocket":
            await send({"type": "websocket.close", "code": 1008})
            return
        code, detail = refusal
        body = json.dumps({"detail": detail}).encode()
        await send({"type": "http.response.start", "status": code,
                    "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]})
        await send({"type": "http.response.body", "body": body})

    def refusal(self, scope: Scope, headers: dict[str, str], host: str) -> tuple[int, str] | None:
        name, _ = split_host(host)
        if self.allowed is not None and name not in self.allowed:
            shown = host[:100] or "none"
            return 400, (f"Host {shown!r} is not a name of this workbench "
                         f"(allowed: {', '.join(sorted(self.allowed))}); add it to ROBOCAL_ALLOWED_HOSTS")
        if scope["type"] == "http" and scope.get("method", "GET") not in UNSAFE_METHODS:
            return None
        origin = headers.get("origin")
        if origin is not None:
            if not same_origin(origin, host, scope.get("scheme", "http")):
                return 403, (f"cross-origin write refused: this request was sent by a page of {origin[:100]!r}, "
                             f"not by this workbench's own pages")
            return None
        # no Origin: a browser still says where a request came from in Sec-Fetch-Site
        site = headers.get("sec-fetch-site")
        if site is not None and site not in ("same-origin", "none"):
            return 403, f"cross-origin write refused: Sec-Fetch-Site is {site[:40]!r}, expected 'same-origin'"
        return None
