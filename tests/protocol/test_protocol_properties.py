"""Properties of the binary codec over random messages and random bytes."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st
from protocol_strategies import binary_messages, fields

from mien_protocol.codec import decode, encode
from mien_protocol.errors import RemoteProtocolError
from mien_protocol.messages import BinaryMessage, StateUpdate
from mien_protocol.quant import quantise


@settings(max_examples=300, deadline=None)
@given(binary_messages)
def test_decode_of_encode_is_the_quantised_message(msg: BinaryMessage) -> None:
    assert decode(encode(msg)) == quantise(msg)


@settings(max_examples=200, deadline=None)
@given(binary_messages)
def test_quantised_messages_encode_to_the_same_bytes(msg: BinaryMessage) -> None:
    data = encode(msg)
    assert encode(quantise(msg)) == data
    assert encode(decode(data)) == data


@settings(max_examples=200, deadline=None)
@given(fields)
def test_quantise_is_idempotent(f: object) -> None:
    assert quantise(quantise(f)) == quantise(f)  # type: ignore[type-var]


def _decode_or_error(data: bytes) -> BinaryMessage | None:
    try:
        msg = decode(data)
    except RemoteProtocolError as exc:
        assert exc.code == 4400 and exc.message
        return None
    # A byte string that decodes is the one canonical encoding of its message.
    assert encode(msg) == data
    return msg


@settings(max_examples=1500, deadline=None)
@given(st.binary(max_size=40))
def test_random_bytes_decode_or_raise_remote_protocol_error(data: bytes) -> None:
    _decode_or_error(data)


@settings(max_examples=600, deadline=None)
@given(st.sampled_from([0x01, 0x02, 0x80, 0x81, 0x83, 0xC0, 0xC2, 0xBF]), st.binary(max_size=60))
def test_random_bodies_after_a_valid_kind_decode_or_raise(kind: int, body: bytes) -> None:
    _decode_or_error(bytes([kind]) + body)


@settings(max_examples=200, deadline=None)
@given(binary_messages, st.integers(0, 10_000), st.integers(0, 255))
def test_flipping_a_byte_never_escapes_remote_protocol_error(
    msg: BinaryMessage, where: int, value: int
) -> None:
    data = bytearray(encode(msg))
    data[where % len(data)] = value
    _decode_or_error(bytes(data))


def test_state_update_with_every_field_is_canonical() -> None:
    from mien_protocol.messages import DEFAULT_FIELDS

    msg = StateUpdate(5, DEFAULT_FIELDS)
    assert decode(encode(msg)) == msg
