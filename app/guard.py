"""The Host and Origin guard: one pure-ASGI middleware in front of the whole application, so it
covers HTTP and WebSocket scopes alike (the API, WS /api/teleop, the viser relay at /viser and
the static files).

Two checks, in this order, on every request and every WebSocket handshake:

1. Host (DNS rebinding). A hostile page whose name is re-pointed at 127.0.0.1 reaches this
   server with its own name in the Host header. Only the server's names are served: 127.0.0.1,
   localhost and [::1] with the bound port, the bound host with the bound port (unless it is a
   wildcard such as 0.0.0.0), the IP address the connection arrived at (the kernel's, not the
   client's: a rebinding page always uses a name, never an IP literal) and the configured
   `allowed_hosts`. Ports are compared exactly; an `allowed_hosts` entry without a port matches
   the bound port and no port (a reverse proxy on the default port).
2. Origin (cross-site requests). A browser names the page behind every WebSocket handshake and
   every request that can change something (any method but GET, HEAD, OPTIONS) in its Origin
   header. Those are refused unless the Origin is one of the server's own (scheme http or https
   and a host that check 1 accepts, so both the 127.0.0.1 and the localhost form: the page
   loads the viewer cross-site on loopback) or a configured `allowed_origins` entry.
   `Origin: null` (sandboxed frames, file pages, some redirects) is foreign. A request without
   an Origin is not from a web page (scripts, curl, the tests) and passes, as before.
   `any_origin` lists (method, path) pairs exempt from this check: the app passes the e-stop,
   since stopping is always safe; releasing it is not exempt.

A refusal is a 403 whose JSON body ({"detail": ...}) names the problem and the fix; a refused
WebSocket handshake is the same 403 (or, on a server without the ASGI WebSocket denial
response, a close before accept, which uvicorn answers with a bare 403). Nothing behind the
guard runs.
"""

from __future__ import annotations

import ipaddress
import json
import logging
import re
from collections.abc import Iterable

from starlette.types import ASGIApp, Receive, Scope, Send

from .tarpit import Tarpit

log = logging.getLogger(__name__)

#: Methods a browser sends without an Origin check here: they change nothing in this app.
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
#: The loopback names every server answers to, with its bound port.
LOOPBACK_NAMES = ("127.0.0.1", "localhost", "[::1]")
#: The default port of each Origin scheme (browsers leave it out of Origin and Host).
DEFAULT_PORTS = {"http": 80, "https": 443}
#: Distinct refusals logged as warnings; later new ones are not logged (a page may retry forever).
MAX_LOGGED_REFUSALS = 100
#: Longest WebSocket close reason [bytes] (RFC 6455: 125 minus the 2-byte code).
MAX_CLOSE_REASON = 123
#: A DNS name: dot-separated labels of letters, digits, '-' and '_', no leading or trailing '-'.
_NAME = re.compile(r"^(?=.{1,253}$)[a-z0-9_]([a-z0-9_-]{0,61}[a-z0-9_])?(\.[a-z0-9_]([a-z0-9_-]{0,61}[a-z0-9_])?)*$")

#: A host as compared here: (name, port); IPv6 names in brackets, compressed; port None = none given.
HostName = tuple[str, int | None]


def parse_host(text: str, *, bare_ipv6: bool = False) -> HostName:
    """`name`, `name:port`, `[v6]` or `[v6]:port` (a Host header value, lower-cased) as
    (name, port). `bare_ipv6` also accepts an unbracketed IPv6 address (configuration only).
    ValueError names what is wrong."""
    value = text.strip().lower()
    if not value:
        raise ValueError("empty host name; give a name such as rover.lan or rover.lan:8000")
    if "*" in value:
        raise ValueError(f"wildcard in {text!r}: wildcards are not supported; list each name")
    if "/" in value:
        raise ValueError(f"host {text!r} has a scheme or a path; give the name only, such as rover.lan:8000")
    if bare_ipv6 and value.count(":") > 1 and not value.startswith("["):
        return _ipv6(value, text), None
    port: int | None = None
    if value.startswith("["):
        end = value.find("]")
        if end < 0:
            raise ValueError(f"host {text!r} opens '[' without ']'; write IPv6 as [addr] or [addr]:port")
        name, rest = _ipv6(value[1:end], text), value[end + 1 :]
        if rest:
            if not rest.startswith(":"):
                raise ValueError(f"host {text!r} has {rest!r} after ']'; expected :port")
            port = _port(rest[1:], text)
        return name, port
    name, colon, port_text = value.partition(":")
    if colon:
        port = _port(port_text, text)
    if not _NAME.match(name):
        raise ValueError(
            f"host {text!r} is not a host name or address; expected name[:port] such as rover.lan:8000 "
            "(no scheme, no path)"
        )
    return name, port


def parse_origin(text: str, *, trailing_slash: bool = False) -> tuple[str, str, int | None]:
    """`scheme://host[:port]` (an Origin header value) as (scheme, name, port), the scheme's
    default port as None. `trailing_slash` tolerates one '/' at the end (configuration).
    ValueError names what is wrong."""
    value = text.strip().lower()
    if "*" in value:
        raise ValueError(f"wildcard in origin {text!r}: wildcards are not supported; list each origin")
    scheme, sep, authority = value.partition("://")
    if not sep or scheme not in DEFAULT_PORTS:
        raise ValueError(f"origin {text!r} must be http://host[:port] or https://host[:port]")
    if trailing_slash and authority.endswith("/"):
        authority = authority[:-1]
    if "/" in authority or "@" in authority or "?" in authority or "#" in authority:
        raise ValueError(f"origin {text!r} has a path, query or user part; an origin is scheme://host[:port] only")
    name, port = parse_host(authority)
    return scheme, name, None if port == DEFAULT_PORTS[scheme] else port


def format_host(host: HostName) -> str:
    name, port = host
    return name if port is None else f"{name}:{port}"


def normalize_host(text: str) -> str:
    """The canonical form of a configured host (lower case, IPv6 bracketed); ValueError if bad."""
    return format_host(parse_host(text, bare_ipv6=True))


def normalize_origin(text: str) -> str:
    """The canonical form of a configured origin (lower case, no default port, no trailing '/')."""
    scheme, name, port = parse_origin(text, trailing_slash=True)
    return f"{scheme}://{format_host((name, port))}"


def _ipv6(value: str, text: str) -> str:
    try:
        return f"[{ipaddress.IPv6Address(value).compressed}]"
    except ValueError:
        raise ValueError(f"host {text!r}: {value!r} is not an IPv6 address") from None


def _port(value: str, text: str) -> int:
    if not value.isdigit() or not 0 < int(value) < 65536:
        raise ValueError(f"host {text!r} has port {value!r}; expected a number 1-65535")
    return int(value)


def _bound_name(bound_host: str) -> str | None:
    """The bound address as a Host name; None for a wildcard address (0.0.0.0, ::)."""
    try:
        if ipaddress.ip_address(bound_host).is_unspecified:
            return None
    except ValueError:
        pass  # a name, such as localhost
    return parse_host(bound_host, bare_ipv6=True)[0]


def _ip_literal(address: str) -> str | None:
    """An IP address as it appears in a Host header ([v6] bracketed; v4-mapped v6 as v4)."""
    try:
        ip = ipaddress.ip_address(address)
    except ValueError:
        return None
    if isinstance(ip, ipaddress.IPv6Address):
        return str(ip.ipv4_mapped) if ip.ipv4_mapped is not None else f"[{ip.compressed}]"
    return str(ip)


class HostOriginGuard:
    """403 for a foreign Host, and for a foreign Origin on a WebSocket handshake or a changing
    request. `port` is the bound TCP port; `bound_host` the address bound (a wildcard adds no
    name); `allowed_hosts` / `allowed_origins` the configured extras (see the module doc);
    `any_origin` (method, path) pairs that skip the Origin check; `tarpit` holds the refusals of
    a client refused again and again (app.tarpit; a default one)."""

    def __init__(
        self,
        app: ASGIApp,
        *,
        port: int,
        bound_host: str,
        allowed_hosts: Iterable[str] = (),
        allowed_origins: Iterable[str] = (),
        any_origin: Iterable[tuple[str, str]] = (),
        tarpit: Tarpit | None = None,
    ) -> None:
        if not 0 < port < 65536:
            raise ValueError(f"port {port} is not a bound TCP port (1-65535); pass the port the server bound")
        self.app = app
        self.port = port
        hosts: set[HostName] = set()
        bound_name = _bound_name(bound_host)
        for name in (*LOOPBACK_NAMES, *([bound_name] if bound_name else [])):
            hosts.add((name, port))
            if port == DEFAULT_PORTS["http"]:
                hosts.add((name, None))
        for entry in allowed_hosts:
            name, entry_port = parse_host(entry, bare_ipv6=True)
            if entry_port is None:
                hosts.update({(name, port), (name, None)})
            else:
                hosts.add((name, entry_port))
                if entry_port in DEFAULT_PORTS.values():
                    hosts.add((name, None))
        self.hosts = frozenset(hosts)
        self.origins = frozenset(parse_origin(entry, trailing_slash=True) for entry in allowed_origins)
        self.any_origin = frozenset(any_origin)
        self._logged: set[str] = set()
        # A client refused again and again waits for its 403s (app.tarpit): a flood of foreign
        # requests answered at once took the interpreter the control loop shares.
        self._tarpit = tarpit if tarpit is not None else Tarpit()

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        host_values, origin_values = [], []
        for key, value in scope["headers"]:
            if key == b"host":
                host_values.append(value.decode("latin-1"))
            elif key == b"origin":
                origin_values.append(value.decode("latin-1"))
        hosts = self.hosts | self._arrival(scope)
        problem = self._host_problem(host_values, hosts)
        if problem is None and (scope["type"] == "websocket" or scope["method"] not in SAFE_METHODS):
            problem = self._origin_problem(origin_values, hosts)
            if problem is not None and (scope.get("method"), scope["path"]) in self.any_origin:
                self._warn(f"accepted {scope['method']} {scope['path']} from foreign Origin {origin_values[0]}")
                problem = None
        if problem is None:
            await self.app(scope, receive, send)
            return
        self._warn(f"refused {scope.get('method', 'WebSocket')} {scope['path']}: {problem}")
        # By address alone: a client could send another Origin or Host with each request.
        await self._tarpit.hold(scope["client"][0] if scope.get("client") else None)
        await self._refuse(scope, send, problem)

    def _arrival(self, scope: Scope) -> frozenset[HostName]:
        """The IP address and port this connection arrived at (from the kernel), as a Host."""
        server = scope.get("server")
        if not server or server[1] is None:
            return frozenset()
        literal = _ip_literal(server[0])
        return frozenset() if literal is None else frozenset({(literal, server[1])})

    def _host_problem(self, values: list[str], hosts: frozenset[HostName]) -> str | None:
        if not values:
            return None  # no browser omits Host (HTTP/1.1 requires it); an HTTP/1.0 tool may
        if len(values) > 1:
            return "more than one Host header; send exactly one"
        try:
            host = parse_host(values[0])
        except ValueError:
            host = None
        if host in hosts:
            return None
        return f"Host {values[0]!r} is not one of this server's names; add it with --allowed-host"

    def _origin_problem(self, values: list[str], hosts: frozenset[HostName]) -> str | None:
        if not values:
            return None  # not sent by a web page: scripts, curl, the headless API
        if len(values) > 1:
            return "more than one Origin header; send exactly one"
        value = values[0]
        if value.strip().lower() == "null":
            return "Origin null (a sandboxed frame, a file page or a redirect) is not allowed; open the page from this server"
        try:
            scheme, name, port = parse_origin(value)
        except ValueError:
            return f"Origin {value!r} is malformed; expected scheme://host[:port]"
        if (scheme, name, port) in self.origins or (name, port) in hosts:
            return None
        return f"Origin {value} is not allowed; add it with --allowed-origin"

    def _warn(self, message: str) -> None:
        if message in self._logged or len(self._logged) >= MAX_LOGGED_REFUSALS:
            return
        self._logged.add(message)
        log.warning("guard: %s", message)

    async def _refuse(self, scope: Scope, send: Send, problem: str) -> None:
        body = json.dumps({"detail": problem}).encode()
        headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
        if scope["type"] == "http":
            await send({"type": "http.response.start", "status": 403, "headers": headers})
            await send({"type": "http.response.body", "body": body})
        elif "websocket.http.response" in scope.get("extensions", {}):
            await send({"type": "websocket.http.response.start", "status": 403, "headers": headers})
            await send({"type": "websocket.http.response.body", "body": body})
        else:
            reason = problem.encode()[:MAX_CLOSE_REASON].decode(errors="ignore")
            await send({"type": "websocket.close", "code": 1008, "reason": reason})
