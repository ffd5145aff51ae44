"""The protocol's errors, split by blame, and the websocket close codes they carry: every
``ProtocolError`` has a ``code`` (a ``CloseCode``) so the websocket shell can close with
exactly the code and reason the SPEC names, without inspecting the message text.

    ProtocolError                  base; .code: CloseCode, .message: str
    ├── RemoteProtocolError        the peer sent bytes or text we cannot accept
    │                              (default code 4400 PROTOCOL_ERROR)
    └── LocalProtocolError         we were asked to encode something invalid: a bug on
                                   our side (default code 1011 INTERNAL_ERROR)
"""

from __future__ import annotations

from enum import IntEnum


class CloseCode(IntEnum):
    """Websocket close codes mien uses (SPEC.md, "Close codes"); ``reason`` is the default
    close reason (ASCII, well under the 123-byte limit of a close frame)."""

    NORMAL = 1000
    GOING_AWAY = 1001
    POLICY_VIOLATION = 1008
    MESSAGE_TOO_BIG = 1009
    INTERNAL_ERROR = 1011
    SERVICE_RESTART = 1012
    TRY_AGAIN_LATER = 1013
    BAD_TOKEN = 4001
    TOKEN_EXPIRED = 4002
    ROOM_FULL = 4003
    UNKNOWN_ROOM = 4004
    UNKNOWN_AVATAR = 4005
    SLOW_CONSUMER = 4007
    RATE_LIMITED = 4008
    AVATAR_DELETED = 4404
    PROTOCOL_ERROR = 4400
    VERSION_UNSUPPORTED = 4426

    @property
    def reason(self) -> str:
        return _REASONS[self]


_REASONS: dict[CloseCode, str] = {
    CloseCode.NORMAL: "bye",
    CloseCode.GOING_AWAY: "server shutting down",
    CloseCode.POLICY_VIOLATION: "policy violation",
    CloseCode.MESSAGE_TOO_BIG: "message too big",
    CloseCode.INTERNAL_ERROR: "internal error",
    CloseCode.SERVICE_RESTART: "service restarting, reconnect",
    CloseCode.TRY_AGAIN_LATER: "try again later",
    CloseCode.BAD_TOKEN: "bad token",
    CloseCode.TOKEN_EXPIRED: "token expired",
    CloseCode.ROOM_FULL: "room full",
    CloseCode.UNKNOWN_ROOM: "unknown room",
    CloseCode.UNKNOWN_AVATAR: "unknown avatar",
    CloseCode.SLOW_CONSUMER: "too slow, reconnect",
    CloseCode.RATE_LIMITED: "rate limited",
    CloseCode.AVATAR_DELETED: "avatar deleted",
    CloseCode.PROTOCOL_ERROR: "protocol error",
    CloseCode.VERSION_UNSUPPORTED: "protocol version unsupported",
}


class ProtocolError(Exception):
    """Base of every protocol error; ``code`` is the close code to send (or log)."""

    default_code: CloseCode = CloseCode.PROTOCOL_ERROR

    def __init__(self, message: str, code: CloseCode | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.code: CloseCode = self.default_code if code is None else code

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.message!r}, code={self.code.value})"


class RemoteProtocolError(ProtocolError):
    """The peer sent something we cannot accept: malformed, truncated or out of range."""

    default_code = CloseCode.PROTOCOL_ERROR


class LocalProtocolError(ProtocolError):
    """We were asked to encode a message that has no valid encoding."""

    default_code = CloseCode.INTERNAL_ERROR
