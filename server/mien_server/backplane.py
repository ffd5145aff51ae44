"""Fan-out of room events between server nodes. A room may have members on several
nodes; each node runs its own tick for its own members, and the backplane carries what
the other nodes need: avatars joining and leaving, and their state changes, addressed by
avatar id (slots are per node). ``InProcessBackplane`` is the embedded default (nodes in
one process, usually just one); a Redis pub/sub backplane implements the same interface.

Handlers run synchronously inside ``publish`` and must not block; a node never receives
its own events."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from mien_protocol.messages import Fields


@dataclass(frozen=True, slots=True)
class AvatarJoined:
    avatar_id: str
    assets: tuple[tuple[str, str], ...] = ()


@dataclass(frozen=True, slots=True)
class AvatarLeft:
    avatar_id: str


@dataclass(frozen=True, slots=True)
class AvatarState:
    avatar_id: str
    fields: Fields


Event = AvatarJoined | AvatarLeft | AvatarState
Handler = Callable[[Event], None]


class Backplane(Protocol):
    def publish(self, node: str, room: str, event: Event) -> None:
        """Deliver ``event`` to every other node subscribed to ``room``."""

    def subscribe(self, node: str, room: str, handler: Handler) -> Callable[[], None]:
        """Call ``handler`` for other nodes' events in ``room``; returns the unsubscribe."""

    def has_peers(self, node: str, room: str) -> bool:
        """Whether another node takes ``room``'s events (when not, the hot path skips
        building them)."""


class InProcessBackplane:
    """Nodes in one process: ``publish`` calls the other nodes' handlers directly."""

    def __init__(self) -> None:
        self._rooms: dict[str, dict[str, Handler]] = {}

    def publish(self, node: str, room: str, event: Event) -> None:
        subs = self._rooms.get(room)
        if not subs or (len(subs) == 1 and node in subs):
            return  # the common single-node case: nobody else to tell
        for other, handler in list(subs.items()):
            if other != node:
                handler(event)

    def has_peers(self, node: str, room: str) -> bool:
        subs = self._rooms.get(room)
        return subs is not None and (len(subs) > 1 or node not in subs)

    def subscribe(self, node: str, room: str, handler: Handler) -> Callable[[], None]:
        subs = self._rooms.setdefault(room, {})
        subs[node] = handler

        def unsubscribe() -> None:
            if subs.get(node) is handler:
                del subs[node]
            if not subs and self._rooms.get(room) is subs:
                del self._rooms[room]

        return unsubscribe
