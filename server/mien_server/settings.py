"""Server settings, from arguments or ``MIEN_*`` environment variables (pydantic-settings).
Defaults are the embedded single-process set-up: SQLite under ``data_dir``, in-process
room fan-out, anyone may create rooms and avatars (as with a meeting link)."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from .forwarded import TrustedProxies


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="MIEN_", extra="ignore")

    host: str = "127.0.0.1"
    port: int = 8000
    data_dir: Path = Path("var")
    # SQLAlchemy async URL; default sqlite+aiosqlite:///<data_dir>/mien.db
    database_url: str | None = None
    # HMAC key for join tokens; when unset a random one is made and kept in data_dir/secret
    secret: str | None = None
    # When set, creating rooms and avatars needs header 'X-API-Key: <key>'
    api_key: str | None = None
    # Join/invite tokens are JWTs (auth.py, protocol/SPEC.md "Join tokens"): HS256 with
    # the secret above; with a public key (PEM text or a file's path) also the RS*/PS*,
    # ES* or EdDSA tokens an application's backend signs with the matching private key
    jwt_public_key: str | None = None
    jwt_issuer: str = "mien"  # iss of the tokens the server mints, and that it accepts
    jwt_audience: str = "mien"  # aud, likewise
    # the longest a token may live (exp - iat); revocations are kept this long
    jwt_max_lifetime_s: int = Field(default=31 * 24 * 3600, ge=60)
    # how often each node looks for revocations made on other nodes (and ends their sessions)
    revocation_poll_s: float = Field(default=2.0, gt=0)
    # Extra websocket Origins allowed besides the server's own (same host:port)
    allowed_origins: list[str] = Field(default_factory=list)
    public_url: str | None = None  # base URL for links; default http://host:port

    # the rate clients sample state at (frames: the next three)
    tick_hz: float = Field(default=30.0, gt=0)
    # the most a change waits for others to share its frame
    frame_delay_s: float = Field(default=0.010, ge=0)
    max_frame_hz: float = Field(default=90.0, gt=0)  # the most frames a room sends per second
    # the most frame writes (members x frames) a room makes per second: past it, frames get
    # fewer and fuller, never fewer than tick_hz a second (docs/PERFORMANCE.md)
    max_room_writes_per_s: float = Field(default=30000.0, gt=0)
    # a member that has not read a frame this many ticks (beyond its round trip) after it
    # was written is skipped; it gets a Snapshot once it has caught up (ws.PROBE_TAG)
    max_lag_ticks: float = Field(default=0.75, gt=0)
    presence_interval_s: float = 0.25  # joins/leaves (and Rosters) at most this often
    max_frame_bytes: int = 64 * 1024
    max_upload_bytes: int = 8 * 1024 * 1024
    max_pixels: int = 4096 * 4096
    rate_per_s: float = 90.0  # state updates a connection may send per second
    rate_burst: int = 120
    max_members_per_room: int = 255
    max_connections_per_client: int = 64  # per remote address
    max_connections: int = 10000  # per node
    # user-defined expressions one avatar's owner token may add (the library holds 256 in
    # all, the shipped ones included)
    max_expressions_per_owner: int = Field(default=16, ge=1, le=256)
    # HTTP guards (http_guard.py): a request head must arrive within head_timeout_s and a
    # body within body_timeout_s plus 1 s per body_min_bytes_per_s received, else the
    # socket is closed (408); at most this many HTTP connections per remote address (None:
    # max_connections_per_client), peers in trusted_proxies exempt
    head_timeout_s: float = Field(default=10.0, gt=0)
    body_timeout_s: float = Field(default=30.0, gt=0)
    body_min_bytes_per_s: float = Field(default=32 * 1024, gt=0)
    max_http_connections_per_client: int | None = Field(default=None, ge=1)
    # proxies whose X-Forwarded-For / Forwarded are believed: a comma list of addresses or
    # CIDRs (e.g. "10.0.0.0/8,192.0.2.7"); default none (forwarded.py)
    trusted_proxies: str = ""
    ping_interval_s: float = 20.0
    ping_timeout_s: float = 20.0
    handshake_timeout_s: float = 10.0
    send_timeout_s: float = 10.0  # a member whose socket takes longer is dropped
    join_token_ttl_s: int = 24 * 3600
    # Rooms across nodes (cluster.py, docs/ARCHITECTURE.md): a redis:// URL; unset, the
    # node serves its rooms alone. Every node of a cluster shares the store and secret.
    redis_url: str | None = None
    node_name: str | None = None  # this node's name in Redis; default host-pid-random
    # the most frames a room of a cluster sends per second, each one Redis publish (and
    # one uplink from each other node): unset, tick_hz, one publish per tick. Frames
    # then wait up to a tick (p50 about 28 ms against 12 ms at one node's max_frame_hz);
    # set it to max_frame_hz for one node's latency at 2-3 publishes a tick
    # (docs/PERFORMANCE.md "Rooms across nodes")
    cluster_frame_hz: float | None = Field(default=None, gt=0)
    cluster_lease_s: float = Field(default=2.0, gt=0.5)  # a room owner's lease (renewed 1/s)
    presence_ttl_s: float = Field(default=1.5, gt=0.5)  # a member of a dead node leaves then
    # "owner" (the design); "naive": every node publishes every update (bench only)
    cluster_design: Literal["owner", "naive"] = "owner"
    # SIGTERM drains (docs/DEPLOY.md): /readyz answers 503, new joins are refused, live
    # websockets close with 1012 and the process exits 0, all within drain_s seconds
    drain_s: float = Field(default=10.0, gt=0)
    # how long /readyz reports draining before the live websockets are closed (a load
    # balancer that does not retry a 503 join elsewhere needs its check interval x fall)
    drain_delay_s: float = Field(default=0.0, ge=0)

    @field_validator("trusted_proxies")
    @classmethod
    def _check_trusted_proxies(cls, value: str) -> str:
        return str(TrustedProxies.parse(value))  # ValueError names the bad entry

    def http_connections_per_client(self) -> int:
        return self.max_http_connections_per_client or self.max_connections_per_client

    def sqlite_path(self) -> Path:
        return self.data_dir / "mien.db"

    def db_url(self) -> str:
        return self.database_url or f"sqlite+aiosqlite:///{self.sqlite_path()}"

    def base_url(self) -> str:
        return self.public_url or f"http://{self.host}:{self.port}"


def describe_error(exc: Exception) -> str:
    """A settings ValidationError as the operator set it: one line a bad variable,
    ``MIEN_NAME=value: what is wrong`` (command-line options map onto the same fields)."""
    errors = getattr(exc, "errors", None)
    if errors is None:
        return str(exc)
    lines = []
    for err in errors():
        name = "MIEN_" + "_".join(str(part) for part in err.get("loc", ())).upper()
        value = err.get("input")
        shown = "" if isinstance(value, dict) else f"={value}"
        lines.append(f"{name}{shown}: {err.get('msg', 'not valid')}")
    return "; ".join(lines) or str(exc)
