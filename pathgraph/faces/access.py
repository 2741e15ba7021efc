"""Who may use the service and where it listens: bearer tokens (an ASGI middleware and the token file), the
loopback rule and the address check made before a server is started (pathgraph/faces/service.py)."""

from __future__ import annotations

import errno
import hmac
import json
import os
import socket

from pathgraph.errors import BindError, InputError

__all__ = ["BearerAuth", "read_tokens", "is_loopback", "check_address", "TOKEN_ENV"]

#: The environment variable holding a bearer token when no token file is given.
TOKEN_ENV = "PATHGRAPH_TOKEN"


class BearerAuth:
    """ASGI middleware: every request but ``GET /health`` needs ``Authorization: Bearer <token>`` with one
    of ``tokens`` (compared in constant time, against all of them); 401 with a JSON reason otherwise. The
    index of the client's token is put in ``request.state.owner`` (each token sees only its own plans)."""

    def __init__(self, app, tokens):
        self.app = app
        self.tokens = [t.encode() for t in tokens]

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http" or (scope.get("method") == "GET" and scope.get("path") == "/health"):
            return await self.app(scope, receive, send)
        header = dict(scope.get("headers") or []).get(b"authorization", b"")
        scheme, _, given = header.partition(b" ")
        owner = None
        if scheme.lower() == b"bearer" and given:
            for k, token in enumerate(self.tokens):  # all compared: no early exit to time
                if hmac.compare_digest(given.strip(), token) and owner is None:
                    owner = k
        if owner is None:
            reason = "missing bearer token" if not header else "invalid bearer token"
            body = json.dumps({"detail": {"reason": f"{reason}: send Authorization: Bearer <token>"}}).encode()
            await send(
                {
                    "type": "http.response.start",
                    "status": 401,
                    "headers": [
                        (b"content-type", b"application/json"),
                        (b"www-authenticate", b"Bearer"),
                        (b"content-length", str(len(body)).encode()),
                    ],
                }
            )
            await send({"type": "http.response.body", "body": body})
            return
        scope.setdefault("state", {})["owner"] = owner
        await self.app(scope, receive, send)


def read_tokens(token_file=None) -> list[str]:
    """Bearer tokens from ``token_file`` (one per line; blank lines and ``#`` comments skipped) or, without
    one, the environment variable PATHGRAPH_TOKEN; [] if neither. An InputError for a missing or empty file."""
    if token_file is None:
        token = os.environ.get(TOKEN_ENV, "").strip()
        return [token] if token else []
    try:
        with open(token_file, encoding="utf-8") as f:
            tokens = [ln.strip() for ln in f if ln.strip() and not ln.lstrip().startswith("#")]
    except OSError as exc:
        raise InputError(f"--token-file {token_file}: {exc.strerror or exc}") from None
    if not tokens:
        raise InputError(f"--token-file {token_file} holds no token (one per line)")
    short = [t for t in tokens if len(t) < 16]
    if short:
        raise InputError(f"--token-file {token_file}: tokens must be at least 16 characters")
    return tokens


def is_loopback(host: str) -> bool:
    """True for localhost and loopback addresses (127.0.0.0/8, ::1)."""
    import ipaddress

    if host in ("localhost", "localhost.localdomain"):
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def check_address(host: str, port: int) -> None:
    """A :class:`BindError` unless a server can listen on ``host``:``port`` now (bound as uvicorn binds:
    SO_REUSEADDR, IPv6 for a host with a colon); port 0 (any free port) always can."""
    if port == 0:
        return
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((host.strip("[]"), port))
    except socket.gaierror as exc:
        raise BindError(f"cannot serve on {host}:{port}: --host {host} is unknown ({exc.strerror})") from None
    except OSError as exc:
        if exc.errno == errno.EADDRINUSE:
            raise BindError(
                f"cannot serve on {host}:{port}: the port is in use (another server?); choose another --port"
            ) from None
        raise BindError(f"cannot serve on {host}:{port}: {exc.strerror or exc}") from None
    finally:
        sock.close()
