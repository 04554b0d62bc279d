"""`robocal camera calibrate` and `robocal camera stereo`, the way a user runs them."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import cv2
import numpy as np
import pytest

from robocal.cli import main
from robocal.geometry import invert_transform
from robocal.measure.camera import (
    CameraIntrinsics,
    Charuco,
    Chessboard,
    CircleGrid,
    DetectionStatus,
    Renderer,
    calibrate_folder,
    look_at,
)
from robocal.measure.camera.calibration import detect_folder

from .camera_samples import SQUARE_MM, stereo_folders

VGA = CameraIntrinsics(fx=700.0, fy=702.0, cx=322.4, cy=236.7, width=640, height=480, dist=(-0.25, 0.12, 0, 0, 0))


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def _views(board, n: int, seed: int, partial_every: int = 0) -> list[np.ndarray]:
    """T_cam_board of n tilted views of the board centre, 450–650 mm (every k-th aimed off it)."""
    x0, x1, y0, y1 = board.extent()
    centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        r, tilt, phi = rng.uniform(450.0, 650.0), np.radians(rng.uniform(15.0, 40.0)), rng.uniform(0, 2 * np.pi)
        eye = centre + r * np.array([np.sin(tilt) * np.cos(phi), np.sin(tilt) * np.sin(phi), -np.cos(tilt)])
        aim = rng.uniform(-1, 1, 2) * [130.0, 100.0] if partial_every and k % partial_every == 0 else np.zeros(2)
        out.append(invert_transform(look_at(eye, centre + np.r_[aim, 0.0], np.array([0.0, -1.0, 0.0]),
                                            rng.uniform(-0.4, 0.4))))
    return out


def _write(folder: Path, board, poses, extra: dict[str, np.ndarray] | None = None) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    r = Renderer(VGA, board, supersample=4, blur_px=1.0)
    for k, T in enumerate(poses):
        cv2.imwrite(str(folder / f"view{k + 1}.png"), r.render(T, rng=k))
    for name, image in (extra or {}).items():
        cv2.imwrite(str(folder / name), image)
    return folder


@pytest.fixture(scope="module")
def chessboard_folder(tmp_path_factory) -> Path:
    """8 good views of a 9 × 6 chessboard (30 mm), a blank frame and a board cut by the border."""
    board = Chessboard(9, 6, 30.0)
    cut = np.eye(4)                      # facing the camera, its centre (120, 75) mm on the left border
    cut[:3, 3] = [-120.0 - 480.0 * VGA.cx / VGA.fx, -75.0, 480.0]
    partial = Renderer(VGA, board, blur_px=1.0).render(cut, rng=99)
    return _write(tmp_path_factory.mktemp("chess"), board, _views(board, 8, seed=3),
                  {"view9_blank.png": np.full((480, 640), 90, np.uint8), "view10_cut.png": partial})


def test_calibrate_prints_intrinsics_with_sigma_and_every_image(capsys, chessboard_folder):
    code, out, err = run(capsys, "camera", "calibrate", chessboard_folder, "--board", "chessboard:9x6:30", "--json")
    assert code == 0 and err == ""
    rep = json.loads(out)
    intr, std = rep["intrinsics"], rep["std"]
    # 8 VGA views: the chessboard tests' 0.5 % on f, and the truth within 4σ of OpenCV's σ
    for name in ("fx", "fy"):
        assert abs(intr[name] / getattr(VGA, name) - 1) < 0.005
        assert abs(intr[name] - getattr(VGA, name)) < 4 * std[name] + 0.05
    assert np.hypot(intr["cx"] - VGA.cx, intr["cy"] - VGA.cy) < 1.5 and intr["k1"] == pytest.approx(VGA.k1, rel=0.03)
    assert rep["model"] == "k1k2" and rep["free"] == ["k1", "k2"] and intr["p1"] == intr["k3"] == 0.0
    assert rep["images_used"] == 8 and 0 < rep["rms_px"] < 0.1
    rows = {r["image"]: r for r in rep["images"]}
    assert [r["image"] for r in rep["images"]][:2] == ["view1.png", "view2.png"]      # natural order
    assert rows["view9_blank.png"]["status"] == "not found" and rows["view9_blank.png"]["rms_px"] is None
    assert rows["view10_cut.png"]["status"] == "too few points"
    assert "the board runs out of the image" in rows["view10_cut.png"]["reason"]
    assert all(r["status"] == "ok" and r["points"] == 54 and 0 < r["rms_px"] < 0.15
               for n, r in rows.items() if n.startswith("view") and "_" not in n)
    # the text form says the same
    code, text, _ = run(capsys, "camera", "calibrate", chessboard_folder, "--board", "chessboard:9x6:30")
    assert code == 0
    assert f"fx {intr['fx']:12.3f} ± {std['fx']:.3f} px" in text and "(p1, p2, k3 held at 0)" in text
    assert "8 of 10 images used" in text and "view10_cut.png" in text and "too few points" in text


def test_models(capsys, chessboard_folder):
    rep = json.loads(run(capsys, "camera", "calibrate", chessboard_folder, "--board", "chessboard:9x6:30",
                         "--model", "k1k2p1p2", "--json")[1])
    assert rep["free"] == ["k1", "k2", "p1", "p2"] and rep["intrinsics"]["p1"] != 0.0 and rep["intrinsics"]["k3"] == 0
    assert abs(rep["intrinsics"]["p1"]) < 3e-3                    # the lens has none: p1 ~ 0 within its noise


def test_circle_grid_and_charuco_boards(capsys, tmp_path):
    """The other two boards by their specs; the ChArUco folder holds partial views."""
    circles = CircleGrid(4, 7, 25.0, 12.5)
    rep = json.loads(run(capsys, "camera", "calibrate", _write(tmp_path / "c", circles, _views(circles, 6, seed=4)),
                         "--board", "circles:4x7:25", "--json")[1])
    assert rep["images_used"] == 6 and abs(rep["intrinsics"]["fx"] / VGA.fx - 1) < 0.01
    charuco = Charuco(8, 6, 30.0, 22.0, "DICT_4X4_50")
    folder = _write(tmp_path / "a", charuco, _views(charuco, 8, seed=5, partial_every=2))
    rep = json.loads(run(capsys, "camera", "calibrate", folder, "--board", "charuco:8x6:30:22:DICT_4X4_50",
                         "--json")[1])
    assert rep["images_used"] == 8 and abs(rep["intrinsics"]["fx"] / VGA.fx - 1) < 0.005
    assert any(r["points"] < charuco.n_points for r in rep["images"])               # partial views used


# --- OpenCV's sample stereo pairs ---------------------------------------------------------

def test_calibrate_real_images_is_the_library(capsys, tmp_path):
    left, _ = stereo_folders(tmp_path)
    rep = json.loads(run(capsys, "camera", "calibrate", left, "--board", f"chessboard:9x6:{SQUARE_MM:g}", "--json")[1])
    lib = calibrate_folder(left, Chessboard(9, 6, SQUARE_MM))
    # OpenCV's LM sums in parallel: two runs agree to ~1e-9, not to the bit
    assert rep["intrinsics"]["fx"] == pytest.approx(lib.calibration.intrinsics.fx, rel=1e-7)
    assert rep["images_used"] == 13
    np.testing.assert_allclose([r["rms_px"] for r in rep["images"]], lib.calibration.per_image_rms_px, rtol=1e-6)


def test_stereo_real_pairs(capsys, tmp_path):
    """13 pairs by number; a left image with no partner is a refused pair, said so."""
    left, right = stereo_folders(tmp_path)
    shutil.copyfile(left / "left01.jpg", left / "left99.jpg")
    code, out, err = run(capsys, "camera", "stereo", left, right, "--board", "chessboard:9x6:25", "--json")
    assert code == 0 and err == ""
    rep = json.loads(out)
    assert [p["number"] for p in rep["pairs"]] == [1, 2, 3, 4, 5, 6, 7, 8, 9, 11, 12, 13, 14]
    assert rep["refused"] == [{"number": 99, "left": "left99.jpg", "right": "", "reason": "no right image numbered 99",
                               "rms_px": None}]
    rig = rep["rig"]
    assert rig["baseline_mm"] == pytest.approx(83.2, abs=0.1) and rig["baseline_mm"] == pytest.approx(
        np.linalg.norm(rig["T_mm"]), rel=1e-12)
    np.testing.assert_allclose(np.asarray(rig["R"]) @ np.asarray(rig["R"]).T, np.eye(3), atol=1e-9)
    assert 0 < rig["rms_px"] < 0.25 and rep["left"]["images_used"] == 14 and rep["right"]["images_used"] == 13
    code, text, _ = run(capsys, "camera", "stereo", left, right, "--board", "chessboard:9x6:25")
    assert f"baseline {rig['baseline_mm']:.3f} mm" in text
    assert "refused pair 99 (left99.jpg + -): no right image numbered 99" in text


# --- bad input: exit 2, one line naming the thing -----------------------------------------

@pytest.mark.parametrize(("board", "message"), [
    ("chessboard:9x6", "board 'chessboard:9x6': expected chessboard:COLSxROWS:SQUARE_MM"),
    ("chessboard:9-6:25", "expected COLSxROWS such as 9x6, got '9-6'"),
    ("chessboard:9x6:big", "expected SQUARE_MM as a number of mm, got 'big'"),
    ("chessboard:8x6:25", "board 'chessboard:8x6:25': a 8x6 chessboard (cols + rows even)"),
    ("hexagons:3x3:10", "board 'hexagons:3x3:10': expected one of chessboard:"),
    ("charuco:5x5:20:25", "board 'charuco:5x5:20:25': expected marker < square"),
    ("charuco:5x5:20:15:DICT_NOPE", "unknown ArUco dictionary 'DICT_NOPE'"),
    ("circles:4x7:10:12", "expected dot diameter < spacing"),
])
def test_bad_board_spec(capsys, chessboard_folder, board, message):
    code, out, err = run(capsys, "camera", "calibrate", chessboard_folder, "--board", board)
    assert code == 2 and out == "" and err.count("\n") == 1 and err.startswith("robocal: error: ")
    assert message in err


def test_bad_folders_and_images(capsys, tmp_path, chessboard_folder):
    def error(*argv: str) -> str:
        code, out, err = run(capsys, "camera", *argv, "--board", "chessboard:9x6:30")
        assert code == 2 and out == "" and err.count("\n") == 1 and err.startswith("robocal: error: "), err
        return err

    assert f"image folder '{tmp_path / 'nope'}' does not exist" in error("calibrate", str(tmp_path / "nope"))
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "notes.txt").write_text("no images here")
    assert "no image files (.png, .jpg" in error("calibrate", str(tmp_path / "empty"))
    bad = tmp_path / "bad"
    shutil.copytree(chessboard_folder, bad)
    (bad / "view5.png").write_bytes(b"\x89PNG\r\n\x1a\n truncated")
    assert "cannot decode image file 'view5.png'" in error("calibrate", str(bad))
    mixed = tmp_path / "mixed"
    shutil.copytree(chessboard_folder, mixed)
    cv2.imwrite(str(mixed / "view5.png"), np.zeros((240, 320), np.uint8))
    assert "image 'view5.png'" in error("calibrate", str(mixed)) and "320 x 240 px" in error("calibrate", str(mixed))
    few = tmp_path / "few"
    few.mkdir()
    for name in ("view1.png", "view2.png", "view9_blank.png"):
        shutil.copyfile(chessboard_folder / name, few / name)
    assert "the board was found in 2 of 3 images, at least 3 are needed (view9_blank.png: no 9x6" in \
        error("calibrate", str(few))
    unnamed = tmp_path / "unnamed"
    shutil.copytree(chessboard_folder, unnamed)
    shutil.copyfile(unnamed / "view1.png", unnamed / "board.png")
    assert "left image 'board.png' has no number in its name" in error("stereo", str(unnamed), str(chessboard_folder))
    twice = tmp_path / "twice"
    shutil.copytree(chessboard_folder, twice)
    shutil.copyfile(twice / "view1.png", twice / "view01.png")
    assert "have the same number 1" in error("stereo", str(chessboard_folder), str(twice))


# --- without OpenCV -----------------------------------------------------------------------

NO_OPENCV = textwrap.dedent("""
    import importlib.abc, sys

    class Block(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] == "cv2":
                raise ModuleNotFoundError("No module named 'cv2' (blocked for this test)")
            return None

    sys.meta_path.insert(0, Block())
    from robocal.cli import main
    code = main(sys.argv[1:])
    assert "cv2" not in sys.modules
    sys.exit(code)
""")


def _without_opencv(*argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", NO_OPENCV, *argv], capture_output=True, text=True, timeout=120)


def test_without_opencv_help_works_and_commands_say_what_is_missing(tmp_path):
    top = _without_opencv("--help")
    assert top.returncode == 0 and "camera" in top.stdout
    sub = _without_opencv("camera", "calibrate", "--help")
    assert sub.returncode == 0 and "--board SPEC" in sub.stdout and "chessboard:COLSxROWS:SQUARE_MM" in sub.stdout
    run_ = _without_opencv("camera", "calibrate", str(tmp_path), "--board", "chessboard:9x6:25")
    assert run_.returncode == 2
    assert run_.stderr == "robocal: error: robocal camera needs OpenCV: pip install 'robocal[camera]'\n"
    assert _without_opencv("camera", "stereo", str(tmp_path), str(tmp_path), "--board", "x").returncode == 2


def test_calibrate_folder_hooks_progress_subfolders_and_unreadable_views(tmp_path):
    """The hooks a service needs: progress(k, n, name) before every image (an exception it
    raises stops the loop), images in subfolders (`recursive`, names relative to the folder),
    unreadable / other-size files reported as UNREADABLE (`skip_unreadable`) instead of raising,
    and the detection budget passed to every image's `detect`."""
    board = Chessboard(9, 6, 25.0)
    folder = _write(tmp_path / "cal" / "sub", board, _views(board, 4, seed=3))
    (folder.parent / "broken.png").write_bytes(b"\x89PNG\r\n\x1a\n not really a PNG")
    cv2.imwrite(str(folder.parent / "zz_small.png"), np.zeros((48, 64), np.uint8))
    with pytest.raises(ValueError, match=r"cannot decode image file 'broken\.png'"):
        calibrate_folder(folder.parent, board, recursive=True)
    seen: list[tuple[int, int, str]] = []
    result = calibrate_folder(folder.parent, board, recursive=True, skip_unreadable=True,
                              progress=lambda k, n, name: seen.append((k, n, name)))
    names = ["broken.png", "sub/view1.png", "sub/view2.png", "sub/view3.png", "sub/view4.png", "zz_small.png"]
    assert seen == [(k, 6, name) for k, name in enumerate(names)]
    status = {s.name: s for s in result.images}
    assert list(status) == names
    assert status["broken.png"].status is DetectionStatus.UNREADABLE and "decode" in status["broken.png"].reason
    assert status["zz_small.png"].status is DetectionStatus.UNREADABLE
    assert status["zz_small.png"].reason == ("image 'zz_small.png' is 64 x 48 px, the folder's first image "
                                             "640 x 480: one camera per folder")
    assert all(status[n].status is DetectionStatus.OK and status[n].n_points == 54 for n in names[1:5])
    assert sum(s.status is DetectionStatus.OK for s in result.images) == 4

    def stop(k: int, n: int, name: str) -> None:
        if k == 2:
            raise KeyboardInterrupt("cancelled")
    with pytest.raises(KeyboardInterrupt, match="cancelled"):
        calibrate_folder(folder.parent, board, recursive=True, skip_unreadable=True, progress=stop)

    budgets: list[float] = []

    class Spy:
        def detect(self, image, *, budget_s):
            budgets.append(budget_s)
            return board.detect(image, budget_s=budget_s)
    size, dets = detect_folder(folder, Spy(), budget_s=0.25)
    assert size == (640, 480) and budgets == [0.25] * 4 and all(d.found for d in dets.values())
