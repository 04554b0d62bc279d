"""`robocal camera …`: calibrate a camera or a stereo rig from folders of board images.

    robocal camera calibrate DIR --board SPEC [--model k1k2|k1k2p1p2|k1k2k3|k1] [--json]
    robocal camera stereo LEFT_DIR RIGHT_DIR --board SPEC [--model …] [--json]

SPEC is `chessboard:COLSxROWS:SQUARE_MM` (inner corners), `circles:COLSxROWS:SPACING_MM` or
`charuco:COLSxROWS:SQUARE_MM:MARKER_MM[:DICT]` (squares); see `robocal.measure.camera.targets`.
`calibrate` prints fx, fy, cx, cy and the fitted distortion terms each with OpenCV's σ, the
RMS reprojection error, and every image's status, point count, RMS and reason; `stereo` each
camera, the rig T_right_left (R, T mm, baseline mm, RMS px) and the pairs used and refused
(matched by the last number in the file names). `--json` prints one JSON object instead.

This module imports nothing of OpenCV until a command runs, so `robocal --help` works without
it; a command then says it needs OpenCV (exit 2). Bad input — no such folder, no images, a bad
board spec, an unreadable image, too few boards — is a ValueError, which `robocal.cli` prints
as one line `robocal: error: …` (exit 2).
"""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

NEEDS_OPENCV = "robocal camera needs OpenCV: pip install 'robocal[camera]'"
#: distortion model -> its free terms (`robocal.measure.camera.model.DISTORTION_MODELS`)
FREE_TERMS = {"k1k2": ("k1", "k2"), "k1k2p1p2": ("k1", "k2", "p1", "p2"), "k1k2k3": ("k1", "k2", "k3"),
              "k1": ("k1",)}
BOARD_HELP = ("chessboard:COLSxROWS:SQUARE_MM (inner corners, e.g. chessboard:9x6:25), "
              "circles:COLSxROWS:SPACING_MM[:DIAMETER_MM] or charuco:COLSxROWS:SQUARE_MM:MARKER_MM[:DICT] (squares)")


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add `camera calibrate` and `camera stereo` to robocal's subcommands."""
    cam = sub.add_parser("camera", help="calibrate a camera or a stereo rig from folders of board images (OpenCV)")
    cmds = cam.add_subparsers(dest="camera_command", required=True)
    cal = cmds.add_parser("calibrate", help="intrinsics (with σ), RMS and every image's status from a folder")
    cal.add_argument("folder", metavar="DIR", help="folder of images (.png, .jpg, …) of the board")
    st = cmds.add_parser("stereo", help="the rig T_right_left from two folders of paired images")
    st.add_argument("left", metavar="LEFT_DIR", help="left camera's images")
    st.add_argument("right", metavar="RIGHT_DIR", help="right camera's images; paired by the last number in the names")
    for p in (cal, st):
        p.add_argument("--board", required=True, metavar="SPEC", help=BOARD_HELP)
        p.add_argument("--model", default="k1k2", choices=list(FREE_TERMS), help="free distortion terms")
        p.add_argument("--json", action="store_true", help="print one JSON object")
    cal.set_defaults(func=run_calibrate)
    st.set_defaults(func=run_stereo)


def _require_opencv() -> None:
    try:
        import cv2  # noqa: F401 — only asks whether the optional extra is there
    except ImportError:
        raise ValueError(NEEDS_OPENCV) from None


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def run_calibrate(args: argparse.Namespace) -> int:
    """`robocal camera calibrate`: print the calibration of one camera."""
    _require_opencv()
    from .calibration import calibrate_folder
    from .targets import parse_board

    result = calibrate_folder(args.folder, parse_board(args.board), model=args.model)
    out = {"board_spec": args.board, **result.as_dict(), "free": list(FREE_TERMS[args.model])}
    if args.json:
        print(json.dumps(_jsonable(out)))
        return 0
    w, h = out["image_size"]
    print(f"camera calibration from {out['folder']}: board {args.board}, model {args.model}, "
          f"{out['images_used']} of {len(out['images'])} images used, {w} x {h} px")
    _print_camera(out)
    _print_images(out["images"])
    return 0


def _print_camera(out: dict[str, Any]) -> None:
    intr, std = out["intrinsics"], out["std"]
    for name in ("fx", "fy", "cx", "cy"):
        print(f"  {name:<3}{intr[name]:12.3f} ± {std[name]:.3f} px")
    for name in out.get("free", FREE_TERMS[out["model"]]):
        print(f"  {name:<3}{intr[name]:12.5f} ± {std[name]:.5f}")
    held = [n for n in ("k1", "k2", "p1", "p2", "k3") if n not in FREE_TERMS[out["model"]]]
    if held:
        print(f"  ({', '.join(held)} held at 0)")
    print(f"  RMS reprojection error {out['rms_px']:.4f} px")


def _print_images(rows: list[dict[str, Any]]) -> None:
    width = max(12, *(len(r["image"]) for r in rows))
    print(f"  {'image':<{width}}  {'status':<15}{'points':>7}{'rms px':>9}  reason")
    for r in rows:
        rms = "" if r["rms_px"] is None else f"{r['rms_px']:.3f}"
        print(f"  {r['image']:<{width}}  {r['status']:<15}{r['points']:>7}{rms:>9}  {r['reason']}")


def run_stereo(args: argparse.Namespace) -> int:
    """`robocal camera stereo`: print the calibration of a stereo rig."""
    _require_opencv()
    from .calibration import calibrate_pairs
    from .targets import parse_board

    result = calibrate_pairs(args.left, args.right, parse_board(args.board), model=args.model)
    out = {"board_spec": args.board, **result.as_dict()}
    if args.json:
        print(json.dumps(_jsonable(out)))
        return 0
    rig = out["rig"]
    print(f"stereo calibration: board {args.board}, model {args.model}; {len(out['pairs'])} pairs used, "
          f"{len(out['refused'])} refused ({out['pairing']})")
    for side in ("left", "right"):
        cam = out[side]
        print(f"{side} camera, {cam['folder']}: {cam['images_used']} of {len(cam['images'])} images")
        _print_camera(cam)
    angle = math.degrees(math.acos(max(-1.0, min(1.0, (sum(rig["R"][i][i] for i in range(3)) - 1) / 2))))
    print("rig T_right_left (p_right = R p_left + T):")
    for k, row in enumerate(rig["R"]):
        print(f"  {'R =' if k == 0 else '   '} [{row[0]: .6f} {row[1]: .6f} {row[2]: .6f}]"
              + (f"   rotation {angle:.3f}°" if k == 0 else ""))
    tx, ty, tz = rig["T_mm"]
    print(f"  T = [{tx:.3f} {ty:.3f} {tz:.3f}] mm, baseline {rig['baseline_mm']:.3f} mm, RMS {rig['rms_px']:.4f} px")
    width = max(10, *(len(p[side]) for p in out["pairs"] for side in ("left", "right")))
    print(f"  {'pair':>5}  {'left':<{width}}  {'right':<{width}}  rms px (left, right)")
    for p in out["pairs"]:
        rms_l, rms_r = p["rms_px"]
        print(f"  {p['number']:>5}  {p['left']:<{width}}  {p['right']:<{width}}  {rms_l:.3f} {rms_r:.3f}")
    for p in out["refused"]:
        print(f"refused pair {p['number']} ({p['left'] or '-'} + {p['right'] or '-'}): {p['reason']}")
    return 0
