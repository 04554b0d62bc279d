"""robocal.io.archive: image sizes from headers (checked against OpenCV's decoders, which are
the independent truth), and safe zip extraction (names, limits, corrupt members, clean-up)."""

from __future__ import annotations

import io
import struct
import zipfile

import cv2
import numpy as np
import pytest

from robocal.io.archive import ZipLimits, extract_zip
from robocal.io.image_header import image_format, read_image_header

W, H = 37, 23                     # odd and unequal, so width/height cannot be swapped unnoticed
GREY = (np.arange(W * H, dtype=np.uint8) * 7).reshape(H, W)


def _encoded(suffix: str) -> bytes:
    image = cv2.cvtColor(GREY, cv2.COLOR_GRAY2BGR) if suffix == ".ppm" else GREY
    ok, buf = cv2.imencode(suffix, image)
    assert ok
    return buf.tobytes()


def _decoded_shape(data: bytes) -> tuple[int, int]:
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_GRAYSCALE)
    assert img is not None
    return img.shape[1], img.shape[0]


@pytest.mark.parametrize("suffix, fmt", [(".png", "PNG"), (".jpg", "JPEG"), (".bmp", "BMP"), (".tiff", "TIFF"),
                                         (".pgm", "PBM/PGM/PPM"), (".ppm", "PBM/PGM/PPM")])
def test_header_size_matches_the_decoder(tmp_path, suffix, fmt):
    data = _encoded(suffix)
    path = tmp_path / f"a{suffix}"
    path.write_bytes(data)
    header = read_image_header(path)
    assert (header.format, header.width, header.height) == (fmt, W, H)
    assert (header.width, header.height) == _decoded_shape(data)


def test_jpeg_frame_header_behind_a_big_segment_and_stray_bytes(tmp_path):
    data = _encoded(".jpg")
    app15 = b"\xff\xef" + struct.pack(">H", 60_002) + bytes(60_000)
    tolerated = data[:2] + app15 + b"junk" + b"\xff\xff" + data[2:]   # stray bytes and fill bytes
    assert _decoded_shape(tolerated) == (W, H)                          # libjpeg reads it ...
    path = tmp_path / "a.jpg"
    path.write_bytes(tolerated)
    header = read_image_header(path)
    assert (header.width, header.height) == (W, H)                      # ... and so do we


def test_netpbm_comments_and_bmp_top_down(tmp_path):
    pgm = b"P5\n# a comment that says 9999 9999\n37 # width\n  23\n255\n" + GREY.tobytes()
    assert _decoded_shape(pgm) == (W, H)
    (tmp_path / "a.pgm").write_bytes(pgm)
    assert read_image_header(tmp_path / "a.pgm").pixels == W * H
    bmp = bytearray(_encoded(".bmp"))
    struct.pack_into("<i", bmp, 22, -H)                                  # rows stored top-down
    assert _decoded_shape(bytes(bmp)) == (W, H)
    (tmp_path / "b.bmp").write_bytes(bytes(bmp))
    assert (read_image_header(tmp_path / "b.bmp").width, read_image_header(tmp_path / "b.bmp").height) == (W, H)


@pytest.mark.parametrize("data", [b"", b"\x89PNG\r\n\x1a\n not really a PNG", _encoded(".jpg")[:60],
                                  b"GIF89a....", b"P5\n# only a comment\n"],
                         ids=["empty", "PNG signature only", "JPEG cut before its frame header", "GIF", "PGM cut"])
def test_unreadable_or_unsupported_headers_are_none(tmp_path, data):
    path = tmp_path / "x.img"
    path.write_bytes(data)
    assert read_image_header(path) is None


def test_signatures():
    assert [image_format(_encoded(s)[:8]) for s in (".png", ".jpg", ".bmp", ".tiff", ".pgm")] \
        == ["PNG", "JPEG", "BMP", "TIFF", "PBM/PGM/PPM"]
    assert image_format(b"RIFF\0\0\0\0WEBP") is None and image_format(b"P7\n") is None and image_format(b"") is None


# --- extraction ----------------------------------------------------------------------------------
def _zip(path, members, compression=zipfile.ZIP_STORED):
    with zipfile.ZipFile(path, "w", compression) as zf:
        for name, data in members:
            zf.writestr(name, data)
    return path


def test_names_are_normalised_and_others_skipped(tmp_path):
    png = _encoded(".png")
    archive = _zip(tmp_path / "a.zip", [("./a/./b.png", png), ("a//c.PNG", png), ("d/", b""), ("e.txt", b"hi")])
    out = extract_zip(archive, tmp_path / "out", image_suffixes=(".png",), others=False)
    assert [p.relative_to(tmp_path / "out").as_posix() for p in out.files] == ["a/b.png", "a/c.PNG"]
    assert (tmp_path / "out" / "a" / "b.png").read_bytes() == png
    assert [name for name, _ in out.skipped] == ["d/", "e.txt"]
    kept = extract_zip(archive, tmp_path / "all")                        # others=True: every file, unchecked
    assert sorted(p.name for p in kept.files) == ["b.png", "c.PNG", "e.txt"]


@pytest.mark.parametrize("name, pattern", [
    ("a\x07b.png", "control characters"), ("./", None), ("x/" + "é" * 130 + ".png", "more than 255 bytes"),
])
def test_more_name_rules(tmp_path, name, pattern):
    archive = _zip(tmp_path / "a.zip", [(name, b"data"), ("ok.txt", b"ok")])
    if pattern is None:                     # a folder entry for the root itself is harmless
        assert [p.name for p in extract_zip(archive, tmp_path / "out").files] == ["ok.txt"]
        return
    with pytest.raises(ValueError, match=pattern):
        extract_zip(archive, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_a_refusal_while_unpacking_leaves_nothing(tmp_path):
    png = _encoded(".png")
    archive = tmp_path / "a.zip"
    _zip(archive, [("sub/first.png", png), ("second.png", png)])
    data = bytearray(archive.read_bytes())
    second = data.rfind(b"PK\x03\x04")
    name_len, extra_len = struct.unpack_from("<HH", data, second + 26)
    data[second + 30 + name_len + extra_len + 20] ^= 0xFF              # the second member's CRC breaks
    archive.write_bytes(bytes(data))
    existing = tmp_path / "existing"
    existing.mkdir()
    (existing / "mine.txt").write_text("keep me")
    for dest in (tmp_path / "new" / "inner", existing):
        with pytest.raises(ValueError, match=r"member 'second.png' is corrupt: Bad CRC-32"):
            extract_zip(archive, dest, image_suffixes=(".png",))
    assert not (tmp_path / "new").exists()
    assert [p.name for p in existing.rglob("*")] == ["mine.txt"]


def test_bomb_is_refused_before_anything_is_written(tmp_path):
    archive = tmp_path / "bomb.zip"
    with zipfile.ZipFile(archive, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("big.bin", bytes(8 << 20))                          # 8 MiB of zeros: ~1000:1
        zf.writestr("small.bin", bytes(1 << 20))                        # 1 MiB: within the ratio grace
    with pytest.raises(ValueError, match=r"member 'big.bin' inflates \d+ bytes to 8388608 \(compression ratio "
                                         r"\d{3,4}:1, at most 100:1 is accepted\)"):
        extract_zip(archive, tmp_path / "out")
    assert not (tmp_path / "out").exists()
    out = extract_zip(archive, tmp_path / "out", limits=ZipLimits(max_ratio=2000))
    assert [p.stat().st_size for p in out.files] == [8 << 20, 1 << 20]


def test_member_count_total_size_and_pixels(tmp_path):
    archive = _zip(tmp_path / "a.zip", [(f"{k}.txt", b"x" * 10) for k in range(4)])
    with pytest.raises(ValueError, match="holds 4 members, at most 3 are accepted"):
        extract_zip(archive, tmp_path / "out", limits=ZipLimits(max_members=3))
    with pytest.raises(ValueError, match="unpacks to 40 bytes, more than 39 bytes"):
        extract_zip(archive, tmp_path / "out", limits=ZipLimits(max_total_bytes=39))
    assert len(extract_zip(archive, tmp_path / "out", limits=ZipLimits(max_members=4, max_total_bytes=40)).files) == 4
    png = _zip(tmp_path / "p.zip", [("a.png", _encoded(".png"))])
    with pytest.raises(ValueError, match=rf"'a.png' is a PNG image of {W} x {H} px, more than the 0.00085 MP"):
        extract_zip(png, tmp_path / "p1", image_suffixes=(".png",), limits=ZipLimits(max_image_pixels=W * H - 1))
    assert len(extract_zip(png, tmp_path / "p2", image_suffixes=(".png",),
                           limits=ZipLimits(max_image_pixels=W * H)).files) == 1


def test_compressed_sizes_cannot_exceed_the_archive(tmp_path):
    archive = _zip(tmp_path / "a.zip", [("a.txt", b"hello")])
    data = bytearray(archive.read_bytes())
    central = data.find(b"PK\x01\x02")
    struct.pack_into("<I", data, central + 20, len(data) + 1)         # claimed compressed size
    archive.write_bytes(bytes(data))
    with pytest.raises(ValueError, match=r"compressed sizes add up to \d+ bytes, more than the archive's"):
        extract_zip(archive, tmp_path / "out")


def test_deflate_garbage_is_corrupt_not_a_crash(tmp_path):
    archive = _zip(tmp_path / "a.zip", [("a.txt", bytes(range(256)) * 40)], zipfile.ZIP_DEFLATED)
    data = bytearray(archive.read_bytes())
    name_len, extra_len = struct.unpack_from("<HH", data, 26)
    start = 30 + name_len + extra_len
    data[start:start + 8] = b"\xff" * 8                                  # an invalid deflate block
    archive.write_bytes(bytes(data))
    with pytest.raises(ValueError, match=r"member 'a.txt' is corrupt"):
        extract_zip(archive, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_streaming_stops_at_the_limits_whatever_the_headers_say(tmp_path, monkeypatch):
    # CPython's zipfile never inflates past a member's declared size; a reader that did (the
    # member's data longer than its header says) is stopped by the byte counts themselves
    archive = _zip(tmp_path / "a.zip", [("a.bin", b"x" * 10)])
    monkeypatch.setattr(zipfile.ZipFile, "open", lambda self, info, *a, **k: io.BytesIO(bytes(5 << 20)))
    with pytest.raises(ValueError, match=r"member 'a.bin' inflates 10 bytes to \d+\+ \(compression ratio"):
        extract_zip(archive, tmp_path / "out")
    with pytest.raises(ValueError, match=r"unpacking member 'a.bin' passes 2000000 bytes in all: stopped"):
        extract_zip(archive, tmp_path / "out", limits=ZipLimits(max_total_bytes=2_000_000, max_ratio=1e9))
    assert not (tmp_path / "out").exists()
