"""Camera measurement (OpenCV): camera model and calibration, boards, synthetic images, board
pose by PnP, flange-camera and stereo campaigns as 6D measurement sets, campaign import.

    >>> from robocal.measure.camera import CameraIntrinsics, Chessboard, Renderer
    >>> cam = CameraIntrinsics(fx=800, fy=800, cx=319.5, cy=239.5, width=640, height=480)

OpenCV is the optional `camera` extra. The names below load on first use (PEP 562), so that
importing this package — `robocal camera --help`, `robocal.measure.camera.commands` — works
without OpenCV; using one of them without OpenCV raises ModuleNotFoundError for cv2.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .board import Chessboard, CircleGrid
    from .calibration import FolderCalibration, ImageStatus, StereoFolderCalibration, calibrate_folder, calibrate_pairs
    from .campaign import (
        CameraCampaign,
        ImageRecord,
        import_campaign,
        measure_image,
        read_image,
        read_joint_table,
        safe_extract,
        write_campaign,
    )
    from .charuco import Charuco
    from .detection import Detection, DetectionStatus
    from .model import (
        DISTORTION_MODELS,
        CameraIntrinsics,
        IntrinsicCalibration,
        calibrate_intrinsics,
        project_board,
        reprojection_rms,
    )
    from .pose import (
        BoardPose,
        PoseError,
        board_pose_errors,
        camera_measurements,
        estimate_board_pose,
        hand_eye,
        pose_measurements,
        with_hand_eye,
    )
    from .render import Renderer, look_at
    from .stereo import StereoCalibration, StereoRig, calibrate_stereo
    from .targets import Board, parse_board

#: default time budget of one image's board search, s (`Chessboard.detect`'s optional last step
#: runs only if predicted to fit); a plain number here, so that reading it needs no OpenCV
DETECT_BUDGET_S = 2.0

_HOME = {
    "board": ("Chessboard", "CircleGrid"),
    "calibration": ("FolderCalibration", "ImageStatus", "StereoFolderCalibration", "calibrate_folder",
                    "calibrate_pairs"),
    "campaign": ("CameraCampaign", "ImageRecord", "import_campaign", "measure_image", "read_image",
                 "read_joint_table", "safe_extract", "write_campaign"),
    "charuco": ("Charuco",),
    "detection": ("Detection", "DetectionStatus"),
    "model": ("DISTORTION_MODELS", "CameraIntrinsics", "IntrinsicCalibration", "calibrate_intrinsics",
              "project_board", "reprojection_rms"),
    "pose": ("BoardPose", "PoseError", "board_pose_errors", "camera_measurements", "estimate_board_pose",
             "hand_eye", "pose_measurements", "with_hand_eye"),
    "render": ("Renderer", "look_at"),
    "stereo": ("StereoCalibration", "StereoRig", "calibrate_stereo"),
    "targets": ("Board", "parse_board"),
}
_MODULE_OF = {name: module for module, names in _HOME.items() for name in names}

__all__ = [
    "DETECT_BUDGET_S", "DISTORTION_MODELS", "Board", "BoardPose", "CameraCampaign", "CameraIntrinsics", "Charuco",
    "Chessboard", "CircleGrid", "Detection", "DetectionStatus", "FolderCalibration", "ImageRecord", "ImageStatus",
    "IntrinsicCalibration", "PoseError", "Renderer", "StereoCalibration", "StereoFolderCalibration", "StereoRig",
    "board_pose_errors", "calibrate_folder", "calibrate_intrinsics", "calibrate_pairs", "calibrate_stereo",
    "camera_measurements", "estimate_board_pose", "hand_eye", "import_campaign", "look_at", "measure_image",
    "parse_board", "pose_measurements", "project_board", "read_image", "read_joint_table", "reprojection_rms",
    "safe_extract", "with_hand_eye", "write_campaign",
]


def __getattr__(name: str) -> Any:
    """Load a public name's module on first use (which imports OpenCV)."""
    module = _MODULE_OF.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value            # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
