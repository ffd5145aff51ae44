"""Which peer the server believes a request came from. ``X-Forwarded-For`` /
``X-Forwarded-Proto`` and RFC 7239 ``Forwarded`` are believed only when the TCP peer is a
configured proxy (``MIEN_TRUSTED_PROXIES``: a comma list of addresses or CIDRs, default
none), so a client cannot name another address to slip past a per-address limit. Behind a
trusted proxy the client is the right-most address in the chain that is not itself a
trusted proxy (proxies append; whatever a client wrote sits further left and is ignored).

``ForwardedHeaders`` is the ASGI middleware that sets ``scope["client"]`` (and the scheme)
for HTTP and websocket scopes; uvicorn's own proxy-header middleware is switched off
(``http_guard.uvicorn_options``), since it trusts 127.0.0.1 by default and reads no
``Forwarded``."""

from __future__ import annotations

import ipaddress
import re
from collections.abc import Iterable

from starlette.types import ASGIApp, Receive, Scope, Send

Network = ipaddress.IPv4Network | ipaddress.IPv6Network

_FORWARDED_FOR = re.compile(r'(?:^|[;,\s])for\s*=\s*("(?:[^"\\]|\\.)*"|[^;,\s]+)', re.IGNORECASE)
_FORWARDED_PROTO = re.compile(r'(?:^|[;,\s])proto\s*=\s*"?([A-Za-z]+)"?', re.IGNORECASE)
SCHEMES = {"http", "https", "ws", "wss"}


class TrustedProxies:
    """A set of addresses and networks. ``parse("10.0.0.0/8, 192.0.2.7")``; ``""``: none."""

    def __init__(self, networks: Iterable[Network] = ()) -> None:
        self.networks = tuple(networks)

    @classmethod
    def parse(cls, text: str | Iterable[str]) -> TrustedProxies:
        items = text.split(",") if isinstance(text, str) else list(text)
        networks: list[Network] = []
        for raw in items:
            item = raw.strip()
            if not item:
                continue
            try:
                networks.append(ipaddress.ip_network(item, strict=False))
            except ValueError:
                raise ValueError(
                    f"MIEN_TRUSTED_PROXIES: {item!r} is not an IP address or CIDR network "
                    "(e.g. 10.0.0.0/8, 192.0.2.7, ::1)"
                ) from None
        return cls(networks)

    def __bool__(self) -> bool:
        return bool(self.networks)

    def __contains__(self, host: object) -> bool:
        if not self.networks or not isinstance(host, str):
            return False
        try:
            addr = ipaddress.ip_address(host.split("%", 1)[0])
        except ValueError:
            return False
        if isinstance(addr, ipaddress.IPv6Address) and addr.ipv4_mapped is not None:
            addr = addr.ipv4_mapped
        return any(addr.version == n.version and addr in n for n in self.networks)

    def __str__(self) -> str:
        return ",".join(str(n) for n in self.networks)


def _node_host(node: str) -> str | None:
    """The address in one X-Forwarded-For entry or Forwarded ``for=`` node, or None when it
    names none (``unknown``, an obfuscated ``_id``, garbage)."""
    node = node.strip().strip('"').strip()
    if node.startswith("["):  # [v6] or [v6]:port
        end = node.find("]")
        node = node[1:end] if end > 0 else ""
    elif node.count(":") == 1:  # v4:port
        node = node.split(":", 1)[0]
    try:
        return str(ipaddress.ip_address(node))
    except ValueError:
        return None


def forwarded_chain(headers: Iterable[tuple[bytes, bytes]]) -> tuple[list[str | None], str | None]:
    """The addresses a request passed through, left (the original client) to right, and
    the original scheme: from ``Forwarded`` when present, else ``X-Forwarded-For`` and
    ``X-Forwarded-Proto``. Several header lines are read as one list, in order."""
    fwd: list[str] = []
    xff: list[str] = []
    xproto: str | None = None
    for name, value in headers:
        if name == b"forwarded":
            fwd.append(value.decode("latin-1"))
        elif name == b"x-forwarded-for":
            xff.append(value.decode("latin-1"))
        elif name == b"x-forwarded-proto":
            xproto = value.decode("latin-1")
    if fwd:
        text = ",".join(fwd)
        chain = [_node_host(m.group(1)) for m in _FORWARDED_FOR.finditer(text)]
        protos = _FORWARDED_PROTO.findall(text)
        return chain, protos[0].lower() if protos else None
    chain = [_node_host(part) for part in ",".join(xff).split(",") if part.strip()]
    return chain, xproto.split(",")[0].strip().lower() if xproto else None


def client_from_chain(chain: list[str | None], trusted: TrustedProxies) -> str | None:
    """The right-most entry that is not a trusted proxy; the left-most if all are. None
    when that entry names no address (then the TCP peer stays the client)."""
    for host in reversed(chain):
        if host is None or host not in trusted:
            return host
    return chain[0] if chain else None


class ForwardedHeaders:
    """ASGI middleware: for a request whose TCP peer is a trusted proxy, the client (and
    scheme) it forwarded become ``scope["client"]`` (and ``scope["scheme"]``); from any
    other peer the headers change nothing."""

    def __init__(self, app: ASGIApp, trusted: TrustedProxies) -> None:
        self.app = app
        self.trusted = trusted

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] in ("http", "websocket") and self.trusted:
            peer = scope.get("client")
            if peer and peer[0] in self.trusted:
                chain, proto = forwarded_chain(scope.get("headers") or ())
                host = client_from_chain(chain, self.trusted)
                if host is not None:
                    scope["client"] = (host, 0)
                if proto in SCHEMES:
                    secure = proto in ("https", "wss")
                    if scope["type"] == "websocket":
                        scope["scheme"] = "wss" if secure else "ws"
                    else:
                        scope["scheme"] = "https" if secure else "http"
        await self.app(scope, receive, send)
