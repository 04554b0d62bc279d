"""Camera campaign schemas: the upload's JSON parts (intrinsics, board), its form options, the
per-image report. Pixels are `_px`, lengths `_mm`; the stored poses are mm / rad as everywhere."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator, model_validator

from robocal.measure.camera import DISTORTION_MODELS, CameraIntrinsics, Charuco, Chessboard, CircleGrid
from robocal.measure.camera.charuco import DEFAULT_DICTIONARY, aruco_dictionary

from .campaigns import CampaignRead
from .jobs import JobRead


# --- the upload's JSON parts -----------------------------------------------------------------
class IntrinsicsIn(BaseModel):
    """A calibrated camera: OpenCV's pinhole + Brown–Conrady model, pixels."""

    model_config = ConfigDict(extra="forbid")

    fx: float = Field(gt=0, description="focal length along x, px")
    fy: float = Field(gt=0, description="focal length along y, px")
    cx: float = Field(description="principal point x, px (centre of the top-left pixel is 0)")
    cy: float = Field(description="principal point y, px")
    k1: float = 0.0
    k2: float = 0.0
    p1: float = 0.0
    p2: float = 0.0
    k3: float = 0.0
    width: int = Field(ge=2, description="image width, px")
    height: int = Field(ge=2, description="image height, px")
    unit: Literal["px"] = "px"

    @model_validator(mode="before")
    @classmethod
    def _image_size(cls, value: Any) -> Any:
        # "image_size": [width, height] (OpenCV's order) is accepted for width / height
        if isinstance(value, dict) and "image_size" in value:
            value = dict(value)
            size = value.pop("image_size")
            if not (isinstance(size, (list, tuple)) and len(size) == 2):
                raise ValueError(f"image_size: expected [width, height] in px, got {size!r}")
            value.setdefault("width", size[0])
            value.setdefault("height", size[1])
        return value

    def to_robocal(self) -> CameraIntrinsics:
        return CameraIntrinsics(self.fx, self.fy, self.cx, self.cy, self.width, self.height,
                                (self.k1, self.k2, self.p1, self.p2, self.k3))


class ChessboardIn(BaseModel):
    """A chessboard with `cols` x `rows` inner corners (one count even, one odd)."""

    model_config = ConfigDict(extra="forbid")

    type: Literal["chessboard"]
    cols: int = Field(ge=2, le=100)
    rows: int = Field(ge=2, le=100)
    square_mm: float = Field(gt=0)
    margin_mm: float | None = Field(default=None, gt=0, description="white border, default one square")

    def to_robocal(self) -> Chessboard:
        return Chessboard(self.cols, self.rows, self.square_mm, self.margin_mm)


class CircleGridIn(BaseModel):
    """OpenCV's asymmetric circle grid: `rows` rows of `cols` dots."""

    model_config = ConfigDict(extra="forbid")

    type: Literal["circle_grid"]
    cols: int = Field(ge=2, le=100)
    rows: int = Field(ge=2, le=100)
    spacing_mm: float = Field(gt=0, description="row pitch (half the in-row pitch)")
    diameter_mm: float = Field(gt=0)
    margin_mm: float | None = Field(default=None, gt=0, description="default 1.5 spacings")

    def to_robocal(self) -> CircleGrid:
        return CircleGrid(self.cols, self.rows, self.spacing_mm, self.diameter_mm, self.margin_mm)


class CharucoIn(BaseModel):
    """A ChArUco board of `cols` x `rows` squares (not corners: (cols-1)(rows-1) inner corners,
    each identified by itself, so partial views measure poses)."""

    model_config = ConfigDict(extra="forbid")

    type: Literal["charuco"]
    cols: int = Field(ge=3, le=100, description="squares per row")
    rows: int = Field(ge=3, le=100, description="squares per column")
    square_mm: float = Field(gt=0, le=10_000, description="side of one square")
    marker_mm: float = Field(gt=0, le=10_000, description="side of one ArUco marker (black border included), "
                                                          "< square_mm")
    dictionary: str = Field(default=DEFAULT_DICTIONARY, min_length=1, max_length=40, pattern=r"^[A-Za-z0-9_]+$",
                            description="OpenCV's predefined ArUco dictionary, e.g. DICT_5X5_100, DICT_6X6_250, "
                                        "DICT_APRILTAG_36h11")
    margin_mm: float | None = Field(default=None, gt=0, le=10_000, description="white border, default one square")

    @field_validator("marker_mm")
    @classmethod
    def _marker_fits(cls, value: float, info: ValidationInfo) -> float:
        square = info.data.get("square_mm")
        if square is not None and value >= square:
            raise ValueError(f"expected marker_mm < square_mm {square:g}")
        return value

    @field_validator("dictionary")
    @classmethod
    def _known_dictionary(cls, value: str) -> str:
        return aruco_dictionary(value)[0]      # OpenCV's name; ValueError listing the names

    def to_robocal(self) -> Charuco:
        return Charuco(self.cols, self.rows, self.square_mm, self.marker_mm, self.dictionary, self.margin_mm)


BoardIn = Annotated[ChessboardIn | CircleGridIn | CharucoIn, Field(discriminator="type")]


class ImageUploadOptions(BaseModel):
    """The plain form fields of `POST /api/campaigns/{id}/images` (all optional)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    joint_unit: Literal["deg", "rad"] | None = Field(
        default=None, description="unit of unsuffixed joint columns q1..qN (suffixed ones, q1_deg, say their own)")
    max_rms_px: float = Field(default=1.0, gt=0, le=100, description="PnP fits worse than this are 'pnp failed'")
    distortion_model: Literal[tuple(DISTORTION_MODELS)] = Field(  # type: ignore[valid-type]  # robocal's DISTORTION_MODELS, read at run time
        default="k1k2", description="free distortion terms when calibrating from calibration_images")


# --- responses -------------------------------------------------------------------------------
class ImageRead(BaseModel):
    """One image and what became of it."""

    file: str
    status: str = Field(description="ok | not found | too few points | pnp failed | unreadable file | "
                                    "missing file | unlisted")
    reason: str = Field(description="why it was skipped ('' when ok)")
    reprojection_rms_px: float | None = Field(description="RMS reprojection error of its fit, px (ok images)")
    n_points: int | None = Field(default=None, description="board points found (ok images; fewer than the board "
                                                           "has in a partial ChArUco view); null in reports "
                                                           "stored before it was recorded")


class CalibrationRead(BaseModel):
    """Zhang calibration from the uploaded calibration views."""

    model: str = Field(description="free distortion terms")
    rms_px: float = Field(description="RMS reprojection error over all points, px")
    n_images: int
    n_used: int
    std: dict[str, float | None] = Field(description="standard deviations of fx, fy, cx, cy (px), k1 … k3")
    images: list[ImageRead]
    board_points: int | None = Field(default=None, description="target points on the whole board")


class CameraRead(BaseModel):
    """The camera the campaign's images were measured with (pixels)."""

    fx: float
    fy: float
    cx: float
    cy: float
    k1: float
    k2: float
    p1: float
    p2: float
    k3: float
    width: int
    height: int
    unit: Literal["px"] = "px"
    source: Literal["given", "calibrated"]
    calibration: CalibrationRead | None = None


class ImageList(BaseModel):
    items: list[ImageRead]
    counts: dict[str, int] = Field(description="images per status, plus 'total' (listed) and 'unlisted'")
    camera: CameraRead | None
    job_id: int | None = Field(description="the camera_import job of the last upload")


class ImportStarted(BaseModel):
    campaign: CampaignRead
    job: JobRead
