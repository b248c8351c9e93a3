"""The dashboard's access rules: loopback by default, a token everywhere else, GET only.

- Bound to a loopback address, the dashboard is as private as the lab PC's own login; bound
  to anything else it needs a token (generated when none is given), and every page, API
  call and script checks it. A browser gives it once as ``?token=...``; the answer sets an
  HttpOnly, SameSite=Strict cookie so links and the live polling carry it without putting it
  in every URL. Scripts may send ``Authorization: Bearer TOKEN`` instead.
- Only GET and HEAD exist: there is no endpoint that writes.
- Only the names it is served as are answered (the ``Host`` header; anything else is 400):
  a web page a lab user visits could otherwise point its own domain at 127.0.0.1 (DNS
  rebinding) and read the tokenless loopback dashboard as its own origin. The port is not
  checked: an SSH tunnel (``ssh -L 9000:127.0.0.1:8050``) arrives as ``localhost:9000``.
- Every answer carries a Content-Security-Policy that allows scripts from this server only,
  so even a name that slipped past escaping could not run as a script.
"""

from __future__ import annotations

import hmac
import ipaddress
import secrets
import socket
from collections.abc import Awaitable, Callable, MutableMapping
from typing import Any

from starlette.requests import Request
from starlette.responses import PlainTextResponse, Response

COOKIE = "tentacle_token"
# plotly.js builds some functions at run time ('unsafe-eval') and sets inline styles.
CSP = (
    "default-src 'self'; script-src 'self' 'unsafe-eval'; style-src 'self' 'unsafe-inline'; "
    "img-src 'self' data:; connect-src 'self'; frame-ancestors 'none'; base-uri 'none'; "
    "form-action 'none'"
)
HEADERS = {
    "Content-Security-Policy": CSP,
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
    "X-Frame-Options": "DENY",
}


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


LOOPBACK_NAMES = ("localhost", "127.0.0.1", "[::1]")


def _host_name(address: str) -> str:
    """How a browser writes an address in the Host header: IPv6 in brackets, lower case."""
    return f"[{address}]" if ":" in address else address.lower()


def allowed_hosts(bind: str, extra: list[str] | None = None) -> list[str]:
    """The Host names the dashboard answers to, bound to ``bind`` (``--host``).

    The bind address itself; for a loopback bind the loopback names; for a wildcard bind
    (0.0.0.0, ::) this machine's name and addresses too; plus ``--allowed-host`` names (a
    lab's DNS name for the PC, ``*.lab.example``)."""
    names = [_host_name(bind), *(_host_name(h) for h in extra or [])]
    if is_loopback(bind):
        names += LOOPBACK_NAMES
    elif bind in ("0.0.0.0", "::", ""):
        names += LOOPBACK_NAMES
        names += [socket.gethostname().lower(), socket.getfqdn().lower()]
        try:
            infos = socket.getaddrinfo(socket.gethostname(), None)
        except OSError:  # a PC whose own name does not resolve: its name is still allowed
            infos = []
        names += [_host_name(str(info[4][0])) for info in infos]
    return list(dict.fromkeys(names))


def new_token() -> str:
    return secrets.token_urlsafe(24)


def _presented(request: Request) -> str | None:
    auth = request.headers.get("authorization", "")
    if auth.lower().startswith("bearer "):
        return auth[7:].strip()
    return request.query_params.get("token") or request.cookies.get(COOKIE)


Handler = Callable[[MutableMapping[str, Any], Any, Any], Awaitable[None]]


class AccessMiddleware:
    """Pure ASGI middleware: method, token and security headers on every HTTP request."""

    def __init__(self, app: Handler, token: str | None) -> None:
        self.app = app
        self.token = token

    async def __call__(self, scope: MutableMapping[str, Any], receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        request = Request(scope)
        refusal = self._refusal(request)
        if refusal is not None:
            await refusal(scope, receive, send)
            return
        set_cookie = self.token is not None and request.query_params.get("token") == self.token

        async def send_with_headers(message: MutableMapping[str, Any]) -> None:
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", []))
                headers += [(k.lower().encode(), v.encode()) for k, v in HEADERS.items()]
                if set_cookie:
                    cookie = f"{COOKIE}={self.token}; HttpOnly; SameSite=Strict; Path=/"
                    headers.append((b"set-cookie", cookie.encode()))
                message["headers"] = headers
            await send(message)

        await self.app(scope, receive, send_with_headers)

    def _refusal(self, request: Request) -> Response | None:
        if request.method not in ("GET", "HEAD"):
            return PlainTextResponse(
                "read-only dashboard: only GET", status_code=405, headers={"Allow": "GET, HEAD"}
            )
        if self.token is None:
            return None
        given = _presented(request)
        if given is None or not hmac.compare_digest(given.encode(), self.token.encode()):
            return PlainTextResponse(
                "a token is required: open the URL `tentacle serve` printed (…/?token=…)",
                status_code=401,
                headers=HEADERS,
            )
        return None
