"""The server's REST API as the headless client uses it (httpx, async): make avatars and
rooms, mint join tokens, fetch content-addressed assets through a local cache, and turn a
Roster member's asset URLs into a ``mien_face`` Bundle. Every failure is a ClientError
that names what was asked and what the server said."""

from __future__ import annotations

import asyncio
import hashlib
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import httpx

from mien_client.errors import ConnectionFailed, ServerError
from mien_face.bundle import Bundle
from mien_face.expressions import ExpressionLibrary, default_library, from_dict
from mien_protocol.errors import RemoteProtocolError
from mien_protocol.manifest import parse_manifest

ASSET_URL = re.compile(r"^/assets/([0-9a-f]{64})$")


def default_cache_dir() -> Path:
    """Where fetched assets are kept: $MIEN_CACHE, else ~/.cache/mien/assets."""
    env = os.environ.get("MIEN_CACHE")
    if env:
        return Path(env)
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "mien" / "assets"


def asset_hash(url: str) -> str:
    """The SHA-256 (hex) in a content-addressed asset URL ('/assets/<sha256>')."""
    m = ASSET_URL.match(url)
    if m is None:
        raise ServerError(f"asset URL {url!r} is not content-addressed", 0, "bad_asset_url")
    return m.group(1)


class AssetCache:
    """A folder of asset files named by their SHA-256; a file is trusted only when its
    bytes hash to its name."""

    def __init__(self, directory: Path | None = None) -> None:
        self.dir = Path(directory) if directory is not None else default_cache_dir()

    def get(self, sha: str) -> bytes | None:
        path = self.dir / sha
        try:
            data = path.read_bytes()
        except OSError:
            return None
        return data if hashlib.sha256(data).hexdigest() == sha else None

    def put(self, sha: str, data: bytes) -> None:
        if hashlib.sha256(data).hexdigest() != sha:
            raise ServerError(f"asset {sha[:12]}… does not match its hash", 0, "bad_asset")
        self.dir.mkdir(parents=True, exist_ok=True)
        tmp = self.dir / f".{sha}.{os.getpid()}"
        tmp.write_bytes(data)
        tmp.replace(self.dir / sha)


@dataclass(frozen=True, slots=True)
class Credentials:
    """An avatar this client may drive."""

    avatar_id: str
    owner_token: str


class Api:
    """``async with Api("http://127.0.0.1:8000") as api: ...``"""

    def __init__(
        self, base_url: str, *, cache: AssetCache | None = None, api_key: str | None = None
    ) -> None:
        self.base_url = base_url.rstrip("/")
        self.cache = cache or AssetCache()
        headers = {"X-API-Key": api_key} if api_key else {}
        self.http = httpx.AsyncClient(base_url=self.base_url, timeout=30.0, headers=headers)
        self._libraries: dict[str, ExpressionLibrary] = {}
        # v5 manifests: URL -> its asset map, one fetch per URL however many ask at once
        self._manifests: dict[str, asyncio.Future[dict[str, str]]] = {}

    async def __aenter__(self) -> Api:
        return self

    async def __aexit__(
        self, t: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        await self.close()

    async def close(self) -> None:
        await self.http.aclose()

    @property
    def ws_url(self) -> str:
        """The websocket base URL (ws:// or wss://) of the same server."""
        return re.sub(r"^http", "ws", self.base_url)

    async def request(self, method: str, path: str, what: str, **kw: Any) -> httpx.Response:
        try:
            resp = await self.http.request(method, path, **kw)
        except httpx.HTTPError as e:
            raise ConnectionFailed(f"{what}: cannot reach {self.base_url} ({e})") from None
        if resp.status_code >= 400:
            code, message = "http_error", resp.text[:200]
            try:
                body = resp.json()
                code, message = body["error"]["code"], body["error"]["message"]
            except (ValueError, KeyError, TypeError):
                pass
            raise ServerError(
                f"{what}: {message} (HTTP {resp.status_code})", resp.status_code, code
            )
        return resp

    # -- avatars and rooms ------------------------------------------------------------------

    async def create_avatar(
        self,
        photo: bytes,
        pupils: Sequence[float] | None = None,
        *,
        nose: Sequence[float] | None = None,
        eyes_closed: bytes | None = None,
        name: str = "avatar",
    ) -> Credentials:
        """Upload a photo (PNG or JPEG), with its pupil centres or without (the server
        then finds the face's landmarks); the server fits it."""
        data = {"name": name}
        if pupils is not None:
            data["pupils"] = ",".join(f"{v:g}" for v in pupils)
        if nose is not None:
            data["nose"] = ",".join(f"{v:g}" for v in nose)
        files: dict[str, tuple[str, bytes, str]] = {"photo": ("photo", photo, _media(photo))}
        if eyes_closed is not None:
            files["eyes_closed"] = ("closed", eyes_closed, _media(eyes_closed))
        resp = await self.request(
            "POST", "/api/avatars", "creating an avatar", data=data, files=files
        )
        body = resp.json()
        return Credentials(body["id"], body["owner_token"])

    async def create_avatar_from_files(
        self, files: Mapping[str, bytes], name: str | None = None
    ) -> Credentials:
        """Upload a whole bundle (file name -> bytes), e.g. a copy of another avatar."""
        parts = [("files", (n, d, "application/octet-stream")) for n, d in files.items()]
        resp = await self.request(
            "POST",
            "/api/avatars/bundle",
            "uploading an avatar bundle",
            files=parts,
            data={"name": name} if name else None,
        )
        body = resp.json()
        return Credentials(body["id"], body["owner_token"])

    async def create_room(self, name: str, max_members: int | None = None) -> dict[str, Any]:
        """{id, name, room_key, invite_token, invite_url, ...} (the key is shown once)."""
        body: dict[str, Any] = {"name": name}
        if max_members is not None:
            body["max_members"] = max_members
        resp = await self.request("POST", "/api/rooms", f"creating room {name!r}", json=body)
        out: dict[str, Any] = resp.json()
        return out

    async def get_room(self, room_id: str) -> dict[str, Any] | None:
        try:
            resp = await self.request("GET", f"/api/rooms/{room_id}", f"looking up {room_id!r}")
        except ServerError as e:
            if e.status in (404, 422):
                return None
            raise
        out: dict[str, Any] = resp.json()
        return out

    async def find_rooms(self, name: str) -> list[dict[str, Any]]:
        """Rooms whose name is ``name`` (the first 500 rooms are searched)."""
        resp = await self.request("GET", "/api/rooms", "listing rooms", params={"limit": 500})
        return [r for r in resp.json() if r.get("name") == name]

    async def join_token(
        self,
        room_id: str,
        *,
        key: str | None = None,
        invite: str | None = None,
        avatars: Sequence[Credentials] = (),
    ) -> str:
        """A signed join token for ``room_id`` covering ``avatars`` (none: a viewer)."""
        body: dict[str, Any] = {
            "avatars": [{"id": a.avatar_id, "owner_token": a.owner_token} for a in avatars]
        }
        if invite and not key:
            body["invite"] = invite
        headers = {"X-Room-Key": key} if key else {}
        resp = await self.request(
            "POST",
            f"/api/rooms/{room_id}/tokens",
            f"joining room {room_id!r}",
            json=body,
            headers=headers,
        )
        return str(resp.json()["token"])

    # -- assets ---------------------------------------------------------------------------

    async def asset(self, url: str) -> bytes:
        sha = asset_hash(url)
        data = self.cache.get(sha)
        if data is None:
            resp = await self.request("GET", url, f"fetching asset {sha[:12]}…")
            data = resp.content
            self.cache.put(sha, data)
        return data

    async def manifest(self, url: str) -> dict[str, str]:
        """The {file name: URL} map of a v5 Roster member's manifest (``url``), fetched
        through the asset cache once per URL (the bytes are checked against it) and kept;
        a failed fetch is tried again on the next call."""
        fut = self._manifests.get(url)
        if fut is None:
            fut = self._manifests[url] = asyncio.ensure_future(self._fetch_manifest(url))
            fut.add_done_callback(lambda f: self._forget_failed(url, f))
        return dict(await asyncio.shield(fut))

    def _forget_failed(self, url: str, fut: asyncio.Future[dict[str, str]]) -> None:
        if (fut.cancelled() or fut.exception() is not None) and self._manifests.get(url) is fut:
            del self._manifests[url]

    async def _fetch_manifest(self, url: str) -> dict[str, str]:
        data = await self.asset(url)
        try:
            return parse_manifest(data, url)
        except RemoteProtocolError as e:
            raise ServerError(e.message, 0, "bad_manifest") from None

    async def bundle_files(self, assets: Mapping[str, str]) -> dict[str, bytes]:
        """A member's asset URLs (file name -> URL) as file name -> bytes."""
        names = sorted(assets)
        blobs = await asyncio.gather(*(self.asset(assets[n]) for n in names))
        return dict(zip(names, blobs, strict=True))

    async def bundle(self, assets: Mapping[str, str]) -> Bundle:
        files = await self.bundle_files(assets)
        return await asyncio.to_thread(Bundle.from_files, files)

    async def library(self, version: str) -> ExpressionLibrary:
        """The expression library with ``version`` (the Roster's): the shipped one, or
        the server's when it has user-defined expressions."""
        lib = default_library()
        if not version or version == lib.version:
            return lib
        if version not in self._libraries:
            resp = await self.request("GET", "/api/expressions", "fetching the expressions")
            self._libraries[version] = from_dict(resp.json()["library"])
        return self._libraries[version]


def _media(data: bytes) -> str:
    return "image/png" if data.startswith(b"\x89PNG") else "image/jpeg"
