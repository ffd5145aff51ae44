"""What every golden-vector test checks, for the v2 and v3 files: a valid vector decodes
to its message and encodes to its bytes, every strict prefix fails as truncated, trailing
bytes fail; an invalid one fails with its close code and error fragment."""

from __future__ import annotations

import json
from typing import Any

import pytest

from mien_protocol import vectors
from mien_protocol.codec import decode, encode
from mien_protocol.data import vectors_dir
from mien_protocol.errors import RemoteProtocolError


def load(name: str, version: int) -> list[dict[str, Any]]:
    doc: dict[str, Any] = json.loads((vectors_dir() / name).read_text(encoding="ascii"))
    assert doc["version"] == version and "SPEC.md" in doc["format"]
    vs: list[dict[str, Any]] = doc["vectors"]
    return vs


def ids(vs: list[dict[str, Any]]) -> list[str]:
    return [v["name"] for v in vs]


def check_valid(vector: dict[str, Any], version: int) -> None:
    data = bytes.fromhex(vector["hex"])
    msg = vectors.message_from_json(vector["message"])
    assert decode(data, version) == msg
    assert encode(msg, version) == data
    for n in range(len(data)):
        with pytest.raises(RemoteProtocolError, match="truncated"):
            decode(data[:n], version)
    for extra in (b"\x00", b"\x80\x01"):
        with pytest.raises(RemoteProtocolError, match="trailing"):
            decode(data + extra, version)


def check_invalid(vector: dict[str, Any], version: int) -> None:
    with pytest.raises(RemoteProtocolError) as info:
        decode(bytes.fromhex(vector["hex"]), version)
    assert info.value.code == vector["code"]
    assert vector["error"] in info.value.message
