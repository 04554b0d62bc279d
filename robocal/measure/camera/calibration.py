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
missing images would look like a good one. A caller that reports every image's status (the
workbench service) passes `skip_unreadable=True` to get them as UNREADABLE instead, and
`progress=` (called before each image; an exception it raises, a cancel, stops the loop),
`recursive=True` (images in subfolders too) and `budget_s=` (each detection's time budget);
`calibrate_detections` is the calibration step alone, on `detect_folder`'s detections.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import DETECT_BUDGET_S
from .campaign import IMAGE_SUFFIXES, read_image
from .detection import Detection, DetectionStatus
from .model import IntrinsicCalibration, calibrate_intrinsics
from .stereo import StereoCalibration, calibrate_stereo
from .targets import Board

MIN_VIEWS = 3     # calibrate_intrinsics / calibrate_stereo need this many views
_DIGITS = re.compile(r"\d+")
#: progress(k, n, name): image k (0-based) of n, about to be read
Progress = Callable[[int, int, str], None]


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


def list_images(folder: str | os.PathLike[str], *, recursive: bool = False) -> list[Path]:
    """The image files directly in `folder` (or anywhere below it: `recursive`), in natural order.

    Raises:
        ValueError: no such folder, or no image file in it.
    """
    d = Path(folder)
    if not d.is_dir():
        raise ValueError(f"image folder {str(d)!r} does not exist or is not a folder")
    found = d.rglob("*") if recursive else d.iterdir()
    files = sorted((p for p in found if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES),
                   key=lambda p: natural_key(p.relative_to(d).as_posix()))
    if not files:
        raise ValueError(f"no image files ({', '.join(IMAGE_SUFFIXES)}) in folder {str(d)!r}")
    return files


def detect_folder(folder: str | os.PathLike[str], board: Board, *, budget_s: float = DETECT_BUDGET_S,
                  progress: Progress | None = None, recursive: bool = False, skip_unreadable: bool = False
                  ) -> tuple[tuple[int, int], dict[str, Detection]]:
    """((width, height) px, {file name: Detection}) for every image in `folder`.

    Args:
        folder, recursive: as `list_images`; names are paths relative to `folder` ('a/b.png').
        board: the target; budget_s: each image's detection time budget, s (`Chessboard.detect`).
        progress: called as progress(k, n, name) before image k of n is read; an exception it
            raises (a cancel) stops the loop and propagates.
        skip_unreadable: an unreadable file, or one whose size differs from the first readable
            image's, gets status UNREADABLE with the reason instead of raising (for callers
            that report every image's status).

    Raises:
        ValueError: as `list_images`, an unreadable image, or images of different sizes (with
            `skip_unreadable`: only when no image is readable).
    """
    size: tuple[int, int] | None = None
    out: dict[str, Detection] = {}
    paths = list_images(folder, recursive=recursive)
    for k, path in enumerate(paths):
        name = path.relative_to(folder).as_posix()
        if progress is not None:
            progress(k, len(paths), name)
        try:
            image = read_image(path)
        except ValueError as exc:
            if not skip_unreadable:
                raise
            out[name] = Detection(DetectionStatus.UNREADABLE, reason=str(exc))
            continue
        shape = (image.shape[1], image.shape[0])
        if size is not None and shape != size:
            where = "" if skip_unreadable else f" in {str(folder)!r}"
            why = (f"image {name!r}{where} is {shape[0]} x {shape[1]} px, the folder's first image "
                   f"{size[0]} x {size[1]}: one camera per folder")
            if not skip_unreadable:
                raise ValueError(why)
            out[name] = Detection(DetectionStatus.UNREADABLE, reason=why)
            continue
        size = shape
        out[name] = board.detect(image, budget_s=budget_s)
    if size is None:
        why = "; ".join(f"{n}: {d.reason}" for n, d in list(out.items())[:3])
        raise ValueError(f"no readable image in folder {str(folder)!r} ({why})")
    return size, out


def _too_few(what: str, found: int, total: int, statuses: list[tuple[str, str]]) -> ValueError:
    why = "; ".join(f"{name}: {reason}" for name, reason in statuses[:3])
    more = f"; … {len(statuses) - 3} more" if len(statuses) > 3 else ""
    return ValueError(f"{what}: the board was found in {found} of {total} images, at least {MIN_VIEWS} are "
                      f"needed ({why}{more})")


def calibrate_folder(folder: str | os.PathLike[str], board: Board, *, model: str = "k1k2",
                     budget_s: float = DETECT_BUDGET_S, progress: Progress | None = None, recursive: bool = False,
                     skip_unreadable: bool = False) -> FolderCalibration:
    """Intrinsic calibration from the images in `folder` (see the module docstring).

    Args:
        budget_s, progress, recursive, skip_unreadable: as `detect_folder`.

    Raises:
        ValueError: bad folder or image files, an unknown model, fewer than 3 images with the board.
    """
    size, detections = detect_folder(folder, board, budget_s=budget_s, progress=progress, recursive=recursive,
                                     skip_unreadable=skip_unreadable)
    return calibrate_detections(detections, board, size, model=model, folder=str(folder))


def calibrate_detections(detections: dict[str, Detection], board: Board, image_size: tuple[int, int], *,
                         model: str = "k1k2", folder: str = "", label: str | None = None) -> FolderCalibration:
    """Zhang calibration from the ok detections of `detect_folder` (partial views: their ids).

    Args:
        detections: {image name: Detection}; image_size: (width, height) px.
        folder: where the images came from (the result's `folder`).
        label: what the images are, for the messages (default: "folder '<folder>'").

    Raises:
        ValueError: an unknown model, fewer than 3 ok detections (the message says why each
            image failed), or calibrate_intrinsics' refusals.
    """
    used = [name for name, d in detections.items() if d.found]
    if len(used) < MIN_VIEWS:
        raise _too_few(f"folder {folder!r}" if label is None else label, len(used), len(detections),
                       [(n, d.reason) for n, d in detections.items() if not d.found])
    p = board.object_points()
    cal = calibrate_intrinsics(p, [_points(detections[n]) for n in used], image_size, model=model,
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
    cal_l = calibrate_detections(det_l, board, size_l, model=model, folder=str(left))
    cal_r = calibrate_detections(det_r, board, size_r, model=model, folder=str(right))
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
