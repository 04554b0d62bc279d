"""`POST /api/campaigns/{id}/measurements/preview`: what the upload of the same multipart body
would do, storing nothing.

The preview's rows are the rows the upload then stores (as `GET …/measurements` lists them),
for the shipped files (UR5 and WAM tracker grids, UR10 ipa-6d) and default-layout CSVs with and
without ids; its detection fields are the upload answer's; its refusals are the upload's
(the same message, naming line and column); it is a write behind the token and the guard."""

from __future__ import annotations

import pytest

from robocal.io.datasets import bundled_dataset_path
from tests.backend.conftest import make_settings, stored_state
from tests.backend.test_campaigns_api import csv_text, new_campaign, upload, ur5_poses

GOOD = {"Authorization": "Bearer s3cret"}
DETECTION = ("layout", "layout_description", "delimiter", "decimal", "header", "units", "ids_generated")
SUM_SENTENCE = "position = x_t + x_dif (the nominal target plus the tracker's measured deviation)"
# Barrett WAM, standard DH [θ, d, a, α] in mm / deg
WAM_DH = [[0, 0, 0, -90], [0, 0, 0, 90], [0, 550, 45, -90], [0, 0, -45, 90], [0, 300, 0, -90], [0, 0, 0, 90],
          [0, 60, 0, 0]]


def preview(client, campaign_id: int, content: bytes | str, filename: str = "bad.csv", headers=None, **fields):
    if isinstance(content, str):
        content = content.encode()
    return client.post(f"/api/campaigns/{campaign_id}/measurements/preview",
                       files={"file": (filename, content, "text/csv")}, data=fields, headers=headers or {})


def wam_campaign(client) -> int:
    r = client.post("/api/robots", json={"dh_table": {"convention": "dh", "rows": WAM_DH, "name": "WAM"}})
    assert r.status_code == 201, r.text
    r = client.post("/api/campaigns", json={"name": "wam", "robot_id": r.json()["id"], "instrument": "laser_tracker"})
    assert r.status_code == 201, r.text
    return r.json()["id"]


def without_ids(text: str) -> str:
    """A default-layout CSV with its id column dropped."""
    return "\n".join(line.split(",", 1)[1] for line in text.splitlines()) + "\n"


CASES = {
    "ur5 tracker-grid": ("ur5", lambda: bundled_dataset_path("ur5_grid_1000").read_bytes(), "tracker-grid", False),
    "ur10 ipa-6d": ("ur10", lambda: bundled_dataset_path("ur10_ipa_6d").read_bytes(), "ipa-6d", True),
    "wam tracker-grid": ("wam", lambda: bundled_dataset_path("wam_grid_215").read_bytes(), "tracker-grid", False),
    "default with ids": ("ur5", lambda: csv_text(ur5_poses(30, 4)), "default", False),
    "default without ids": ("ur5", lambda: without_ids(csv_text(ur5_poses(30, 5))), "default", True),
    "default, 6D, m / rad": ("ur5", lambda: csv_text(ur5_poses(25, 6, orientation=True), length_unit="m",
                                                     angle_unit="rad"), "default", False),
}


@pytest.mark.parametrize("case", list(CASES))
def test_preview_rows_are_the_rows_the_upload_stores(client, case):
    robot, content, layout, generated = CASES[case]
    content = content()
    cid = wam_campaign(client) if robot == "wam" else new_campaign(client, builtin=robot)
    units = {"length_unit": "m", "angle_unit": "rad"} if "m / rad" in case else {}
    before = stored_state(client)
    r = preview(client, cid, content, filename="file.csv", **units)
    assert r.status_code == 200, r.text
    seen = r.json()
    assert stored_state(client) == before                        # nothing stored
    assert (seen["layout"], seen["ids_generated"]) == (layout, generated)
    if layout == "tracker-grid":
        assert SUM_SENTENCE in seen["layout_description"]
        assert seen["header"][:4] == ["step_order", "x_t", "y_t", "z_t"]
    assert len(seen["rows"]) == min(20, seen["n_poses"])

    r = upload(client, cid, content, filename="file.csv", **units)
    assert r.status_code == 201, r.text
    done = r.json()
    assert done["added"] == seen["n_poses"] and done["campaign"]["has_orientation"] is seen["has_orientation"]
    assert {k: done[k] for k in DETECTION} == {k: seen[k] for k in DETECTION}
    page = client.get(f"/api/campaigns/{cid}/measurements", params={"limit": 20}).json()
    assert page["items"] == seen["rows"]                       # exactly: ids, seq, deg, mm, rotation …


def test_a_second_upload_is_previewed_after_the_stored_poses(client):
    cid = new_campaign(client)
    first = without_ids(csv_text(ur5_poses(12, 1)))
    assert upload(client, cid, first, filename="a.csv").status_code == 201
    second = without_ids(csv_text(ur5_poses(8, 2)))
    seen = preview(client, cid, second, filename="b.csv").json()
    assert [row["seq"] for row in seen["rows"]] == list(range(12, 20))
    assert [row["pose_id"] for row in seen["rows"]] == [str(k) for k in range(12, 20)]
    assert upload(client, cid, second, filename="b.csv").status_code == 201
    page = client.get(f"/api/campaigns/{cid}/measurements", params={"offset": 12, "limit": 20}).json()
    assert page["items"] == seen["rows"]


def test_the_preview_shows_twenty_rows_of_a_long_file(client):
    cid = new_campaign(client)
    seen = preview(client, cid, bundled_dataset_path("ur5_grid_1000").read_bytes()).json()
    assert seen["n_poses"] == 1000 and [row["seq"] for row in seen["rows"]] == list(range(20))
    assert seen["delimiter"] == "," and seen["decimal"] == "." and seen["units"] == {
        "length": "mm", "angle": "deg", "joint": "deg"}


def grid_with_bad_cell() -> tuple[str, int]:
    lines = bundled_dataset_path("ur5_grid_1000").read_text().splitlines()[:6]
    cells = lines[3].split(",")
    cells[lines[0].split(",").index("joint_3")] = "12.5.1"
    lines[3] = ",".join(cells)
    return "\n".join(lines) + "\n", 4


def refusals(client) -> dict[str, tuple[int, str | bytes, dict]]:
    """(campaign, content, form fields) the upload refuses with a 422, one per kind of refusal."""
    ur5, wam = new_campaign(client), wam_campaign(client)
    stored = csv_text(ur5_poses(5, 9, prefix="s"))
    assert upload(client, ur5, stored, filename="stored.csv").status_code == 201
    bad, _ = grid_with_bad_cell()
    grid = bundled_dataset_path("ur5_grid_1000").read_bytes()
    return {
        "bad cell": (ur5, bad, {}),
        "unknown header": (ur5, "a;b;c\n1;2;3\n", {}),
        "one column": (ur5, "id|q1|x\n1|2|3\n", {}),
        "layout units": (ur5, grid, {"length_unit": "m"}),
        "unknown unit": (ur5, grid, {"angle_unit": "gon"}),
        "column map": (ur5, csv_text(ur5_poses(3, 1)), {"columns": '{"q": ["q1"]}'}),
        "robot's joints": (ur5, bundled_dataset_path("wam_grid_215").read_bytes(), {}),
        "declared units vs reach": (ur5, csv_text(ur5_poses(10, 3)), {"length_unit": "m"}),
        "stored ids": (ur5, stored, {}),
        "kind of measurement": (ur5, csv_text(ur5_poses(5, 8, orientation=True, prefix="o")), {}),
        "not UTF-8": (wam, "id,q1,x,y,z\n\xe4,1,2,3,4\n".encode("latin-1"), {}),
    }


def test_refusals_are_the_uploads_and_store_nothing(client):
    cases = refusals(client)
    for name, (cid, content, fields) in cases.items():
        before = stored_state(client)
        r = preview(client, cid, content, filename="f.csv", **fields)
        assert r.status_code == 422, (name, r.text)
        assert stored_state(client) == before, name
        refused = upload(client, cid, content, filename="f.csv", **fields)
        assert refused.status_code == 422 and refused.json() == {"detail": r.json()["detail"]}, (name, refused.text)
        assert stored_state(client) == before, name
        assert set(r.json()) <= {"detail", "header"}, name


def test_a_refusal_names_line_and_column_and_gives_the_header(client):
    cid = new_campaign(client)
    bad, line = grid_with_bad_cell()
    body = preview(client, cid, bad, filename="bad.csv").json()
    assert body["detail"] == f"bad.csv: line {line}, column 'joint_3': expected a number, got '12.5.1'"
    assert body["header"] == bad.splitlines()[0].split(",")
    body = preview(client, cid, "pose;J1;X\n1;2;3\n", filename="odd.csv").json()
    assert body["detail"].startswith("odd.csv: line 1: no column map given and the header is not the default layout")
    assert body["header"] == ["pose", "J1", "X"]
    # once its columns are mapped, a file of that header is read
    odd = "pose;J1;J2;J3;J4;J5;J6;X;Y;Z\nk7;1;2;3;4;5;6;100;200;300\n"
    cmap = '{"q": ["J1", "J2", "J3", "J4", "J5", "J6"], "x": "X", "y": "Y", "z": "Z", "id": "pose"}'
    body = preview(client, cid, odd, filename="odd.csv", columns=cmap, format="default").json()
    assert (body["layout"], body["delimiter"], body["ids_generated"], body["n_poses"]) == ("default", ";", False, 1)
    assert body["layout_description"] == ("column map: joints J1, J2, J3, J4, J5, J6 in deg; position = (X, Y, Z) "
                                          "in mm; pose ids from 'pose'")
    row = body["rows"][0]
    assert (row["pose_id"], row["seq"], row["x_mm"], row["y_mm"], row["z_mm"]) == ("k7", 0, 100.0, 200.0, 300.0)
    assert row["q_deg"] == pytest.approx([1, 2, 3, 4, 5, 6], rel=1e-15)
    body = preview(client, cid, "id\xff".encode("latin-1") + b"\n", filename="bin.csv").json()
    assert body == {"detail": "bin.csv: not UTF-8 text (invalid start byte): expected a UTF-8 CSV"}


def test_form_and_state_refusals(client):
    cid = new_campaign(client)
    r = client.post(f"/api/campaigns/{cid}/measurements/preview", json={"units": {}, "poses": []})
    assert r.status_code == 422 and "expected multipart/form-data" in r.json()["detail"]
    r = client.post(f"/api/campaigns/{cid}/measurements/preview", files={"other": ("a.csv", b"x")})
    assert r.status_code == 422 and r.json()["detail"].startswith("file: missing")
    r = preview(client, cid, csv_text(ur5_poses(3, 1)), delimiter="|")
    assert r.status_code == 422 and r.json()["detail"].startswith("form field(s): delimiter")
    assert preview(client, 999, b"id,q1\n").status_code == 404
    assert client.post(f"/api/campaigns/{cid}/close").status_code == 200
    r = preview(client, cid, csv_text(ur5_poses(3, 1)))
    assert r.status_code == 409 and "closed" in r.json()["detail"]


def test_the_preview_is_a_write_behind_the_token(tmp_path):
    from fastapi.testclient import TestClient

    from robocal_workbench.backend.main import create_app

    with TestClient(create_app(make_settings(tmp_path, api_token="s3cret"))) as c:
        rid = c.post("/api/robots", json={"builtin": "ur5"}, headers=GOOD).json()["id"]
        cid = c.post("/api/campaigns", json={"name": "c", "robot_id": rid, "instrument": "laser_tracker"},
                     headers=GOOD).json()["id"]
        content = csv_text(ur5_poses(4, 1))
        for headers in ({}, {"Authorization": "Bearer wrong"}, {"Authorization": "s3cret"}):
            r = preview(c, cid, content, headers=headers)
            assert r.status_code == 401 and r.headers["www-authenticate"] == "Bearer", r.text
        r = preview(c, cid, content, headers={**GOOD, "Origin": "http://evil.example"})
        assert r.status_code == 403 and "cross-origin write refused" in r.json()["detail"]
        r = preview(c, cid, content, headers=GOOD)
        assert r.status_code == 200 and r.json()["n_poses"] == 4
        assert c.get(f"/api/campaigns/{cid}").json()["n_poses"] == 0
        op = c.app.openapi()["paths"]["/api/campaigns/{campaign_id}/measurements/preview"]["post"]
        assert {"200", "401", "403", "404", "409", "413", "422"} <= set(op["responses"])
        assert list(op["requestBody"]["content"]) == ["multipart/form-data"]


def test_cross_site_preview_is_refused_without_a_token(client):
    cid = new_campaign(client)
    for headers in ({"Origin": "http://evil.example"}, {"Sec-Fetch-Site": "cross-site"}):
        r = preview(client, cid, csv_text(ur5_poses(4, 1)), headers=headers)
        assert r.status_code == 403 and "cross-origin write refused" in r.json()["detail"]
    assert preview(client, cid, csv_text(ur5_poses(4, 1)), headers={"Origin": "http://testserver"}).status_code == 200
