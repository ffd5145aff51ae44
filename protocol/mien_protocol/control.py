"""The rare control messages as JSON text frames (SPEC.md, "Control messages"):
``encode_control(msg) -> str`` and ``decode_control(text) -> msg`` for Hello, Roster,
RosterUpdate (v3), Latency (v4) and ErrorMessage. Decoding checks the shape strictly, names the
offending field in its ``RemoteProtocolError``, and ignores unknown keys so later
versions can add some. A Roster or RosterUpdate of version 5 or later names each member's
asset manifest (``"manifest": "/assets/<sha256>"``) instead of carrying its assets."""

from __future__ import annotations

import json
from typing import Any

from . import safejson
from .errors import CloseCode, LocalProtocolError, RemoteProtocolError
from .manifest import is_asset_url, manifest_url
from .messages import (
    MANIFEST_VERSION,
    MAX_AVATAR_ID_LENGTH,
    MAX_SLOTS,
    MAX_SLOTS_V2,
    Claim,
    ControlMessage,
    ErrorMessage,
    Hello,
    Latency,
    Member,
    Roster,
    RosterUpdate,
)

#: The largest control message accepted, in bytes of UTF-8 (bigger: close 1009).
MAX_CONTROL_SIZE = 65536
#: v2: the most a server's Roster may take (a room of 4096 avatars with a few asset URLs
#: each); every other control message, and everything a client sends, stays within
#: MAX_CONTROL_SIZE (the server's frame cap enforces it before any parsing).
MAX_ROSTER_SIZE = 1 << 20
#: Tokens and URLs are opaque strings, bounded so a hostile peer cannot make us store much.
MAX_STRING_LENGTH = 4096
#: The deepest nesting of arrays/objects accepted (a Roster is 4 deep); deeper: 4400.
MAX_CONTROL_DEPTH = 16
#: v4 Latency: a round trip is reported in whole milliseconds, at most a minute.
MAX_LATENCY_MS = 60000


def encode_control(msg: ControlMessage) -> str:
    """The JSON text of a control message (compact, keys in a fixed order)."""
    obj: dict[str, Any]
    if isinstance(msg, Hello):
        obj = {
            "type": "hello",
            "version": msg.version,
            "token": msg.token,
            "claims": [
                {"avatar_id": c.avatar_id, "owner_token": c.owner_token} for c in msg.claims
            ],
        }
    elif isinstance(msg, Roster):
        obj = {
            "type": "roster",
            "version": msg.version,
            "room": msg.room,
            "members": _members_json(msg.members, msg.version),
            "driven": list(msg.driven),
            "expression_library": msg.expression_library,
        }
    elif isinstance(msg, RosterUpdate):
        obj = {
            "type": "roster_update",
            "version": msg.version,
            "room": msg.room,
            "members": _members_json(msg.members, msg.version),
            "left": list(msg.left),
            "expression_library": msg.expression_library,
        }
    elif isinstance(msg, Latency):
        obj = {"type": "latency", "members": {str(s): ms for s, ms in msg.members}}
    elif isinstance(msg, ErrorMessage):
        obj = {"type": "error", "code": msg.code, "reason": msg.reason}
    else:
        raise LocalProtocolError(f"not a control message: {type(msg).__name__}")
    text = json.dumps(obj, separators=(",", ":"))
    try:
        decode_control(text)
    except RemoteProtocolError as exc:
        raise LocalProtocolError(f"cannot encode {type(msg).__name__}: {exc.message}") from exc
    return text


def _members_json(members: tuple[Member, ...], version: int) -> list[dict[str, Any]]:
    if version >= MANIFEST_VERSION:  # v5: the manifest's URL, not the whole asset map
        return [
            {
                "slot": m.slot,
                "avatar_id": m.avatar_id,
                "manifest": m.manifest or manifest_url(m.assets),
            }
            for m in members
        ]
    return [{"slot": m.slot, "avatar_id": m.avatar_id, "assets": dict(m.assets)} for m in members]


def decode_control(text: str | bytes, max_size: int = MAX_ROSTER_SIZE) -> ControlMessage:
    """The control message in one websocket text frame. ``max_size``: a server reading a
    client passes MAX_CONTROL_SIZE; anything but a Roster over MAX_CONTROL_SIZE is refused
    in any case."""
    size = len(text) if isinstance(text, bytes) else len(text.encode("utf-8", "replace"))
    if size > max_size:
        raise RemoteProtocolError(
            f"control message of {size} bytes exceeds {max_size}",
            code=CloseCode.MESSAGE_TOO_BIG,
        )
    try:
        obj = safejson.loads(text, max_depth=MAX_CONTROL_DEPTH)
    except ValueError as exc:  # also UnicodeDecodeError, safejson.JSONLimitError
        raise RemoteProtocolError(f"control message is not valid JSON: {exc}") from None
    if not isinstance(obj, dict):
        raise RemoteProtocolError("control message is not a JSON object")
    kind = obj.get("type")
    if kind not in ("roster", "roster_update") and size > MAX_CONTROL_SIZE:
        raise RemoteProtocolError(
            f"control message of {size} bytes exceeds {MAX_CONTROL_SIZE}",
            code=CloseCode.MESSAGE_TOO_BIG,
        )
    if kind == "hello":
        return _hello(_Obj(obj, "hello"))
    if kind == "roster":
        return _roster(_Obj(obj, "roster"))
    if kind == "roster_update":
        return _roster_update(_Obj(obj, "roster_update"))
    if kind == "latency":
        return _latency(_Obj(obj, "latency"))
    if kind == "error":
        o = _Obj(obj, "error")
        code = o.integer("code", 1000, 4999)
        return ErrorMessage(code, o.string("reason", 123))
    if kind is None:
        raise RemoteProtocolError("control message has no 'type'")
    raise RemoteProtocolError(f"unknown control message type {kind!r}")


class _Obj:
    """A JSON object being validated; ``where`` prefixes every error ("roster.members[2]")."""

    def __init__(self, obj: Any, where: str) -> None:
        if not isinstance(obj, dict):
            raise RemoteProtocolError(f"{where}: expected a JSON object")
        self.obj: dict[str, Any] = obj
        self.where = where

    def get(self, key: str) -> Any:
        if key not in self.obj:
            raise RemoteProtocolError(f"{self.where}: missing field {key!r}")
        return self.obj[key]

    def integer(self, key: str, lo: int, hi: int) -> int:
        v = self.get(key)
        if type(v) is not int or not lo <= v <= hi:
            raise RemoteProtocolError(
                f"{self.where}: field {key!r} must be an integer in {lo}..{hi}"
            )
        return v

    def string(self, key: str, limit: int = MAX_STRING_LENGTH, empty: bool = True) -> str:
        v = self.get(key)
        if not isinstance(v, str) or len(v) > limit or (not empty and not v):
            raise RemoteProtocolError(
                f"{self.where}: field {key!r} must be a string of at most {limit} characters"
                + ("" if empty else ", not empty")
            )
        return v

    def array(self, key: str, limit: int) -> list[Any]:
        v = self.get(key)
        if not isinstance(v, list) or len(v) > limit:
            raise RemoteProtocolError(
                f"{self.where}: field {key!r} must be a list of at most {limit} items"
            )
        return v

    def avatar_id(self, key: str) -> str:
        v = self.string(key, MAX_AVATAR_ID_LENGTH, empty=False)
        if not all("!" <= ch <= "~" for ch in v):
            raise RemoteProtocolError(f"{self.where}: field {key!r} must be printable ASCII")
        return v


def _hello(o: _Obj) -> Hello:
    claims = []
    for i, item in enumerate(o.array("claims", MAX_SLOTS)):
        c = _Obj(item, f"hello.claims[{i}]")
        claims.append(Claim(c.avatar_id("avatar_id"), c.string("owner_token")))
    return Hello(o.integer("version", 0, 0xFFFF), o.string("token"), tuple(claims))


def _members(o: _Obj, where: str) -> tuple[Member, ...]:
    members = []
    seen: set[int] = set()
    # the version is checked after the members (as before v5); here it only says which
    # form a member takes
    version = o.obj.get("version")
    manifests = type(version) is int and MANIFEST_VERSION <= version <= 0xFFFF
    for i, item in enumerate(o.array("members", MAX_SLOTS_V2)):
        m = _Obj(item, f"{where}.members[{i}]")
        slot = m.integer("slot", 0, MAX_SLOTS_V2 - 1)
        if slot in seen:
            raise RemoteProtocolError(f"{where}.members[{i}]: slot {slot} listed twice")
        seen.add(slot)
        if manifests:
            url = m.get("manifest")
            if not is_asset_url(url):
                raise RemoteProtocolError(
                    f"{where}.members[{i}]: field 'manifest' must be an /assets/<sha256> URL "
                    "(64 lower-case hex digits)"
                )
            members.append(Member(slot, m.avatar_id("avatar_id"), (), url))
            continue
        assets = m.get("assets")
        if not isinstance(assets, dict) or not all(
            isinstance(k, str) and isinstance(v, str) and len(v) <= MAX_STRING_LENGTH
            for k, v in assets.items()
        ):
            raise RemoteProtocolError(
                f"{where}.members[{i}]: field 'assets' must map names to URL strings"
            )
        members.append(Member(slot, m.avatar_id("avatar_id"), tuple(sorted(assets.items()))))
    return tuple(members)


def _roster(o: _Obj) -> Roster:
    members = _members(o, "roster")
    seen = {m.slot for m in members}
    driven = []
    for s in o.array("driven", MAX_SLOTS_V2):
        if type(s) is not int or s not in seen:
            raise RemoteProtocolError(f"roster: driven slot {s!r} is not a member's slot")
        driven.append(s)
    return Roster(
        o.integer("version", 0, 0xFFFF),
        o.string("room", 256),
        members,
        tuple(driven),
        o.string("expression_library", 256),
    )


def _roster_update(o: _Obj) -> RosterUpdate:
    members = _members(o, "roster_update")
    joined = {m.slot for m in members}
    left: list[int] = []
    for s in o.array("left", MAX_SLOTS_V2):
        if type(s) is not int or not 0 <= s < MAX_SLOTS_V2:
            raise RemoteProtocolError(f"roster_update: left slot {s!r} is not a slot")
        if left and s <= left[-1]:
            raise RemoteProtocolError(
                f"roster_update: left slots not ascending: {s} after {left[-1]}"
            )
        if s in joined:
            raise RemoteProtocolError(f"roster_update: left slot {s} is also in members")
        left.append(s)
    return RosterUpdate(
        o.integer("version", 0, 0xFFFF),
        o.string("room", 256),
        members,
        tuple(left),
        o.string("expression_library", 256),
    )


def _latency(o: _Obj) -> Latency:
    members = o.get("members")
    if not isinstance(members, dict) or len(members) > MAX_SLOTS_V2:
        raise RemoteProtocolError(
            f"latency: field 'members' must map at most {MAX_SLOTS_V2} slots to milliseconds"
        )
    out: list[tuple[int, int]] = []
    for key, ms in members.items():
        # a slot is written in decimal without sign or leading zero: one spelling per slot
        if not (key.isascii() and key.isdigit() and (key == "0" or key[0] != "0")):
            raise RemoteProtocolError(f"latency: member key {key!r} is not a slot number")
        slot = int(key)
        if slot >= MAX_SLOTS_V2:
            raise RemoteProtocolError(f"latency: member key {key!r} is not a slot number")
        if type(ms) is not int or not 0 <= ms <= MAX_LATENCY_MS:
            raise RemoteProtocolError(
                f"latency: members[{key!r}] must be an integer in 0..{MAX_LATENCY_MS}"
            )
        out.append((slot, ms))
    return Latency(tuple(sorted(out)))
