"""Hand-built PNG files for the tests that feed bad images to the CLI and the REST API
(importable from every test folder: pytest's ``pythonpath`` holds tests/)."""

from __future__ import annotations

import struct
import zlib


def png(w: int, h: int, bit_depth: int, idat: bytes) -> bytes:
    """A grey PNG whose header says ``w``×``h`` at ``bit_depth``, with ``idat`` as its
    (compressed) pixel data, valid or not."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        crc = struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
        return struct.pack(">I", len(data)) + kind + data + crc

    ihdr = struct.pack(">IIBBBBB", w, h, bit_depth, 0, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat) + chunk(b"IEND", b"")


def decompression_bomb(w: int = 30000, h: int = 30000) -> bytes:
    """A w×h 1-bit PNG of zeros, whole: 100 kB on disk, 112 MB decoded (30000²)."""
    return png(w, h, 1, zlib.compress(b"".join(b"\0" + bytes((w + 7) // 8) for _ in range(h)), 9))


def oversized_header(w: int = 30000, h: int = 30000) -> bytes:
    """A tiny PNG whose header declares w×h 8-bit pixels (the data is a few rows)."""
    return png(w, h, 8, zlib.compress(b"\x00" * (w + 1) * 4))
