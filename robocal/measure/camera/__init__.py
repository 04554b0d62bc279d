"""Camera measurement (OpenCV): camera model and calibration, boards, synthetic images, board
pose by PnP, flange-camera and stereo campaigns as 6D measurement sets, campaign import.

    >>> from robocal.measure.camera import CameraIntrinsics, Chessboard, Renderer
    >>> cam = CameraIntrinsics(fx=800, fy=800, cx=319.5, cy=239.5, width=640, height=480)
"""

from .board import Board, Chessboard, CircleGrid, Detection, DetectionStatus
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

__all__ = [
    "DISTORTION_MODELS", "Board", "BoardPose", "CameraCampaign", "CameraIntrinsics", "Chessboard", "CircleGrid",
    "Detection", "DetectionStatus", "ImageRecord", "IntrinsicCalibration", "PoseError", "Renderer", "StereoCalibration",
    "StereoRig", "board_pose_errors", "calibrate_intrinsics", "calibrate_stereo", "camera_measurements",
    "estimate_board_pose", "hand_eye", "import_campaign", "look_at", "measure_image", "pose_measurements",
    "project_board", "read_image", "read_joint_table", "reprojection_rms", "safe_extract", "with_hand_eye",
    "write_campaign",
]
