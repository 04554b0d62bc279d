"""Image files' format and pixel size, read from their headers alone (no decoder involved):
PNG IHDR, JPEG SOFn, BMP info header, TIFF first IFD, Netpbm header."""

from __future__ import annotations

import mmap
import os
import re
import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeAlias

IMAGE_FORMATS = ("PNG", "JPEG", "BMP", "TIFF", "PBM/PGM/PPM")
_MAX_JPEG_SEGMENTS = 1_000
#: what the size readers take: a file's bytes, or the file mapped into memory
_Data: TypeAlias = bytes | mmap.mmap


@dataclass(frozen=True)
class ImageHeader:
    """An image file's format and pixel size, as its header declares them."""

    format: str
    width: int
    height: int

    @property
    def pixels(self) -> int:
        return self.width * self.height


_SIGNATURES = ((b"\x89PNG\r\n\x1a\n", "PNG"), (b"\xff\xd8\xff", "JPEG"), (b"BM", "BMP"),
               (b"II*\x00", "TIFF"), (b"MM\x00*", "TIFF"))
_NETPBM = re.compile(rb"P[1-6]\s")
# whitespace and '#' comments between the fields; possessive, so never backtracking
_NETPBM_SIZE = re.compile(rb"P[1-6](?>\s|#[^\r\n]*+)++([0-9]++)(?>\s|#[^\r\n]*+)++([0-9]++)")
_JPEG_MARKER = re.compile(rb"\xff++([^\xff])", re.DOTALL)
# SOF0-15 but DHT (C4), JPG (C8) and DAC (CC)
_JPEG_SOF = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}


def image_format(head: bytes) -> str | None:
    """The format whose signature `head` (a file's first bytes) starts with, or None."""
    for signature, fmt in _SIGNATURES:
        if head.startswith(signature):
            return fmt
    return IMAGE_FORMATS[-1] if _NETPBM.match(head) else None


def read_image_header(path: str | os.PathLike[str]) -> ImageHeader | None:
    """Format and pixel size of an image file from its header, without decoding it.

    Returns:
        None when the file has no supported signature or its header cannot be read
        (truncated or corrupt: the decoders fail on those too).

    Raises:
        ValueError: a JPEG with more segments before its frame header than any real one.
    """
    with open(path, "rb") as f:
        if os.fstat(f.fileno()).st_size == 0:
            return None
        with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as data:
            fmt = image_format(data[:8])
            if fmt is None:
                return None
            size = _SIZE_READERS[fmt](data)
    return None if size is None else ImageHeader(fmt, int(size[0]), int(size[1]))


def _png_size(data: _Data) -> tuple[int, int] | None:
    if len(data) < 24 or data[12:16] != b"IHDR":  # libpng needs IHDR as the first chunk too
        return None
    return struct.unpack_from(">II", data, 16)


def _jpeg_size(data: _Data) -> tuple[int, int] | None:
    """Walk the segments to the first SOFn, skipping stray bytes before a marker as libjpeg does."""
    pos = 2
    for _ in range(_MAX_JPEG_SEGMENTS):
        hit = _JPEG_MARKER.search(data, pos)
        if hit is None:
            return None
        marker, pos = hit.group(1)[0], hit.end()
        if marker in (0x00, 0x01) or 0xD0 <= marker <= 0xD8:   # stuffed byte, TEM, RSTn, SOI: no length
            continue
        if marker in (0xD9, 0xDA) or pos + 2 > len(data):     # EOI / SOS before a frame header
            return None
        length = int.from_bytes(data[pos:pos + 2], "big")
        if marker in _JPEG_SOF:
            if length < 8 or pos + 7 > len(data):
                return None
            height, width = struct.unpack_from(">HH", data, pos + 3)
            return width, height
        if length < 2:
            return None
        pos += length
    raise ValueError(f"JPEG header: more than {_MAX_JPEG_SEGMENTS} segments before the frame header")


def _bmp_size(data: _Data) -> tuple[int, int] | None:
    if len(data) < 26:
        return None
    header_size, = struct.unpack_from("<I", data, 14)
    if header_size == 12:                            # OS/2 1.x: 16-bit sizes
        return struct.unpack_from("<HH", data, 18)
    if header_size < 16:
        return None
    width, height = struct.unpack_from("<ii", data, 18)  # negative height: top-down rows
    return abs(width), abs(height)


def _tiff_size(data: _Data) -> tuple[int, int] | None:
    """ImageWidth (256) and ImageLength (257) of the first IFD (the page a decoder reads)."""
    order = "<" if data[:2] == b"II" else ">"
    if len(data) < 8:
        return None
    ifd, = struct.unpack_from(order + "I", data, 4)
    if ifd + 2 > len(data):
        return None
    count = min(struct.unpack_from(order + "H", data, ifd)[0], (len(data) - ifd - 2) // 12)
    size: dict[int, int] = {}
    for k in range(count):
        tag, kind, n, value = struct.unpack_from(order + "HHI4s", data, ifd + 2 + 12 * k)
        if tag in (256, 257) and n >= 1 and kind in (3, 4):   # SHORT or LONG
            size[tag] = struct.unpack_from(order + ("H" if kind == 3 else "I"), value)[0]
    return (size[256], size[257]) if len(size) == 2 else None


def _netpbm_size(data: _Data) -> tuple[int, int] | None:
    hit = _NETPBM_SIZE.match(data)
    if hit is None:
        return None
    # digits beyond 9 (after leading zeros) are over any limit: no need to convert them
    digits = [g.lstrip(b"0") or b"0" for g in hit.groups()]
    width, height = (10**9 if len(d) > 9 else int(d) for d in digits)
    return width, height


_SIZE_READERS: dict[str, Callable[[_Data], tuple[int, int] | None]] = {
    "PNG": _png_size, "JPEG": _jpeg_size, "BMP": _bmp_size, "TIFF": _tiff_size, IMAGE_FORMATS[-1]: _netpbm_size}
