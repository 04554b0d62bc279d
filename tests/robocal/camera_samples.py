"""OpenCV's sample stereo chessboard images, the camera tests' real images.

Debian's `opencv-doc` package installs them in /usr/share/doc/opencv-doc/examples/data:
left01.jpg … left14.jpg and right01.jpg … right14.jpg (no 10), 640 × 480 px, a 9 × 6 inner
corner chessboard (OpenCV's left_intrinsics.yml there gives its square as 25 mm). Without
them the tests that need them are SKIPPED with a loud reason, unless ROBOCAL_REQUIRE_CAMERA_DATA=1
(set by `.ci/run`): then they FAIL. ROBOCAL_CAMERA_DATA points elsewhere.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

DATA = Path(os.environ.get("ROBOCAL_CAMERA_DATA", "/usr/share/doc/opencv-doc/examples/data"))
REQUIRE_ENV = "ROBOCAL_REQUIRE_CAMERA_DATA"
NUMBERS = (1, 2, 3, 4, 5, 6, 7, 8, 9, 11, 12, 13, 14)
SQUARE_MM = 25.0
MISSING_REASON = (f"OPENCV'S SAMPLE IMAGES ARE MISSING ({DATA}/left01.jpg …): the camera tests on real images did "
                  f"NOT run. Install Debian's opencv-doc (apt-get install -y opencv-doc); .ci/run does, and sets "
                  f"{REQUIRE_ENV}=1 so that CI fails instead")


def names(side: str) -> list[str]:
    return [f"{side}{k:02d}.jpg" for k in NUMBERS]


def sample_dir() -> Path:
    """The folder of the sample images; skip (or fail under ROBOCAL_REQUIRE_CAMERA_DATA=1) without them."""
    missing = [n for n in names("left") + names("right") if not (DATA / n).is_file()]
    if missing:
        if os.environ.get(REQUIRE_ENV, "").strip() not in ("", "0", "false", "no"):
            pytest.fail(f"{REQUIRE_ENV} is set but {len(missing)} sample images are missing, e.g. "
                        f"{DATA / missing[0]}", pytrace=False)
        pytest.skip(MISSING_REASON)
    return DATA


def stereo_folders(root: Path) -> tuple[Path, Path]:
    """Copies of the samples as two folders left/ and right/ under `root` (the data folder
    also holds left.jpg, right.jpg and a YAML file, which are not calibration views)."""
    data = sample_dir()
    out = []
    for side in ("left", "right"):
        d = root / side
        d.mkdir(parents=True, exist_ok=True)
        for n in names(side):
            shutil.copyfile(data / n, d / n)
        out.append(d)
    return out[0], out[1]
