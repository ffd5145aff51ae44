"""avatar.json's schema: what a bundle's metadata may hold, checked whole before anything
is stored (``parse_avatar_json``), and the part of a stored record the server hands out
(``stored_source``). Both answer a bad document with a ``BundleError`` naming the field.

    {"format": "mien-avatar", "version": 1, "name": "me", "mesh": "mien-face-1",
     "texture_size": [512, 512], "files": {"texture.png": "<sha256>", ...},
     "source": {"photo_size": [w, h], "pupils_px": [[x, y], [x, y]], "nose_px": [x, y],
                "scale_by": "ipd", "landmarks": "found", "scale": 1.3,
                "eyes_closed": "synthesised", ...}}

``source`` says how the fit was made (``make_bundle`` writes it); every key is optional,
so a bundle of an older ``mien fit`` passes, and a key this version does not know is kept
if it is a short string, a finite number, a boolean or null."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, FiniteFloat, ValidationError, model_validator

from mien_face.errors import BundleError
from mien_protocol import safejson

FORMAT = "mien-avatar"
VERSION = 1
#: avatar.json nests 3 deep (source > pupils_px > point); a little room for later keys.
MAX_DEPTH = 8

Point = tuple[FiniteFloat, FiniteFloat]
Given = Literal["given", "synthesised"]
Pixels = Annotated[int, Field(ge=1, le=1 << 16)]
Short = Annotated[str, Field(max_length=64)]


class FitSource(BaseModel):
    """How the fit was made (all optional: older bundles lack some)."""

    model_config = ConfigDict(extra="allow", strict=True)

    photo_size: tuple[Pixels, Pixels] | None = None
    pupils_px: tuple[Point, Point] | None = None
    nose_px: Point | None = None
    scale_by: Literal["ipd", "nose"] | None = None
    landmarks: Short | None = None
    scale: Annotated[FiniteFloat, Field(gt=0)] | None = None
    eyes_closed: Given | None = None
    pupil_mask: Given | None = None
    hole_mask: Given | None = None
    wrinkles: Given | None = None
    mouth_open: Given | None = None

    @model_validator(mode="after")
    def _extras_are_scalars(self) -> FitSource:
        for key, value in (self.model_extra or {}).items():
            if len(key) > 64 or not (
                value is None
                or isinstance(value, bool | int)
                or (isinstance(value, float) and value == value and abs(value) != float("inf"))
                or (isinstance(value, str) and len(value) <= 256)
            ):
                raise ValueError(
                    f"unknown key {key[:64]!r} must hold a string of at most 256 characters, "
                    "a finite number, a boolean or null"
                )
        return self


class AvatarMeta(BaseModel):
    """The whole of avatar.json."""

    model_config = ConfigDict(extra="forbid", strict=True)

    format: Literal["mien-avatar"]
    version: Literal[1]
    name: Annotated[str, Field(max_length=256)] = "avatar"
    mesh: Short | None = None
    texture_size: tuple[Pixels, Pixels] | None = None
    files: (
        dict[
            Annotated[str, Field(max_length=64)],
            Annotated[str, Field(pattern=r"^[0-9a-f]{64}$")],
        ]
        | None
    ) = None
    source: FitSource = Field(default_factory=FitSource)


def _field(loc: tuple[int | str, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif part in ("function-after[_extras_are_scalars()]",) or "[" in str(part):
            continue  # pydantic's name for a validator or a union member, not a field
        else:
            out += f".{part}" if out else str(part)
    return out or "(document)"


def describe(e: ValidationError, what: str) -> str:
    """The first problem of a failed validation, naming the field ('avatar.json:
    field 'source.pupils_px[0][1]': Input should be a finite number')."""
    err = e.errors(include_url=False)[0]
    msg = str(err["msg"]).replace("a valid dictionary or instance of FitSource", "an object")
    msg = msg.replace("a valid dictionary", "an object")
    more = len(e.errors()) - 1
    tail = f" (and {more} more problem{'s' * (more > 1)})" if more else ""
    return f"{what}: field {_field(tuple(err['loc']))!r}: {msg}{tail}"


def parse_avatar_json(data: bytes) -> dict[str, Any]:
    """avatar.json's bytes -> its document, checked whole against ``AvatarMeta``.
    Raises ``BundleError`` naming the first bad field."""
    try:
        doc = safejson.loads(data, max_depth=MAX_DEPTH)
    except ValueError as e:  # also UnicodeDecodeError and the depth/NaN refusals
        raise BundleError(f"avatar.json is not valid JSON: {e}") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise BundleError(f"avatar.json is not a {FORMAT!r} document")
    try:
        AvatarMeta.model_validate_json(data)
    except ValidationError as e:
        raise BundleError(describe(e, "avatar.json")) from None
    return doc


def stored_source(meta: Any) -> dict[str, Any]:
    """The ``source`` of a stored record's meta (avatar.json without ``files``), checked
    as ``parse_avatar_json`` checks a new one; a record that fails (written by an older
    server that did not check) raises ``BundleError`` naming the field."""
    if not isinstance(meta, dict):
        raise BundleError(f"stored meta is a {type(meta).__name__}, not an object")
    source = meta.get("source")
    if source is None:
        return {}
    try:
        checked = FitSource.model_validate(source, strict=False)
    except ValidationError as e:
        raise BundleError(describe(e, "stored meta 'source'")) from None
    return dict(checked.model_dump(mode="json", exclude_unset=True))
