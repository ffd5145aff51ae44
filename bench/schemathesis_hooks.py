"""Schemathesis hooks for mien (loaded by bench/schemathesis_run.py through
SCHEMATHESIS_HOOKS): the photo fields the OpenAPI document types as PNG or JPEG get real
face photos — the two public-domain portraits that ship inside scikit-image and
matplotlib, or mien's synthetic faces when those are not installed — instead of random
bytes, so schema-valid avatar uploads can succeed and the stateful phase follows the
document's links (avatar -> UV set, images, delete with its owner token)."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import schemathesis
from hypothesis import strategies as st


def _portraits() -> tuple[list[bytes], list[bytes]]:
    png: list[bytes] = []
    jpeg: list[bytes] = []
    try:
        import matplotlib
        import skimage

        png.append((Path(skimage.__file__).parent / "data" / "astronaut.png").read_bytes())
        jpeg.append(
            (
                Path(matplotlib.__file__).parent / "mpl-data" / "sample_data" / "grace_hopper.jpg"
            ).read_bytes()
        )
    except (ImportError, OSError):
        from mien_face.synthetic import make_face

        for seed in (1, 2):
            im = make_face(seed)[0]
            for fmt, out in (("PNG", png), ("JPEG", jpeg)):
                buf = io.BytesIO()
                im.save(buf, fmt)
                out.append(buf.getvalue())
    return png, jpeg


PNG, JPEG = _portraits()
schemathesis.openapi.media_type("image/png", st.sampled_from(PNG))
schemathesis.openapi.media_type("image/jpeg", st.sampled_from(JPEG))

# Credentials this server issued during the run (room keys, owner tokens, invites), read
# from its responses. A request that carries one got it through an OpenAPI link, so it is
# real, not generated: schemathesis' ignored_auth check then probes the same request
# without it and with a wrong one, and both must be refused (401/403).
ISSUED: set[str] = set()


@schemathesis.hook
def after_call(ctx: Any, case: Any, response: Any) -> None:
    try:
        body = response.json()
    except Exception:
        return
    if isinstance(body, dict):
        for field in ("room_key", "owner_token", "invite_token"):
            value = body.get(field)
            if isinstance(value, str) and value:
                ISSUED.add(value)


@schemathesis.hook
def before_call(ctx: Any, case: Any, **kwargs: Any) -> None:
    headers = case.headers or {}
    key = headers.get("X-Room-Key")
    bearer = str(headers.get("Authorization") or "").removeprefix("Bearer ")
    if key in ISSUED or bearer in ISSUED:
        case._has_explicit_auth = True
