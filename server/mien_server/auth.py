"""Join and invite tokens are standard JWTs (RFC 7519, PyJWT): HS256 signed with the
server's secret, or RS*/PS*/ES*/EdDSA signed by an application's backend whose public key
the server is given (``MIEN_JWT_PUBLIC_KEY``). A join token names a room and the avatars
its holder may drive; an invite names only a room. The claims are in protocol/SPEC.md
("Join tokens"). Owner tokens and room keys are random secrets kept hashed in the store
(``new_secret``/``digest``); an owner token the REST API mints is also bound to its
avatar's id by an HMAC with the server's secret (``owner_token``), so the server can tell
its avatar's own token from any other without the avatar's row (after a delete: 404 for
the owner, 403 for anyone else; protocol/SPEC.md "Owner tokens")."""

from __future__ import annotations

import base64
import functools
import hashlib
import hmac
import math
import re
import secrets
import time
import warnings
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jwt
from cryptography.hazmat.primitives.asymmetric import ec, ed448, ed25519, rsa
from cryptography.hazmat.primitives.serialization import load_pem_public_key

from .errors import TokenError

ISSUER = "mien"
AUDIENCE = "mien"
KINDS = ("join", "invite")
# A token may live at most this long (exp - iat): a revocation is kept as long, so it
# outlives every token it can refuse (invites live a week, the demo's link 30 days).
MAX_LIFETIME_S = 31 * 24 * 3600
MAX_TOKEN = 8192
MAX_JTI = 64
JTI = re.compile(r"[A-Za-z0-9._~-]{1,64}")  # what DELETE /api/rooms/{id}/tokens/{jti} takes
MAX_SUBJECT = 128
_RSA_ALGS = ("RS256", "RS384", "RS512", "PS256", "PS384", "PS512")
_EC_ALGS = ("ES256", "ES384", "ES512")


@dataclass(frozen=True, slots=True)
class Claims:
    kind: str  # "join" or "invite"
    room: str
    avatars: tuple[str, ...]
    expires: float  # exp
    jti: str = ""  # the token's id (revocation names it)
    issued_at: float = 0.0  # iat (a room-wide revocation refuses tokens issued before it)
    subject: str = ""  # sub: who holds it (an application's user id, or what we minted)


def _subject(kind: str, avatars: Iterable[str]) -> str:
    ids = list(avatars)
    if kind == "invite":
        return "invite"
    return ("avatar:" + ",".join(ids))[:MAX_SUBJECT] if ids else "viewer"


def new_jti() -> str:
    return secrets.token_urlsafe(12)


def sign(
    secret: str,
    kind: str,
    room: str,
    avatars: tuple[str, ...] | list[str] = (),
    ttl_s: float = 86400.0,
    now: float | None = None,
    *,
    jti: str | None = None,
    subject: str | None = None,
    issuer: str = ISSUER,
    audience: str = AUDIENCE,
) -> str:
    """An HS256 JWT for ``kind`` ("join"/"invite"). ``iat`` keeps milliseconds, so a
    token minted right after a room-wide revocation is newer than it."""
    t = time.time() if now is None else now
    payload: dict[str, Any] = {
        "iss": issuer,
        "aud": audience,
        "sub": subject if subject is not None else _subject(kind, avatars),
        "jti": jti or new_jti(),
        "iat": round(t, 3),
        "exp": int(t + ttl_s),
        "kind": kind,
        "room": room,
        "avatars": list(avatars),
    }
    with warnings.catch_warnings():
        # a configured MIEN_SECRET may be short (create_app logs that once)
        warnings.simplefilter("ignore", jwt.warnings.InsecureKeyLengthWarning)
        return jwt.encode(payload, secret, algorithm="HS256")


@functools.lru_cache(maxsize=8)
def _load_public_key(text: str) -> tuple[Any, tuple[str, ...]]:
    """A PEM public key (the text, or a path to a file holding it) and the algorithms
    it verifies."""
    pem = text if "-----BEGIN" in text else Path(text).expanduser().read_text()
    try:
        key = load_pem_public_key(pem.encode())
    except ValueError as e:
        raise ValueError(f"MIEN_JWT_PUBLIC_KEY is not a PEM public key: {e}") from None
    if isinstance(key, rsa.RSAPublicKey):
        return key, _RSA_ALGS
    if isinstance(key, ec.EllipticCurvePublicKey):
        return key, _EC_ALGS
    if isinstance(key, ed25519.Ed25519PublicKey | ed448.Ed448PublicKey):
        return key, ("EdDSA",)
    raise ValueError(f"MIEN_JWT_PUBLIC_KEY: unsupported key type {type(key).__name__}")


@dataclass(frozen=True, slots=True)
class Tokens:
    """What tokens are signed with and checked against: the HS256 secret, an optional
    public key (PEM text or file) for tokens an application's backend signs, iss and aud."""

    secret: str
    public_key: str | None = None
    issuer: str = ISSUER
    audience: str = AUDIENCE
    leeway_s: float = 5.0
    max_lifetime_s: float = MAX_LIFETIME_S

    @classmethod
    def from_settings(cls, settings: Any) -> Tokens:
        """From ``Settings`` (its secret resolved): MIEN_SECRET, MIEN_JWT_PUBLIC_KEY,
        MIEN_JWT_ISSUER, MIEN_JWT_AUDIENCE, MIEN_JWT_MAX_LIFETIME_S."""
        if not settings.secret:
            raise ValueError("the token secret is not resolved")
        return cls(
            secret=settings.secret,
            public_key=settings.jwt_public_key or None,
            issuer=settings.jwt_issuer,
            audience=settings.jwt_audience,
            max_lifetime_s=settings.jwt_max_lifetime_s,
        )

    def sign(
        self,
        kind: str,
        room: str,
        avatars: tuple[str, ...] | list[str] = (),
        ttl_s: float = 86400.0,
        now: float | None = None,
        *,
        jti: str | None = None,
    ) -> str:
        """An HS256 token with this server's iss and aud (see ``sign``)."""
        return sign(
            self.secret,
            kind,
            room,
            avatars,
            ttl_s,
            now,
            jti=jti,
            issuer=self.issuer,
            audience=self.audience,
        )

    def algorithms(self) -> tuple[str, ...]:
        extra = _load_public_key(self.public_key)[1] if self.public_key else ()
        return ("HS256", *extra)

    def _key(self, alg: str) -> Any:
        if alg == "HS256":
            return self.secret
        if self.public_key:
            key, algs = _load_public_key(self.public_key)
            if alg in algs:
                return key
        raise TokenError(
            f"token algorithm {alg[:16]!r} is not accepted here "
            f"(this server takes {', '.join(self.algorithms())})"
        )

    def _decode(self, token: str, alg: str) -> dict[str, Any]:
        payload: dict[str, Any] = jwt.decode(
            token,
            self._key(alg),
            algorithms=[alg],
            audience=self.audience,
            issuer=self.issuer,
            # times are checked in verify, against its ``now`` and with its messages
            options={
                "verify_exp": False,
                "verify_iat": False,
                "verify_nbf": False,
                "require": ["exp", "iat", "jti", "iss", "aud"],
            },
        )
        return payload

    def verify(self, token: str, *, kind: str | None = None, now: float | None = None) -> Claims:
        """Check signature, iss, aud, expiry and the claims' shapes; raises TokenError
        naming what is wrong (code ``expired`` for a token past its exp)."""
        if len(token) > MAX_TOKEN:
            raise TokenError(f"token is longer than {MAX_TOKEN} characters")
        try:
            header = jwt.get_unverified_header(token)
        except jwt.PyJWTError:
            raise TokenError("token is malformed (not a JWT)") from None
        alg = str(header.get("alg"))
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", jwt.warnings.InsecureKeyLengthWarning)
                p = self._decode(token, alg)
        except jwt.InvalidSignatureError:
            raise TokenError("token signature does not match") from None
        except jwt.MissingRequiredClaimError as e:
            raise TokenError(f"token has no '{e.claim}' claim") from None
        except jwt.InvalidAudienceError:
            raise TokenError(
                f"token audience is not this server's ('{self.audience}')", code="wrong_audience"
            ) from None
        except jwt.InvalidIssuerError:
            raise TokenError(
                f"token issuer is not this server's ('{self.issuer}')", code="wrong_issuer"
            ) from None
        except jwt.PyJWTError as e:
            raise TokenError(f"token is malformed ({str(e)[:80]})") from None
        claims = _claims(p)
        t = time.time() if now is None else now
        if kind is not None and claims.kind != kind:
            raise TokenError(f"a {claims.kind} token cannot be used here; a {kind} token is needed")
        if claims.expires < t - self.leeway_s:
            raise TokenError("token has expired", code="expired")
        nbf = p.get("nbf")
        if nbf is not None and (not _number(nbf) or float(nbf) > t + self.leeway_s):
            raise TokenError("token is not valid yet (nbf)")
        if claims.issued_at > t + self.leeway_s:
            raise TokenError("token is issued in the future (iat)")
        if claims.expires - claims.issued_at > self.max_lifetime_s:
            raise TokenError(
                f"token lives {int(claims.expires - claims.issued_at)} s, over this server's "
                f"cap of {int(self.max_lifetime_s)} s (exp - iat)"
            )
        return claims


def _number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _claims(p: dict[str, Any]) -> Claims:
    kind = p.get("kind", "join")
    if kind not in KINDS:
        raise TokenError(f"token 'kind' must be one of {', '.join(KINDS)}")
    room = p.get("room")
    if not isinstance(room, str) or not room:
        raise TokenError("token has no 'room' claim (the room id, a string)")
    avatars = p.get("avatars", [])
    if not isinstance(avatars, list) or not all(isinstance(a, str) and a for a in avatars):
        raise TokenError("token 'avatars' must be a list of avatar ids")
    if len(avatars) > 255:
        raise TokenError("token names more than 255 avatars")
    jti = p["jti"]
    if not isinstance(jti, str) or not JTI.fullmatch(jti):
        raise TokenError(f"token 'jti' must be 1..{MAX_JTI} of A-Z a-z 0-9 . _ ~ -")
    sub = p.get("sub", "")
    if not isinstance(sub, str) or len(sub) > MAX_SUBJECT:
        raise TokenError(f"token 'sub' must be a string of at most {MAX_SUBJECT} characters")
    exp, iat = p["exp"], p["iat"]
    if not _number(exp) or not _number(iat):
        raise TokenError("token 'exp' and 'iat' must be numbers (Unix seconds)")
    return Claims(
        kind=kind,
        room=room,
        avatars=tuple(avatars),
        expires=float(exp),
        jti=jti,
        issued_at=float(iat),
        subject=sub,
    )


def verify(
    key: str | Tokens, token: str, *, kind: str | None = None, now: float | None = None
) -> Claims:
    """``Tokens(key).verify(token)`` for a bare secret (HS256, iss/aud 'mien')."""
    v = key if isinstance(key, Tokens) else Tokens(key)
    return v.verify(token, kind=kind, now=now)


def new_secret() -> str:
    """A random secret for owner tokens and room keys (shown once, stored as a digest)."""
    return secrets.token_urlsafe(24)


def digest(secret: str) -> str:
    return hashlib.sha256(secret.encode()).hexdigest()


# Owner tokens. ``new_secret`` makes 32 characters of base64url: what the store minted
# before tokens were bound (the demo's avatars and stores' own callers still do). The REST
# API mints ``o1.<32 random>.<22: HMAC-SHA256(secret, domain | avatar id | random), 128
# bits>``. Either form is checked against the stored digest; the MAC only matters when
# there is no row to check against.
OWNER_PREFIX = "o1."
_OWNER_DOMAIN = b"mien owner token v1\0"
_OWNER_MAC_CHARS = 22
_B64URL = "[A-Za-z0-9_-]"
OWNER_TOKEN = re.compile(
    rf"{_B64URL}{{32}}|{re.escape(OWNER_PREFIX)}{_B64URL}{{32}}\.{_B64URL}{{{_OWNER_MAC_CHARS}}}"
)


def _owner_mac(secret: str, avatar_id: str, nonce: str) -> str:
    mac = hmac.new(
        secret.encode(), _OWNER_DOMAIN + avatar_id.encode() + b"\0" + nonce.encode(), "sha256"
    ).digest()
    return base64.urlsafe_b64encode(mac).decode()[:_OWNER_MAC_CHARS]


def owner_token(secret: str, avatar_id: str) -> str:
    """A new owner token for ``avatar_id``, bound to it with ``secret``."""
    nonce = new_secret()
    return f"{OWNER_PREFIX}{nonce}.{_owner_mac(secret, avatar_id, nonce)}"


def owner_token_well_formed(token: str) -> bool:
    """Whether ``token`` has an owner token's form (either; see OWNER_TOKEN)."""
    return OWNER_TOKEN.fullmatch(token) is not None


def owner_token_bound(secret: str, avatar_id: str, token: str) -> bool:
    """Whether ``token`` is an owner token this server (``secret``) minted for
    ``avatar_id``; False for the unbound form and for any other id or secret."""
    if not token.startswith(OWNER_PREFIX) or not owner_token_well_formed(token):
        return False
    nonce, mac = token[len(OWNER_PREFIX) :].split(".")
    return hmac.compare_digest(mac, _owner_mac(secret, avatar_id, nonce))
