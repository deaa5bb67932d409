"""The private viser server, reachable through the app's /viser relay alone.

viser 1.1.1 runs its own HTTP+WebSocket server on a loopback port and checks neither Host nor
Origin, and its panel drives the rover. A page in the operator's browser can find that port
(loopback ports can be probed from JavaScript) and talk to it directly, past the public port's
Host, Origin and token guards. So the private server answers only handshakes that carry a
per-process secret in RELAY_HEADER, which the relay adds to its upstream connection and no
browser can: a page cannot learn the secret, and a cross-origin page cannot set custom headers
on a WebSocket handshake at all.

viser has no hook for this. It builds its server with `websockets.asyncio.server.serve(...,
process_request=...)` on its own thread while ViserServer() starts; for that one call the
function is wrapped so that the secret check runs before viser's own request handler. The
wrapper applies only to handlers defined by viser's server module and is removed as soon as the
server is up.
"""

from __future__ import annotations

import hmac
import http
import secrets
import threading
from collections.abc import Callable
from typing import Any

import viser
import websockets.asyncio.server

#: The header that proves a connection to the private viser port comes from the relay.
RELAY_HEADER = "X-Archimede-Relay"
#: The module that defines viser's connection handler (the one server call we wrap).
_VISER_SERVER_MODULE = "viser.infra._infra"
#: Only one ViserServer starts at a time while the wrapper is installed.
_START_LOCK = threading.Lock()


class PrivateViserError(RuntimeError):
    """The viser server could not be started behind the relay secret."""


def _guard(secret: str, inner: Callable[..., Any] | None) -> Callable[..., Any]:
    def process_request(connection, request):
        offered = request.headers.get(RELAY_HEADER, "")
        if not hmac.compare_digest(offered.encode(), secret.encode()):
            return connection.respond(http.HTTPStatus.FORBIDDEN, "viser is reachable through the app's /viser/ only\n")
        return None if inner is None else inner(connection, request)

    return process_request


def start_private_viser(label: str) -> tuple[viser.ViserServer, str]:
    """Start viser on 127.0.0.1 (a free port) behind a fresh secret; returns (server, secret).
    PrivateViserError when viser did not build its server through the wrapped call (a viser
    version that does it differently must not start unguarded)."""
    secret = secrets.token_urlsafe(32)
    original = websockets.asyncio.server.serve
    guarded = 0

    def serve(handler, *args, process_request=None, **kwargs):
        nonlocal guarded
        if getattr(handler, "__module__", None) == _VISER_SERVER_MODULE:
            process_request = _guard(secret, process_request)
            guarded += 1
        return original(handler, *args, process_request=process_request, **kwargs)

    with _START_LOCK:
        websockets.asyncio.server.serve = serve
        try:
            server = viser.ViserServer(host="127.0.0.1", port=0, label=label, verbose=False)
        finally:
            websockets.asyncio.server.serve = original
    if guarded == 0:
        server.stop()
        raise PrivateViserError(
            f"viser {viser.__version__} did not start its server through websockets.asyncio.server.serve; "
            "the relay secret cannot be installed (the project pins the viser version it was checked with)"
        )
    return server, secret
