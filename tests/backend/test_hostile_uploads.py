"""Hostile uploads, as an adversarial client would send them: over-long CSV lines and cells,
bare carriage returns, quoted cells that never close, JSON nested 100 000 deep or holding a
5000-digit integer, pose ids of the wrong type, and zips that collide, escape, lie, bomb or
carry something other than images.

Each one is answered with a 4xx whose message names the line, the field or the zip member,
and leaves everything as it was: the database rows, and no staging or scratch directory
under `<data_dir>/jobs/`."""

from __future__ import annotations

import io
import json
import struct
import warnings
import zipfile
import zlib

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient

from robocal.measure.camera import CameraIntrinsics
from robocal.measure.virtual import measure_exact, sample_joints
from robocal.report import run_result
from robocal_workbench.backend.main import create_app
from robocal_workbench.backend.models import CampaignRow, JobRow, JobStatus, RunRow
from robocal_workbench.backend.services.campaigns import load_measurements
from robocal_workbench.backend.services.robots import load_robot_model
from robocal_workbench.backend.worker import queue
from tests.backend.conftest import make_settings, stored_state

CAMERA = CameraIntrinsics(fx=700.0, fy=700.0, cx=320.0, cy=240.0, width=640, height=480)
BOARD_JSON = json.dumps({"type": "chessboard", "cols": 9, "rows": 6, "square_mm": 40})
JOINTS = ("image," + ",".join(f"q{j}_deg" for j in range(1, 7)) + "\n"
          "pose_000.png,0,0,0,0,0,0\n").encode()
HEADER = "id,q1,q2,q3,q4,q5,q6,x,y,z\n"
ROW = "p0,0,10,20,30,40,50,100,200,300\n"
MB = 1_000_000


# --- helpers -----------------------------------------------------------------------------
state = stored_state


def new_campaign(client, builtin: str, instrument: str) -> int:
    rid = client.post("/api/robots", json={"builtin": builtin}).json()["id"]
    r = client.post("/api/campaigns", json={"name": "hostile", "robot_id": rid, "instrument": instrument})
    assert r.status_code == 201, r.text
    return r.json()["id"]


def assert_refused(client, response, before, code: int, *words: str) -> None:
    assert response.status_code == code, response.text[:2000]
    detail = response.json()["detail"]
    for w in words:
        assert w in detail, (w, detail[:2000])
    assert len(detail) < 2000, "the message quotes the hostile input instead of naming it"
    assert state(client) == before


def png(width: int = 64, height: int = 48) -> bytes:
    ok, buf = cv2.imencode(".png", np.full((height, width), 128, np.uint8))
    assert ok
    return buf.tobytes()


def png_header(width: int, height: int) -> bytes:
    """A PNG signature and IHDR chunk claiming `width` x `height` px, and no pixel data."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)) \
        + chunk(b"IEND", b"")


def zip_of(members: list[tuple[str, bytes]], compression: int = zipfile.ZIP_STORED) -> bytes:
    buf = io.BytesIO()
    with warnings.catch_warnings(), zipfile.ZipFile(buf, "w", compression) as zf:
        warnings.simplefilter("ignore", UserWarning)      # "Duplicate name": on purpose
        for name, data in members:
            zf.writestr(name, data)
    return buf.getvalue()


def patch_headers(data: bytes, *, flag_bits: int = 0, method: int | None = None) -> bytes:
    """Set general-purpose flag bits / the compression method of a one-member zip, in both
    its local header and its central-directory entry."""
    out = bytearray(data)
    for signature, at in ((b"PK\x03\x04", 6), (b"PK\x01\x02", 8)):
        i = out.find(signature)
        assert i >= 0 and out.find(signature, i + 4) < 0
        flags, = struct.unpack_from("<H", out, i + at)
        struct.pack_into("<H", out, i + at, flags | flag_bits)
        if method is not None:
            struct.pack_into("<H", out, i + at + 2, method)
    return bytes(out)


def flip_data_byte(data: bytes, k: int = 20) -> bytes:
    """Flip byte `k` of the first member's (stored) data: its CRC no longer matches."""
    out = bytearray(data)
    name_len, extra_len = struct.unpack_from("<HH", out, 26)
    out[30 + name_len + extra_len + k] ^= 0xFF
    return bytes(out)


def post_images(client, campaign_id: int, images: bytes, joints: bytes = JOINTS):
    return client.post(f"/api/campaigns/{campaign_id}/images",
                       files={"images": ("campaign.zip", images, "application/zip"),
                              "joints": ("joints.csv", joints, "text/csv")},
                       data={"intrinsics": json.dumps(CAMERA.as_dict()), "board": BOARD_JSON})


@pytest.fixture(scope="module")
def bomb() -> bytes:
    """500 MiB of zeros after a PNG header, deflated to ~0.5 MB (1029:1), written in chunks."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf, zf.open("bomb.png", "w") as member:
        member.write(png_header(640, 480))
        zeros = bytes(1 << 20)
        for _ in range(500):
            member.write(zeros)
    data = buf.getvalue()
    assert len(data) < MB and 500 * 2**20 / len(data) > 1000
    return data


# --- zips ------------------------------------------------------------------------------------
HOSTILE_ZIPS = {
    # name: (members or a builder, words the 422 must contain)
    "file, then a folder of that name": ([("a", b"x"), ("a/pose_000.png", png())], ("'a'", "a/pose_000.png")),
    "a member named '.'": ([(".", png())], ("'.'", "empty")),
    "a 300-character name": ([("n" * 296 + ".png", png())], ("nnnnnnnnnnnnnnnnnnnn", "300 characters")),
    "the same name twice": ([("pose_000.png", png()), ("pose_000.png", png())], ("'pose_000.png'", "twice")),
    "not an image": ([("pose_000.png", b"GIF89a, or rather not an image at all")], ("'pose_000.png'", "PNG")),
    "too many pixels": ([("pose_000.png", png_header(20_000, 20_000))],
                        ("'pose_000.png'", "20000 x 20000 px")),
    "20 000 members": ([(f"p{k:05d}.png", b"x") for k in range(20_000)], ("20000 members", "at most")),
}


@pytest.mark.parametrize("case", list(HOSTILE_ZIPS))
def test_hostile_zip_members_are_refused_by_name(client, case):
    members, words = HOSTILE_ZIPS[case]
    cid = new_campaign(client, "rs010n", "camera")
    before = state(client)
    r = post_images(client, cid, zip_of(members))
    assert_refused(client, r, before, 422, "images", "campaign.zip", *words)


@pytest.mark.parametrize("patch, words", [
    pytest.param(flip_data_byte, ("'pose_000.png'", "CRC"), id="bad CRC"),
    pytest.param(lambda z: patch_headers(z, flag_bits=0x1), ("'pose_000.png'", "encrypted"), id="encrypted flag"),
    pytest.param(lambda z: patch_headers(z, method=99), ("'pose_000.png'", "method 99"), id="compression method 99"),
])
def test_corrupt_or_unsupported_zip_members_are_refused_by_name(client, patch, words):
    cid = new_campaign(client, "rs010n", "camera")
    before = state(client)
    r = post_images(client, cid, patch(zip_of([("pose_000.png", png())])))
    assert_refused(client, r, before, 422, "images", *words)


def test_zip_bomb_is_refused_from_its_headers(client, bomb):
    cid = new_campaign(client, "rs010n", "camera")
    before = state(client)
    r = post_images(client, cid, bomb)
    # the declared size, 500 MiB + the 45-byte header, exactly: refused from the central
    # directory, before a byte was inflated (a refusal while streaming would say "…+")
    assert_refused(client, r, before, 422, "images", "'bomb.png'", f"to {500 * 2**20 + 45} (compression ratio",
                   "at most 100:1")


def test_total_unzipped_size_is_bounded_by_the_upload_limit(tmp_path):
    # 0.05 MB upload limit -> at most 8 x 52 428 bytes unpacked; 12 members of 40 kB zeros
    # (each under the per-member ratio grace) unpack to 480 kB from ~2 kB of zip
    with TestClient(create_app(make_settings(tmp_path, upload_limit_mb=0.05))) as c:
        cid = new_campaign(c, "rs010n", "camera")
        before = state(c)
        members = [(f"pose_{k:03d}.png", png_header(640, 480) + bytes(40_000)) for k in range(12)]
        r = post_images(c, cid, zip_of(members, zipfile.ZIP_DEFLATED))
        assert_refused(c, r, before, 422, "images", "unpacks to", "more than 419424 bytes")


def test_directories_and_other_files_are_skipped_with_a_reason(client):
    cid = new_campaign(client, "rs010n", "camera")
    images = zip_of([("sub/", b""), ("pose_000.png", png()), ("notes.txt", b"taken on Tuesday"),
                     ("sub/pose_001.png", png()), ("__MACOSX/._pose_000.png", b"\0\5\26\7 Mac metadata")])
    r = post_images(client, cid, images)
    assert r.status_code == 202, r.text
    job_id = r.json()["job"]["id"]
    scratch = client.app.state.settings.data_dir / "jobs" / str(job_id) / "images"
    assert sorted(p.relative_to(scratch).as_posix() for p in scratch.rglob("*") if p.is_file()) \
        == ["pose_000.png", "sub/pose_001.png"]
    with client.app.state.session_factory() as s:
        skipped = s.get(JobRow, job_id).payload["skipped"]["images"]
    reasons = dict(skipped)
    assert set(reasons) == {"sub/", "notes.txt", "__MACOSX/._pose_000.png"}
    assert "folder" in reasons["sub/"] and "not an image" in reasons["notes.txt"]
    assert "macOS" in reasons["__MACOSX/._pose_000.png"]
    # no staging directory is left next to the job's scratch directory
    assert [p.name for p in scratch.parent.parent.iterdir()] == [str(job_id)]


def test_joint_table_with_an_8_mb_line_is_refused_with_its_line(client):
    cid = new_campaign(client, "rs010n", "camera")
    before = state(client)
    joints = JOINTS + b"x" * (8 * MB) + b"\n"
    r = post_images(client, cid, zip_of([("pose_000.png", png())]), joints=joints)
    assert_refused(client, r, before, 422, "joints", "line 3", "longer than")


# --- measurement CSV -----------------------------------------------------------------------------
def upload_csv(client, campaign_id: int, text: str):
    return client.post(f"/api/campaigns/{campaign_id}/measurements",
                       files={"file": ("hostile.csv", text.encode(), "text/csv")})


@pytest.mark.parametrize("text, words", [
    pytest.param("x" * (8 * MB) + "\n" + ROW, ("line 1", "longer than"), id="8 MB header line"),
    pytest.param(HEADER + ROW + "x" * (8 * MB) + "\n", ("line 3", "longer than"),
                 id="8 MB data line without delimiters"),
    pytest.param(HEADER + "p1," + "1" * (5 * MB) + ",0,0,0,0,0,0,0,0\n", ("line 2", "longer than"), id="5 MB cell"),
    pytest.param(HEADER + 'p1,"' + "1\n" * (5 * MB // 2) + '",0,0,0,0,0,0,0,0\n',
                 ("line 2", "quoted cell is not closed"), id="5 MB quoted cell over 2.5 M lines"),
])
def test_measurement_csv_lines_and_cells_are_bounded(client, text, words):
    cid = new_campaign(client, "ur5", "laser_tracker")
    before = state(client)
    assert_refused(client, upload_csv(client, cid, text), before, 422, "hostile.csv", *words)


def test_measurement_csv_bare_cr_is_a_line_break(client):
    cid = new_campaign(client, "ur5", "laser_tracker")
    before = state(client)
    r = upload_csv(client, cid, HEADER + "p0,0,10,20\r30,40,50,100,200,300\n")
    assert_refused(client, r, before, 422, "line 2", "expected 10 fields", "got 4")
    r = upload_csv(client, cid, HEADER.replace("\n", "\r") + ROW.replace("\n", "\r"))   # classic Mac file
    assert r.status_code == 201, r.text
    with client.app.state.session_factory() as s:
        assert load_measurements(s, cid).ids.tolist() == ["p0"]


# --- compensated targets CSV -----------------------------------------------------------------------
@pytest.fixture
def succeeded_run(client) -> int:
    """A frames run of the UR5 on exact virtual measurements, stored as a succeeded job would."""
    cid = new_campaign(client, "ur5", "laser_tracker")
    with client.app.state.session_factory() as s:
        campaign = s.get(CampaignRow, cid)
        nominal = load_robot_model(s, campaign.robot_id)
        data = measure_exact(nominal, sample_joints(nominal, 30, np.random.default_rng(0)))
        ident, valid = data.split(0.7, seed=0)
        result = run_result(nominal, ident, valid, "frames").as_dict()
        job = queue.enqueue(s, kind="identify", payload={}, max_attempts=1)
        job.status = JobStatus.SUCCEEDED
        run = RunRow(robot_id=campaign.robot_id, campaign_id=cid, scheme="frames", controller="ur",
                     scheme_label="frames", options={}, job_id=job.id, result=result)
        s.add(run)
        s.commit()
        return run.id


TARGETS = "id,x,y,z,rx,ry,rz\n"


@pytest.mark.parametrize("text, words", [
    pytest.param(TARGETS + "A,400,100,500\r,0,0,0\n", ("line 2", "expected 7 columns", "got 4"),
                 id="bare CR in an unquoted field"),
    pytest.param(TARGETS + "A" * (8 * MB) + "\n", ("line 2", "longer than"), id="8 MB line"),
    pytest.param(TARGETS + '"' + "A\n" * (5 * MB // 2) + '",400,100,500,0,0,0\n',
                 ("line 2", "quoted cell is not closed"), id="5 MB quoted cell over 2.5 M lines"),
])
def test_compensated_targets_csv_is_bounded(client, succeeded_run, text, words):
    before = state(client)
    r = client.post(f"/api/runs/{succeeded_run}/compensated-targets",
                    files={"file": ("targets.csv", text.encode(), "text/csv")})
    assert_refused(client, r, before, 422, *words)


# --- measurement JSON ----------------------------------------------------------------------------
def post_json(client, campaign_id: int, body: bytes | str):
    return client.post(f"/api/campaigns/{campaign_id}/measurements", content=body,
                       headers={"content-type": "application/json"})


def pose_body(q0: str = "0", id_json: str = '"p0"') -> str:
    return ('{"units": {"length": "mm", "angle": "deg"}, "poses": [{"id": ' + id_json + ', "q": [' + q0
            + ', 0, 0, 0, 0, 0], "position": [400, 100, 500]}]}')


@pytest.mark.parametrize("body, words", [
    pytest.param("[" * 100_000, ("JSON body", "line 1, column 65", "deeper than 64"), id="[ x 100 000"),
    pytest.param(pose_body(q0='{"a":' * 100_000), ("JSON body", "deeper than 64"), id="{ x 100 000 inside a pose"),
    pytest.param(pose_body(q0="7" * 5000), ("JSON body", "line 1, column 74", "5000 digits"),
                 id="a 5000-digit integer"),
    pytest.param(pose_body(q0="7" * 400), ("JSON body", "400 digits"), id="a 400-digit integer (no float holds it)"),
])
def test_json_body_nesting_and_integers_are_bounded(client, body, words):
    cid = new_campaign(client, "ur5", "laser_tracker")
    before = state(client)
    assert_refused(client, post_json(client, cid, body), before, 422, *words)


@pytest.mark.parametrize("id_json", ['["a"]', "null", "true", "1.5", '{"id": "a"}', '""'])
def test_json_pose_ids_are_strings_or_integers(client, id_json):
    cid = new_campaign(client, "ur5", "laser_tracker")
    before = state(client)
    r = post_json(client, cid, pose_body(id_json=id_json))
    assert_refused(client, r, before, 422, "pose 0", "field 'id'", "string or an integer")


def test_json_integer_pose_id_is_stored_as_its_digits(client):
    cid = new_campaign(client, "ur5", "laser_tracker")
    r = post_json(client, cid, pose_body(id_json="7"))
    assert r.status_code == 201, r.text
    with client.app.state.session_factory() as s:
        assert load_measurements(s, cid).ids.tolist() == ["7"]
