"""Fuzz targets, one per decoder of outside bytes (issue 14, "Also"): each is a function
of one ``bytes`` that feeds them to the decoder and lets only the decoder's documented
error through (swallowed); any other exception is a finding. Shared by the bounded run
in the suite (tests/fuzz/test_fuzz_decoders.py, Hypothesis) and the long run
(bench/fuzz.py --seconds N, a mutation loop).

    target          decoder                                     documented error
    binary          mien_protocol.codec.decode (v1..v4)         RemoteProtocolError
    state_update    mien_protocol.blocks.parse_state_update     RemoteProtocolError
    ws_frame        mien_server.framing.parse                   FrameError
    control         mien_protocol.control.decode_control        RemoteProtocolError
    avatar_json     mien_face.avatar_meta.parse_avatar_json     BundleError
    uvset_json      mien_face.bundle.parse_uvset_json           UVSetError / BundleError
    image           mien_face.images.load_image                 ImageError
    recording       mien_client.recording.read_recording        RecordingError
    llf_packet      mien_client.drive.llf.parse_packet          ValueError
    llf_csv         mien_client.drive.llf.read_csv              TakeError
    fap             mien_client.drive.fap.read_fap              TakeError
    vmc             mien_client.drive.vmc.VmcState.feed         ValueError
"""

from __future__ import annotations

import io
import json
import os
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

import numpy as np
from PIL import Image

from mien_client.drive.fap import read_fap
from mien_client.drive.llf import TakeError, build_packet, parse_packet, read_csv
from mien_client.drive.mapping import default_mapping
from mien_client.drive.vmc import VmcState
from mien_client.errors import RecordingError
from mien_client.recording import read_recording
from mien_face.avatar_meta import parse_avatar_json
from mien_face.bundle import parse_uvset_json
from mien_face.errors import BundleError, ImageError, UVSetError
from mien_face.images import load_image
from mien_face.uvset import UVSet
from mien_protocol.blocks import parse_state_update
from mien_protocol.codec import SUPPORTED_VERSIONS, decode
from mien_protocol.control import MAX_CONTROL_SIZE, decode_control
from mien_protocol.errors import RemoteProtocolError
from mien_server.errors import FrameError
from mien_server.framing import parse as parse_ws_frame

ROOT = Path(__file__).resolve().parents[2]
VECTORS = ROOT / "protocol" / "vectors"
DRIVE_DATA = ROOT / "client_py" / "mien_client" / "drive" / "data"
# the files the path-based readers read (one per process, rewritten per input)
SCRATCH = Path(tempfile.gettempdir()) / f"mien-fuzz-{os.getpid()}"


@dataclass(frozen=True)
class Target:
    name: str
    run: Callable[[bytes], None]
    seeds: Callable[[], list[bytes]] = field(default=lambda: [b""])


def _scratch(data: bytes, suffix: str) -> Path:
    SCRATCH.mkdir(exist_ok=True)
    p = SCRATCH / f"input{suffix}"
    p.write_bytes(data)
    return p


# -- the targets ------------------------------------------------------------------------


def binary(data: bytes) -> None:
    for version in SUPPORTED_VERSIONS:
        try:
            decode(data, version)
        except RemoteProtocolError as e:
            assert (e.message and 4000 <= e.code <= 4999) or e.code == 1009, e


def state_update(data: bytes) -> None:
    for version in SUPPORTED_VERSIONS:
        try:
            parse_state_update(data, version)
        except RemoteProtocolError as e:
            assert e.message, e


def ws_frame(data: bytes) -> None:
    try:
        parse_ws_frame(data, max_size=1 << 16)
    except FrameError as e:
        assert e.message, e


def control(data: bytes) -> None:
    for text in (data, data.decode("utf-8", "replace")):
        try:
            decode_control(text, MAX_CONTROL_SIZE)
        except RemoteProtocolError as e:
            assert e.message, e


def avatar_json(data: bytes) -> None:
    try:
        doc = parse_avatar_json(data)
    except BundleError as e:
        assert str(e), e
        return
    assert isinstance(doc, dict) and doc["format"] == "mien-avatar"
    json.dumps(doc, allow_nan=False)  # what was accepted can be served as strict JSON


def uvset_json(data: bytes) -> None:
    try:
        uv = parse_uvset_json(data)
    except (UVSetError, BundleError) as e:
        assert str(e), e
        return
    json.dumps(uv.to_json(), allow_nan=False)


def image(data: bytes) -> None:
    for mode in ("RGB", "RGBA", "L"):
        try:
            load_image(data, what="fuzzed image", mode=mode, max_pixels=1 << 16)
        except ImageError as e:
            assert str(e), e


def recording(data: bytes) -> None:
    path = _scratch(data, ".mienrec")
    for salvage in (False, True):
        try:
            read_recording(path, salvage=salvage)
        except RecordingError as e:
            assert str(e), e


def llf_packet(data: bytes) -> None:
    try:
        parse_packet(data)
    except ValueError as e:
        assert str(e), e


def llf_csv(data: bytes) -> None:
    try:
        read_csv(str(_scratch(data, ".csv")))
    except TakeError as e:
        assert str(e), e


def fap(data: bytes) -> None:
    try:
        read_fap(str(_scratch(data, ".fap")), default_mapping())
    except TakeError as e:
        assert str(e), e


def vmc(data: bytes) -> None:
    state = VmcState(default_mapping())
    try:
        state.feed(data)
    except ValueError as e:
        assert str(e), e


# -- seeds: valid inputs, which mutations start from --------------------------------------


def _codec_seeds() -> list[bytes]:
    out = []
    for f in sorted(VECTORS.glob("codec*_valid.json")):
        out += [bytes.fromhex(v["hex"]) for v in json.loads(f.read_text())["vectors"]]
    return out


def _control_seeds() -> list[bytes]:
    doc = json.loads((VECTORS / "control_v4.json").read_text())
    texts = [v["text"] for v in doc["valid"]]
    texts += [
        '{"type":"hello","version":4,"token":"t","claims":[{"avatar_id":"a","owner_token":"o"}]}',
        '{"type":"roster","version":4,"room":"r","members":[{"slot":0,"avatar_id":"a",'
        '"assets":{"texture.png":"/assets/x"}}],"driven":[0],"expression_library":"v"}',
        '{"type":"roster_update","version":4,"room":"r","members":[],"left":[1,2],'
        '"expression_library":"v"}',
        '{"type":"error","code":4400,"reason":"protocol error"}',
    ]
    return [t.encode() for t in texts]


def _uvset_seed() -> bytes:
    uv = UVSet.default().shift_all([0.01, 0.0]).nudge([3], [0.0, 0.01]).clamped()
    return json.dumps(uv.to_json()).encode()


def _avatar_seed() -> bytes:
    return json.dumps(
        {
            "format": "mien-avatar",
            "version": 1,
            "name": "fuzz",
            "mesh": "mien-face-1",
            "texture_size": [512, 640],
            "files": {"texture.png": "0" * 64},
            "source": {
                "photo_size": [400, 500],
                "pupils_px": [[150.5, 200.0], [250.0, 201.5]],
                "nose_px": None,
                "scale_by": "ipd",
                "landmarks": "found",
                "scale": 1.25,
                "eyes_closed": "synthesised",
            },
        }
    ).encode()


def _image_seeds() -> list[bytes]:
    out = []
    for fmt, mode in (("PNG", "RGBA"), ("PNG", "L"), ("JPEG", "RGB")):
        buf = io.BytesIO()
        Image.new(mode, (12, 9), 128).save(buf, format=fmt)
        out.append(buf.getvalue())
    return out


def _recording_seeds() -> list[bytes]:
    from mien_client.recording import RecordingWriter

    path = SCRATCH / "seed.mienrec"
    SCRATCH.mkdir(exist_ok=True)
    w = RecordingWriter(path, {"source": "fuzz"})
    roster = _control_seeds()[-3].decode()
    w.message(roster, w.t0)
    for k, msg in enumerate(m for m in _codec_seeds() if m[0] & 0x80 or m[0] == 0x01):
        w.message(msg, w.t0 + k * 0.033)
    w.close()
    return [path.read_bytes()]


def _llf_packet_seed() -> list[bytes]:
    return [build_packet(np.full(61, 0.1), subject="iPhone", frame=7)]


def _files(pattern: str) -> Callable[[], list[bytes]]:
    return lambda: [p.read_bytes()[:4000] for p in sorted(DRIVE_DATA.glob(pattern))] or [b""]


def _fap_seed() -> list[bytes]:
    mask = ["0"] * 68
    for f in (2, 3, 4, 19, 31, 48):  # the expression, the jaw, a lid, a brow, head pitch
        mask[f - 1] = "1"
    lines = ["# fuzz seed", "2.1 fuzz 25 2"]
    for frame in range(2):
        lines += [" ".join(mask), f"{frame} 3 40 0 0 120 -30 50 -80 600"]
    return [("\n".join(lines) + "\n").encode()]


def _vmc_seeds() -> list[bytes]:
    from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
    from pythonosc.osc_message_builder import OscMessageBuilder

    b = OscBundleBuilder(IMMEDIATELY)
    for addr, args in (
        ("/VMC/Ext/Blend/Val", ["JawOpen", 0.5]),
        ("/VMC/Ext/Bone/Pos", ["Head", 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]),
        ("/VMC/Ext/Blend/Apply", []),
    ):
        m = OscMessageBuilder(address=addr)
        for a in args:
            m.add_arg(a)
        b.add_content(m.build())  # type: ignore[arg-type]
    return [b.build().dgram]


TARGETS: dict[str, Target] = {
    t.name: t
    for t in (
        Target("binary", binary, _codec_seeds),
        Target("state_update", state_update, _codec_seeds),
        Target("ws_frame", ws_frame, lambda: [b"\x82\x85abcd" + b"\x01" * 5, b"\x81\x00"]),
        Target("control", control, _control_seeds),
        Target("avatar_json", avatar_json, lambda: [_avatar_seed()]),
        Target("uvset_json", uvset_json, lambda: [_uvset_seed()]),
        Target("image", image, _image_seeds),
        Target("recording", recording, _recording_seeds),
        Target("llf_packet", llf_packet, _llf_packet_seed),
        Target("llf_csv", llf_csv, _files("*.csv")),
        Target("fap", fap, _fap_seed),
        Target("vmc", vmc, _vmc_seeds),
    )
}


@cache
def seeds(name: str) -> tuple[bytes, ...]:
    return tuple(TARGETS[name].seeds())
