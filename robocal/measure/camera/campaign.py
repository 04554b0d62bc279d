"""Camera campaign import: a folder or zip of images plus a joint table, with per-image status.

The joint table is a CSV with one row per image:

    image,q1_deg,q2_deg,...,q6_deg          units in the column names (_deg, _rad, _mrad; _mm
    pose_000.png,12.5,-30.1,...             for prismatic joints), or plain q1..qN with
                                            `joint_unit=` given — never guessed

Every listed image gets a status (`DetectionStatus`): ok, not found, too few points, pnp
failed, unreadable file (not a decodable image; the reason names the file), missing file.
Only ok images enter the measurement set; the others are reported, never silently used.
Images in the folder that the table does not list are reported as `unlisted`.

A zip is extracted into a directory by `robocal.io.archive.extract_zip`, after checking
*every* member first: absolute paths, drive letters, backslashes, '..' components, symbolic
links, a name that resolves outside the directory, colliding or over-long names, encrypted or
unsupported members refuse the whole archive (ValueError naming the member); so do a total
uncompressed size over `max_unzipped_bytes`, a member compressed more than 100:1 and a bad CRC.
"""

from __future__ import annotations

import contextlib
import os
import re
import tempfile
import zipfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from ...io.archive import ZipLimits, extract_zip
from ...io.csvtable import Source, read_csv_table
from ...typing import ArrayLike, FloatArray
from ...units import ANGLE_UNITS, LENGTH_UNITS, Quantity, angle_scale, scale_for
from ..sets import MeasurementSet
from . import DETECT_BUDGET_S
from .detection import Detection, DetectionStatus
from .model import CameraIntrinsics
from .pose import BoardPose, PoseError, camera_measurements, estimate_board_pose
from .targets import Board

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm")
MAX_UNZIPPED_BYTES = 4 * 1024**3


@dataclass(frozen=True, eq=False)
class ImageRecord:
    """One listed image and what became of it.

    Attributes:
        name: file name as listed in the joint table.
        q: (n_joints,) joint values, rad (mm for prismatic joints).
        status: ok or why the image is skipped; reason: the sentence for the report.
        detection: the board points found (None when the file could not be read).
        pose: the PnP board pose (None unless ok).
    """

    name: str
    q: FloatArray
    status: DetectionStatus
    reason: str = ""
    detection: Detection | None = None
    pose: BoardPose | None = None


@dataclass(frozen=True, eq=False)
class CameraCampaign:
    """An imported flange-camera campaign."""

    records: tuple[ImageRecord, ...]
    unlisted: tuple[str, ...] = ()
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> tuple[ImageRecord, ...]:
        return tuple(r for r in self.records if r.status is DetectionStatus.OK)

    @property
    def skipped(self) -> tuple[ImageRecord, ...]:
        return tuple(r for r in self.records if r.status is not DetectionStatus.OK)

    def counts(self) -> dict[str, int]:
        """{'total', 'ok', 'not found', 'too few points', 'pnp failed', 'unreadable file',
        'missing file', 'unlisted'}: numbers of images."""
        out = {"total": len(self.records)}
        out.update({s.value: sum(r.status is s for r in self.records) for s in DetectionStatus})
        out["unlisted"] = len(self.unlisted)
        return out

    def report(self) -> list[dict[str, Any]]:
        """One row per listed image: name, status, reason, board points found, reprojection RMS
        (px, ok images)."""
        return [{"image": r.name, "status": r.status.value, "reason": r.reason,
                 "points": 0 if r.detection is None else r.detection.n_points,
                 "rms_px": None if r.pose is None else r.pose.rms_px} for r in self.records]

    def measurements(self) -> MeasurementSet:
        """T_board_cam of the ok images as a 6D MeasurementSet (ids = image names).

        Raises:
            ValueError: no image is ok (the message counts the reasons).
        """
        good = self.ok
        if not good:
            raise ValueError(f"no usable image in the campaign: {self.counts()}")
        poses = [r.pose for r in good if r.pose is not None]
        assert len(poses) == len(good), "an ok image has its board pose"
        return camera_measurements(np.stack([r.q for r in good]), poses, ids=[r.name for r in good], meta=self.meta)


def read_image(path: str | os.PathLike[str]) -> NDArray[np.uint8]:
    """An image file as an 8-bit grey array (H, W).

    Raises:
        ValueError: the file does not exist or cannot be decoded (naming the file).
    """
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"image file {str(p)!r} does not exist")
    data = np.fromfile(p, dtype=np.uint8)
    img = None
    if data.size:
        # the decoders log their complaints to stderr; the error raised here says it instead
        level = cv2.utils.logging.getLogLevel()
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
        try:
            img = cv2.imdecode(data, cv2.IMREAD_GRAYSCALE)
        finally:
            cv2.utils.logging.setLogLevel(level)
    if img is None:
        raise ValueError(f"cannot decode image file {p.name!r} ({data.size} bytes): not an image "
                         f"format OpenCV reads, or the file is truncated/corrupt")
    return np.asarray(img, dtype=np.uint8)   # IMREAD_GRAYSCALE decodes to 8 bits: no copy


_UNIT_SUFFIX = re.compile(r"^(?:q|joint_?)(\d+)(?:_([a-z]+))?$", re.IGNORECASE)


def read_joint_table(source: Source, *, joint_unit: str | None = None, image_column: str = "image",
                     n_joints: int | None = None) -> tuple[list[str], FloatArray]:
    """(image names, q (N, n_joints) rad/mm) from a joint CSV (see the module docstring).

    Raises:
        ValueError: no image column, no or non-consecutive joint columns, undeclared or
            unknown units, duplicate image names, wrong joint count, bad numbers.
    """
    table = read_csv_table(source)
    names = [str(n) for n in table.unique_ids(image_column)]
    joints = {}
    for h in table.header:
        m = _UNIT_SUFFIX.match(h)
        if m:
            joints[int(m.group(1))] = (h, m.group(2))
    if not joints or sorted(joints) != list(range(1, len(joints) + 1)):
        raise ValueError(f"{table.source}: expected joint columns q1..qN (e.g. q1_deg), "
                         f"got header {list(table.header)}")
    if n_joints is not None and len(joints) != n_joints:
        raise ValueError(f"{table.source}: expected {n_joints} joint columns, got {len(joints)}")
    cols = []
    for j in range(1, len(joints) + 1):
        col, unit = joints[j]
        unit = unit or joint_unit
        if unit is None:
            raise ValueError(f"{table.source}: column {col!r} declares no unit: name it {col}_deg / {col}_rad "
                             f"or pass joint_unit")
        kind: Quantity | None = "angle" if unit in ANGLE_UNITS else "length" if unit in LENGTH_UNITS else None
        if kind is None:
            raise ValueError(f"{table.source}: column {col!r}: unknown unit {unit!r}, expected one of "
                             f"{sorted(ANGLE_UNITS) + sorted(LENGTH_UNITS)}")
        cols.append(table.numbers(col) * scale_for(kind, unit))
    return names, np.column_stack(cols)


def safe_extract(archive: str | os.PathLike[str], destination: str | os.PathLike[str], *,
                 max_unzipped_bytes: int = MAX_UNZIPPED_BYTES) -> list[Path]:
    """Extract a zip into `destination` with robocal's `extract_zip` (see `robocal.io.archive`:
    names, member count, sizes and compression ratio, encryption and methods, CRC).

    Returns:
        The extracted regular files.

    Raises:
        ValueError: not a zip file, or a member that would leave `destination` or is otherwise
            refused (named; nothing is extracted then), or too large.
    """
    limits = ZipLimits(max_total_bytes=max_unzipped_bytes)
    return list(extract_zip(archive, destination, limits=limits, label=f"campaign archive {str(archive)!r}").files)


def measure_image(name: str, q: FloatArray, image: NDArray[np.uint8] | None, board: Board,
                  intrinsics: CameraIntrinsics, *, max_rms_px: float = 1.0, reason: str = "",
                  budget_s: float = DETECT_BUDGET_S) -> ImageRecord:
    """Detect the board (within `budget_s` s) and estimate its pose in one image (None:
    unreadable, with `reason`)."""
    if image is None:
        return ImageRecord(name, q, DetectionStatus.UNREADABLE, reason)
    if image.shape[:2] != (intrinsics.height, intrinsics.width):
        return ImageRecord(name, q, DetectionStatus.UNREADABLE,
                           f"image {name!r} is {image.shape[1]} x {image.shape[0]} px, the camera "
                           f"{intrinsics.width} x {intrinsics.height}")
    det = board.detect(image, budget_s=budget_s)
    if not det.found:
        return ImageRecord(name, q, det.status, det.reason, det)
    p_board, uv = det.matched(board.object_points())   # all points, or a ChArUco view's subset
    try:
        pose = estimate_board_pose(intrinsics, p_board, uv, max_rms_px=max_rms_px)
    except PoseError as exc:
        return ImageRecord(name, q, DetectionStatus.PNP_FAILED, str(exc), det)
    return ImageRecord(name, q, DetectionStatus.OK, "", det, pose)


def import_campaign(source: str | os.PathLike[str], board: Board, intrinsics: CameraIntrinsics, *,
                    joints: str | os.PathLike[str] = "joints.csv", joint_unit: str | None = None,
                    n_joints: int | None = None, max_rms_px: float = 1.0,
                    extract_to: str | os.PathLike[str] | None = None, budget_s: float = DETECT_BUDGET_S,
                    progress: Callable[[int, int, str], None] | None = None) -> CameraCampaign:
    """Import a flange-camera campaign from a folder or a .zip.

    Args:
        source: folder, or zip archive, holding the images (and normally the joint table).
        board, intrinsics: the target and the calibrated camera.
        joints: the joint table: a name inside `source`, or a path to a file elsewhere.
        joint_unit: unit of unsuffixed joint columns ('deg', 'rad', …).
        n_joints: if given, the expected number of joint columns.
        max_rms_px: PnP fits worse than this are 'pnp failed'.
        extract_to: where a zip is unpacked (default: a temporary directory, removed after).
        budget_s: each image's board detection time budget, s (`Chessboard.detect`).
        progress: called as progress(k, n, name) before listed image k of n is looked at
            (readable files only); an exception it raises (a cancel) stops the import.

    Raises:
        ValueError: unreadable joint table or archive, unsafe zip member names.
    """
    src = Path(source)
    options = (board, intrinsics, joints, joint_unit, n_joints, max_rms_px, src, budget_s, progress)
    if src.is_dir():
        return _import_folder(src, *options)
    if not (src.is_file() and zipfile.is_zipfile(src)):
        raise ValueError(f"campaign source {str(src)!r} is neither a folder nor a zip archive")
    where = (contextlib.nullcontext(extract_to) if extract_to is not None
             else tempfile.TemporaryDirectory(prefix="robocal-campaign-"))
    with where as dest:
        safe_extract(src, dest)
        return _import_folder(Path(dest), *options)


def _import_folder(folder: Path, board: Board, intrinsics: CameraIntrinsics, joints: str | os.PathLike[str],
                   joint_unit: str | None, n_joints: int | None, max_rms_px: float, origin: Path, budget_s: float,
                   progress: Callable[[int, int, str], None] | None) -> CameraCampaign:
    table = Path(joints)
    if not table.is_absolute() and (folder / table).is_file():
        table = folder / table
    if not table.is_file():
        raise ValueError(f"joint table {str(joints)!r} not found in {str(origin)!r} or as a path")
    names, q = read_joint_table(table, joint_unit=joint_unit, n_joints=n_joints)
    records = []
    for k, (name, qk) in enumerate(zip(names, q, strict=True)):
        path = (folder / name).resolve()
        if not path.is_relative_to(folder.resolve()):
            records.append(ImageRecord(name, qk, DetectionStatus.MISSING,
                                       f"image name {name!r} points outside the campaign"))
            continue
        if not path.is_file():
            records.append(ImageRecord(name, qk, DetectionStatus.MISSING,
                                       f"image file {name!r} is not in the campaign"))
            continue
        try:
            image, why = read_image(path), ""
        except ValueError as exc:
            image, why = None, str(exc)
        if image is not None and progress is not None:
            progress(k, len(names), name)
        records.append(measure_image(name, qk, image, board, intrinsics, max_rms_px=max_rms_px, reason=why,
                                     budget_s=budget_s))
    listed = {str(PurePosixPath(n)) for n in names}
    found = sorted(str(p.relative_to(folder).as_posix()) for p in folder.rglob("*")
                   if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
    meta = {"source": str(origin), "joint_table": table.name, "board": repr(board),
            "camera": intrinsics.as_dict()}
    return CameraCampaign(tuple(records), tuple(n for n in found if n not in listed), meta)


def write_campaign(folder: str | os.PathLike[str], names: Sequence[str], images: Sequence[NDArray[np.uint8] | bytes],
                   q: ArrayLike, *, joint_unit: str = "deg") -> Path:
    """Write images (arrays as PNG, or raw bytes as given) and `joints.csv` (q rad → joint_unit).

    Returns:
        The joint table's path.
    """
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    q = np.asarray(q, dtype=float)
    if len(names) != len(images) or q.shape[0] != len(names):
        raise ValueError(f"expected as many names, images and joint rows, "
                         f"got {len(names)}, {len(images)}, {q.shape[0]}")
    scale = angle_scale(joint_unit)
    for name, img in zip(names, images, strict=True):
        if isinstance(img, (bytes, bytearray)):
            (out / name).write_bytes(bytes(img))
        elif not cv2.imwrite(str(out / name), img):
            raise ValueError(f"could not write image {name!r}")
    header = ["image"] + [f"q{j + 1}_{joint_unit}" for j in range(q.shape[1])]
    lines = [",".join(header)] + [",".join([n] + [repr(float(v)) for v in row / scale])
                                  for n, row in zip(names, q, strict=True)]
    path = out / "joints.csv"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path
