"""Campaign import: folder or zip of images plus a joint table, with a status for every image."""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import pytest

from robocal.geometry import invert_transform
from robocal.measure.camera import (
    CameraIntrinsics,
    Chessboard,
    DetectionStatus,
    Renderer,
    import_campaign,
    look_at,
    measure_image,
    read_image,
    read_joint_table,
    safe_extract,
    write_campaign,
)

CAM = CameraIntrinsics(fx=700.0, fy=700.0, cx=321.0, cy=238.0, width=640, height=480, dist=(-0.2, 0.08, 0, 0, 0))
BOARD = Chessboard(cols=9, rows=6, square=30.0)
CENTRE = np.array([120.0, 75.0, 0.0])


def _view(distance: float, tilt_deg: float, phi: float, aim=(0.0, 0.0)) -> np.ndarray:
    t = np.radians(tilt_deg)
    eye = CENTRE + distance * np.array([np.sin(t) * np.cos(phi), np.sin(t) * np.sin(phi), -np.cos(t)])
    return invert_transform(look_at(eye, CENTRE + np.r_[aim, 0.0], np.array([0.0, -1.0, 0.0])))


@pytest.fixture(scope="module")
def campaign_folder(tmp_path_factory) -> tuple[Path, np.ndarray, np.ndarray]:
    """3 good views, a blank frame, a half-visible board, a corrupt file, a listed file that
    is missing, an image of the wrong size and an extra image the table does not list."""
    r = Renderer(CAM, BOARD, blur_px=1.0)
    rng = np.random.default_rng(0)
    good = np.stack([_view(500.0, 20.0, 0.3), _view(600.0, 30.0, 2.0), _view(550.0, 25.0, 4.0)])
    names = ["good_0.png", "good_1.png", "good_2.png", "blank.png", "partial.png", "corrupt.png", "small.png"]
    images = [r.render(T, rng=rng) for T in good]
    images += [np.full((480, 640), 77, np.uint8), r.render(_view(450.0, 0.0, 0.0, aim=(230.0, 0.0)), rng=rng),
               b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR garbage", np.zeros((240, 320), np.uint8)]
    q = np.radians(np.arange(len(names) * 6, dtype=float).reshape(-1, 6))
    folder = tmp_path_factory.mktemp("campaign")
    table = write_campaign(folder, names, images, q, joint_unit="deg")
    with table.open("a") as f:
        f.write("missing.png" + ",0.5" * 6 + "\n")
    write_campaign(folder / "extra", ["unlisted.png"], [images[0]], q[:1])
    (folder / "extra" / "joints.csv").unlink()
    return folder, q, good


def _check_campaign(campaign, q, good):
    counts = campaign.counts()
    assert counts == {"total": 8, "ok": 3, "not found": 1, "too few points": 1, "pnp failed": 0,
                      "unreadable file": 2, "missing file": 1, "unlisted": 1}
    status = {r.name: r for r in campaign.records}
    assert status["blank.png"].status is DetectionStatus.NOT_FOUND
    assert status["partial.png"].status is DetectionStatus.TOO_FEW_POINTS
    assert "corrupt.png" in status["corrupt.png"].reason and "cannot decode" in status["corrupt.png"].reason
    assert "320 x 240 px" in status["small.png"].reason
    assert status["missing.png"].status is DetectionStatus.MISSING
    assert campaign.unlisted == ("extra/unlisted.png",)
    # only the ok images are measurements, in table order, with their joints converted to rad
    data = campaign.measurements()
    assert list(data.ids) == ["good_0.png", "good_1.png", "good_2.png"]
    np.testing.assert_allclose(data.q, q[:3], atol=1e-12)
    # T_board_cam: the camera centre in the board frame, within 0.2 mm at 500–600 mm
    np.testing.assert_allclose(data.position, invert_transform(good)[:, :3, 3], atol=0.2)
    assert data.meta["world"] == "board" and data.meta["position_sigma_mm"] > 0
    rows = {row["image"]: row for row in campaign.report()}
    assert rows["good_1.png"]["status"] == "ok" and 0 < rows["good_1.png"]["rms_px"] < 0.1
    assert rows["blank.png"]["rms_px"] is None


def test_import_folder(campaign_folder):
    folder, q, good = campaign_folder
    _check_campaign(import_campaign(folder, BOARD, CAM, n_joints=6), q, good)


def test_import_zip_equals_folder(campaign_folder, tmp_path):
    folder, q, good = campaign_folder
    archive = tmp_path / "campaign.zip"
    with zipfile.ZipFile(archive, "w") as zf:
        for p in sorted(folder.rglob("*")):
            if p.is_file():
                zf.write(p, p.relative_to(folder).as_posix())
    campaign = import_campaign(archive, BOARD, CAM, n_joints=6)
    _check_campaign(campaign, q, good)
    ref = import_campaign(folder, BOARD, CAM, n_joints=6).measurements()
    np.testing.assert_array_equal(campaign.measurements().position, ref.position)
    # an explicit extraction directory keeps the files
    import_campaign(archive, BOARD, CAM, extract_to=tmp_path / "out")
    assert (tmp_path / "out" / "good_0.png").is_file()


def test_no_usable_image_is_an_error(tmp_path):
    table = write_campaign(tmp_path / "c", ["a.png"], [np.full((480, 640), 50, np.uint8)], np.zeros((1, 6)))
    (tmp_path / "secret.png").write_bytes(b"not yours")
    with table.open("a") as f:                          # a table row may not reach out of the campaign
        f.write("../secret.png" + ",0" * 6 + "\n")
    campaign = import_campaign(tmp_path / "c", BOARD, CAM)
    outside = campaign.records[1]
    assert outside.status is DetectionStatus.MISSING and "outside the campaign" in outside.reason
    with pytest.raises(ValueError, match=r"no usable image in the campaign: .*'not found': 1"):
        campaign.measurements()


@pytest.mark.parametrize("member", ["../evil.png", "/tmp/evil.png", "a/../../evil.png", "C:/evil.png",
                                    "a\\..\\evil.png"])
def test_zip_names_cannot_escape(tmp_path, member):
    archive = tmp_path / "bad.zip"
    with zipfile.ZipFile(archive, "w") as zf:
        zf.writestr("joints.csv", "image,q1_deg\nok.png,0\n")
        zf.writestr(member, b"payload")
    dest = tmp_path / "dest" / "inner"
    with pytest.raises(ValueError, match="would be written outside the extraction directory"):
        safe_extract(archive, dest)
    # nothing at all was extracted, inside or out
    assert not dest.exists()
    assert not list(tmp_path.rglob("evil.png"))
    with pytest.raises(ValueError, match=f"member {member!r}".replace("\\", "\\\\")):
        import_campaign(archive, BOARD, CAM)


def test_zip_size_limit(tmp_path):
    archive = tmp_path / "big.zip"
    with zipfile.ZipFile(archive, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("a.png", b"\0" * 100_000)
    with pytest.raises(ValueError, match="unpacks to 100000 bytes, more than 1000"):
        safe_extract(archive, tmp_path / "dest", max_unzipped_bytes=1000)
    assert [p.name for p in safe_extract(archive, tmp_path / "dest")] == ["a.png"]
    assert (tmp_path / "dest" / "a.png").stat().st_size == 100_000


def test_zip_symlink_member_refused(tmp_path):
    archive = tmp_path / "link.zip"
    info = zipfile.ZipInfo("link.png")
    info.external_attr = (0o120777 << 16)          # a symbolic link
    with zipfile.ZipFile(archive, "w") as zf:
        zf.writestr(info, "/etc/passwd")
    with pytest.raises(ValueError, match=r"'link\.png' would be written outside"):
        safe_extract(archive, tmp_path / "dest")


def test_not_a_zip_and_not_a_folder(tmp_path):
    bogus = tmp_path / "campaign.zip"
    bogus.write_bytes(b"PK\x03\x04 broken")
    with pytest.raises(ValueError, match="cannot open campaign archive"):
        safe_extract(bogus, tmp_path / "x")
    with pytest.raises(ValueError, match="neither a folder nor a zip archive"):
        import_campaign(bogus, BOARD, CAM)
    with pytest.raises(ValueError, match=r"joint table 'joints\.csv' not found"):
        import_campaign(tmp_path, BOARD, CAM)


def test_read_image_errors_name_the_file(tmp_path):
    bad = tmp_path / "frame_17.png"
    bad.write_bytes(b"\x89PNG\r\n\x1a\n truncated")
    with pytest.raises(ValueError, match=r"cannot decode image file 'frame_17\.png'"):
        read_image(bad)
    with pytest.raises(ValueError, match=r"frame_18\.png' does not exist"):
        read_image(tmp_path / "frame_18.png")
    empty = tmp_path / "empty.png"
    empty.write_bytes(b"")
    with pytest.raises(ValueError, match=r"'empty\.png' \(0 bytes\)"):
        read_image(empty)


def test_pnp_failure_is_reported():
    r = Renderer(CAM, BOARD, supersample=3)
    image = r.render(_view(500.0, 20.0, 0.3), rng=0)
    rec = measure_image("x.png", np.zeros(6), image, BOARD, CAM, max_rms_px=1e-4)
    assert rec.status is DetectionStatus.PNP_FAILED and "exceeds 0.0001 px" in rec.reason
    assert rec.detection is not None and rec.pose is None
    ok = measure_image("x.png", np.zeros(6), image, BOARD, CAM)
    assert ok.status is DetectionStatus.OK and ok.pose.rms_px < 0.2


def test_joint_table_units(tmp_path):
    names, q = read_joint_table("image,q1_deg,q2_rad,q3_mm\na.png,90,0.5,12\nb.png,-45,1,3\n")
    assert names == ["a.png", "b.png"]
    np.testing.assert_allclose(q, [[np.pi / 2, 0.5, 12.0], [-np.pi / 4, 1.0, 3.0]])
    _, q = read_joint_table("image,q1,q2\na.png,90,180\n", joint_unit="deg")
    np.testing.assert_allclose(q, [[np.pi / 2, np.pi]])
    with pytest.raises(ValueError, match="column 'q1' declares no unit: name it q1_deg"):
        read_joint_table("image,q1,q2\na.png,90,180\n")
    with pytest.raises(ValueError, match="unknown unit 'grad'"):
        read_joint_table("image,q1_grad\na.png,90\n")
    with pytest.raises(ValueError, match=r"expected joint columns q1\.\.qN"):
        read_joint_table("image,q1_deg,q3_deg\na.png,1,2\n")
    with pytest.raises(ValueError, match="expected 6 joint columns, got 2"):
        read_joint_table("image,q1_deg,q2_deg\na.png,1,2\n", n_joints=6)
    with pytest.raises(ValueError, match="duplicate pose ids"):
        read_joint_table("image,q1_deg\na.png,1\na.png,2\n")
    with pytest.raises(ValueError, match="missing column"):
        read_joint_table("file,q1_deg\na.png,1\n")
