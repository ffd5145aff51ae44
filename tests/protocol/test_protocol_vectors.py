"""The golden vectors in protocol/vectors/, checked both ways, whole, by every strict
prefix and with trailing data (the same files drive the JavaScript codec's tests)."""

from __future__ import annotations

import json
from typing import Any

import pytest

from mien_protocol import vectors
from mien_protocol.codec import decode, encode
from mien_protocol.data import vectors_dir
from mien_protocol.errors import RemoteProtocolError


def _load(name: str) -> dict[str, Any]:
    doc: dict[str, Any] = json.loads((vectors_dir() / name).read_text(encoding="ascii"))
    return doc


V = 1  # codec_valid.json and codec_invalid.json pin version 1 (test_protocol_vectors_v2.py: 2)
VALID = _load("codec_valid.json")["vectors"]
INVALID = _load("codec_invalid.json")["vectors"]


def _ids(vs: list[dict[str, Any]]) -> list[str]:
    return [v["name"] for v in vs]


@pytest.mark.parametrize("vector", VALID, ids=_ids(VALID))
def test_valid_vector_decodes_to_its_message(vector: dict[str, Any]) -> None:
    assert decode(bytes.fromhex(vector["hex"]), V) == vectors.message_from_json(vector["message"])


@pytest.mark.parametrize("vector", VALID, ids=_ids(VALID))
def test_valid_vector_message_encodes_to_its_bytes(vector: dict[str, Any]) -> None:
    assert encode(vectors.message_from_json(vector["message"]), V).hex() == vector["hex"]


@pytest.mark.parametrize("vector", VALID, ids=_ids(VALID))
def test_every_strict_prefix_is_truncated(vector: dict[str, Any]) -> None:
    data = bytes.fromhex(vector["hex"])
    for n in range(len(data)):
        with pytest.raises(RemoteProtocolError, match="truncated") as info:
            decode(data[:n], V)
        assert info.value.code == 4400


@pytest.mark.parametrize("vector", VALID, ids=_ids(VALID))
@pytest.mark.parametrize("extra", [b"\x00", b"\x80\x01"])
def test_trailing_bytes_are_rejected(vector: dict[str, Any], extra: bytes) -> None:
    with pytest.raises(RemoteProtocolError, match="trailing"):
        decode(bytes.fromhex(vector["hex"]) + extra, V)


@pytest.mark.parametrize("vector", INVALID, ids=_ids(INVALID))
def test_invalid_vector_fails_with_its_code_and_message(vector: dict[str, Any]) -> None:
    with pytest.raises(RemoteProtocolError) as info:
        decode(bytes.fromhex(vector["hex"]), V)
    assert info.value.code == vector["code"]
    assert vector["error"] in info.value.message


def test_vector_files_are_what_the_generator_writes() -> None:
    for filename, document in (
        ("codec_valid.json", vectors.valid_document()),
        ("codec_invalid.json", vectors.invalid_document()),
    ):
        on_disk = (vectors_dir() / filename).read_text(encoding="ascii")
        assert on_disk == vectors.render(document), (
            f"{filename} is stale: run `python -m mien_protocol.vectors`"
        )


def test_vector_files_document_their_format() -> None:
    for name in ("codec_valid.json", "codec_invalid.json"):
        doc = _load(name)
        assert "SPEC.md" in doc["format"] and doc["version"] == 1


def test_every_message_type_has_a_vector() -> None:
    assert {v["message"]["type"] for v in VALID} == {
        "state_update",
        "snapshot_request",
        "ping",
        "pong",
        "room_frame",
        "snapshot",
    }
