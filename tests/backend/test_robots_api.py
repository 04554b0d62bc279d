"""Robots API: create (built-in / robot file / DH table), list, read, edit and versioning."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from numpy.testing import assert_allclose
from sqlalchemy import func, select

from robocal.io.robot_file import robot_to_dict
from robocal.library import builtin_robot_names, load_robot
from robocal_workbench.backend.models import CampaignRow, RobotRow
from robocal_workbench.backend.services.robots import load_robot_model, lock_robot

DEG = np.pi / 180.0


def robot_count(client) -> int:
    with client.app.state.session_factory() as s:
        return s.scalar(select(func.count()).select_from(RobotRow))


def params(body: dict) -> dict[str, tuple[float, str]]:
    return {p["name"]: (p["value"], p["unit"]) for p in body["parameters"]}


def test_builtin_names(client):
    r = client.get("/api/robots/builtin")
    assert r.status_code == 200
    assert r.json() == list(builtin_robot_names()) == ["puma560_dh", "puma560_mcpc", "rs010n", "ur10", "ur5",
                                                       "wam"]


def test_create_builtin_with_tool_override_in_mm_deg(client):
    r = client.post("/api/robots", json={"builtin": "UR5", "name": "cell 3 arm",
                                         "tool": {"x": 1.5, "z": 100.0, "rz": 90.0}})
    assert r.status_code == 201, r.text
    body = r.json()
    assert (body["name"], body["convention"], body["n_joints"], body["version"]) == ("cell 3 arm", "mdh", 6, 1)
    assert body["lineage_id"] == body["id"] and body["locked"] is False and body["source"] == "builtin:ur5"
    assert body["created_at"].endswith("Z") or "+00:00" in body["created_at"]
    p = params(body)
    assert p["tool.z"] == (100.0, "mm") and p["tool.x"] == (1.5, "mm")
    assert_allclose(p["tool.rz"][0], 90.0, atol=1e-12)
    assert p["tool.rz"][1] == "deg"
    assert_allclose(p["d[1]"][0], 89.159) and p["alpha[1]"][1] == "deg"
    assert body["robot_file"]["units"] == {"length": "mm", "angle": "deg"}
    assert_allclose(body["robot_file"]["tool"]["rz"], 90.0, atol=1e-12)
    assert_allclose(body["joint_limits_deg"], [[-360, 360]] * 6)
    assert body["compensable"] == list(load_robot("ur5").compensable)
    with client.app.state.session_factory() as s:  # the stored model is the one described
        model = load_robot_model(s, body["id"])
    assert_allclose(model.value("tool.rz"), np.pi / 2, atol=1e-15)
    assert_allclose(model.value("tool.z"), 100.0)


def test_create_from_robot_file_in_other_units_is_normalised(client):
    nominal = load_robot("rs010n")
    spec = robot_to_dict(nominal, length_unit="m", angle_unit="rad")
    r = client.post("/api/robots", json={"robot_file": spec})
    assert r.status_code == 201, r.text
    body = r.json()
    assert body["robot_file"]["units"] == {"length": "mm", "angle": "deg"} and body["source"] == "robot_file"
    p = params(body)
    for name, quantity, value in zip(nominal.param_names, nominal.param_quantities, nominal.params, strict=True):
        expected = value / DEG if quantity == "angle" else value
        assert p[name][1] == ("deg" if quantity == "angle" else "mm")
        assert_allclose(p[name][0], expected, atol=1e-9, err_msg=name)


def test_create_from_dh_table_rows_and_text(client):
    rows = [[0, 400, 25, -90], [-90, 0, 455, 0], [0, 0, 35, -90], [0, 420, 0, 90], [0, 0, 0, -90], [0, 80, 0, 0]]
    r = client.post("/api/robots", json={"dh_table": {"convention": "dh", "rows": rows, "name": "six",
                                                      "joints": [{"limits": [-170, 170]}] * 6}})
    assert r.status_code == 201, r.text
    body = r.json()
    assert (body["name"], body["convention"], body["source"]) == ("six", "dh", "dh_table")
    assert_allclose(body["joint_limits_deg"], [[-170, 170]] * 6)
    p = params(body)
    assert_allclose([p["d[1]"][0], p["a[2]"][0], p["theta_off[2]"][0], p["alpha[4]"][0]], [400, 455, -90, 90])

    text = "theta d a alpha\n0 0.1 0 90\n0 0 0.4 0\n0 0 0.3 0\n"
    r = client.post("/api/robots", json={"dh_table": {"convention": "mdh", "rows": text,
                                                      "units": {"length": "m", "angle": "deg"}}})
    assert r.status_code == 201, r.text
    p = params(r.json())
    assert_allclose([p["d[1]"][0], p["a[2]"][0], p["a[3]"][0]], [100.0, 400.0, 300.0])
    assert "beta[2]" in p and "beta[3]" not in p  # parallel axes 2, 3: a Hayati beta on joint 2


def test_list_and_read(client):
    ids = [client.post("/api/robots", json={"builtin": name}).json()["id"] for name in ("ur5", "rs010n")]
    r = client.get("/api/robots")
    assert r.status_code == 200
    assert r.json()["count"] == 2 and [b["id"] for b in r.json()["items"]] == ids
    one = client.get(f"/api/robots/{ids[1]}")
    assert one.status_code == 200 and one.json() == r.json()["items"][1]
    missing = client.get("/api/robots/999")
    assert missing.status_code == 404 and "robot 999" in missing.json()["detail"]


@pytest.mark.parametrize("body, expected", [
    ({"builtin": "kuka_kr16"}, "unknown built-in robot 'kuka_kr16'"),
    ({"robot_file": {**robot_to_dict(load_robot("ur5")), "units": {"length": "furlong", "angle": "deg"}}},
     "robot_file: units.length: unknown length unit 'furlong'"),
    ({"dh_table": {"rows": [[0, 1, 2, 3], [0, 1, 2]]}}, "dh_table: rows[1]: expected 4 values"),
    ({"dh_table": {"rows": [[0, 1, 2, 3]], "units": {"length": "mm", "angle": "grad"}}},
     "dh_table: units.angle: unknown angle unit 'grad'"),
])
def test_refused_creations_name_the_field_and_store_nothing(client, body, expected):
    before = robot_count(client)
    r = client.post("/api/robots", json=body)
    assert r.status_code == 422
    assert expected in r.json()["detail"]
    assert robot_count(client) == before


def test_bad_robot_file_names_the_field(client):
    spec = robot_to_dict(load_robot("ur5"))
    spec["links"][3]["d"] = "x"
    r = client.post("/api/robots", json={"robot_file": spec})
    assert r.status_code == 422
    assert r.json()["detail"] == "robot_file: links[3].d: expected a number, got 'x'"
    spec = robot_to_dict(load_robot("ur5"))
    del spec["joints"][0]["limits"]
    r = client.post("/api/robots", json={"robot_file": spec})
    assert r.status_code == 422 and "joints[0].limits: missing" in r.json()["detail"]
    assert robot_count(client) == 0


def test_schema_refuses_two_sources(client):
    r = client.post("/api/robots", json={"builtin": "ur5", "robot_file": robot_to_dict(load_robot("ur5"))})
    assert r.status_code == 422 and "exactly one of" in str(r.json()["detail"])
    r = client.post("/api/robots", json={"robot_file": robot_to_dict(load_robot("ur5")), "name": "x"})
    assert r.status_code == 422
    assert robot_count(client) == 0


def _edited(body: dict, d4: float) -> dict:
    spec = copy.deepcopy(body["robot_file"])
    spec["links"][3]["d"] = d4
    return spec


def test_edit_in_place_while_unlocked(client):
    body = client.post("/api/robots", json={"builtin": "ur5"}).json()
    r = client.put(f"/api/robots/{body['id']}", json={"robot_file": _edited(body, 110.0)})
    assert r.status_code == 200, r.text
    edited = r.json()
    assert (edited["id"], edited["version"], edited["source"]) == (body["id"], 1, "edit")
    assert params(edited)["d[4]"] == (110.0, "mm")
    assert robot_count(client) == 1


def test_edit_of_a_locked_robot_creates_a_new_version(client):
    body = client.post("/api/robots", json={"builtin": "ur5"}).json()
    with client.app.state.session_factory() as s:
        lock_robot(s, body["id"])
        s.commit()
    assert client.get(f"/api/robots/{body['id']}").json()["locked"] is True
    r = client.put(f"/api/robots/{body['id']}", json={"robot_file": _edited(body, 110.0)})
    assert r.status_code == 201, r.text
    v2 = r.json()
    assert v2["id"] != body["id"] and v2["lineage_id"] == body["lineage_id"] and v2["version"] == 2
    assert v2["locked"] is False and params(v2)["d[4]"] == (110.0, "mm")
    original = client.get(f"/api/robots/{body['id']}").json()
    assert params(original)["d[4]"] == (109.15, "mm") and original["version"] == 1
    # editing the locked version again still appends to the lineage
    r = client.put(f"/api/robots/{body['id']}", json={"robot_file": _edited(body, 111.0)})
    assert r.status_code == 201 and r.json()["version"] == 3 and r.json()["lineage_id"] == body["lineage_id"]
    # the unlocked version 2 is edited in place
    r = client.put(f"/api/robots/{v2['id']}", json={"robot_file": _edited(body, 112.0)})
    assert r.status_code == 200 and r.json()["id"] == v2["id"] and r.json()["version"] == 2
    assert robot_count(client) == 3


def test_refused_edits_change_nothing(client):
    body = client.post("/api/robots", json={"builtin": "ur5"}).json()
    bad = _edited(body, "deep")
    r = client.put(f"/api/robots/{body['id']}", json={"robot_file": bad})
    assert r.status_code == 422 and "links[3].d" in r.json()["detail"]
    assert client.put("/api/robots/999", json={"robot_file": body["robot_file"]}).status_code == 404
    # a joint-count change under existing campaigns is a conflict
    client.post("/api/campaigns", json={"name": "c", "robot_id": body["id"], "instrument": "laser_tracker"})
    three = client.post("/api/robots", json={"dh_table": {"rows": [[0, 1, 2, 3]] * 3}}).json()["robot_file"]
    r = client.put(f"/api/robots/{body['id']}", json={"robot_file": three})
    assert r.status_code == 409 and "6 joints" in r.json()["detail"]
    after = client.get(f"/api/robots/{body['id']}").json()
    assert after == body
    with client.app.state.session_factory() as s:
        assert s.scalar(select(func.count()).select_from(CampaignRow)) == 1
