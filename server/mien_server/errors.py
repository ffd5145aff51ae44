"""Typed errors of the REST side. Each carries the HTTP status and a short machine ``code``;
the app turns every one (and every face-engine error, and every request-validation error)
into ``{"error": {"code": ..., "message": ...}}`` with a 4xx status, so a client always
gets a reason and nothing half-done is stored.

    ApiError                    (status, code)
    ├── BadRequest              400  a request that cannot be understood
    ├── Unauthorized            401  a credential is needed and missing
    ├── Forbidden               403  the credential given does not allow this
    ├── NotFound                404  no such avatar, room, asset
    ├── Conflict                409  a name that already exists
    ├── ContentTooLarge         413  a body over the upload cap
    └── Unprocessable           422  well-formed but invalid (pupils, UV set, image size)
"""

from __future__ import annotations

from typing import ClassVar


class ApiError(Exception):
    status: ClassVar[int] = 400
    code: str = "bad_request"

    def __init__(self, message: str, *, code: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        if code is not None:
            self.code = code


class BadRequest(ApiError):
    status = 400
    code = "bad_request"


class Unauthorized(ApiError):
    status = 401
    code = "unauthorized"


class Forbidden(ApiError):
    status = 403
    code = "forbidden"


class NotFound(ApiError):
    status = 404
    code = "not_found"


class Conflict(ApiError):
    status = 409
    code = "conflict"


class ContentTooLarge(ApiError):
    status = 413
    code = "too_large"


class Unprocessable(ApiError):
    status = 422
    code = "invalid"


# Status -> the code used when a plain Starlette/FastAPI HTTPException carries no code.
STATUS_CODES: dict[int, str] = {
    400: "bad_request",
    401: "unauthorized",
    403: "forbidden",
    404: "not_found",
    405: "method_not_allowed",
    409: "conflict",
    413: "too_large",
    415: "unsupported_media_type",
    422: "invalid",
}
