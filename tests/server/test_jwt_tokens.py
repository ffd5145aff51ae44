"""Join and invite tokens are standard JWTs (protocol/SPEC.md "Join tokens"): a token an
application's backend mints with plain PyJWT — HS256 with the server's secret, or RS256 /
ES256 with a private key whose public half the server is given (MIEN_JWT_PUBLIC_KEY) —
joins a room over a real websocket; an expired, wrongly addressed, forged or
algorithm-swapped token is closed with 4001/4002 and a reason naming what is wrong."""

from __future__ import annotations

import asyncio
import time
import uuid
from pathlib import Path
from typing import TYPE_CHECKING, Any

import httpx
import jwt
import pytest
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric import ec, rsa
from realtime_helpers import join
from test_rest_avatars import bundle_files
from websockets.asyncio.client import connect
from websockets.exceptions import ConnectionClosed

from mien_protocol.codec import PROTOCOL_VERSION, encode_control
from mien_protocol.errors import CloseCode
from mien_protocol.messages import Hello
from mien_server import auth

if TYPE_CHECKING:
    from conftest import LiveServer

SECRET = "jwt-test-secret-0123456789abcdef-0123456789"


def claims(room_id: str, avatars: list[str] | None = None, **over: Any) -> dict[str, Any]:
    now = int(time.time())
    c: dict[str, Any] = {
        "iss": "mien",
        "aud": "mien",
        "sub": "user-42",
        "jti": str(uuid.uuid4()),
        "iat": now,
        "exp": now + 600,
        "room": room_id,
        "avatars": avatars or [],
    }
    c.update(over)
    return {k: v for k, v in c.items() if v is not None}


async def refusal(url: str, token: str) -> tuple[int, str]:
    """Join with ``token`` and read until the server closes: (close code, reason)."""
    ws = await connect(f"{url}/ws?token={token}", open_timeout=5)
    try:
        await ws.send(encode_control(Hello(PROTOCOL_VERSION, token)))
        while True:
            await asyncio.wait_for(ws.recv(), 5)
    except ConnectionClosed as e:
        assert e.rcvd is not None, "closed without a close frame"
        return e.rcvd.code, e.rcvd.reason
    finally:
        await ws.close()


@pytest.fixture(scope="module")
def hs_server(tmp_path_factory: pytest.TempPathFactory) -> Any:
    from conftest import LiveServer

    from mien_server.settings import Settings

    data = tmp_path_factory.mktemp("jwt")
    srv = LiveServer(Settings(host="127.0.0.1", port=0, data_dir=data, secret=SECRET)).start()
    yield srv
    srv.stop()


@pytest.fixture(scope="module")
def room_and_avatar(hs_server: LiveServer, astronaut_bundle: dict[str, bytes]) -> tuple[str, str]:
    with hs_server.client() as c:
        room = c.post("/api/rooms", json={"name": "jwt"}).json()
        av = c.post("/api/avatars/bundle", files=bundle_files(astronaut_bundle)).json()
    return str(room["id"]), str(av["id"])


async def test_plain_pyjwt_hs256_token_joins_and_drives(
    hs_server: LiveServer, room_and_avatar: tuple[str, str]
) -> None:
    room, avatar = room_and_avatar
    token = jwt.encode(claims(room, [avatar]), SECRET, algorithm="HS256")
    client = await join(hs_server.ws_url, token)
    try:
        assert [m.avatar_id for m in client.roster.members] == [avatar]
    finally:
        await client.ws.close()
    # a viewer token without 'sub' or 'avatars' (both optional) joins too
    viewer = jwt.encode(claims(room, sub=None, avatars=None), SECRET, algorithm="HS256")
    client = await join(hs_server.ws_url, viewer)
    await client.ws.close()


async def test_server_minted_tokens_are_jwts_with_documented_claims(
    hs_server: LiveServer, astronaut_bundle: dict[str, bytes]
) -> None:
    async with httpx.AsyncClient(base_url=hs_server.url, timeout=60) as c:
        created = (await c.post("/api/rooms", json={"name": "minted"})).json()
        av = (await c.post("/api/avatars/bundle", files=bundle_files(astronaut_bundle))).json()
        r = await c.post(
            f"/api/rooms/{created['id']}/tokens",
            json={"avatars": [{"id": av["id"], "owner_token": av["owner_token"]}]},
            headers={"X-Room-Key": created["room_key"]},
        )
    assert r.status_code == 201, r.text
    body = r.json()
    p = jwt.decode(body["token"], SECRET, algorithms=["HS256"], audience="mien", issuer="mien")
    assert p["room"] == created["id"] and p["avatars"] == [av["id"]]
    assert p["kind"] == "join" and p["jti"] == body["jti"] and p["exp"] == body["expires"]
    assert p["sub"] == f"avatar:{av['id']}" and p["iat"] <= time.time()
    invite = jwt.decode(created["invite_token"], SECRET, algorithms=["HS256"], audience="mien")
    assert invite["kind"] == "invite" and invite["room"] == created["id"]
    assert invite["avatars"] == []


@pytest.mark.parametrize(
    ("make", "code", "reason"),
    [
        (lambda r: claims(r, exp=int(time.time()) - 60), CloseCode.TOKEN_EXPIRED, "expired"),
        (lambda r: claims(r, aud="another-service"), CloseCode.BAD_TOKEN, "audience"),
        (lambda r: claims(r, iss="someone-else"), CloseCode.BAD_TOKEN, "issuer"),
        (lambda r: claims(r, jti=None), CloseCode.BAD_TOKEN, "'jti'"),
        (lambda r: claims(r, exp=None), CloseCode.BAD_TOKEN, "'exp'"),
        (lambda r: claims(r, kind="invite"), CloseCode.BAD_TOKEN, "invite token cannot"),
        (lambda r: claims(r, room=None), CloseCode.BAD_TOKEN, "'room'"),
        (lambda r: claims(r, room="no-such-room"), CloseCode.UNKNOWN_ROOM, "unknown room"),
        (lambda r: claims(r, avatars=["nobody"]), CloseCode.UNKNOWN_AVATAR, "unknown avatar"),
        (lambda r: claims(r, iat=int(time.time()) + 600), CloseCode.BAD_TOKEN, "future"),
        (lambda r: claims(r, nbf=int(time.time()) + 600), CloseCode.BAD_TOKEN, "not valid yet"),
        (
            lambda r: claims(r, exp=int(time.time()) + 40 * 86400),
            CloseCode.BAD_TOKEN,
            "over this server's cap",
        ),
    ],
)
async def test_refused_claims_are_named(
    hs_server: LiveServer,
    room_and_avatar: tuple[str, str],
    make: Any,
    code: CloseCode,
    reason: str,
) -> None:
    token = jwt.encode(make(room_and_avatar[0]), SECRET, algorithm="HS256")
    got, why = await refusal(hs_server.ws_url, token)
    assert (got, reason in why) == (code, True), why


async def test_forged_and_swapped_algorithm_tokens_are_refused(
    hs_server: LiveServer, room_and_avatar: tuple[str, str]
) -> None:
    room = room_and_avatar[0]
    forged = jwt.encode(claims(room), "not-the-secret-but-long-enough-0123456789", "HS256")
    assert await refusal(hs_server.ws_url, forged) == (
        CloseCode.BAD_TOKEN,
        "token signature does not match",
    )
    # alg "none" and an RS256 token are refused when no public key is configured
    unsigned = jwt.encode(claims(room), None, algorithm="none")
    code, why = await refusal(hs_server.ws_url, unsigned)
    assert code == CloseCode.BAD_TOKEN and "'none' is not accepted" in why, why
    key = rsa.generate_private_key(public_exponent=65537, key_size=2048)
    rs = jwt.encode(claims(room), key, algorithm="RS256")
    code, why = await refusal(hs_server.ws_url, rs)
    assert code == CloseCode.BAD_TOKEN and "takes HS256" in why, why
    code, why = await refusal(hs_server.ws_url, "not.a.jwt")
    assert code == CloseCode.BAD_TOKEN and "malformed" in why


async def test_rest_names_a_bad_invite(
    hs_server: LiveServer, room_and_avatar: tuple[str, str]
) -> None:
    room = room_and_avatar[0]
    old = jwt.encode(
        claims(room, kind="invite", exp=int(time.time()) - 60), SECRET, algorithm="HS256"
    )
    foreign = jwt.encode(claims(room, kind="invite", aud="x"), SECRET, algorithm="HS256")
    async with httpx.AsyncClient(base_url=hs_server.url, timeout=60) as c:
        r1 = await c.post(f"/api/rooms/{room}/tokens", json={"invite": old})
        r2 = await c.post(f"/api/rooms/{room}/tokens", json={"invite": foreign})
    assert (r1.status_code, r1.json()["error"]["code"]) == (403, "invite_expired")
    assert (r2.status_code, r2.json()["error"]["code"]) == (403, "invite_wrong_audience")
    assert "audience" in r2.json()["error"]["message"]


def _pem(key: Any, tmp_path: Path, name: str) -> Path:
    path = tmp_path / name
    path.write_bytes(
        key.public_key().public_bytes(
            serialization.Encoding.PEM, serialization.PublicFormat.SubjectPublicKeyInfo
        )
    )
    return path


@pytest.mark.parametrize("kind", ["RS256", "ES256"])
async def test_backend_signed_token_joins_with_the_configured_public_key(
    server_factory: Any, tmp_path: Path, astronaut_bundle: dict[str, bytes], kind: str
) -> None:
    if kind == "RS256":
        key: Any = rsa.generate_private_key(public_exponent=65537, key_size=2048)
        other: Any = rsa.generate_private_key(public_exponent=65537, key_size=2048)
    else:
        key, other = (
            ec.generate_private_key(ec.SECP256R1()),
            ec.generate_private_key(ec.SECP256R1()),
        )
    srv = server_factory(
        secret=SECRET,
        jwt_public_key=str(_pem(key, tmp_path, "backend.pem")),
        jwt_issuer="https://app.example",
    )
    async with httpx.AsyncClient(base_url=srv.url, timeout=60) as c:
        room = (await c.post("/api/rooms", json={"name": "backend"})).json()
        av = (await c.post("/api/avatars/bundle", files=bundle_files(astronaut_bundle))).json()
        # the server's own tokens carry the configured issuer and still join
        minted = await c.post(
            f"/api/rooms/{room['id']}/tokens", headers={"X-Room-Key": room["room_key"]}, json={}
        )
    own = minted.json()["token"]
    assert jwt.decode(own, SECRET, algorithms=["HS256"], audience="mien")["iss"] == (
        "https://app.example"
    )
    await (await join(srv.ws_url, own)).ws.close()
    good = jwt.encode(
        claims(room["id"], [av["id"]], iss="https://app.example"), key, algorithm=kind
    )
    client = await join(srv.ws_url, good)
    assert [m.avatar_id for m in client.roster.members] == [av["id"]]
    await client.ws.close()
    bad = jwt.encode(claims(room["id"], iss="https://app.example"), other, algorithm=kind)
    assert await refusal(srv.ws_url, bad) == (CloseCode.BAD_TOKEN, "token signature does not match")
    # HS256 signed with the public key's PEM as the secret (algorithm confusion) is refused
    pem = (tmp_path / "backend.pem").read_bytes()
    token = _hs256_with(pem, claims(room["id"], iss="https://app.example"))
    assert await refusal(srv.ws_url, token) == (
        CloseCode.BAD_TOKEN,
        "token signature does not match",
    )


def _hs256_with(secret: bytes, payload: dict[str, Any]) -> str:
    """An HS256 token keyed with raw bytes PyJWT's encode refuses (a PEM public key)."""
    import base64
    import hashlib
    import hmac
    import json

    def b64(b: bytes) -> str:
        return base64.urlsafe_b64encode(b).rstrip(b"=").decode()

    head = b64(json.dumps({"alg": "HS256", "typ": "JWT"}).encode())
    body = b64(json.dumps(payload).encode())
    mac = hmac.new(secret, f"{head}.{body}".encode(), hashlib.sha256).digest()
    return f"{head}.{body}.{b64(mac)}"


def test_a_bad_public_key_stops_the_server_at_start(tmp_path: Path) -> None:
    from mien_server.app import create_app
    from mien_server.settings import Settings

    bad = tmp_path / "bad.pem"
    bad.write_text("-----BEGIN PUBLIC KEY-----\nnot base64\n-----END PUBLIC KEY-----\n")
    with pytest.raises(ValueError, match="not a PEM public key"):
        auth.Tokens(SECRET, public_key=str(bad)).algorithms()
    with pytest.raises(ValueError, match="not a PEM public key"):
        create_app(Settings(data_dir=tmp_path / "d", secret=SECRET, jwt_public_key=str(bad)))
