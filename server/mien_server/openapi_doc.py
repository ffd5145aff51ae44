"""The published OpenAPI document, made to say exactly what this server accepts: FastAPI's
document, then

- security as configured: ``X-API-Key`` only when ``MIEN_API_KEY`` is set; a route's
  credentials all required (one requirement object), except the real alternatives: the
  join token route's room key or an invite in the body, an expression's owner token or
  the operator's key;
- multipart file fields are plain binary parts (never ``null``), a bundle has at least
  one file, and photo fields name their media types (PNG, JPEG);
- a pair of integers is ``items`` with min/maxItems 2, not ``prefixItems``;
- the expression cues are the library's own names (``propertyNames``), amounts -2..2;
- OpenAPI links from what creates to what it unlocks (avatar -> get, UV set, images,
  delete with its owner token; room -> get, invites, join tokens, revocation with its
  room key), so a stateful contract checker reaches the owner-only routes with real
  credentials (bench/schemathesis_run.py).

Built once per app, on first request of /openapi.json."""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI

from mien_face.expressions import default_library
from mien_server.settings import Settings

PHOTO_TYPES = "image/png, image/jpeg"
PHOTO_FIELDS = {"photo", "eyes_closed", "mouth_open", "pupil_mask", "hole_mask", "wrinkles", "file"}
CUE_RANGE = 2.0

_AVATAR = "/api/avatars/{avatar_id}"
_ROOM = "/api/rooms/{room_id}"
# (source path, method, status) -> {link name: (target path, method, parameters)}
LINKS: dict[tuple[str, str, str], dict[str, tuple[str, str, dict[str, str]]]] = {}
_owner = {"path.avatar_id": "$response.body#/id"}
_owned = {**_owner, "header.Authorization": "Bearer {$response.body#/owner_token}"}
_avatar_links = {
    "GetAvatar": (_AVATAR, "get", _owner),
    "GetUvset": (f"{_AVATAR}/uvset", "get", _owner),
    "PutUvset": (f"{_AVATAR}/uvset", "put", _owned),
    "PutImage": (f"{_AVATAR}/images/{{image}}", "put", _owned),
    "DeleteAvatar": (_AVATAR, "delete", _owned),
}
LINKS[("/api/avatars", "post", "201")] = _avatar_links
LINKS[("/api/avatars/bundle", "post", "201")] = _avatar_links
_room = {"path.room_id": "$response.body#/id"}
_keyed = {**_room, "header.X-Room-Key": "$response.body#/room_key"}
LINKS[("/api/rooms", "post", "201")] = {
    "GetRoom": (_ROOM, "get", _room),
    "CreateInvite": (f"{_ROOM}/invites", "post", _keyed),
    "CreateJoinToken": (f"{_ROOM}/tokens", "post", _keyed),
    "RevokeRoomTokens": (f"{_ROOM}/tokens", "delete", _keyed),
}


def _operation_ids(doc: dict[str, Any]) -> dict[tuple[str, str], str]:
    return {
        (path, method): op["operationId"]
        for path, item in doc["paths"].items()
        for method, op in item.items()
        if isinstance(op, dict) and "operationId" in op
    }


def _security(doc: dict[str, Any], settings: Settings) -> None:
    schemes = doc.get("components", {}).get("securitySchemes", {})
    for item in doc["paths"].values():
        for op in item.values():
            if not isinstance(op, dict) or "security" not in op:
                continue
            reqs = op["security"]
            if not settings.api_key:
                reqs = [r for r in reqs if "ApiKey" not in r]
            if reqs:
                # FastAPI lists each Security dependency as its own requirement, which
                # OpenAPI reads as "any one of"; a route needs all of them (POST
                # /api/expressions with MIEN_API_KEY: the key and an owner token)
                op["security"] = [{k: v for r in reqs for k, v in r.items()}]
            else:
                del op["security"]
    if not settings.api_key:
        schemes.pop("ApiKey", None)
    # The real alternatives. POST /api/rooms/{room_id}/tokens: the room key, or an
    # invite in the body.
    tokens = doc["paths"].get(f"{_ROOM}/tokens", {}).get("post")
    if tokens is not None and "security" in tokens:
        tokens["security"] = [*tokens["security"], {}]
    # DELETE /api/expressions/{name}: its avatar's owner token, or the operator's key.
    expression = doc["paths"].get("/api/expressions/{name}", {}).get("delete")
    if expression is not None and "security" in expression and settings.api_key:
        expression["security"] = [*expression["security"], {"ApiKey": []}]


def _body_schema(doc: dict[str, Any], op: dict[str, Any], media: str) -> dict[str, Any] | None:
    """The body's schema object itself (a component resolved), to edit in place."""
    content = op.get("requestBody", {}).get("content", {}).get(media)
    if content is None:
        return None
    schema: dict[str, Any] = content.get("schema", {})
    ref = schema.get("$ref")
    if ref:
        schema = doc["components"]["schemas"][ref.rsplit("/", 1)[-1]]
    return schema


def _multipart(doc: dict[str, Any]) -> None:
    for item in doc["paths"].values():
        for op in item.values():
            if not isinstance(op, dict):
                continue
            schema = _body_schema(doc, op, "multipart/form-data")
            if schema is None:
                continue
            encoding: dict[str, Any] = {}
            for name, prop in schema.get("properties", {}).items():
                if _binary(prop):
                    # an optional file is left out, never sent as null or text
                    prop.pop("anyOf", None)
                    prop.update({"type": "string", "format": "binary"})
                if prop.get("type") == "array" and _binary(prop.get("items", {})):
                    prop["items"] = {"type": "string", "format": "binary"}
                    prop["minItems"] = 1
                if name in PHOTO_FIELDS and _binary(prop):
                    encoding[name] = {"contentType": PHOTO_TYPES}
            if encoding:
                op["requestBody"]["content"]["multipart/form-data"]["encoding"] = encoding


def _binary(prop: dict[str, Any]) -> bool:
    if prop.get("format") == "binary" or prop.get("contentMediaType"):
        return True
    return any(_binary(p) for p in prop.get("anyOf", []) if isinstance(p, dict))


def _cues(doc: dict[str, Any]) -> None:
    schema = doc.get("components", {}).get("schemas", {}).get("ExpressionIn")
    if schema is None or "cues" not in schema.get("properties", {}):
        return
    names = sorted(default_library().raw["cues"])
    cues = schema["properties"]["cues"]
    cues["propertyNames"] = {"enum": names}
    cues["additionalProperties"] = {
        "type": "number",
        "minimum": -CUE_RANGE,
        "maximum": CUE_RANGE,
    }


def _links(doc: dict[str, Any]) -> None:
    ids = _operation_ids(doc)
    for (path, method, status), links in LINKS.items():
        op = doc["paths"].get(path, {}).get(method)
        if op is None or status not in op.get("responses", {}):
            continue
        out = {}
        for name, (target, target_method, params) in links.items():
            op_id = ids.get((target, target_method))
            if op_id is not None:
                out[name] = {"operationId": op_id, "parameters": dict(params)}
        if out:
            op["responses"][status]["links"] = out


def _tuples(node: Any) -> None:
    """A fixed-length array of one item type (``texture_size``: two integers) as
    ``items`` + ``minItems``/``maxItems`` rather than ``prefixItems``: the same values,
    and contract checkers that translate ``prefixItems`` to draft-7 tuples (a list
    under ``items``, which OpenAPI 3.1 forbids) no longer reject the document."""
    if isinstance(node, dict):
        prefix = node.get("prefixItems")
        if isinstance(prefix, list) and prefix and all(p == prefix[0] for p in prefix):
            del node["prefixItems"]
            node["items"] = prefix[0]
            node["minItems"] = node["maxItems"] = len(prefix)
        for value in node.values():
            _tuples(value)
    elif isinstance(node, list):
        for value in node:
            _tuples(value)


def document(app: FastAPI, settings: Settings, base: dict[str, Any]) -> dict[str, Any]:
    """FastAPI's document ``base``, edited as the module docstring says."""
    _tuples(base)
    _security(base, settings)
    _multipart(base)
    _cues(base)
    _links(base)
    return base


def install(app: FastAPI, settings: Settings) -> None:
    """Make ``app.openapi()`` publish ``document``."""
    make = app.openapi

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            app.openapi_schema = document(app, settings, make())
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]
