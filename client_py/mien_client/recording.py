"""The recording file format (docs/RECORDING.md): what a room member received, message
by message, with the time it arrived. The messages are kept in their wire form (RoomFrame
and Snapshot bytes), with each avatar's asset hashes once, so a recording costs little
more than the stream itself and replays or renders exactly as it was seen.

    file    = magic record* ; magic = b"MIENREC" 0x01 (format version 1)
    record  = kind u8, dt varint (ms since the previous record), length varint,
              payload (length bytes), crc u32 LE (CRC-32 of kind..payload)
    kinds   = 1 HEADER (JSON, first) · 2 ROOM (JSON: room id, expression library)
              · 3 SNAPSHOT · 4 FRAME (wire bytes) · 5 END (JSON, last)
              · 6 AVATAR (u8 n, avatar id, u8 files, per file: u8 n, name, sha256 32 bytes)

An AVATAR record is written the first time a Roster names an avatar (or when its assets
change), not every Roster: a Roster repeats every member, and its hashes as hex JSON. A
v5 Roster names each member's manifest instead; the record holds the map it resolves to
(``RecordingWriter.manifests``), so a recording reads the same whatever the protocol.

``RecordingWriter`` appends and flushes as it goes (a crash leaves a readable prefix);
``read_recording`` checks everything and raises ``RecordingError`` saying where the file
is cut short or damaged; with ``salvage=True`` it returns the intact prefix instead."""

from __future__ import annotations

import json
import time
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import IntEnum
from pathlib import Path
from typing import Any, BinaryIO

from mien_client.errors import ClientError, RecordingError
from mien_client.rest import asset_hash
from mien_protocol import safejson
from mien_protocol.codec import decode, decode_control
from mien_protocol.errors import ProtocolError
from mien_protocol.messages import RoomFrame, Roster, RosterUpdate, Snapshot

MAGIC = b"MIENREC\x01"
FORMAT = "mien-recording"
VERSION = 1
MAX_RECORD = 1 << 20  # no message the server sends comes near this
JSON_DEPTH = 16  # the HEADER and ROOM records are flat objects


class Kind(IntEnum):
    HEADER = 1
    ROOM = 2
    SNAPSHOT = 3
    FRAME = 4
    END = 5
    AVATAR = 6


def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        b = n & 0x7F
        n >>= 7
        if n:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


@dataclass(frozen=True, slots=True)
class Entry:
    """One message: ``t`` seconds after the header, and the decoded message."""

    t: float
    message: RoomFrame | Snapshot


@dataclass
class Recording:
    """A read recording: ``header`` (JSON), ``entries`` in time order, ``duration`` (s),
    ``complete`` (False for a salvaged prefix), ``size`` in bytes, ``avatars`` avatar id
    -> {file name: asset URL}, ``room`` the latest ROOM record."""

    header: dict[str, Any]
    entries: list[Entry] = field(default_factory=list)
    avatars: dict[str, dict[str, str]] = field(default_factory=dict)
    room: dict[str, Any] = field(default_factory=dict)
    duration: float = 0.0
    complete: bool = True
    size: int = 0

    @property
    def frames(self) -> int:
        return sum(isinstance(e.message, RoomFrame) for e in self.entries)

    def asset_urls(self) -> dict[str, dict[str, str]]:
        """avatar id -> {file name: asset URL}, from the AVATAR records."""
        return {a: dict(files) for a, files in self.avatars.items()}

    def avatar_ids(self) -> list[str]:
        """Every avatar present at some point, in order of first appearance."""
        seen: dict[str, None] = {}
        for e in self.entries:
            if isinstance(e.message, Snapshot):
                for j in e.message.members:
                    seen.setdefault(j.avatar_id)
            elif isinstance(e.message, RoomFrame):
                for j in e.message.joins:
                    seen.setdefault(j.avatar_id)
        return list(seen)

    def max_members(self) -> int:
        """The most avatars present at once (the grid a video needs)."""
        members: dict[int, str] = {}
        most = 0
        for e in self.entries:
            m = e.message
            if isinstance(m, Snapshot):
                members = {j.slot: j.avatar_id for j in m.members}
            elif isinstance(m, RoomFrame):
                for s in m.leaves:
                    members.pop(s, None)
                for j in m.joins:
                    members[j.slot] = j.avatar_id
            most = max(most, len(members))
        return most


def encode_avatar(avatar_id: str, assets: dict[str, str]) -> bytes:
    """An AVATAR record's payload: the avatar id and its files' SHA-256 digests."""
    out = bytearray()
    aid = avatar_id.encode()
    out += bytes((len(aid),)) + aid
    items = sorted(assets.items())
    out.append(len(items))
    for name, url in items:
        n = name.encode()[:255]
        out += bytes((len(n),)) + n + bytes.fromhex(asset_hash(url))
    return bytes(out)


def decode_avatar(payload: bytes) -> tuple[str, dict[str, str]]:
    cur = _Cursor(payload)
    try:
        aid = cur.need(cur.need(1, "id length")[0], "avatar id").decode()
        files = {}
        for _ in range(cur.need(1, "file count")[0]):
            name = cur.need(cur.need(1, "name length")[0], "file name").decode()
            files[name] = "/assets/" + cur.need(32, "digest").hex()
    except (EOFError, UnicodeDecodeError) as e:
        raise ValueError(f"a malformed AVATAR record ({e})") from None
    if cur.pos != len(payload):
        raise ValueError("an AVATAR record with trailing bytes")
    return aid, files


class RecordingWriter:
    """Writes a recording as messages arrive; ``close()`` adds the END record."""

    def __init__(self, path: Path, header: dict[str, Any], *, flush_every: float = 1.0) -> None:
        self.path = Path(path)
        self.f: BinaryIO = open(self.path, "wb")  # noqa: SIM115 (closed in close())
        self.t0 = time.monotonic()
        self.started = time.time()
        self.last_ms = 0
        self.records = 0
        self.flush_every = flush_every
        self._flushed = self.t0
        self._avatars: dict[str, bytes] = {}
        self._room = b""
        # v5 Rosters name manifests: their resolved maps (the recorder shares its
        # RoomClient's ``manifests``), for AVATAR records that hold the map as before
        self.manifests: Mapping[str, Mapping[str, str]] = {}
        self.f.write(MAGIC)
        head = {"format": FORMAT, "version": VERSION, "started": self.started, **header}
        self._record(Kind.HEADER, json.dumps(head, separators=(",", ":")).encode(), self.t0)

    def _record(self, kind: Kind, payload: bytes, t: float) -> None:
        ms = max(self.last_ms, round((t - self.t0) * 1000))
        body = bytes((kind,)) + _varint(ms - self.last_ms) + _varint(len(payload)) + payload
        self.f.write(body + zlib.crc32(body).to_bytes(4, "little"))
        self.last_ms = ms
        self.records += 1
        if t - self._flushed >= self.flush_every:
            self.f.flush()
            self._flushed = t

    def message(self, raw: bytes | str, t: float | None = None) -> bool:
        """Record a received message if it is one a recording keeps (RoomFrame,
        Snapshot, the Roster and roster updates as ROOM and AVATAR records); returns
        whether it was kept."""
        t = time.monotonic() if t is None else t
        if isinstance(raw, str):
            if '"roster' not in raw:
                return False
            try:
                roster = decode_control(raw)
            except ProtocolError:
                return False
            if not isinstance(roster, Roster | RosterUpdate):
                return False
            room = json.dumps(
                {"room": roster.room, "expression_library": roster.expression_library},
                separators=(",", ":"),
            ).encode()
            if room != self._room:
                self._room = room
                self._record(Kind.ROOM, room, t)
            for m in roster.members:
                assets = dict(m.assets)
                if m.manifest:
                    resolved = self.manifests.get(m.manifest)
                    if resolved is None:  # not fetched: nothing to keep
                        continue
                    assets = dict(resolved)
                try:
                    payload = encode_avatar(m.avatar_id, assets)
                except ClientError:  # not content-addressed: nothing to keep
                    continue
                if self._avatars.get(m.avatar_id) != payload:
                    self._avatars[m.avatar_id] = payload
                    self._record(Kind.AVATAR, payload, t)
            return True
        if not raw:
            return False
        if raw[0] & 0x80:
            self._record(Kind.FRAME, bytes(raw), t)
        elif raw[0] == 0x01:
            self._record(Kind.SNAPSHOT, bytes(raw), t)
        else:
            return False
        return True

    def close(self) -> None:
        if self.f.closed:
            return
        now = time.monotonic()
        end = {"records": self.records, "duration_ms": round((now - self.t0) * 1000)}
        self._record(Kind.END, json.dumps(end).encode(), now)
        self.f.close()


class _Cursor:
    def __init__(self, data: bytes) -> None:
        self.data = data
        self.pos = 0

    def need(self, n: int, what: str) -> bytes:
        if self.pos + n > len(self.data):
            raise EOFError(what)
        out = self.data[self.pos : self.pos + n]
        self.pos += n
        return out

    def varint(self, what: str) -> int:
        n = shift = 0
        while True:
            b = self.need(1, what)[0]
            n |= (b & 0x7F) << shift
            if not b & 0x80:
                return n
            shift += 7
            if shift > 35:
                raise ValueError(f"{what} is not a valid varint")


def read_recording(path: Path, *, salvage: bool = False) -> Recording:
    """Read and check a whole recording (see the module doc)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise RecordingError(f"cannot read {path}: {e.strerror}") from None
    if not data.startswith(MAGIC):
        if MAGIC.startswith(data[:7]) and data[:7] == MAGIC[:7]:
            raise RecordingError(
                f"{path} is a mien recording of format {data[7:8]!r}; this reads 1"
            )
        raise RecordingError(f"{path} is not a mien recording (no {MAGIC[:7].decode()} header)")
    cur = _Cursor(data)
    cur.pos = len(MAGIC)
    rec = Recording(header={}, size=len(data))
    ms = 0
    index = 0
    ended = False
    while cur.pos < len(data) and not ended:
        start = cur.pos
        try:
            kind_b = cur.need(1, "kind")[0]
            ms += cur.varint("time")
            n = cur.varint("length")
            if n > MAX_RECORD:
                raise ValueError(f"length {n} is over {MAX_RECORD}")
            payload = cur.need(n, "payload")
            crc = int.from_bytes(cur.need(4, "checksum"), "little")
        except EOFError:
            return _cut(rec, path, index, start, salvage, "is cut short (the file is truncated)")
        except ValueError as e:
            return _cut(rec, path, index, start, salvage, f"is damaged ({e})")
        if zlib.crc32(data[start : cur.pos - 4]) != crc:
            return _cut(
                rec, path, index, start, salvage, "fails its checksum (the file is corrupt)"
            )
        try:
            kind = Kind(kind_b)
        except ValueError:
            return _cut(rec, path, index, start, salvage, f"has unknown kind {kind_b}")
        if (index == 0) != (kind is Kind.HEADER):
            return _cut(
                rec, path, index, start, salvage, "is out of place (the header comes first, once)"
            )
        t = ms / 1000
        try:
            if kind is Kind.HEADER:
                head = safejson.loads(payload, max_depth=JSON_DEPTH)
                if not isinstance(head, dict) or head.get("format") != FORMAT:
                    raise ValueError("the header is not a mien-recording header")
                if head.get("version") != VERSION:
                    raise ValueError(f"format version {head.get('version')!r} (this reads 1)")
                rec.header = head
            elif kind is Kind.END:
                ended = True
            elif kind is Kind.ROOM:
                room = safejson.loads(payload, max_depth=JSON_DEPTH)
                if not isinstance(room, dict):
                    raise ValueError("a ROOM record that is not a JSON object")
                rec.room = room
            elif kind is Kind.AVATAR:
                avatar, files = decode_avatar(payload)
                rec.avatars[avatar] = files
            else:
                bmsg = decode(payload)
                want = RoomFrame if kind is Kind.FRAME else Snapshot
                if not isinstance(bmsg, want):
                    raise ValueError(f"a {kind.name} record holding a {type(bmsg).__name__}")
                rec.entries.append(Entry(t, bmsg))
        except (ValueError, ProtocolError) as e:
            why = e.message if isinstance(e, ProtocolError) else str(e)
            return _cut(rec, path, index, start, salvage, f"cannot be decoded: {why}")
        rec.duration = t
        index += 1
    if not ended:
        return _cut(
            rec,
            path,
            index,
            cur.pos,
            salvage,
            "is missing: no END record (the file is truncated, or the recorder did not finish)",
        )
    if cur.pos != len(data):
        raise RecordingError(f"{path}: {len(data) - cur.pos} byte(s) after the END record")
    return rec


def _cut(rec: Recording, path: Path, index: int, pos: int, salvage: bool, why: str) -> Recording:
    if salvage and rec.header:
        rec.complete = False
        return rec
    hint = "" if not rec.header else f"; --salvage keeps the {index} records before it"
    raise RecordingError(f"{path}: record {index} at byte {pos} {why}{hint}")


def avatar_seconds(rec: Recording) -> float:
    """The sum over time of the avatars present (an avatar-minute is 60 of these)."""
    total = 0.0
    members: set[int] = set()
    last = 0.0
    for e in rec.entries:
        total += len(members) * (e.t - last)
        last = e.t
        m = e.message
        if isinstance(m, Snapshot):
            members = {j.slot for j in m.members}
        elif isinstance(m, RoomFrame):
            members.difference_update(m.leaves)
            members.update(j.slot for j in m.joins)
    return total + len(members) * (rec.duration - last)


def summary(rec: Recording) -> str:
    """One line: size, length, avatars, bytes per avatar-minute."""
    av = avatar_seconds(rec)
    per = f", {rec.size / (av / 60):.0f} B per avatar-minute" if av > 0 else ""
    return (
        f"{rec.size} bytes, {rec.duration:.1f} s, {len(rec.avatar_ids())} avatar(s), "
        f"{rec.frames} frames{per}"
    )
