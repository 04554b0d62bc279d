"""The end-to-end virtual flange-camera experiment, judged by the issue's criteria."""

from __future__ import annotations

import json

import numpy as np
import pytest

from robocal.experiments import camera

pytestmark = pytest.mark.slow  # the camera experiment renders and measures many images: ~15 s


@pytest.fixture(scope="module")
def result():
    return camera.run(seed=0)


def test_output_is_json_with_the_promised_keys(result):
    out = json.loads(json.dumps(result))
    assert set(out["intrinsics"]) >= {"focal_rel_error", "k1_true", "k1_est", "k2_true", "k2_est",
                                      "principal_point_error_px", "reprojection_rms_px"}
    assert set(out["board_pose"]["translation_mm"]) == {"mean", "max"}
    assert set(out["board_pose"]["rotation_deg"]) == {"mean", "max"}
    for arm in ("perfect_pose", "camera"):
        assert {"mean", "rms", "max", "p95", "n"} <= set(out["validation"][arm])
        assert out["validation"][arm]["n"] == 20
    assert out["detection"]["total"] == 34


def test_intrinsics_recovered(result):
    """The issue asks for the focal length within 0.5 % and distortion of the right sign and
    size; 15 views at 1280 × 960 do ~10× better. k1, k2 are judged against OpenCV's own σ
    (k1 and k2 are strongly correlated, so each alone is less certain than the fit)."""
    r = result["intrinsics"]
    assert r["focal_rel_error"] < 0.005
    assert r["focal_rel_error"] < 0.001
    assert np.sign(r["k1_est"]) == np.sign(r["k1_true"]) and np.sign(r["k2_est"]) == np.sign(r["k2_true"])
    assert abs(r["k1_est"] - r["k1_true"]) < max(4 * r["std"]["k1"], 0.01 * abs(r["k1_true"]))
    assert abs(r["k2_est"] - r["k2_true"]) < max(4 * r["std"]["k2"], 0.05 * abs(r["k2_true"]))
    assert r["principal_point_error_px"] < 1.0
    # corner noise ~0.03 px: every image's reprojection RMS well under 0.1 px
    assert r["n_images"] == 15 and max(r["per_image_rms_px"]) < 0.1 and r["reprojection_rms_px"] < 0.05


def test_board_pose_accuracy_at_600_to_1000_mm(result):
    """Seed 001 measured 0.2–0.4 mm at 600–1000 mm with a 752 × 582 camera; with 1280 × 960
    and the calibrated (not the true) intrinsics the board pose is within 0.4 mm everywhere."""
    b = result["board_pose"]
    assert b["distance_mm"]["min"] > 590.0 and b["distance_mm"]["max"] < 1010.0
    assert b["n"] == 30
    assert b["translation_mm"]["max"] < 0.4 and b["translation_mm"]["mean"] < 0.3
    assert b["camera_position_mm"]["max"] < 0.4 and b["camera_position_mm"]["mean"] < 0.2
    assert b["rotation_deg"]["max"] < 0.05


def test_rejected_images_are_reported_and_skipped(result):
    assert result["detection"] == {"total": 34, "ok": 30, "not found": 1, "too few points": 1, "pnp failed": 0,
                                   "unreadable file": 1, "missing file": 1, "unlisted": 0}
    reasons = {row["image"]: (row["status"], row["reason"]) for row in result["skipped"]}
    assert reasons["reject_0_away.png"][0] == "not found"
    assert reasons["reject_1_partial.png"][0] == "too few points"
    assert reasons["reject_2_corrupt.png"][0] == "unreadable file"
    assert "cannot decode image file 'reject_2_corrupt.png'" in reasons["reject_2_corrupt.png"][1]
    assert reasons["reject_missing.png"][0] == "missing file"


def test_end_to_end_validation(result):
    """Camera campaign → full-pose identification → held-out poses: the error is what perfect
    pose measurements at the same poses leave (nothing, for an identifiable model) plus about
    the camera's own pose error; and far below the hand–eye start (the nominal links)."""
    v = result["validation"]
    own = result["board_pose"]["camera_position_mm"]["mean"]
    assert v["perfect_pose"]["max"] < 1e-3
    assert v["camera"]["mean"] < v["perfect_pose"]["mean"] + 2.0 * own
    assert v["camera"]["max"] < 0.4
    assert v["camera"]["mean"] < 0.4 * v["nominal_hand_eye"]["mean"]
    rot = v["orientation_rad"]
    assert rot["camera"]["mean"] < 0.5 * rot["nominal_hand_eye"]["mean"] and rot["camera"]["max"] < 5e-4
    assert result["identification"]["camera"]["converged"]
    # the same parameters were identifiable from either data set
    assert result["identification"]["camera"]["fixed"] == result["identification"]["perfect_pose"]["fixed"]
