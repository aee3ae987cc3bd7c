"""What every request passes before the app sees it (plain ASGI middleware, outermost first):

- :class:`SecurityHeaders` (outermost, so the refusals below carry them too): a Content-Security-Policy on
  every response (no inline script on our pages), ``nosniff``, no referrer.
- :class:`HostGuard`: one ``Host`` header, naming this server (DNS rebinding): an IP address, ``localhost``,
  the address it listens on, or an ``--allowed-host`` name. Anything else is 400, as is a NUL (``%00``)
  in the query string.
- :class:`BodyLimit`: a request body larger than the cap is refused with 413 before it is read (from its
  ``Content-Length``) or as soon as it grows past the cap (a chunked body): before any authentication or
  parsing, and without buffering it.
"""

from __future__ import annotations

import ipaddress
import json
from collections.abc import Awaitable, Callable, MutableMapping
from typing import Any

from starlette.exceptions import HTTPException

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]

# Our own pages: scripts and styles only from files we serve; images may be data: or blob: URLs (downloads).
PAGE_POLICY = (
    "default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data: blob:; connect-src 'self'; "
    "frame-src 'self'; worker-src 'self'; object-src 'none'; base-uri 'none'; form-action 'self'; "
    "frame-ancestors 'self'"
)


JUDGED_HOSTS = 64  # Host header values whose answer is remembered


def _header(scope: Scope, name: bytes) -> str | None:
    for key, value in scope.get("headers", ()):
        if key == name:
            return str(value.decode("latin-1"))
    return None


async def _refuse(scope: Scope, send: Send, status: int, detail: str) -> None:
    """Answer with ``status`` and a JSON ``detail``; a websocket is refused before its upgrade."""
    if scope["type"] == "websocket":
        await send({"type": "websocket.close", "code": 1008, "reason": detail[:120]})
        return
    body = json.dumps({"detail": detail}).encode()
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())],
        }
    )
    await send({"type": "http.response.body", "body": body})


def host_name(host_header: str) -> str:
    """The name part of a Host header (``example.org:8000`` → ``example.org``, ``[::1]:80`` → ``::1``)."""
    h = host_header.strip().lower()
    if h.startswith("["):
        return h[1 : h.find("]")] if "]" in h else h
    return h.rsplit(":", 1)[0] if h.count(":") == 1 else h


def host_allowed(name: str, allowed: frozenset[str]) -> bool:
    """An IP address cannot come from DNS rebinding (that needs a name); names must be known."""
    try:
        ipaddress.ip_address(name)
        return True
    except ValueError:
        return name in allowed


class HostGuard:
    def __init__(self, app: ASGIApp, allowed_names: set[str]):
        self.app = app
        self.allowed = frozenset({"localhost", *(n.lower() for n in allowed_names)})
        # The answer per Host header seen: a team sends the same one or two, and parsing an address on
        # every request was 2 % of a busy server's time. Bounded: other values are judged afresh.
        self._judged: dict[bytes, bool] = {}

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] in ("http", "websocket"):
            hosts = [v for k, v in scope.get("headers", ()) if k == b"host"]
            if len(hosts) > 1:  # which one counts differs between a proxy in front and this server
                await _refuse(scope, send, 400, "more than one Host header")
                return
            if b"%00" in scope.get("query_string", b""):  # no database text holds NUL; no page sends one
                await _refuse(scope, send, 400, "the query string holds a NUL character (%00)")
                return
            if not hosts or not self._allowed(hosts[0]):
                await _refuse(
                    scope, send, 400, "unknown Host: this server answers to its own names only (see --allowed-host)"
                )
                return
        await self.app(scope, receive, send)

    def _allowed(self, host: bytes) -> bool:
        judged = self._judged.get(host)
        if judged is None:
            judged = host_allowed(host_name(host.decode("latin-1")), self.allowed)
            if len(self._judged) < JUDGED_HOSTS:
                self._judged[host] = judged
        return judged


class BodyTooLarge(HTTPException):
    """Raised while the body streams in. An HTTPException, so that FastAPI, reading the body, answers it
    with 413 instead of taking it for a malformed body."""

    def __init__(self, limit: int):
        super().__init__(413, f"the request body is over {limit:,} bytes")


class BodyLimit:
    def __init__(self, app: ASGIApp, max_bytes: int):
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        limit = self.max_bytes
        declared = _header(scope, b"content-length")
        too_large = f"the request body is over {limit:,} bytes"
        if declared is not None:
            try:
                if int(declared) > limit:
                    await _refuse(scope, send, 413, too_large)
                    return
            except ValueError:
                await _refuse(scope, send, 400, "Content-Length is not a number")
                return
        seen = 0
        started = False

        async def counted() -> Message:
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > limit:
                    raise BodyTooLarge(limit)
            return message

        async def tracked(message: Message) -> None:
            nonlocal started
            started = started or message["type"] == "http.response.start"
            await send(message)

        try:
            await self.app(scope, counted, tracked)
        except BodyTooLarge:
            if not started:
                await _refuse(scope, send, 413, too_large)


class SecurityHeaders:
    """Adds the page policy (unless the response set its own, as the proxied 3D view does) and the
    other headers every response should carry."""

    def __init__(self, app: ASGIApp):
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        async def with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", ()))
                names = {k.lower() for k, _ in headers}
                if b"content-security-policy" not in names:
                    headers.append((b"content-security-policy", PAGE_POLICY.encode()))
                headers += [(b"x-content-type-options", b"nosniff"), (b"referrer-policy", b"no-referrer")]
                message["headers"] = headers
            await send(message)

        await self.app(scope, receive, with_headers)
