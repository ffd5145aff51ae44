"""JSON from a peer, parsed with limits: ``loads(text, max_depth=...)`` refuses a document
nested deeper than ``max_depth`` arrays/objects before ``json.loads`` sees it (Python's
parser recurses once per level: 100,000 ``[`` is a ``RecursionError``, not a refusal),
and refuses ``NaN``/``Infinity``, which are not JSON (RFC 8259) and which a browser's
``JSON.parse`` rejects. Every refusal is a ``JSONLimitError`` (a ``ValueError``), so
callers that catch a malformed document's ``ValueError`` catch these too."""

from __future__ import annotations

import json
import re
from typing import Any

#: Depth of the deepest control message (a Roster: object > members > member > assets)
#: is 4; anything much deeper is not a mien document.
DEFAULT_MAX_DEPTH = 32

# A JSON string (the unrolled form: linear, no nested quantifier backtracking), and the
# brackets left once strings are taken out.
_STRING = re.compile(r'"[^"\\]*(?:\\.[^"\\]*)*"', re.DOTALL)
_STRING_B = re.compile(rb'"[^"\\]*(?:\\.[^"\\]*)*"', re.DOTALL)
_BRACKETS = re.compile(r"[\[\]{}]")
_BRACKETS_B = re.compile(rb"[\[\]{}]")


class JSONLimitError(ValueError):
    """A document over a limit (too deep) or with a value JSON does not have (NaN)."""


def depth(text: str | bytes) -> int:
    """The deepest nesting of arrays and objects in ``text`` (0 for a scalar). Brackets
    inside strings do not count; for text that is not JSON the figure is an upper bound."""
    if isinstance(text, bytes):
        found = _BRACKETS_B.findall(_STRING_B.sub(b"", text))
        opening: tuple[Any, ...] = (b"[", b"{")
    else:
        found = _BRACKETS.findall(_STRING.sub("", text))
        opening = ("[", "{")
    d = deepest = 0
    for c in found:
        if c in opening:
            d += 1
            deepest = max(deepest, d)
        else:
            d -= 1
    return deepest


def check_depth(text: str | bytes, max_depth: int = DEFAULT_MAX_DEPTH) -> None:
    """Raise ``JSONLimitError`` when ``text`` nests deeper than ``max_depth``."""
    if isinstance(text, bytes):
        opens = text.count(b"[") + text.count(b"{")
    else:
        opens = text.count("[") + text.count("{")
    if opens <= max_depth:  # the common case: cannot be deeper than its brackets
        return
    d = depth(text)
    if d > max_depth:
        raise JSONLimitError(f"JSON nested {d} levels deep; at most {max_depth} are accepted")


def _no_constant(name: str) -> Any:
    raise JSONLimitError(f"{name} is not a JSON value")


def loads(text: str | bytes, *, max_depth: int = DEFAULT_MAX_DEPTH) -> Any:
    """``json.loads`` with the depth cap and without NaN/Infinity. Raises ``ValueError``
    (``json.JSONDecodeError``, ``UnicodeDecodeError`` or ``JSONLimitError``)."""
    check_depth(text, max_depth)
    return json.loads(text, parse_constant=_no_constant)


def dumps(obj: Any, **kwargs: Any) -> str:
    """``json.dumps`` that refuses NaN/Infinity (a ``ValueError``) instead of writing them."""
    return json.dumps(obj, allow_nan=False, **kwargs)
