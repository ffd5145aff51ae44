"""v5 asset manifests (SPEC.md 6, "Asset manifests"): an avatar's {name: url} asset map as
one content-addressed file, so a Roster entry names one URL instead of the whole map.

The manifest's bytes are the canonical JSON of the sorted map (compact, keys sorted,
ASCII), its URL ``/assets/<sha256 of those bytes>``: a pure function of the assets, so
every server node (and anyone holding the map) computes the same URL, and a changed
asset gives a new URL while the old one keeps serving the old map."""

from __future__ import annotations

import hashlib
import json
import re
from collections.abc import Iterable, Mapping
from functools import lru_cache

from . import safejson
from .errors import RemoteProtocolError

#: A content-addressed asset URL as servers write them: ``/assets/`` and 64 lower-case hex.
ASSET_URL = re.compile(r"/assets/[0-9a-f]{64}")
#: The most a manifest may take (an avatar's dozen asset URLs take about 1 kB).
MAX_MANIFEST_SIZE = 65536
#: The most names a manifest may map.
MAX_MANIFEST_ASSETS = 256

Assets = tuple[tuple[str, str], ...]


def manifest_bytes(assets: Mapping[str, str] | Iterable[tuple[str, str]]) -> bytes:
    """The manifest of ``assets`` (a {name: url} map or (name, url) pairs): the JSON of
    the sorted map, compact, keys sorted, non-ASCII escaped."""
    pairs = assets.items() if isinstance(assets, Mapping) else assets
    text = json.dumps(dict(sorted(pairs)), separators=(",", ":"), sort_keys=True)
    return text.encode("ascii")


@lru_cache(maxsize=8192)
def _url_of(assets: Assets) -> str:
    return "/assets/" + hashlib.sha256(manifest_bytes(assets)).hexdigest()


def manifest_url(assets: Mapping[str, str] | Iterable[tuple[str, str]]) -> str:
    """The content-addressed URL of ``assets``' manifest (``/assets/<sha256>``); computed
    once per distinct asset set (a server seats the same avatars again and again)."""
    pairs = assets.items() if isinstance(assets, Mapping) else assets
    return _url_of(tuple(sorted(pairs)))


def is_asset_url(url: object) -> bool:
    """Whether ``url`` is a content-addressed asset path (what a v5 manifest URL must be)."""
    return isinstance(url, str) and ASSET_URL.fullmatch(url) is not None


def parse_manifest(data: bytes, url: str | None = None) -> dict[str, str]:
    """The {name: url} map a fetched manifest holds. ``url``: the URL it was fetched from,
    whose digest the bytes must have. Raises RemoteProtocolError naming the problem."""
    where = f"manifest {url}" if url else "manifest"
    if len(data) > MAX_MANIFEST_SIZE:
        raise RemoteProtocolError(f"{where}: {len(data)} bytes exceeds {MAX_MANIFEST_SIZE}")
    if url is not None:
        if not is_asset_url(url):
            raise RemoteProtocolError(f"{where}: not an /assets/<sha256> URL")
        digest = hashlib.sha256(data).hexdigest()
        if url != "/assets/" + digest:
            raise RemoteProtocolError(f"{where}: its bytes hash to {digest[:12]}…, not its URL")
    try:
        obj = safejson.loads(data, max_depth=2)
    except ValueError as exc:
        raise RemoteProtocolError(f"{where}: not valid JSON: {exc}") from None
    if (
        not isinstance(obj, dict)
        or len(obj) > MAX_MANIFEST_ASSETS
        or not all(isinstance(v, str) and len(v) <= 4096 for v in obj.values())
    ):
        raise RemoteProtocolError(
            f"{where}: must map at most {MAX_MANIFEST_ASSETS} names to URL strings"
        )
    return dict(obj)
