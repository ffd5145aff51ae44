"""The server's one error tree. Every refusal the server makes is a ``MienError``
carrying what it maps to on both sides: the HTTP status and machine ``code`` a REST
client gets (``create_app`` turns any of them into ``{"error": {"code", "message"}}``),
and the websocket close code (``refusal`` turns any of them, and the protocol's
``ProtocolError``, into the ``Refusal`` the websocket shell closes with: an error
message, then a close frame with the same code and reason). Nothing half-done is kept.

    MienError                   HTTP  close code            raised by
    ├── ApiError                 400  1008 POLICY_VIOLATION REST routers
    │   ├── BadRequest           400                        a request that cannot be understood
    │   ├── Unauthorized         401                        a credential needed and missing
    │   ├── Forbidden            403                        the credential does not allow this
    │   ├── NotFound             404                        no such avatar, room, asset
    │   ├── Conflict             409                        a name that already exists
    │   ├── Gone                 410                        a stored record that cannot be read
    │   ├── ContentTooLarge      413                        a body over the upload cap
    │   │   └── BodyTooLarge     413                        ... found while streaming it (app)
    │   └── Unprocessable        422                        well-formed but invalid
    ├── TokenError               401  4001 BAD_TOKEN        auth.verify (expired: 4002)
    ├── LimitExceeded            429  1013 TRY_AGAIN_LATER  limits.ConnectionCounter
    ├── RoomError                409  1008 POLICY_VIOLATION room.Room
    │   ├── RoomFull             409  4003 ROOM_FULL
    │   ├── NotDriven            403  1008 POLICY_VIOLATION a StateUpdate for another's slot
    │   └── PhaseError           500  1011 INTERNAL_ERROR   an illegal member phase change
    ├── FrameError               400  4400 PROTOCOL_ERROR   framing.parse
    └── Refusal                  400  (its own)             realtime: close with this code;
                                                            ``deny_status``: refuse the
                                                            handshake with that HTTP status

The layers below have their own roots and are converted at the same two points: the
protocol's ``ProtocolError`` (it carries its close code) by ``refusal``, the face
engine's ``FaceError`` (422, or 409 for a duplicate) by the app's handler.
"""

from __future__ import annotations

from typing import ClassVar

from starlette.exceptions import HTTPException as StarletteHTTPException

from mien_protocol.errors import CloseCode, ProtocolError

CLOSE_REASON_BYTES = 120  # a close frame's reason fits in 123 bytes (RFC 6455 5.5.1)


class MienError(Exception):
    """A refused request or message: ``message`` says why, ``code`` is the REST
    machine code, ``http_status`` and ``close_code`` what it maps to."""

    http_status: ClassVar[int] = 400
    code: str = "bad_request"
    close_code: CloseCode = CloseCode.POLICY_VIOLATION

    def __init__(self, message: str, *, code: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        if code is not None:
            self.code = code


# -- REST -------------------------------------------------------------------------------


class ApiError(MienError):
    """A refused REST request."""


class BadRequest(ApiError):
    http_status = 400
    code = "bad_request"


class Unauthorized(ApiError):
    http_status = 401
    code = "unauthorized"


class Forbidden(ApiError):
    http_status = 403
    code = "forbidden"


class NotFound(ApiError):
    http_status = 404
    code = "not_found"


class Conflict(ApiError):
    http_status = 409
    code = "conflict"


class Gone(ApiError):
    """A stored record that can no longer be served (written by an older server that did
    not check it); its owner may still delete it."""

    http_status = 410
    code = "unreadable"


class ContentTooLarge(ApiError):
    http_status = 413
    code = "too_large"


class BodyTooLarge(ContentTooLarge, StarletteHTTPException):
    """Raised from inside ``receive`` when a streamed body passes the cap. It is also an
    HTTPException because FastAPI lets only those out of body parsing untouched (any
    other error becomes a 400 'error parsing the body')."""

    def __init__(self, limit: int) -> None:
        message = f"the request body is over the {limit}-byte upload cap"
        ContentTooLarge.__init__(self, message)
        self.status_code = self.http_status
        self.detail = message
        self.headers = None


class Unprocessable(ApiError):
    http_status = 422
    code = "invalid"


# -- realtime ---------------------------------------------------------------------------


class TokenError(MienError):
    """A token that is malformed, forged (``bad_token``) or past its expiry (``expired``)."""

    http_status = 401

    def __init__(self, message: str, code: str = "bad_token") -> None:
        super().__init__(message, code=code)
        self.close_code = CloseCode.TOKEN_EXPIRED if code == "expired" else CloseCode.BAD_TOKEN


class LimitExceeded(MienError):
    """A connection refused by a counter; ``what`` names the limit ("address", "node")."""

    http_status = 429
    code = "too_many_connections"
    close_code = CloseCode.TRY_AGAIN_LATER

    def __init__(self, what: str, limit: int) -> None:
        super().__init__(f"too many connections ({what} limit {limit})")
        self.what = what
        self.limit = limit


class RoomError(MienError):
    """A refused room operation; ``close_code`` is what the connection gets."""

    http_status = 409
    code = "room"


class RoomFull(RoomError):
    code = "room_full"
    close_code = CloseCode.ROOM_FULL


class NotDriven(RoomError):
    """A StateUpdate for a slot this member does not drive (close 1008, nothing applied)."""

    http_status = 403
    code = "not_driven"


class PhaseError(RoomError):
    """A member phase change ``room.TRANSITIONS`` does not allow: a bug in the server."""

    http_status = 500
    code = "internal"
    close_code = CloseCode.INTERNAL_ERROR


class FrameError(MienError):
    """A websocket frame RFC 6455 does not allow, or over the frame cap (framing.parse)."""

    http_status = 400
    code = "bad_frame"
    close_code = CloseCode.PROTOCOL_ERROR


class Refusal(MienError):
    """Close the websocket with ``close_code`` and ``reason``; with ``deny_status``,
    refuse the handshake (before accept) with that HTTP status instead."""

    http_status = 400
    code = "refused"

    def __init__(self, code: CloseCode, reason: str | None = None, deny_status: int = 0) -> None:
        self.reason = (reason or code.reason)[:CLOSE_REASON_BYTES]
        super().__init__(self.reason)
        self.close_code = code
        self.deny_status = deny_status

    def __str__(self) -> str:
        return f"{int(self.close_code)} {self.reason}"


def refusal(exc: MienError | ProtocolError) -> Refusal:
    """The one conversion of an error to the websocket close it causes."""
    if isinstance(exc, Refusal):
        return exc
    if isinstance(exc, ProtocolError):
        return Refusal(exc.code, exc.message)
    return Refusal(exc.close_code, exc.message)


# Status -> the code used when a plain Starlette/FastAPI HTTPException carries no code.
STATUS_CODES: dict[int, str] = {
    400: "bad_request",
    401: "unauthorized",
    403: "forbidden",
    404: "not_found",
    405: "method_not_allowed",
    409: "conflict",
    410: "gone",
    413: "too_large",
    415: "unsupported_media_type",
    422: "invalid",
}
