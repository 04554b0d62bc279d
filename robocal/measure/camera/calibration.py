"""Calibrating from folders of images: one camera's intrinsics, a stereo rig's pairs.

    calibrate_folder(folder, board)          every image file directly in `folder` (.png, .jpg,
                                             …, in natural order: img2 before img10); the board
                                             detected in each, Zhang calibration on the ok ones
    calibrate_pairs(left, right, board)      each camera calibrated on its own folder (every
                                             image with the board, paired or not), then
                                             T_right_left from the pairs in which both images
                                             show it, intrinsics held fixed

Stereo pairs are matched by the last number in the file name: left07.png ↔ right07.png,
cam0/000123.png ↔ cam1/000123.png (leading zeros do not matter). A number found in one folder
only is a refused pair; a file name without a number, or two files with the same number in
one folder, are refused as input (ValueError).

Every image gets a status: ok (with its point count and RMS reprojection error) or why not
(`DetectionStatus`). Files that are not readable images, or whose size differs from the
folder's first image, are errors (ValueError naming the file): a calibration silently
missing images would look like a good one.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .campaign import IMAGE_SUFFIXES, read_image
from .detection import Detection, DetectionStatus
from .model import IntrinsicCalibration, calibrate_intrinsics
from .stereo import StereoCalibration, calibrate_stereo
from .targets import Board

MIN_VIEWS = 3     # calibrate_intrinsics / calibrate_stereo need this many views
_DIGITS = re.compile(r"\d+")


@dataclass(frozen=True)
class ImageStatus:
    """One image and what became of it: status, reason, points found, RMS (px, ok images)."""

    name: str
    status: DetectionStatus
    reason: str = ""
    n_points: int = 0
    rms_px: float | None = None

    def as_dict(self) -> dict[str, Any]:
        return {"image": self.name, "status": self.status.value, "reason": self.reason,
                "points": self.n_points, "rms_px": self.rms_px}


@dataclass(frozen=True, eq=False)
class FolderCalibration:
    """Result of `calibrate_folder`: the calibration, every image's status, the detections."""

    folder: str
    board: Board
    model: str
    calibration: IntrinsicCalibration
    images: tuple[ImageStatus, ...]
    detections: dict[str, Detection]

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready: intrinsics (px; distortion dimensionless) with σ, RMS (px), every image."""
        cal = self.calibration
        return {"folder": self.folder, "board": repr(self.board), "model": self.model,
                "image_size": list(cal.intrinsics.image_size), "intrinsics": dict(cal.intrinsics.as_dict()),
                "std": dict(cal.std), "rms_px": cal.rms_px,
                "images_used": sum(s.status is DetectionStatus.OK for s in self.images),
                "images": [s.as_dict() for s in self.images]}


def natural_key(name: str) -> tuple[Any, ...]:
    """Sort key putting 'img2' before 'img10'."""
    return tuple(int(p) if p.isdigit() else p.lower() for p in re.split(r"(\d+)", name))


def list_images(folder: str | os.PathLike[str]) -> list[Path]:
    """The image files directly in `folder`, in natural order.

    Raises:
        ValueError: no such folder, or no image file in it.
    """
    d = Path(folder)
    if not d.is_dir():
        raise ValueError(f"image folder {str(d)!r} does not exist or is not a folder")
    files = sorted((p for p in d.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES),
                   key=lambda p: natural_key(p.name))
    if not files:
        raise ValueError(f"no image files ({', '.join(IMAGE_SUFFIXES)}) in folder {str(d)!r}")
    return files


def detect_folder(folder: str | os.PathLike[str], board: Board) -> tuple[tuple[int, int], dict[str, Detection]]:
    """((width, height) px, {file name: Detection}) for every image in `folder`.

    Raises:
        ValueError: as `list_images`, an unreadable image, or images of different sizes.
    """
    size: tuple[int, int] | None = None
    out: dict[str, Detection] = {}
    for path in list_images(folder):
        image = read_image(path)
        shape = (image.shape[1], image.shape[0])
        if size is not None and shape != size:
            raise ValueError(f"image {path.name!r} in {str(folder)!r} is {shape[0]} x {shape[1]} px, "
                             f"the folder's first image {size[0]} x {size[1]}: one camera per folder")
        size = shape
        out[path.name] = board.detect(image)
    assert size is not None, "list_images returns at least one file"
    return size, out


def _too_few(what: str, found: int, total: int, statuses: list[tuple[str, str]]) -> ValueError:
    why = "; ".join(f"{name}: {reason}" for name, reason in statuses[:3])
    more = f"; … {len(statuses) - 3} more" if len(statuses) > 3 else ""
    return ValueError(f"{what}: the board was found in {found} of {total} images, at least {MIN_VIEWS} are "
                      f"needed ({why}{more})")


def calibrate_folder(folder: str | os.PathLike[str], board: Board, *, model: str = "k1k2") -> FolderCalibration:
    """Intrinsic calibration from the images in `folder` (see the module docstring).

    Raises:
        ValueError: bad folder or image files, an unknown model, fewer than 3 images with the board.
    """
    size, detections = detect_folder(folder, board)
    return _calibrate(str(folder), board, model, size, detections)


def _calibrate(folder: str, board: Board, model: str, size: tuple[int, int], detections: dict[str, Detection]
               ) -> FolderCalibration:
    used = [name for name, d in detections.items() if d.found]
    if len(used) < MIN_VIEWS:
        raise _too_few(f"folder {folder!r}", len(used), len(detections),
                       [(n, d.reason) for n, d in detections.items() if not d.found])
    p = board.object_points()
    cal = calibrate_intrinsics(p, [_points(detections[n]) for n in used], size, model=model,
                               ids=[detections[n].ids for n in used])
    rms = dict(zip(used, cal.per_image_rms_px.tolist(), strict=True))
    images = tuple(ImageStatus(n, d.status, d.reason, d.n_points, rms.get(n)) for n, d in detections.items())
    return FolderCalibration(folder, board, model, cal, images, detections)


def _points(d: Detection) -> np.ndarray:
    assert d.image_points is not None, "an ok detection has its points"
    return d.image_points


@dataclass(frozen=True)
class PairStatus:
    """One stereo pair: its frame number, file names ('' when missing), RMS (px) or why refused."""

    number: int
    left: str
    right: str
    reason: str = ""
    rms_px: tuple[float, float] | None = None

    def as_dict(self) -> dict[str, Any]:
        return {"number": self.number, "left": self.left, "right": self.right, "reason": self.reason,
                "rms_px": None if self.rms_px is None else list(self.rms_px)}


@dataclass(frozen=True, eq=False)
class StereoFolderCalibration:
    """Result of `calibrate_pairs`: each camera's calibration, the rig, pairs used and refused."""

    left: FolderCalibration
    right: FolderCalibration
    stereo: StereoCalibration
    pairs: tuple[PairStatus, ...]
    refused: tuple[PairStatus, ...]

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready: both cameras, the rig (R, T mm, baseline mm, RMS px), the pairs."""
        T = self.stereo.rig.T_right_left
        return {"left": self.left.as_dict(), "right": self.right.as_dict(),
                "rig": {"R": T[:3, :3].tolist(), "T_mm": T[:3, 3].tolist(), "baseline_mm": self.stereo.rig.baseline_mm,
                        "rms_px": self.stereo.rms_px, "maps": "p_right = R p_left + T"},
                "pairing": "by the last number in the file names", "pairs": [p.as_dict() for p in self.pairs],
                "refused": [p.as_dict() for p in self.refused]}


def frame_numbers(names: list[str], side: str) -> dict[int, str]:
    """{frame number: file name}: the last number in each name's stem.

    Raises:
        ValueError: a name without a number, or two names with the same number.
    """
    out: dict[int, str] = {}
    for name in names:
        digits = _DIGITS.findall(Path(name).stem)
        if not digits:
            raise ValueError(f"{side} image {name!r} has no number in its name: stereo pairs are matched by "
                             f"the last number in the file names (left07.png with right07.png)")
        k = int(digits[-1])
        if k in out:
            raise ValueError(f"{side} images {out[k]!r} and {name!r} have the same number {k}: "
                             f"stereo pairs are matched by the last number in the file names")
        out[k] = name
    return out


def calibrate_pairs(left: str | os.PathLike[str], right: str | os.PathLike[str], board: Board, *,
                    model: str = "k1k2") -> StereoFolderCalibration:
    """Stereo calibration from two folders of images (see the module docstring).

    Raises:
        ValueError: as `calibrate_folder` for either folder, names that cannot be paired, or
            fewer than 3 pairs in which both images show the board.
    """
    size_l, det_l = detect_folder(left, board)
    size_r, det_r = detect_folder(right, board)
    num_l, num_r = frame_numbers(list(det_l), "left"), frame_numbers(list(det_r), "right")
    cal_l = _calibrate(str(left), board, model, size_l, det_l)
    cal_r = _calibrate(str(right), board, model, size_r, det_r)
    used, refused = [], []
    for k in sorted(set(num_l) | set(num_r)):
        nl, nr = num_l.get(k, ""), num_r.get(k, "")
        if not nl or not nr:
            refused.append(PairStatus(k, nl, nr, f"no {'left' if not nl else 'right'} image numbered {k}"))
            continue
        dl, dr = det_l[nl], det_r[nr]
        why = "; ".join(f"{side}: {d.reason}" for side, d in (("left", dl), ("right", dr)) if not d.found)
        common = _common(dl, dr, len(board.object_points())) if not why else 0
        if not why and common < 4:
            why = f"only {common} board points seen in both images"
        if why:
            refused.append(PairStatus(k, nl, nr, why))
        else:
            used.append(PairStatus(k, nl, nr))
    if len(used) < MIN_VIEWS:
        raise _too_few(f"stereo folders {str(left)!r} and {str(right)!r}", len(used), len(used) + len(refused),
                       [(f"pair {p.number}", p.reason) for p in refused])
    stereo = calibrate_stereo(board.object_points(), [_points(det_l[p.left]) for p in used],
                              [_points(det_r[p.right]) for p in used], cal_l.calibration.intrinsics,
                              cal_r.calibration.intrinsics, ids_left=[det_l[p.left].ids for p in used],
                              ids_right=[det_r[p.right].ids for p in used])
    pairs = tuple(PairStatus(p.number, p.left, p.right, "", (float(a), float(b)))
                  for p, (a, b) in zip(used, stereo.per_view_rms_px, strict=True))
    return StereoFolderCalibration(cal_l, cal_r, stereo, pairs, tuple(refused))


def _common(a: Detection, b: Detection, n: int) -> int:
    """Number of board points both detections hold."""
    ia = np.arange(n) if a.ids is None else a.ids
    ib = np.arange(n) if b.ids is None else b.ids
    return len(np.intersect1d(ia, ib))
