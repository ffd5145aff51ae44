"""The protocol's messages as frozen, slotted dataclasses: the binary state messages
(``StateUpdate``, ``RoomFrame``, ``Snapshot`` and their small companions) and the JSON
control messages (``Hello``, ``Roster``, ``ErrorMessage``). They hold plain values only:
quantisation lives in ``quant``, bytes in ``codec`` and text in ``control``."""

from __future__ import annotations

from dataclasses import dataclass, fields
from operator import attrgetter

from .fields import CODEC, NAMES
from .fields import DEFAULT_GAZE_SPEED as DEFAULT_GAZE_SPEED  # re-exported: its home is the table

_values = attrgetter(*NAMES)  # a Fields' values in table order

#: Highest expression id (ids are u8); 0..7 are the built-in expressions.
MAX_EXPRESSION_ID = 255
#: Slots are 0..MAX_SLOTS-1 in protocol v1 (a u8 slot; 7 bits in an entry's slot byte).
MAX_SLOTS = 128
#: Slots are 0..MAX_SLOTS_V2-1 in protocol v2 and v3 (varint slots; SPEC.md 2).
MAX_SLOTS_V2 = 4096
#: The protocol version that adds delta entries to RoomFrames (SPEC.md 4.4).
DELTA_VERSION = 3
#: The protocol version that adds the mouth field and escaped field masks (SPEC.md 4.1).
MOUTH_VERSION = 4
#: The protocol version whose Roster members name an asset manifest instead of carrying
#: their asset map (SPEC.md 6); its binary messages are v4's.
MANIFEST_VERSION = 5
#: The newest version, the one clients speak by default.
LATEST_VERSION = PROTOCOL_VERSION = 5


def max_slots(version: int) -> int:
    """How many slots (avatars) a room may hold in protocol ``version``."""
    return MAX_SLOTS if version < 2 else MAX_SLOTS_V2


#: Avatar ids are 1..64 printable ASCII characters (0x21..0x7E).
MAX_AVATAR_ID_LENGTH = 64

NEUTRAL, MELANCHOLY, SURPRISE, FEAR, HAPPY, DISGUST, ANGER, CUNNING = range(8)
BUILTIN_EXPRESSIONS: dict[int, str] = {
    NEUTRAL: "neutral",
    MELANCHOLY: "melancholy",
    SURPRISE: "surprise",
    FEAR: "fear",
    HAPPY: "happy",
    DISGUST: "disgust",
    ANGER: "anger",
    CUNNING: "cunning",
}


@dataclass(frozen=True, slots=True)
class Fields:
    """An avatar's target state, or the part of it that changed; ``None`` = not present.

    ``expressions`` replaces the whole weight vector: ids not listed weigh 0, and ``()``
    sets every weight to 0. ``eyes`` is (left, right) closure, 0 open .. 1 closed;
    ``gaze`` is (x, y) in -1..1; ``gaze_speed`` is per second; ``head`` is (yaw, pitch,
    roll) in degrees; ``wrinkle`` is 0..1; ``mouth`` (v4) is 0 shut .. 1 open.
    """

    expressions: tuple[tuple[int, float], ...] | None = None
    eyes: tuple[float, float] | None = None
    gaze: tuple[float, float] | None = None
    gaze_speed: float | None = None
    head: tuple[float, float, float] | None = None
    wrinkle: float | None = None
    mouth: float | None = None

    def merge(self, newer: Fields) -> Fields:
        """This state overlaid with ``newer``: per field, the latest present value wins."""
        return Fields(*(
            old if new is None else new
            for old, new in zip(_values(self), _values(newer), strict=True)
        ))  # fmt: skip

    def is_empty(self) -> bool:
        """True when no field is present (such an entry is not worth sending)."""
        return all(getattr(self, f.name) is None for f in fields(self))

    def is_full(self) -> bool:
        """True when every field is present (what a snapshot entry should hold)."""
        return all(getattr(self, f.name) is not None for f in fields(self))


#: The state of an avatar that never sent anything (each field's default in the field
#: table: no weights, eyes open, gaze centred, 12 /s, head level, no wrinkle, mouth shut);
#: ``DEFAULT_FIELDS.merge(x)`` is full.
DEFAULT_FIELDS = Fields(*CODEC.defaults)


@dataclass(frozen=True, slots=True)
class Delta:
    """v3 RoomFrame entries (SPEC.md 4.4): fields as steps of their wire codes against the
    state the receiver holds; ``None`` = not present. ``expressions`` are the steps of the
    receiver's current one or two weights (ascending ids; the ids stay), ``eyes`` the
    (left, right) eyelid codes 0..15 themselves, every other value a step in -8..7 of the
    field's code (``quant.apply_delta`` turns base + delta into fields)."""

    expressions: tuple[int, ...] | None = None
    eyes: tuple[int, int] | None = None
    gaze: tuple[int, int] | None = None
    gaze_speed: int | None = None
    head: tuple[int, int, int] | None = None
    wrinkle: int | None = None
    mouth: int | None = None  # v4: the mouth code 0..15 itself, like the eyelids


# -- binary messages ---------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class AvatarEntry:
    """One avatar's (changed) fields inside a RoomFrame or Snapshot, addressed by slot; in
    a v3 RoomFrame the fields may come as a ``Delta``."""

    slot: int
    fields: Fields | Delta


@dataclass(frozen=True, slots=True)
class Join:
    """Presence: ``avatar_id`` now occupies ``slot`` (asset URLs come from the Roster)."""

    slot: int
    avatar_id: str


@dataclass(frozen=True, slots=True)
class StateUpdate:
    """Client -> server: new target fields for an avatar this connection drives."""

    slot: int
    fields: Fields


@dataclass(frozen=True, slots=True)
class SnapshotRequest:
    """Client -> server: I saw a gap (or an epoch change); send me a Snapshot."""


@dataclass(frozen=True, slots=True)
class Ping:
    """Either direction: answer with a Pong carrying the same nonce (u32)."""

    nonce: int


@dataclass(frozen=True, slots=True)
class Pong:
    """The answer to a Ping."""

    nonce: int


@dataclass(frozen=True, slots=True)
class RoomFrame:
    """Server -> client, once per room per tick: what changed during that tick.

    A receiver applies ``leaves``, then ``joins``, then ``updates``. ``seq`` counts frames
    modulo 2**16 within ``epoch`` (see ``sequence``); a receiver that sees anything but
    the next seq of the same epoch sends a SnapshotRequest.
    """

    epoch: int
    seq: int
    updates: tuple[AvatarEntry, ...] = ()
    joins: tuple[Join, ...] = ()
    leaves: tuple[int, ...] = ()


@dataclass(frozen=True, slots=True)
class Snapshot:
    """Server -> client: the whole room as of frame (epoch, seq); the next frame is seq+1.

    ``members`` maps every occupied slot to its avatar; ``entries`` hold each member's full
    state (a member without an entry has ``DEFAULT_FIELDS``).
    """

    epoch: int
    seq: int
    entries: tuple[AvatarEntry, ...] = ()
    members: tuple[Join, ...] = ()


# -- JSON control messages ---------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Claim:
    """In a Hello: the client asks to drive ``avatar_id``, proving it with its owner token."""

    avatar_id: str
    owner_token: str


@dataclass(frozen=True, slots=True)
class Hello:
    """Client -> server, the first message: protocol version, room join token, claims."""

    version: int
    token: str
    claims: tuple[Claim, ...] = ()


@dataclass(frozen=True, slots=True)
class Member:
    """In a Roster: who holds a slot, and the content-addressed URLs of its assets
    (``assets`` is sorted (name, url) pairs, e.g. ("texture.png", "/assets/<sha256>")).

    v5 carries ``manifest`` on the wire instead of ``assets``: the URL of the asset map's
    manifest (``mien_protocol.manifest``). A decoded v5 member has ``assets`` empty until
    a client fills it in from the fetched manifest; encoding a v5 message writes
    ``manifest``, or the URL that ``assets`` give when it is empty."""

    slot: int
    avatar_id: str
    assets: tuple[tuple[str, str], ...] = ()
    manifest: str = ""


@dataclass(frozen=True, slots=True)
class Roster:
    """Server -> client after Hello and whenever membership changes: the room's members,
    the slots this connection drives, and the expression library's version."""

    version: int
    room: str
    members: tuple[Member, ...]
    driven: tuple[int, ...] = ()
    expression_library: str = ""


@dataclass(frozen=True, slots=True)
class RosterUpdate:
    """v3, server -> client: what changed since the previous Roster or RosterUpdate this
    connection received — ``members`` joined (with their assets), ``left`` slots gone.
    ``driven`` never changes after the first Roster, so it is not repeated."""

    version: int
    room: str
    members: tuple[Member, ...] = ()
    left: tuple[int, ...] = ()
    expression_library: str = ""


@dataclass(frozen=True, slots=True)
class ErrorMessage:
    """Server -> client: an error, usually just before closing with the same ``code``."""

    code: int
    reason: str


@dataclass(frozen=True, slots=True)
class Latency:
    """v4, server -> client, at most every 2 s: per driven slot, the driving connection's
    round trip to its server in milliseconds (smoothed; in a cluster, every node's drivers,
    each to its own node) — all of them
    in a receiver's first report, then the slots that moved. ``members`` is sorted
    (slot, ms) pairs."""

    members: tuple[tuple[int, int], ...] = ()


BinaryMessage = StateUpdate | SnapshotRequest | Ping | Pong | RoomFrame | Snapshot
ControlMessage = Hello | Roster | RosterUpdate | ErrorMessage | Latency
Message = BinaryMessage | ControlMessage
