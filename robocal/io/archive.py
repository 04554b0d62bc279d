"""Zip archives from untrusted sources, unpacked safely; image sizes read from headers alone.

`extract_zip` checks the whole archive before it writes anything, then bounds what it writes:

- the member count (`ZipLimits.max_members`);
- every name: normalised (`./a//b.png` -> `a/b.png`) and refused when absolute, with a drive
  letter, a backslash, a `..` component or control characters, when empty (or `.`), longer
  than `max_name_chars` (or with a component over `MAX_COMPONENT_BYTES`, the usual file-system
  limit), the same as another member's, or both a file and a folder (`a` and `a/b.png`);
  symbolic links are refused;
- every file member's storage: encrypted members, and compression methods other than stored
  (0) and deflate (8), are refused; the compressed sizes together may not exceed the size of
  the archive (overlapping members: the trick of non-recursive zip bombs);
- sizes: the uncompressed total (`max_total_bytes`) and each member's compression ratio
  (`max_ratio`, once a member passes `ratio_grace_bytes`) — first from the central directory,
  then again on the bytes actually inflated, where the copy stops at the limit;
- CRC-32: `zipfile` checks it when a member has been read to its end; a mismatch, like any
  other corrupt data, refuses the member.

Members whose suffix marks them as images must start with the signature of a PNG, JPEG, BMP,
TIFF or PBM/PGM/PPM file, and the pixel size in their header (PNG IHDR, JPEG SOFn, BMP info
header, TIFF first IFD, Netpbm header) may not exceed `max_image_pixels`: checked before any
decoder sees the file. A header that cannot be read (truncated, corrupt) is left for the
decoder to report. Folders, macOS metadata (`__MACOSX/`, `._*`) and — when asked — members
that are not images are skipped, each with a reason.

Every refusal is a `ValueError` naming the member; nothing of the archive is left on disk then.
"""

from __future__ import annotations

import os
import re
import shutil
import stat
import struct
import zipfile
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

from .image_header import IMAGE_FORMATS, image_format, read_image_header

#: longest path component the common file systems store (ext4, XFS, APFS, NTFS: 255)
MAX_COMPONENT_BYTES = 255
#: compression methods a member may use
METHODS = {zipfile.ZIP_STORED: "stored", zipfile.ZIP_DEFLATED: "deflate"}
_CHUNK = 1 << 16
#: JPEG segments before the frame header: real files have a handful (APPn, DQT, DHT, COM)


@dataclass(frozen=True)
class ZipLimits:
    """Bounds of `extract_zip`.

    Attributes:
        max_members: entries in the central directory (5000: five times the largest campaign
            of the shipped datasets, 1000 poses, and far below where per-file work matters).
        max_total_bytes: uncompressed bytes of all extracted members together.
        max_ratio: uncompressed / compressed size of one member (100:1, the usual zip-bomb
            threshold; images are compressed already and deflate 1-5:1 — a 500 MiB member
            of zeros deflates about 1030:1), applied once a member passes `ratio_grace_bytes`.
        max_name_chars: length of a member's name as stored.
        max_image_pixels: width x height of an image member (50 MP: above the largest
            machine-vision sensors in common use; a grey decode of it is 50 MB).
    """

    max_members: int = 5_000
    max_total_bytes: int = 4 * 1024**3
    max_ratio: float = 100.0
    ratio_grace_bytes: int = 1 << 20
    max_name_chars: int = 255
    max_image_pixels: int = 50_000_000


@dataclass(frozen=True)
class ExtractedZip:
    """What `extract_zip` wrote (regular files, in archive order) and what it skipped, why."""

    files: tuple[Path, ...]
    skipped: tuple[tuple[str, str], ...]


def extract_zip(archive: str | os.PathLike[str], destination: str | os.PathLike[str], *,
                limits: ZipLimits = ZipLimits(), image_suffixes: Sequence[str] = (), others: bool = True,
                label: str | None = None) -> ExtractedZip:
    """Unpack the zip `archive` into `destination` (see the module docstring for the checks).

    Args:
        archive: path of the zip file.
        destination: folder to unpack into (created when missing; a file already there is never
            overwritten).
        limits: the bounds.
        image_suffixes: lower-case suffixes ('.png', ...) of members checked as images.
        others: unpack members that are not images too; False skips them with a reason.
        label: how messages name the archive (default: "zip archive '<path>'").

    Raises:
        ValueError: not a zip file, or a member refused (named); nothing is left unpacked.
    """
    label = label or f"zip archive {str(archive)!r}"
    suffixes = tuple(s.lower() for s in image_suffixes)
    try:
        zf = zipfile.ZipFile(archive)
        size = os.path.getsize(archive)
    except (zipfile.BadZipFile, OSError, EOFError, ValueError, NotImplementedError, struct.error) as exc:
        raise ValueError(f"cannot open {label}: {exc}") from None
    with zf:
        keep, skipped = _plan(zf, size, Path(destination), label, limits, suffixes, others)
        return ExtractedZip(_unpack(zf, keep, Path(destination), label, limits), tuple(skipped))


@dataclass(frozen=True)
class _Member:
    info: zipfile.ZipInfo
    parts: tuple[str, ...]
    image: bool


def _shown(name: str) -> str:
    return repr(name) if len(name) <= 60 else repr(name[:60]) + "…"


def _plan(zf: zipfile.ZipFile, size: int, dest: Path, label: str, limits: ZipLimits, suffixes: tuple[str, ...],
          others: bool) -> tuple[list[_Member], list[tuple[str, str]]]:
    """Every check that needs no member data: the members to unpack and the skipped ones."""
    members = zf.infolist()
    if len(members) > limits.max_members:
        raise ValueError(f"{label} holds {len(members)} members, at most {limits.max_members} are accepted")
    files: dict[str, str] = {}
    folders: dict[str, str] = {}
    keep: list[_Member] = []
    skipped: list[tuple[str, str]] = []
    root = dest.resolve()
    for info in members:
        name, shown = info.filename, _shown(info.filename)
        parts = _name_parts(info, label, limits)
        key = "/".join(parts)
        if parts and not (root / key).resolve().is_relative_to(root):
            raise ValueError(f"{label}: member {shown} would be written outside the extraction directory; "
                             f"refusing the archive")
        for k in range(1, len(parts)):
            folders.setdefault("/".join(parts[:k]), name)
        if info.is_dir():
            if key:
                folders.setdefault(key, name)
            skipped.append((name, "a folder: its files are unpacked with their paths"))
            continue
        if key in files:
            raise ValueError(f"{label}: member {shown} appears twice")
        files[key] = name
        if info.flag_bits & 0x1:
            raise ValueError(f"{label}: member {shown} is encrypted: expected unencrypted members")
        if info.compress_type not in METHODS:
            raise ValueError(f"{label}: member {shown} uses compression method {info.compress_type}: expected "
                             + " or ".join(f"{v} ({k})" for k, v in METHODS.items()))
        if parts[0] == "__MACOSX" or parts[-1].startswith("._"):
            skipped.append((name, "macOS metadata (__MACOSX/, ._*), not an image"))
            continue
        image = PurePosixPath(key).suffix.lower() in suffixes
        if not (image or others):
            skipped.append((name, f"not an image file (expected one of {', '.join(suffixes)})"))
            continue
        keep.append(_Member(info, parts, image))
    for key, name in files.items():
        if key in folders:
            raise ValueError(f"{label}: member {_shown(name)} is a file, but {_shown(folders[key])} needs a "
                             f"folder of that name")
    compressed = sum(i.compress_size for i in members)
    if compressed > size:
        raise ValueError(f"{label}: its members' compressed sizes add up to {compressed} bytes, more than the "
                         f"archive's {size}: overlapping or false entries")
    total = sum(m.info.file_size for m in keep)
    if total > limits.max_total_bytes:
        raise ValueError(f"{label} unpacks to {total} bytes, more than {limits.max_total_bytes} bytes")
    for m in keep:
        _check_ratio(m.info, m.info.file_size, label, limits)
    return keep, skipped


def _name_parts(info: zipfile.ZipInfo, label: str, limits: ZipLimits) -> tuple[str, ...]:
    """The normalised path components of a member's name; unsafe names -> ValueError."""
    name, shown = info.filename, _shown(info.filename)
    if len(name) > limits.max_name_chars:
        raise ValueError(f"{label}: member {shown} has a name of {len(name)} characters, at most "
                         f"{limits.max_name_chars} are accepted")
    escapes = (name.startswith("/") or "\\" in name or re.match(r"^[A-Za-z]:", name) is not None
               or ".." in name.split("/") or stat.S_ISLNK(info.external_attr >> 16))
    if escapes:
        raise ValueError(f"{label}: member {shown} would be written outside the extraction directory; "
                         f"refusing the archive")
    if any(ord(c) < 32 or ord(c) == 127 for c in name):
        raise ValueError(f"{label}: member {shown} has control characters in its name")
    parts = tuple(p for p in name.split("/") if p not in ("", "."))
    if not parts and not info.is_dir():
        raise ValueError(f"{label}: member {shown} has an empty name (nothing but '.' and '/'): expected a "
                         f"file name")
    long = [p for p in parts if len(p.encode("utf-8", "surrogateescape")) > MAX_COMPONENT_BYTES]
    if long:
        raise ValueError(f"{label}: member {shown} has a path component of more than {MAX_COMPONENT_BYTES} bytes")
    return parts


def _check_ratio(info: zipfile.ZipInfo, inflated: int, label: str, limits: ZipLimits) -> None:
    if inflated > limits.ratio_grace_bytes and inflated > limits.max_ratio * info.compress_size:
        ratio = inflated / max(info.compress_size, 1)
        raise ValueError(f"{label}: member {_shown(info.filename)} inflates {info.compress_size} bytes to "
                         f"{inflated}{'+' if inflated != info.file_size else ''} (compression ratio {ratio:.0f}:1, "
                         f"at most {limits.max_ratio:g}:1 is accepted)")


def _unpack(zf: zipfile.ZipFile, keep: list[_Member], dest: Path, label: str, limits: ZipLimits) -> tuple[Path, ...]:
    """Stream the members to disk with the limits enforced on the bytes themselves; on any
    failure remove everything this call created."""
    top = dest
    while not top.parent.exists() and top.parent != top:
        top = top.parent
    made_root = not dest.exists()
    created: list[Path] = []
    out: list[Path] = []
    try:
        dest.mkdir(parents=True, exist_ok=True)
        budget = limits.max_total_bytes
        for m in keep:
            target = dest.joinpath(*m.parts)
            for k in range(1, len(m.parts)):
                folder = dest.joinpath(*m.parts[:k])
                if not folder.exists():
                    folder.mkdir()
                    created.append(folder)
            budget -= _copy(zf, m, target, created, label, limits, budget)
            if m.image:
                _check_image(target, m.info, label, limits)
            out.append(target)
    except BaseException:
        if made_root:
            shutil.rmtree(top, ignore_errors=True)
        else:
            for path in reversed(created):
                (path.rmdir if path.is_dir() and not path.is_symlink() else path.unlink)()
        raise
    return tuple(out)


def _copy(zf: zipfile.ZipFile, m: _Member, target: Path, created: list[Path], label: str, limits: ZipLimits,
          budget: int) -> int:
    """Copy one member to `target`, stopping past the total budget or the ratio; bytes written."""
    shown = _shown(m.info.filename)
    written = 0
    try:
        with zf.open(m.info) as src:
            data = src.read(_CHUNK)
            if m.image and image_format(data) is None:
                raise ValueError(f"{label}: member {shown} is not a {', '.join(IMAGE_FORMATS[:-1])} or "
                                 f"{IMAGE_FORMATS[-1]} image (it starts with {data[:8]!r})")
            with open(target, "xb") as dst:
                created.append(target)
                while data:
                    written += len(data)
                    if written > budget:
                        raise ValueError(f"{label}: unpacking member {shown} passes {limits.max_total_bytes} "
                                         f"bytes in all: stopped")
                    _check_ratio(m.info, written, label, limits)
                    dst.write(data)
                    data = src.read(_CHUNK)
    except (zipfile.BadZipFile, zlib.error, EOFError) as exc:
        raise ValueError(f"{label}: member {shown} is corrupt: {exc}") from None
    except (RuntimeError, NotImplementedError) as exc:
        raise ValueError(f"{label}: member {shown} cannot be read: {exc}") from None
    except OSError as exc:
        raise ValueError(f"{label}: member {shown} cannot be written: {exc.strerror or exc}") from None
    return written


def _check_image(path: Path, info: zipfile.ZipInfo, label: str, limits: ZipLimits) -> None:
    try:
        header = read_image_header(path)
    except ValueError as exc:
        raise ValueError(f"{label}: member {_shown(info.filename)}: {exc}") from None
    if header is not None and header.pixels > limits.max_image_pixels:
        raise ValueError(f"{label}: member {_shown(info.filename)} is a {header.format} image of {header.width} x "
                         f"{header.height} px, more than the {limits.max_image_pixels / 1e6:g} MP accepted "
                         f"(refused before decoding)")
