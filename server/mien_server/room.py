"""One room's state machine, with no I/O: who is in the room (members are connections,
seats are avatars in slots), the latest state of every avatar, the changes coalesced since
the last frame, and the per-member decisions that make "latest state wins" hold. The
realtime shell feeds it events (join, leave, update, resync) and calls ``flush`` when a
frame is due; ``flush`` encodes ONE RoomFrame that every up-to-date member receives as is.

State travels as field blocks (``mien_protocol.blocks``: the wire bytes of a mask and its
payload): an update is merged per field on the bytes and copied into the frame, never
decoded to floats and re-encoded. Each avatar's full state is kept as block parts; for
members speaking v3 the frame is encoded a second time with each entry written as a delta
against that state where it fits (SPEC.md 4.4), which every up-to-date member holds.

Invariants:
- ``view`` and ``_state`` are the room as of frame (epoch, seq): what a Snapshot
  carries, and the base every delta in the next frame is taken against. ``seats``,
  ``_joined``, ``_left`` and ``pending`` are what later frames change.
- A slot freed by a leave is not reused until that leave has been flushed, so a frame
  never carries a leave and a join for the same slot.
- Presence (joins, leaves) goes out together with a new Roster (for v3 members that hold
  the previous one: a RosterUpdate of just the joins and leaves), at most once per
  ``presence_interval`` (a burst of joins costs each member one Roster, not one per join)
  and, in big rooms, no more often than keeps Roster traffic under ROSTER_BYTES_PER_S;
  every member gets that Roster before the frame that carries the presence.
- Memory per member is O(its driven slots), its ``Phase`` and the Roster version it
  holds: a member that cannot take the current frame goes LIVE -> LAGGING and later gets
  one Snapshot (the newest state of each avatar), never a backlog of frames. Every phase
  change goes through ``Room.move`` (the table is ``TRANSITIONS``), which also keeps the
  count of members waiting for a Snapshot.
- A member speaking protocol v1 keeps the room within v1's slots (0..126, the slots whose
  bytes v1 and v2 share), so one encoding serves every v1 and v2 member; v3 members get
  a second one (the same frame with delta entries), made only while such a member is in.
- Rosters are encoded once per protocol version (the driven slots spliced in per member):
  v1-v4 list each member's assets, v5 its manifest URL (``Seat.manifest``, a function of
  the assets); a publication's RosterUpdate likewise once for v3/v4 and once for v5.
"""

from __future__ import annotations

from collections.abc import Hashable, Iterable, Mapping
from dataclasses import dataclass, field
from enum import Enum

from mien_protocol import blocks
from mien_protocol.codec import PROTOCOL_VERSION, encode_control
from mien_protocol.fields import MASK_ESCAPE
from mien_protocol.manifest import manifest_url
from mien_protocol.messages import (
    DELTA_VERSION,
    MANIFEST_VERSION,
    MAX_SLOTS_V2,
    MOUTH_VERSION,
    Fields,
    Join,
    Member,
    Roster,
    RosterUpdate,
)
from mien_protocol.sequence import next_seq

from .errors import NotDriven, PhaseError, RoomError, RoomFull
from .framing import Payload

V1_SLOTS = 127  # slots 0..126: the ones v1 and v2 write alike (SPEC.md 2)
# Every membership change sends every member the whole Roster, O(N) bytes to N members:
# presence is published no more often than keeps that under this many bytes a second.
ROSTER_BYTES_PER_S = 16e6


@dataclass(frozen=True, slots=True)
class Seat:
    """An avatar in a slot, with its content-addressed asset URLs for the Roster and (v5)
    the URL of their manifest (``new_seat`` fills it in)."""

    slot: int
    avatar_id: str
    assets: tuple[tuple[str, str], ...] = ()
    manifest: str = ""

    def member(self) -> Member:
        return Member(self.slot, self.avatar_id, self.assets, self.manifest)


def new_seat(slot: int, avatar_id: str, assets: tuple[tuple[str, str], ...]) -> Seat:
    """``avatar_id`` in ``slot`` with ``assets`` and their manifest's URL."""
    return Seat(slot, avatar_id, assets, manifest_url(assets))


class Phase(Enum):
    """Where a member stands with the room's frames."""

    JOINING = "joining"  # seated, no Snapshot yet: it has no base to apply frames to
    LIVE = "live"  # holds frame (epoch, seq): takes the next shared frame as is
    LAGGING = "lagging"  # its socket could not take a frame: skipped, gets a Snapshot
    RESYNCING = "resyncing"  # it asked for a Snapshot (it saw a gap): gets one next
    CLOSING = "closing"  # left, or displaced and being closed: gets nothing more

    @property
    def needs_snapshot(self) -> bool:
        return self in NEEDS_SNAPSHOT


NEEDS_SNAPSHOT = frozenset({Phase.JOINING, Phase.LAGGING, Phase.RESYNCING})
_LIVE = Phase.LIVE  # bound once: ``route`` compares it for every member of every frame
# The legal phase changes; anything else is a bug in the caller (PhaseError).
TRANSITIONS: dict[Phase, frozenset[Phase]] = {
    Phase.JOINING: frozenset({Phase.LIVE, Phase.CLOSING}),
    Phase.LIVE: frozenset({Phase.LAGGING, Phase.RESYNCING, Phase.CLOSING}),
    Phase.LAGGING: frozenset({Phase.LIVE, Phase.CLOSING}),
    Phase.RESYNCING: frozenset({Phase.LIVE, Phase.CLOSING}),
    Phase.CLOSING: frozenset(),
}


@dataclass(slots=True)
class MemberState:
    """What the room keeps per connection: bounded by the slots it drives."""

    driven: set[int] = field(default_factory=set)
    phase: Phase = Phase.JOINING  # changed only by Room.move
    roster_seen: int = -1  # roster version it last received
    version: int = PROTOCOL_VERSION  # the protocol version its Hello chose


@dataclass(frozen=True, slots=True)
class Flush:
    """One frame: its bytes for v1/v2 members (``frame``), for v3 members (``frame_v3``:
    delta entries where they fit; ``frame`` itself while no v3 member is in) and for v4
    members (``frame_v4``: with the mouth; ``frame_v3`` itself when the frame carries no
    v4 field, as the bytes are the same), each the same for every member of that
    version, and what went into it."""

    seq: int
    frame: bytes
    updates: int  # avatar entries in the frame
    joins: int
    leaves: int
    frame_v3: bytes = b""
    frame_v4: bytes = b""

    def frame_for(self, version: int) -> bytes:
        if version >= MOUTH_VERSION and self.frame_v4:
            return self.frame_v4
        return self.frame_v3 if version >= DELTA_VERSION and self.frame_v3 else self.frame


class Room:
    def __init__(
        self,
        room_id: str,
        epoch: int,
        *,
        library_version: str = "",
        max_members: int = 255,
        max_seats: int = MAX_SLOTS_V2,
        presence_interval: float = 0.0,
    ) -> None:
        self.id = room_id
        self.library_version = library_version
        self.max_members = max_members
        self.max_seats = min(max_seats, MAX_SLOTS_V2)
        self.presence_interval = presence_interval
        self.reset(epoch)

    def reset(self, epoch: int) -> None:
        """Empty the room (no member, no seat, no state) under ``epoch``, keeping its
        settings: a node that starts or stops owning the room (cluster) re-seats its
        own members in the same object, which its sessions hold."""
        self.epoch = epoch
        self.seq = 0  # seq of the last frame; a Snapshot before any frame says seq 0
        self.members: dict[Hashable, MemberState] = {}
        self.seats: dict[int, Seat] = {}  # live: includes pending joins, excludes leaves
        self.driver: dict[int, Hashable] = {}  # slot -> member driving it
        self.by_avatar: dict[str, int] = {}
        self.view: dict[int, str] = {}  # slot -> avatar id, as of frame seq
        self._state: dict[int, blocks.Parts] = {}  # slot -> full state parts, as of frame seq
        self.pending: dict[int, bytes] = {}  # slot -> block of fields changed since then
        self._joined: set[int] = set()
        self._left: set[int] = set()
        self.roster_version = 0
        self._published = 0  # roster version the members are being sent
        self._published_at = -1e18
        self.behind = 0  # members whose phase needs a Snapshot (kept by ``move``)
        self.v1_members = 0  # members speaking v1 (kept by ``join``/``leave``)
        self.v3_members = 0  # members that take delta frames (likewise)
        self.v5_members = 0  # members whose Rosters name manifests (likewise)
        self._snapshots: dict[bool, bytes] = {}  # v4 or not -> the Snapshot as of seq
        self._roster_base: dict[int, str] = {}  # protocol version -> roster, driven = []
        self._roster_bytes = 0  # size of the last Roster built
        # v3: the RosterUpdate of the last publication, for members holding a Roster at
        # least as new as the publication before it: (that version, JSON text for v3/v4
        # members, for v5 members; "" when no such member was in)
        self._update: tuple[int, str, str] | None = None
        self._reassets: set[int] = set()  # seated slots whose avatar's files changed

    # -- membership ----------------------------------------------------------------------

    def _free(self, n: int, v1: bool = False) -> list[int]:
        """``n`` free slots (fewer when there are not); ``v1``: within v1's slots."""
        limit = V1_SLOTS if v1 or self.v1_members else self.max_seats
        out: list[int] = []
        if n:
            for s in range(limit):
                if s not in self.seats and s not in self.view:
                    out.append(s)
                    if len(out) == n:
                        break
        return out

    def join(
        self,
        key: Hashable,
        avatars: Iterable[tuple[str, tuple[tuple[str, str], ...]]],
        version: int = PROTOCOL_VERSION,
        at: Mapping[str, int] | None = None,
    ) -> tuple[tuple[int, ...], list[Hashable]]:
        """Seat ``avatars`` ((avatar id, assets) pairs) for the new member ``key``; an
        avatar already seated is taken over (same slot, no presence change). Returns the
        member's driven slots and the members that lost an avatar to this one (the shell
        closes those). Raises RoomFull and changes nothing when the room has no room.
        ``at``: the slot each avatar held before (a cluster node re-seating its members
        under a new owner), used where still free."""
        wanted = list(dict(avatars).items())
        if key in self.members:
            raise RoomError("member joined twice")
        if len(self.members) >= self.max_members:
            raise RoomFull(f"room {self.id} has its {self.max_members} members")
        if version < 2 and any(s >= V1_SLOTS for s in (*self.seats, *self.view)):
            raise RoomFull(f"room {self.id} holds more avatars than protocol v1 can address")
        new = [a for a, _ in wanted if a not in self.by_avatar]
        v1 = version < 2
        chosen: dict[str, int] = {}
        if at:
            top = V1_SLOTS if v1 or self.v1_members else self.max_seats
            for a in new:
                s = at.get(a)
                if (
                    s is not None
                    and 0 <= s < top
                    and s not in self.seats
                    and s not in self.view
                    and s not in chosen.values()
                ):
                    chosen[a] = s
            taken = set(chosen.values())
            need = len(new) - len(chosen)
            free = [s for s in self._free(need + len(taken), v1) if s not in taken][:need]
            new = [a for a in new if a not in chosen]
        else:
            free = self._free(len(new), v1)
        if len(new) > len(free):
            limit = V1_SLOTS if self.v1_members or v1 else self.max_seats
            raise RoomFull(f"room {self.id} has no free slot (at most {limit} avatars)")
        member = MemberState(version=version)  # JOINING: needs its first Snapshot
        self.members[key] = member
        self.behind += 1
        self.v1_members += v1
        self.v3_members += version >= DELTA_VERSION
        self.v5_members += version >= MANIFEST_VERSION
        displaced: list[Hashable] = []
        free.reverse()
        for avatar_id, assets in wanted:
            slot = self.by_avatar.get(avatar_id)
            if slot is None:
                slot = chosen[avatar_id] if avatar_id in chosen else free.pop()
                self.by_avatar[avatar_id] = slot
                self._joined.add(slot)
            else:
                old = self.driver.get(slot)
                if old is not None and old != key:
                    was = self.members[old]
                    was.driven.discard(slot)
                    if was.phase is not Phase.CLOSING:  # the shell closes it: no more frames
                        self.move(was, Phase.CLOSING)
                        displaced.append(old)
            self.seats[slot] = new_seat(slot, avatar_id, assets)
            self.driver[slot] = key
            member.driven.add(slot)
        self._roster_changed()
        return tuple(sorted(member.driven)), displaced

    def leave(self, key: Hashable) -> None:
        """``key`` is gone: its avatars leave in a later frame."""
        member = self.members.pop(key, None)
        if member is None:
            return
        if member.phase is not Phase.CLOSING:
            self.move(member, Phase.CLOSING)
        self.v1_members -= member.version < 2
        self.v3_members -= member.version >= DELTA_VERSION
        self.v5_members -= member.version >= MANIFEST_VERSION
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
            free = self._free(1)
            if not free:
                return None
            slot = free[0]
            self.by_avatar[avatar_id] = slot
            self._joined.add(slot)
        self.seats[slot] = new_seat(slot, avatar_id, assets)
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
        return self._merge(slot, blocks.block_of(fields))

    def reassets(self, avatar_id: str, assets: tuple[tuple[str, str], ...]) -> bool:
        """The seated avatar's files changed (its owner saved a new UV set): the next
        Roster carries its new asset URLs, and v3's roster_update names it in ``members``
        at its own slot (a rejoined slot, SPEC.md 6) so clients load its files again; the
        frames' presence is untouched. False when the avatar is not here or unchanged."""
        slot = self.by_avatar.get(avatar_id)
        seat = None if slot is None else self.seats.get(slot)
        if slot is None or seat is None or seat.assets == assets:
            return False
        self.seats[slot] = new_seat(slot, avatar_id, assets)
        self._reassets.add(slot)
        self._roster_changed()
        return True

    def _roster_changed(self) -> None:
        self.roster_version += 1
        self._roster_base.clear()

    # -- state -----------------------------------------------------------------------------

    def update(self, key: Hashable, slot: int, fields: Fields) -> bool:
        """``update_block`` for decoded fields."""
        return self.update_block(key, slot, blocks.block_of(fields))

    def update_block(self, key: Hashable, slot: int, block: bytes) -> bool:
        """Apply a member's StateUpdate (its field block) to the next frame: latest value
        wins per field. Returns True when it coalesced with an earlier update not yet sent.
        Raises NotDriven (and applies nothing) when ``key`` does not drive ``slot``."""
        if self.driver.get(slot) != key:
            raise NotDriven(f"slot {slot} is not driven by this connection")
        return self._merge(slot, block)

    def _merge(self, slot: int, block: bytes) -> bool:
        pending = self.pending
        old = pending.get(slot)
        if old is None:
            pending[slot] = block
            return False
        pending[slot] = blocks.merge(old, block)
        return True

    def state_of(self, slot: int) -> Fields:
        """The full state of ``slot`` as of the last frame (DEFAULT_FIELDS if none)."""
        return blocks.fields_of(self.state_block(slot))

    def state_block(self, slot: int) -> bytes:
        """The full state of ``slot`` as of the last frame, as a block."""
        state = self._state.get(slot)
        return blocks.DEFAULT_BLOCK if state is None else blocks.join(state)

    def has_work(self) -> bool:
        """Anything for the next frame: changes to send, members waiting to catch up, or
        a Roster change not yet published (a changed avatar's new asset URLs wait for
        ``presence_due`` as joins do, even in a room where no one drives anything)."""
        return bool(
            self.pending
            or self._joined
            or self._left
            or self.behind
            or self.roster_version != self._published
        )

    def presence_due(self, now: float | None) -> bool:
        """Whether a frame flushed at ``now`` would publish a new Roster and presence."""
        if self.roster_version == self._published:
            return False
        if now is None:
            return True
        # full Rosters to v1/v2 members, the joins' and leaves' share to v3 members
        per_seat = self._roster_bytes / max(1, len(self.seats))
        changes = len(self._joined) + len(self._left)
        cost = (
            self._roster_bytes * (len(self.members) - self.v3_members)
            + (per_seat * changes + 100) * self.v3_members
        ) / ROSTER_BYTES_PER_S
        return now - self._published_at >= max(self.presence_interval, cost)

    def flush(self, now: float | None = None) -> Flush | None:
        """Encode the next frame from what changed since the last one (None: nothing to
        send) and advance ``view``/state/``seq`` to it. Presence (and a new Roster) is
        published when due at ``now`` (always when ``now`` is None); until then updates
        for avatars not yet announced wait."""
        publish = self.presence_due(now)
        pending = self.pending
        if publish:
            before = self._published
            self._published = self.roster_version
            self._published_at = now if now is not None else 0.0
            joins = [Join(s, self.seats[s].avatar_id) for s in sorted(self._joined)]
            leaves = sorted(self._left)
            self._update = None
            changed = sorted(s for s in self._reassets if s in self.seats and s not in self._joined)
            self._reassets.clear()
            if self.v3_members:  # only they take updates; the others get whole Rosters
                members = tuple(
                    self.seats[s].member() for s in sorted([*(j.slot for j in joins), *changed])
                )

                def text(version: int, n: int) -> str:  # "" when no member would take it
                    if not n:
                        return ""
                    msg = RosterUpdate(
                        version, self.id, members, tuple(leaves), self.library_version
                    )
                    return encode_control(msg)

                self._update = (
                    before,
                    text(DELTA_VERSION, self.v3_members - self.v5_members),  # v3 and v4
                    text(MANIFEST_VERSION, self.v5_members),
                )
            ready = sorted(pending.items())
            pending.clear()
            for s in leaves:
                del self.view[s]
                self._state.pop(s, None)
            for j in joins:
                self.view[j.slot] = j.avatar_id
            self._joined.clear()
            self._left.clear()
            section = blocks.presence_section(joins, leaves) if joins or leaves else b""
        else:
            if not pending:
                return None
            joins, leaves, section = [], [], b""
            if self._joined:
                view = self.view
                ready = sorted((s, b) for s, b in pending.items() if s in view)
                for s, _ in ready:
                    del pending[s]
                if not ready:
                    return None
            else:
                ready = sorted(pending.items())
                pending.clear()
        if not ready and not section:
            return None
        seq = next_seq(self.seq)
        # v1/v2 bytes (encode_*_blocks leaves out the fields older versions lack)
        frame = blocks.encode_room_frame_blocks(self.epoch, seq, ready, section, 2)
        states = self._state
        default = blocks.DEFAULT_PARTS
        overlay, delta_block = blocks.overlay, blocks.delta_block
        # v3 entries: each block as a delta against the state before it, where it fits;
        # v4 entries likewise with the fields only v4 has (rare: then a frame of its own)
        entries: list[tuple[int, bytes]] | None = [] if self.v3_members else None
        v4: list[tuple[int, bytes]] | None = None
        if entries is not None and any(b[0] == MASK_ESCAPE for _, b in ready):
            v4 = []
        for s, b in ready:
            state = states.get(s)
            if state is None:
                state = states[s] = list(default)
            if entries is not None:
                if v4 is not None:
                    d4 = delta_block(state, b)
                    v4.append((s, b if d4 is None else d4))
                    b3 = blocks.for_version(b, DELTA_VERSION)
                    if b3 is not None:
                        d = delta_block(state, b3)
                        entries.append((s, b3 if d is None else d))
                else:
                    d = delta_block(state, b)
                    entries.append((s, b if d is None else d))
            overlay(state, b)
        frame_v3 = frame_v4 = b""
        if entries is not None:
            frame_v3 = blocks.encode_room_frame_blocks(
                self.epoch, seq, entries, section, DELTA_VERSION
            )
        if v4 is not None:
            frame_v4 = blocks.encode_room_frame_blocks(self.epoch, seq, v4, section, MOUTH_VERSION)
        self.seq = seq
        self._snapshots.clear()
        return Flush(seq, frame, len(ready), len(joins), len(leaves), frame_v3, frame_v4)

    def snapshot(self, version: int = PROTOCOL_VERSION) -> bytes:
        """The room as of frame (epoch, seq) for a member of protocol ``version``,
        encoded once per frame (v4, and once for older members) and shared."""
        v4 = version >= MOUTH_VERSION
        snap = self._snapshots.get(v4)
        if snap is None:
            gen = MOUTH_VERSION if v4 else DELTA_VERSION
            default = blocks.join_for(blocks.DEFAULT_PARTS, gen)
            entries = []
            states = self._state
            for s in sorted(states):
                b = blocks.join_for(states[s], gen)
                if b is not None and b != default:
                    entries.append((s, b))
            members = [Join(s, a) for s, a in sorted(self.view.items())]
            snap = self._snapshots[v4] = blocks.encode_snapshot_blocks(
                self.epoch, self.seq, members, entries, MOUTH_VERSION if v4 else DELTA_VERSION
            )
        return snap

    def roster(self, key: Hashable) -> str:
        """The Roster for member ``key`` (members' assets, its driven slots), as JSON."""
        return self.roster_for(self.members[key])

    def roster_for(self, member: MemberState) -> str:
        """``roster``: one encoding per roster version, the member's driven slots spliced in."""
        base = self._roster_base.get(member.version)
        if base is None:
            members = tuple(s.member() for _, s in sorted(self.seats.items()))
            msg = Roster(member.version, self.id, members, (), self.library_version)
            base = self._roster_base[member.version] = encode_control(msg)
            self._roster_bytes = len(base)
        if not member.driven:
            return base
        driven = ",".join(str(s) for s in sorted(member.driven))
        # JSON strings cannot hold an unescaped quote, so this key occurs exactly once
        return base.replace('"driven":[]', f'"driven":[{driven}]', 1)

    def roster_parts(self, member: MemberState, payload: Payload) -> tuple[str, str] | None:
        """When ``payload`` is ``roster_for(member)`` with its driven slots spliced in: the
        shared base (``"driven":[]``) and the slots as written; else None. A cluster owner
        sends the base once per message and each member's slots beside it, so a burst of
        joins costs one Roster through Redis, not one per joiner (cluster.py)."""
        if not isinstance(payload, str) or not member.driven:
            return None
        base = self._roster_base.get(member.version)
        if base is None or payload is base:
            return None
        driven = ",".join(str(s) for s in sorted(member.driven))
        if len(payload) != len(base) + len(driven) or not payload.startswith(base[:16]):
            return None
        return base, driven

    # -- delivery: latest state wins -------------------------------------------------------

    def move(self, member: MemberState, to: Phase) -> None:
        """The one way a member's phase changes: refuses (PhaseError) what ``TRANSITIONS``
        does not allow, and keeps ``behind``, the count of members needing a Snapshot."""
        was = member.phase
        if to not in TRANSITIONS[was]:
            raise PhaseError(f"a member cannot go from {was.name} to {to.name}")
        member.phase = to
        self.behind += to.needs_snapshot - was.needs_snapshot

    def current_roster(self) -> int:
        """The Roster version a LIVE member must hold to take the next frame as is."""
        return max(self._published, 0)

    def route(
        self, member: MemberState, flush: Flush | None, writable: bool
    ) -> list[Payload] | None:
        """The delivery decision for one member, made here for both paths (a flush's pass
        over the members and a single member's catch-up). None: it takes ``flush``'s
        shared frame as is (the caller writes it pre-framed); else the payloads to write
        now: a Roster (if membership changed) and a Snapshot when its phase needs one;
        nothing when its socket cannot take more (a LIVE member goes LAGGING) or it is
        closing."""
        phase = member.phase
        if phase is _LIVE and writable and member.roster_seen >= self._published:
            return None if flush is not None else []  # the common case, tested first
        if not writable:
            if flush is not None and phase is _LIVE:
                self.move(member, Phase.LAGGING)
            return []
        if phase is Phase.CLOSING:
            return []
        out: list[Payload] = []
        if member.roster_seen < self._published or member.roster_seen < 0:
            update = self._update
            text = ""
            if (
                member.version >= DELTA_VERSION
                and update is not None
                and 0 <= update[0] <= member.roster_seen
            ):
                text = update[2] if member.version >= MANIFEST_VERSION else update[1]
            if text:
                member.roster_seen = self._published
                out.append(text)  # it holds the Roster this update follows
            else:
                member.roster_seen = self.roster_version
                out.append(self.roster_for(member))
        if phase.needs_snapshot:
            self.move(member, Phase.LIVE)
            out.append(self.snapshot(member.version))
        elif flush is not None:
            out.append(flush.frame_for(member.version))
        return out

    def deliver(self, key: Hashable, flush: Flush | None, writable: bool) -> list[Payload]:
        """What to write to member ``key`` now (``route``, with the shared frame spelt
        out): the frame when it is LIVE, a Roster and a Snapshot when it needs them,
        nothing when its socket cannot take more (it then gets a Snapshot later)."""
        member = self.members[key]
        out = self.route(member, flush, writable)
        if out is None:
            assert flush is not None
            return [flush.frame_for(member.version)]
        return out

    def new_epoch(self, epoch: int) -> None:
        """Go on under ``epoch`` (a cluster owner that starts a new ownership): frames of
        the old epoch stop, and every member gets a Snapshot of the new one."""
        self.epoch = epoch
        self._snapshots.clear()
        for member in self.members.values():
            if member.phase is Phase.LIVE:
                self.move(member, Phase.RESYNCING)

    def resync(self, key: Hashable) -> None:
        """Member ``key`` asked for a Snapshot (it saw a gap): it gets one on delivery."""
        member = self.members[key]
        if member.phase is Phase.LIVE:
            self.move(member, Phase.RESYNCING)
