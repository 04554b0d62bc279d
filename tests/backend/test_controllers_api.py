"""Controller profiles through the API: a robot's profile, scheme labels that count its set,
edits of the profile and the set, URDF robots, a run's files by name and its controller table.

The truths are independent of the code under test where they can be: labels against the
robot's own set size, the UR YAML parsed by PyYAML, the URDF export's forward kinematics by
yourdfpy's parser against robocal's FK of the run's calibrated robot file, controller-table
values against the calibrated robot file read back by robocal's reader.
"""

from __future__ import annotations

import io
import json
import re
from pathlib import Path

import numpy as np
import pytest
import yaml
import yourdfpy
from fastapi.testclient import TestClient

from robocal.controllers import controller_file, export_names
from robocal.io.robot_file import robot_from_dict
from robocal.kinematics import forward_kinematics
from robocal.library import load_robot
from robocal.measure.virtual import sample_joints
from tests.robocal.test_urdf import BAD_URDFS

from .conftest import row_counts
from .test_runs_api import add_campaign, post_run, run_in_process, simulated

IIWA = Path(__file__).resolve().parents[1] / "data" / "urdf" / "kuka_iiwa.urdf"
IIWA_TCP = "lbr_iiwa_link_7"          # as tests/robocal/test_urdf.py reads it: the last link
UR_LINKS = {"shoulder", "upper_arm", "forearm", "wrist_1", "wrist_2", "wrist_3"}
ZERO_FRAME = dict.fromkeys(("x", "y", "z", "rx", "ry", "rz"), 0.0)


def labels(robot: dict) -> dict[str, str]:
    return {s["name"]: s["label"] for s in robot["schemes"]}


def create(client: TestClient, body: dict) -> dict:
    r = client.post("/api/robots", json=body)
    assert r.status_code == 201, r.text
    return r.json()


def campaign_for(client: TestClient, robot: dict, n_ident: int = 40, n_valid: int = 15, seed: int = 0) -> tuple:
    """Identification and validation campaigns simulated on the stored robot (ORM rows)."""
    nominal = robot_from_dict(robot["robot_file"])
    ident, valid = simulated(nominal, n_ident, n_valid, seed=seed)
    factory = client.app.state.session_factory
    return add_campaign(factory, robot["id"], ident), add_campaign(factory, robot["id"], valid, "validation")


def finished_run(client: TestClient, robot: dict, scheme: str, campaigns: tuple) -> dict:
    """A run solved here, in process (no worker): the run as the API reads it."""
    cid, vid = campaigns
    created = post_run(client, robot_id=robot["id"], campaign_id=cid, validation_campaign_id=vid, scheme=scheme)
    run_in_process(client.app.state.session_factory, created["job"]["id"])
    run = client.get(f"/api/runs/{created['run']['id']}").json()
    assert run["status"] == "succeeded", run
    return run


# --- a robot's profile and its labels --------------------------------------------------------------
def test_a_ur5_counts_its_24_and_never_says_10(client: TestClient) -> None:
    robot = create(client, {"builtin": "ur5"})
    assert len(robot["compensable"]) == 24
    assert (labels(robot)["d10"], labels(robot)["t10"]) == ("direct (24)", "re-identified (24)")
    assert not any("10" in s["label"] or "10" in s["title"] for s in robot["schemes"])
    assert robot["controller"] == "ur" and robot["controller_title"].startswith("Universal Robots")
    assert robot["controller_note"] == load_robot("ur5").meta["controller_note"]     # the robot file's own
    params = robot["controller_parameters"]
    assert len(params) == 24 and {p["robocal"] for p in params} == set(robot["compensable"])
    assert params[0] == {"robocal": "theta_off[1]", "controller": "delta_theta[1]", "unit": "rad"}
    assert {"robocal": "d[4]", "controller": "delta_d[4]", "unit": "m"} in params
    assert (robot["urdf"], robot["warnings"]) == (False, [])
    schemes = client.get("/api/schemes", params={"robot_id": robot["id"]}).json()
    assert schemes["items"] == robot["schemes"] and schemes["count"] == 5
    plain = client.get("/api/schemes").json()["items"]
    assert [s["label"] for s in plain] == ["frames", "full", "D-10", "T-10", "target"]   # robocal's own


def test_an_rs010n_says_d10_and_t10(client: TestClient) -> None:
    robot = create(client, {"builtin": "rs010n"})
    assert robot["controller"] == "seed002" and len(robot["compensable"]) == 10
    assert (labels(robot)["d10"], labels(robot)["t10"]) == ("D-10", "T-10")
    assert [p["controller"] for p in robot["controller_parameters"]] == [
        "theta1", "theta2", "theta3", "theta4", "theta5", "theta6", "d4", "a1", "a2", "a3"]
    assert client.get("/api/schemes", params={"robot_id": 999}).status_code == 404


def test_the_controller_profiles(client: TestClient) -> None:
    got = client.get("/api/controllers").json()
    by_name = {c["name"]: c for c in got["items"]}
    assert got["count"] == 3 and list(by_name) == ["dh-table", "seed002", "ur"]
    assert by_name["ur"]["units"] == {"length": "m", "angle": "rad"} and by_name["ur"]["exports"] == ["ur-yaml"]
    assert by_name["seed002"]["units"] == {"length": "mm", "angle": "deg"}
    assert by_name["dh-table"]["exports"] == ["dh-table-csv", "dh-table-json"]
    assert all(e in export_names() for c in got["items"] for e in c["exports"])


# --- edits of the profile and the set --------------------------------------------------------------
def test_a_smaller_set_relabels_the_schemes_and_the_runs_made_after(client: TestClient) -> None:
    robot = create(client, {"builtin": "ur5"})
    chosen = [p["robocal"] for p in robot["controller_parameters"]][:18]
    r = client.put(f"/api/robots/{robot['id']}", json={"compensable": chosen})
    assert r.status_code == 200, r.text                       # not locked yet: in place
    edited = r.json()
    assert edited["id"] == robot["id"] and edited["compensable"] == chosen and edited["controller"] == "ur"
    assert (labels(edited)["d10"], labels(edited)["t10"]) == ("direct (18)", "re-identified (18)")
    cid, vid = campaign_for(client, edited, 30, 10)
    created = post_run(client, robot_id=robot["id"], campaign_id=cid, validation_campaign_id=vid, scheme="t10")
    assert (created["run"]["controller"], created["run"]["scheme_label"]) == ("ur", "re-identified (18)")
    listed = client.get("/api/runs").json()["items"]
    assert [(x["controller"], x["scheme_label"]) for x in listed] == [("ur", "re-identified (18)")]
    full = post_run(client, robot_id=robot["id"], campaign_id=cid, validation_campaign_id=vid, scheme="full")
    assert full["run"]["scheme_label"] == "full"
    # locked now: the next edit is a new version, and the runs keep what they recorded
    r = client.put(f"/api/robots/{robot['id']}", json={"compensable": chosen[:5]})
    assert r.status_code == 201 and r.json()["version"] == 2 and labels(r.json())["d10"] == "direct (5)"
    assert client.get(f"/api/runs/{created['run']['id']}").json()["scheme_label"] == "re-identified (18)"


def test_a_new_profile_keeps_the_part_of_the_set_it_holds(client: TestClient) -> None:
    robot = create(client, {"builtin": "ur5"})
    r = client.put(f"/api/robots/{robot['id']}", json={"controller": "seed002"})
    assert r.status_code == 200, r.text
    seed002 = r.json()
    assert seed002["controller"] == "seed002" and seed002["robot_file"]["controller"] == "seed002"
    assert seed002["compensable"] == [f"theta_off[{i}]" for i in range(1, 7)] + ["d[4]", "a[1]", "a[2]", "a[3]"]
    assert labels(seed002)["d10"] == "D-10"
    notes = {c["name"]: c["note"] for c in client.get("/api/controllers").json()["items"]}
    assert seed002["controller_note"] == notes["seed002"]         # the UR note went with the UR profile
    assert "controller_note" not in seed002["robot_file"]
    back = client.put(f"/api/robots/{robot['id']}", json={"controller": "ur"}).json()
    assert len(back["compensable"]) == 10 and labels(back)["t10"] == "re-identified (10)"
    both = client.put(f"/api/robots/{robot['id']}", json={"controller": "seed002", "compensable": ["d[4]"]})
    assert both.status_code == 200 and labels(both.json())["d10"] == "D-1"


@pytest.mark.parametrize("body, words", [
    ({"compensable": ["theta_off[1]", "bogus[7]"]}, ["compensable", "bogus[7]"]),
    ({"compensable": ["theta_off[1]", "beta[2]"]}, ["compensable", "beta[2]"]),          # ur has no β
    ({"compensable": ["d[4]", "d[4]"]}, ["compensable", "d[4]"]),
    ({"controller": "fanuc"}, ["controller", "fanuc"]),
    ({"controller": "seed002", "compensable": ["alpha[2]"]}, ["compensable", "alpha[2]"]),
    ({}, ["robot_file", "controller", "compensable"]),
])
def test_refused_profile_edits_name_the_key_and_change_nothing(client: TestClient, body: dict,
                                                                words: list[str]) -> None:
    robot = create(client, {"builtin": "ur5"})
    before, counts = client.get(f"/api/robots/{robot['id']}").json(), row_counts(client)
    r = client.put(f"/api/robots/{robot['id']}", json=body)
    assert r.status_code == 422, r.text
    assert all(w in r.json()["detail"] for w in words), r.json()["detail"]
    assert client.get(f"/api/robots/{robot['id']}").json() == before and row_counts(client) == counts


def test_a_robot_file_and_a_profile_edit_do_not_go_together(client: TestClient) -> None:
    robot = create(client, {"builtin": "ur5"})
    r = client.put(f"/api/robots/{robot['id']}", json={"robot_file": robot["robot_file"], "controller": "ur"})
    assert r.status_code == 422 and "'robot_file'" in r.json()["detail"]
    assert client.put("/api/robots/999", json={"controller": "ur"}).status_code == 404


# --- URDF robots -------------------------------------------------------------------------------------
def test_a_urdf_is_imported_with_its_text(client: TestClient) -> None:
    robot = create(client, {"urdf": {"text": IIWA.read_text(encoding="utf-8"), "tcp_link": IIWA_TCP}})
    assert (robot["n_joints"], robot["convention"], robot["urdf"], robot["controller"], robot["source"]) == (
        7, "urdf", True, "dh-table", "urdf")
    assert robot["name"] == "lbr_iiwa" and robot["warnings"] == []
    assert client.get(f"/api/robots/{robot['id']}").json() == robot
    # ur cannot take a 7-axis arm: refused, nothing changes
    r = client.put(f"/api/robots/{robot['id']}", json={"controller": "ur"})
    assert r.status_code == 422 and "controller" in r.json()["detail"] and "7 joints" in r.json()["detail"]
    assert client.get(f"/api/robots/{robot['id']}").json() == robot
    # an edit keeps the lineage's URDF text
    edited = client.put(f"/api/robots/{robot['id']}", json={"compensable": ["origin[lbr_iiwa_joint_2].z"]}).json()
    assert edited["urdf"] is True and edited["compensable"] == ["origin[lbr_iiwa_joint_2].z"]
    # an MDH conversion exports as a fresh URDF: no text kept, and the import says so
    mdh = create(client, {"urdf": {"text": IIWA.read_text(encoding="utf-8"), "as_mdh": True, "name": "iiwa mdh"}})
    assert (mdh["convention"], mdh["urdf"], mdh["name"]) == ("mdh", False, "iiwa mdh")
    assert any("converted to MDH" in w for w in mdh["warnings"])


def _arm(parent: str = "a") -> str:
    return (f"<robot name='arm'><link name='a'/><link name='b'/><joint name='j1' type='revolute'>"
            f"<parent link='{parent}'/><child link='b'/><axis xyz='0 0 1'/><limit lower='-1' upper='1'/>"
            f"</joint></robot>")


@pytest.mark.parametrize("urdf, words", [
    ({"text": "<robot name='arm'><link name='a'>"}, ["urdf", "not well-formed XML"]),
    ({"text": "not xml at all"}, ["urdf", "not well-formed XML"]),
    ({"text": _arm("nowhere")}, ["urdf", "joint 'j1'", "parent link 'nowhere'"]),
    ({"text": _arm(), "tcp_link": "tool0"}, ["urdf", "tcp_link 'tool0'"]),
    ({"text": "<robot name='arm'><link name='a'/></robot>"}, ["urdf"]),
])
def test_bad_urdfs_name_the_element_and_store_nothing(client: TestClient, urdf: dict, words: list[str]) -> None:
    counts = row_counts(client)
    r = client.post("/api/robots", json={"urdf": urdf})
    assert r.status_code == 422, r.text
    assert all(w in r.json()["detail"] for w in words), r.json()["detail"]
    assert row_counts(client) == counts


@pytest.mark.parametrize("text, kwargs, match", BAD_URDFS)
def test_every_class_of_bad_urdf_is_named_by_the_api(client: TestClient, text: str, kwargs: dict,
                                                     match: str) -> None:
    """The library's cases (tests/robocal/test_urdf.py), sent as a user's upload would be."""
    counts = row_counts(client)
    r = client.post("/api/robots", json={"urdf": {"text": text, **kwargs}})
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert detail.startswith("urdf: ") and re.search(match, detail), detail
    assert row_counts(client) == counts


def test_a_good_small_urdf_and_the_one_source_rule(client: TestClient) -> None:
    assert create(client, {"urdf": {"text": _arm()}})["n_joints"] == 1
    r = client.post("/api/robots", json={"builtin": "ur5", "urdf": {"text": _arm()}})
    assert r.status_code == 422 and "exactly one of" in r.json()["detail"]


# --- a run's files -------------------------------------------------------------------------------------
def test_a_ur5_run_exports_its_ur_yaml_first(client: TestClient) -> None:
    robot = create(client, {"builtin": "ur5", "tool": {"z": 31.0}})
    campaigns = campaign_for(client, robot)
    run = finished_run(client, robot, "full", campaigns)
    assert (run["controller"], run["scheme_label"]) == ("ur", "full")
    listed = client.get(f"/api/runs/{run['id']}/exports").json()
    names = [e["name"] for e in listed["items"]]
    assert names == ["ur-yaml", "dh-table-csv", "dh-table-json", "seed002-csv", "robot-file", "controller-table-csv",
                     "urdf"]
    assert listed["count"] == len(names)
    by_name = {e["name"]: e for e in listed["items"]}
    ur = by_name["ur-yaml"]
    assert (ur["available"], ur["reason"], ur["media_type"]) == (True, None, "application/yaml")
    assert ur["url"] == f"/api/runs/{run['id']}/exports/ur-yaml" and ur["filename"].endswith(".yaml")
    # a full model changes more than seed 002's ten: that writer refuses, and says why
    seed = by_name["seed002-csv"]
    assert seed["available"] is False and "cannot hold" in seed["reason"]
    assert all(e["available"] for n, e in by_name.items() if n != "seed002-csv")

    r = client.get(ur["url"])
    assert r.status_code == 200 and r.headers["content-type"].startswith("application/yaml")
    assert r.headers["content-disposition"] == f'attachment; filename="{ur["filename"]}"'
    doc = yaml.safe_load(r.text)
    assert set(doc["kinematics"]) == UR_LINKS | {"hash"}
    for link in UR_LINKS:
        assert set(doc["kinematics"][link]) == {"x", "y", "z", "roll", "pitch", "yaw"}
        assert all(isinstance(v, float) for v in doc["kinematics"][link].values())
    nominal = robot_from_dict(robot["robot_file"])
    plain = yaml.safe_load(controller_file(nominal, nominal, None, "ur-yaml").content)["kinematics"]
    moved = max(abs(doc["kinematics"][k][c] - plain[k][c]) for k in UR_LINKS for c in ("x", "y", "z"))
    assert moved > 1e-5                                          # m: the calibration moved a joint origin
    assert doc["kinematics"]["hash"] != plain["hash"]

    refused = client.get(seed["url"])
    assert refused.status_code == 422 and refused.json()["detail"] == f"seed002-csv: {seed['reason']}"
    unknown = client.get(f"/api/runs/{run['id']}/exports/kuka-krl")
    assert unknown.status_code == 404 and "ur-yaml" in unknown.json()["detail"] and "urdf" in unknown.json()["detail"]
    assert client.get("/api/runs/999/exports").status_code == 404
    assert client.get("/api/runs/999/exports/ur-yaml").status_code == 404
    # the robot file by name is the old route's, as a download
    by_route = client.get(f"/api/runs/{run['id']}/robot-file").json()
    assert json.loads(client.get(by_name["robot-file"]["url"]).text) == by_route
    old_csv = client.get(f"/api/runs/{run['id']}/controller-table.csv")
    assert old_csv.status_code == 200 and client.get(by_name["controller-table-csv"]["url"]).text == old_csv.text


def test_an_rs010n_d10_run_exports_its_seed002_table_first(client: TestClient) -> None:
    robot = create(client, {"builtin": "rs010n", "tool": {"z": 100.0}})
    run = finished_run(client, robot, "d10", campaign_for(client, robot, 40, 10, seed=3))
    assert (run["controller"], run["scheme_label"]) == ("seed002", "D-10")
    items = client.get(f"/api/runs/{run['id']}/exports").json()["items"]
    assert [e["name"] for e in items][:2] == ["seed002-csv", "dh-table-csv"] and items[0]["available"]
    assert next(e for e in items if e["name"] == "ur-yaml")["available"] is True   # a 6R MDH arm: ur takes it
    r = client.get(items[0]["url"])
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
    assert r.text.splitlines()[0] == "name,nominal,calibrated,delta,unit,sigma,below_3sigma,robocal_name"


def test_an_unfinished_run_has_no_files(client: TestClient) -> None:
    robot = create(client, {"builtin": "ur5"})
    cid, vid = campaign_for(client, robot, 20, 5)
    created = post_run(client, robot_id=robot["id"], campaign_id=cid, validation_campaign_id=vid, scheme="full")
    rid = created["run"]["id"]
    for url in (f"/api/runs/{rid}/exports", f"/api/runs/{rid}/exports/ur-yaml", f"/api/runs/{rid}/controller-table"):
        r = client.get(url)
        assert r.status_code == 409 and "no result" in r.json()["detail"], url
    assert client.get(f"/api/runs/{rid}/exports/kuka-krl").status_code == 404   # an unknown name first


def test_a_urdf_robot_run_writes_its_own_urdf(client: TestClient) -> None:
    source = IIWA.read_text(encoding="utf-8")
    robot = create(client, {"urdf": {"text": source, "tcp_link": IIWA_TCP}})
    run = finished_run(client, robot, "full", campaign_for(client, robot, 40, 10, seed=5))
    assert (run["controller"], run["scheme_label"]) == ("dh-table", "full")
    items = {e["name"]: e for e in client.get(f"/api/runs/{run['id']}/exports").json()["items"]}
    assert list(items)[:2] == ["dh-table-csv", "dh-table-json"]
    for name in ("ur-yaml", "seed002-csv"):     # 7 joints: neither controller takes the arm
        assert items[name]["available"] is False and "7" in items[name]["reason"], items[name]
    assert items["urdf"]["available"] and items["urdf"]["media_type"] == "application/xml"
    text = client.get(items["urdf"]["url"]).text
    assert text != source and "<inertial>" in text              # the source file, joint origins rewritten
    calibrated = robot_from_dict(client.get(items["robot-file"]["url"]).json())
    kinematic = calibrated.with_frames(base=ZERO_FRAME, tool=ZERO_FRAME)   # the URDF holds the joints only
    urdf = yourdfpy.URDF.load(io.BytesIO(text.encode()), load_meshes=False, load_collision_meshes=False,
                              build_collision_scene_graph=False)
    names = [uj.name for uj in calibrated.urdf_joints if uj.type.is_movable]
    root, tip = calibrated.urdf_joints[0].parent, calibrated.urdf_joints[-1].child
    q = sample_joints(calibrated, 8, rng=7)
    ours = forward_kinematics(kinematic, q)
    for qi, T in zip(q, ours, strict=True):
        urdf.update_cfg(dict(zip(names, qi, strict=True)))
        ref = np.array(urdf.get_transform(tip, root))
        np.testing.assert_allclose(ref[:3, 3] * 1000.0, T[:3, 3], rtol=0, atol=1e-6)   # mm
        np.testing.assert_allclose(ref[:3, :3], T[:3, :3], rtol=0, atol=1e-9)
    nominal = robot_from_dict(robot["robot_file"])
    assert np.abs(forward_kinematics(nominal, q)[:, :3, 3] - forward_kinematics(calibrated, q)[:, :3, 3]).max() > 0.1


# --- the controller table ----------------------------------------------------------------------------
def _table(client: TestClient, run_id: int) -> dict:
    r = client.get(f"/api/runs/{run_id}/controller-table")
    assert r.status_code == 200, r.text
    return r.json()


def test_the_controller_table_in_mm_and_deg(client: TestClient) -> None:
    robot = create(client, {"builtin": "ur5", "tool": {"z": 31.0}})
    campaigns = campaign_for(client, robot, 60, 15, seed=1)
    nominal = robot_from_dict(robot["robot_file"])
    for scheme in ("full", "t10"):
        run = finished_run(client, robot, scheme, campaigns)
        table = _table(client, run["id"])
        assert (table["controller"], table["scheme_label"]) == ("ur", run["scheme_label"])
        assert table["controller_title"] == robot["controller_title"]
        rows = {r["robocal_name"]: r for r in table["rows"]}
        assert len(table["rows"]) == 24 + 12 and {r["unit"] for r in table["rows"]} == {"mm", "deg"}
        with_sigma = [r for r in table["rows"] if r["sigma"] is not None]
        assert with_sigma, "a fit gives σ"
        for r in with_sigma:
            assert r["below_3sigma"] == (abs(r["delta"]) < 3 * r["sigma"]), r
        for r in table["rows"]:
            assert (r["sigma"] is None) == (r["below_3sigma"] is None)
        assert rows["d[4]"]["name"] == "delta_d[4]" and rows["d[4]"]["unit"] == "mm"
        calibrated = robot_from_dict(run["result"]["calibrated_robot_file"])
        # the frames are robocal's own values: the calibrated robot file's, in mm / deg
        for name in ("base.x", "base.y", "base.z", "tool.x", "tool.y", "tool.z"):
            np.testing.assert_allclose(rows[name]["calibrated"] - rows[name]["nominal"],
                                       calibrated.value(name) - nominal.value(name), rtol=0, atol=1e-9)
        if scheme == "t10":
            # β nominal (t10 fits UR's 24 DH terms): the UR model is the robot file's, every term
            assert calibrated.value("beta[2]") == nominal.value("beta[2]") == 0.0
            for name, r in rows.items():
                deg = r["unit"] == "deg"
                want = calibrated.value(name) - nominal.value(name)
                np.testing.assert_allclose(r["calibrated"] - r["nominal"], np.degrees(want) if deg else want,
                                           rtol=0, atol=1e-9, err_msg=name)
            d4 = robot_from_dict(client.get(f"/api/runs/{run['id']}/robot-file").json()).value("d[4]")
            np.testing.assert_allclose(rows["d[4]"]["calibrated"] - rows["d[4]"]["nominal"],
                                       d4 - nominal.value("d[4]"), rtol=0, atol=1e-9)
            assert any(r["delta"] != 0.0 for n, r in rows.items() if not n.startswith(("base.", "tool.")))
    assert client.get("/api/runs/999/controller-table").status_code == 404
