"""PNG encoding of rendered images with zlib only (no imaging library in the environment)."""
from __future__ import annotations

import struct
import zlib

import numpy as np

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _chunk(kind: bytes, data: bytes) -> bytes:
    return (struct.pack(">I", len(data)) + kind + data
            + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))


def encode_png(rgb: np.ndarray, level: int = 6) -> bytes:
    """An 8-bit RGB PNG of an (H, W, 3) uint8 array; ValueError/TypeError for anything else."""
    if isinstance(level, bool) or not isinstance(level, int) or not -1 <= level <= 9:
        raise ValueError(f"zlib level must be an integer -1..9, got {level!r}")
    try:
        a = np.ascontiguousarray(rgb, dtype=np.uint8)
    except OverflowError as exc:  # a value no uint8 holds (numpy refuses, not wraps)
        raise ValueError(f"not an 8-bit image: {exc}") from None
    if a.ndim != 3 or a.shape[2] != 3 or a.shape[0] == 0 or a.shape[1] == 0:
        raise ValueError(f"expected an (H, W, 3) image, got shape {a.shape}")
    h, w = a.shape[:2]
    # every scanline starts with filter type 0 (none)
    raw = np.concatenate([np.zeros((h, 1), np.uint8), a.reshape(h, w * 3)], axis=1).tobytes()
    header = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    return (PNG_SIGNATURE + _chunk(b"IHDR", header) + _chunk(b"IDAT", zlib.compress(raw, level))
            + _chunk(b"IEND", b""))


def decode_png(data: bytes) -> np.ndarray:
    """Decode a PNG written by ``encode_png`` (8-bit RGB, filter 0) back to (H, W, 3); for tests.
    ValueError for bytes that are not such a PNG, TypeError for what is not bytes."""
    if not isinstance(data, bytes | bytearray | memoryview):
        raise TypeError(f"a PNG is bytes, got {type(data).__name__}")
    try:
        return _decode_png(bytes(data))
    except (struct.error, zlib.error) as exc:  # cut short, or not zlib data
        raise ValueError(f"not a PNG of encode_png: {exc}") from None


def _decode_png(data: bytes) -> np.ndarray:
    if not data.startswith(PNG_SIGNATURE):
        raise ValueError("not a PNG")
    pos, idat, w, h = len(PNG_SIGNATURE), b"", 0, 0
    while pos < len(data):
        (n,) = struct.unpack(">I", data[pos:pos + 4])
        kind, body = data[pos + 4:pos + 8], data[pos + 8:pos + 8 + n]
        pos += 12 + n
        if kind == b"IHDR":
            w, h, depth, color = struct.unpack(">IIBB", body[:10])
            if depth != 8 or color != 2:
                raise ValueError("only 8-bit RGB PNGs are supported")
        elif kind == b"IDAT":
            idat += body
    rows = np.frombuffer(zlib.decompress(idat), np.uint8).reshape(h, 1 + 3 * w)
    if rows[:, 0].any():
        raise ValueError("only filter type 0 is supported")
    return rows[:, 1:].reshape(h, w, 3).copy()
