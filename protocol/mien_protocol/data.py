"""Where the shared face data lives: protocol/face/ (mesh.json, expressions.json) and
protocol/vectors/. Both are data, not code, so the browser client can fetch the very same
files the Python engine loads; mien is installed editable, so they are found beside this
package. ``MIEN_PROTOCOL_DIR`` points elsewhere (an unpacked copy of protocol/)."""

from __future__ import annotations

import os
from pathlib import Path


def protocol_dir() -> Path:
    """The protocol/ folder: the parent of this package, or ``$MIEN_PROTOCOL_DIR``."""
    override = os.environ.get("MIEN_PROTOCOL_DIR")
    root = Path(override) if override else Path(__file__).resolve().parent.parent
    if not (root / "face").is_dir():
        raise FileNotFoundError(
            f"mien's protocol data is missing: {root / 'face'} is not a folder "
            "(install mien editable from its repository, or set MIEN_PROTOCOL_DIR)"
        )
    return root


def face_dir() -> Path:
    """protocol/face/: mesh.json and expressions.json."""
    return protocol_dir() / "face"


def vectors_dir() -> Path:
    """protocol/vectors/: golden vectors shared by the Python and JS tests."""
    return protocol_dir() / "vectors"
