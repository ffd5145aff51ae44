"""One room's state machine, with no I/O: who is in the room (members are connections,
seats are avatars in slots), the latest state of every avatar, the changes coalesced since
the last frame, and the per-member decisions that make "latest state wins" hold. The
realtime shell feeds it events (join, leave, update, resync) and calls ``flush`` once per
tick; ``flush`` encodes ONE RoomFrame that every up-to-date member receives as is.

Invariants:
- ``view`` and ``state`` are the room as of frame (epoch, seq): what a Snapshot carries.
  ``seats``, ``_joined``, ``_left`` and ``pending`` are what the next frame will change.
- A slot freed by a leave is not reused until that leave has been flushed, so a frame
  never carries a leave and a join for the same slot.
- Memory per member is O(its driven slots) plus two flags: a member that cannot take the
  current frame is marked ``behind`` and later gets one Snapshot (the newest state of each
  avatar), never a backlog of frames.
"""

from __future__ import annotations

from collections.abc import Hashable, Iterable
from dataclasses import dataclass, field

from mien_protocol.codec import PROTOCOL_VERSION, encode, encode_control, encode_room_frame
from mien_protocol.errors import CloseCode
from mien_protocol.messages import (
    DEFAULT_FIELDS,
    MAX_SLOTS,
    AvatarEntry,
    Fields,
    Join,
    Member,
    Roster,
    Snapshot,
)
from mien_protocol.sequence import next_seq

Payload = bytes | str  # a binary message, or a JSON control message (text frame)


class RoomError(Exception):
    """A refused room operation; ``code`` is the close code the connection gets."""

    code: CloseCode = CloseCode.POLICY_VIOLATION

    def __init__(self, message: str, code: CloseCode | None = None) -> None:
        super().__init__(message)
        self.message = message
        if code is not None:
            self.code = code


class RoomFull(RoomError):
    code = CloseCode.ROOM_FULL


class NotDriven(RoomError):
    """A StateUpdate for a slot this member does not drive (close 1008, nothing applied)."""

    code = CloseCode.POLICY_VIOLATION


@dataclass(frozen=True, slots=True)
class Seat:
    """An avatar in a slot, with its content-addressed asset URLs for the Roster."""

    slot: int
    avatar_id: str
    assets: tuple[tuple[str, str], ...] = ()


@dataclass(slots=True)
class MemberState:
    """What the room keeps per connection: bounded by the slots it drives."""

    driven: set[int] = field(default_factory=set)
    behind: bool = True  # True until its first Snapshot: it has no base to apply frames to
    roster_seen: int = -1  # roster version it last received


@dataclass(frozen=True, slots=True)
class Flush:
    """One tick's frame: its bytes (the same for every member) and what went into it."""

    seq: int
    frame: bytes
    updates: int  # avatar entries in the frame
    joins: int
    leaves: int


class Room:
    def __init__(
        self,
        room_id: str,
        epoch: int,
        *,
        library_version: str = "",
        max_members: int = 255,
        max_seats: int = MAX_SLOTS,
    ) -> None:
        self.id = room_id
        self.epoch = epoch
        self.seq = 0  # seq of the last frame; a Snapshot before any frame says seq 0
        self.library_version = library_version
        self.max_members = max_members
        self.max_seats = min(max_seats, MAX_SLOTS)
        self.members: dict[Hashable, MemberState] = {}
        self.seats: dict[int, Seat] = {}  # live: includes pending joins, excludes leaves
        self.driver: dict[int, Hashable] = {}  # slot -> member driving it
        self.by_avatar: dict[str, int] = {}
        self.view: dict[int, str] = {}  # slot -> avatar id, as of frame seq
        self.state: dict[int, Fields] = {}  # slot -> full state, as of frame seq
        self.pending: dict[int, Fields] = {}  # slot -> fields changed since frame seq
        self._joined: set[int] = set()
        self._left: set[int] = set()
        self.roster_version = 0
        self.behind = 0  # members marked behind (they need a Snapshot)
        self._snapshot: bytes | None = None
        self._rosters: dict[tuple[int, ...], str] = {}

    # -- membership ----------------------------------------------------------------------

    def join(
        self, key: Hashable, avatars: Iterable[tuple[str, tuple[tuple[str, str], ...]]]
    ) -> tuple[tuple[int, ...], list[Hashable]]:
        """Seat ``avatars`` ((avatar id, assets) pairs) for the new member ``key``; an
        avatar already seated is taken over (same slot, no presence change). Returns the
        member's driven slots and the members that lost an avatar to this one (the shell
        closes those). Raises RoomFull and changes nothing when the room has no room."""
        wanted = list(dict(avatars).items())
        if key in self.members:
            raise RoomError("member joined twice")
        if len(self.members) >= self.max_members:
            raise RoomFull(f"room {self.id} has its {self.max_members} members")
        new = [a for a, _ in wanted if a not in self.by_avatar]
        free = [s for s in range(self.max_seats) if s not in self.seats and s not in self.view]
        if len(new) > len(free):
            raise RoomFull(f"room {self.id} has no free slot (at most {self.max_seats} avatars)")
        member = MemberState()
        self.members[key] = member
        self.behind += 1
        displaced: list[Hashable] = []
        free.reverse()
        for avatar_id, assets in wanted:
            slot = self.by_avatar.get(avatar_id)
            if slot is None:
                slot = free.pop()
                self.by_avatar[avatar_id] = slot
                self._joined.add(slot)
            else:
                old = self.driver.get(slot)
                if old is not None and old != key:
                    self.members[old].driven.discard(slot)
                    displaced.append(old)
            self.seats[slot] = Seat(slot, avatar_id, assets)
            self.driver[slot] = key
            member.driven.add(slot)
        self._roster_changed()
        return tuple(sorted(member.driven)), displaced

    def leave(self, key: Hashable) -> None:
        """``key`` is gone: its avatars leave in the next frame."""
        member = self.members.pop(key, None)
        if member is None:
            return
        if member.behind:
            self.behind -= 1
        for slot in member.driven:
            self._unseat(slot)
        if member.driven:
            self._roster_changed()

    def _unseat(self, slot: int) -> None:
        seat = self.seats.pop(slot)
        self.driver.pop(slot, None)
        del self.by_avatar[seat.avatar_id]
        self.pending.pop(slot, None)
        if slot in self._joined:
            self._joined.discard(slot)  # never announced: nothing to take back
        else:
            self._left.add(slot)

    # -- avatars driven on other nodes (see backplane) --------------------------------------

    def seat_remote(self, avatar_id: str, assets: tuple[tuple[str, str], ...]) -> int | None:
        """Seat an avatar whose driver is on another node; None when no slot is free."""
        slot = self.by_avatar.get(avatar_id)
        if slot is None:
            free = [s for s in range(self.max_seats) if s not in self.seats and s not in self.view]
            if not free:
                return None
            slot = free[0]
            self.by_avatar[avatar_id] = slot
            self._joined.add(slot)
        self.seats[slot] = Seat(slot, avatar_id, assets)
        self._roster_changed()
        return slot

    def unseat_remote(self, avatar_id: str) -> None:
        slot = self.by_avatar.get(avatar_id)
        if slot is not None and slot not in self.driver:
            self._unseat(slot)
            self._roster_changed()

    def update_remote(self, avatar_id: str, fields: Fields) -> bool:
        """A state change relayed from another node (its owner was checked there)."""
        slot = self.by_avatar.get(avatar_id)
        if slot is None or slot in self.driver:
            return False
        old = self.pending.get(slot)
        self.pending[slot] = fields if old is None else old.merge(fields)
        return old is not None

    def _roster_changed(self) -> None:
        self.roster_version += 1
        self._rosters.clear()

    # -- state -----------------------------------------------------------------------------

    def update(self, key: Hashable, slot: int, fields: Fields) -> bool:
        """Apply a member's StateUpdate to the next frame: latest value wins per field.
        Returns True when it coalesced with an earlier update of the same tick. Raises
        NotDriven (and applies nothing) when ``key`` does not drive ``slot``."""
        if self.driver.get(slot) != key:
            raise NotDriven(f"slot {slot} is not driven by this connection")
        old = self.pending.get(slot)
        if old is None:
            self.pending[slot] = fields
            return False
        self.pending[slot] = old.merge(fields)
        return True

    def has_work(self) -> bool:
        """Anything for the next tick: changes to send, or members waiting to catch up."""
        return bool(self.pending or self._joined or self._left or self.behind)

    def flush(self) -> Flush | None:
        """Encode the next frame from what changed since the last one (None: nothing did)
        and advance ``view``/``state``/``seq`` to it."""
        if not (self.pending or self._joined or self._left):
            return None
        seq = next_seq(self.seq)
        joins = [Join(s, self.seats[s].avatar_id) for s in sorted(self._joined)]
        leaves = sorted(self._left)
        updates = [AvatarEntry(s, f) for s, f in sorted(self.pending.items()) if not f.is_empty()]
        frame = encode_room_frame(self.epoch, seq, updates, joins, leaves)
        for s in leaves:
            del self.view[s]
            self.state.pop(s, None)
        for j in joins:
            self.view[j.slot] = j.avatar_id
        for e in updates:
            self.state[e.slot] = self.state.get(e.slot, DEFAULT_FIELDS).merge(e.fields)
        self.seq = seq
        self.pending.clear()
        self._joined.clear()
        self._left.clear()
        self._snapshot = None
        return Flush(seq, frame, len(updates), len(joins), len(leaves))

    def snapshot(self) -> bytes:
        """The room as of frame (epoch, seq), encoded once per frame and shared."""
        if self._snapshot is None:
            entries = tuple(
                AvatarEntry(s, f) for s, f in sorted(self.state.items()) if f != DEFAULT_FIELDS
            )
            members = tuple(Join(s, a) for s, a in sorted(self.view.items()))
            self._snapshot = encode(Snapshot(self.epoch, self.seq, entries, members))
        return self._snapshot

    def roster(self, key: Hashable) -> str:
        """The Roster for member ``key`` (members' assets, its driven slots), as JSON."""
        driven = tuple(sorted(self.members[key].driven))
        text = self._rosters.get(driven)
        if text is None:
            members = tuple(
                Member(s.slot, s.avatar_id, s.assets) for _, s in sorted(self.seats.items())
            )
            msg = Roster(PROTOCOL_VERSION, self.id, members, driven, self.library_version)
            text = self._rosters[driven] = encode_control(msg)
        return text

    # -- delivery: latest state wins -------------------------------------------------------

    def deliver(self, key: Hashable, flush: Flush | None, writable: bool) -> list[Payload]:
        """What to write to member ``key`` now: the shared frame when it is up to date; a
        Roster (if membership changed) and a Snapshot when it was behind; nothing when its
        socket cannot take more (then it is marked behind and will get a Snapshot)."""
        member = self.members[key]
        if not writable:
            if flush is not None and not member.behind:
                member.behind = True
                self.behind += 1
            return []
        out: list[Payload] = []
        if member.roster_seen != self.roster_version:
            member.roster_seen = self.roster_version
            out.append(self.roster(key))
        if member.behind:
            member.behind = False
            self.behind -= 1
            out.append(self.snapshot())
        elif flush is not None:
            out.append(flush.frame)
        return out

    def resync(self, key: Hashable) -> None:
        """Member ``key`` asked for a Snapshot (it saw a gap): it gets one on delivery."""
        member = self.members[key]
        if not member.behind:
            member.behind = True
            self.behind += 1
