"""Measurement plans end to end: create → the `plan` job → the result equals robocal.plan's
own answer; the downloads parsed back give the planned joints; the joint range, workspace
and keep-out boxes hold for every planned pose (checked by forward kinematics here);
refused input is a 422 naming the field and stores nothing; 409 before the result; 404s."""

from __future__ import annotations

import csv
import io
import re

import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import func, select

from robocal.identify import Cancelled
from robocal.kinematics import forward_kinematics
from robocal.library import load_robot
from robocal.plan import Box, expected_sigma, plan_poses, sigma_curve
from robocal_workbench.backend.errors import Conflict
from robocal_workbench.backend.models import JobRow, JobStatus, PlanRow
from robocal_workbench.backend.services.plans import execute_plan
from robocal_workbench.backend.worker import queue
from robocal_workbench.backend.worker.tasks import JobContext

from .conftest import wait_for_job

TOOL = {"x": 0.0, "y": 0.0, "z": 100.0, "rx": 0.0, "ry": 0.0, "rz": 0.0}   # mm / deg
RANGE_DEG = [[-170.0, 170.0], [-160.0, -20.0], [-150.0, 150.0], [-180.0, 180.0], [-120.0, 120.0], [-180.0, 180.0]]
WORKSPACE = {"lo": [-900.0, -900.0, 0.0], "hi": [900.0, 900.0, 900.0]}
KEEP_OUT = [{"lo": [-250.0, -250.0, -1000.0], "hi": [250.0, 250.0, 2000.0]}]   # a column around the base axis


def add_robot(client: TestClient, name: str) -> int:
    r = client.post("/api/robots", json={"builtin": name})
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


def post_plan(client: TestClient, robot_id: int, **body) -> dict:
    r = client.post(f"/api/robots/{robot_id}/plans", json=body)
    assert r.status_code == 202, r.text
    return r.json()


def run_here(client: TestClient, job_id: int) -> None:
    """Claim and execute one plan job in this process (no worker), as the pool would."""
    factory = client.app.state.session_factory
    claimed = queue.claim(factory, "test")
    assert claimed is not None and claimed.id == job_id and claimed.kind == "plan"
    execute_plan(JobContext(job_id=job_id, kind="plan", payload=claimed.payload, session_factory=factory,
                            report=lambda f, m: False, lease=claimed.lease))
    with factory() as s:  # the plan's result and the job's success were written together
        assert s.get(JobRow, job_id).status is JobStatus.SUCCEEDED


def counts(client: TestClient) -> tuple[int, int]:
    with client.app.state.session_factory() as s:
        return (s.scalar(select(func.count()).select_from(PlanRow)), s.scalar(select(func.count()).select_from(JobRow)))


def tcp(robot, q_deg) -> np.ndarray:
    return forward_kinematics(robot, np.radians(np.asarray(q_deg)))[:, :3, 3]


# --- the main flow ----------------------------------------------------------------------------
def test_plan_equals_the_library_honours_its_space_and_downloads_read_back(client: TestClient) -> None:
    robot_id = add_robot(client, "ur5")
    created = post_plan(client, robot_id, n_poses=12, n_candidates=150, seed=3, joint_range_deg=RANGE_DEG,
                        workspace=WORKSPACE, keep_out=KEEP_OUT, tool=TOOL)
    plan_id, job_id = created["plan"]["id"], created["job"]["id"]
    assert created["plan"]["status"] == "queued" and created["plan"]["result"] is None
    assert created["job"]["kind"] == "plan"
    run_here(client, job_id)
    got = client.get(f"/api/plans/{plan_id}").json()
    assert got["status"] == "succeeded" and got["finished_at"] is not None
    result = got["result"]

    # the same call, made here with the library's own arguments (mm / rad)
    robot = load_robot("ur5").with_frames(tool={"z": 100.0})
    workspace = Box.from_bounds(WORKSPACE["lo"], WORKSPACE["hi"])
    keep_out = tuple(Box.from_bounds(b["lo"], b["hi"]) for b in KEEP_OUT)
    plan = plan_poses(robot, 12, parameters="full", n_candidates=150, seed=3, orientation=False, method="detmax",
                      criterion="D", joint_range=np.radians(RANGE_DEG), workspace=workspace, keep_out=keep_out)
    q_deg = np.array(result["q_deg"])
    np.testing.assert_allclose(q_deg, np.degrees(plan.q), rtol=0, atol=1e-9)
    assert result["pose_ids"] == [f"P{i:03d}" for i in range(1, 13)]
    assert result["names"] == list(plan.names) and result["redundant"] == list(plan.redundant)
    assert result["exchanges"] == plan.exchanges and result["n_candidates"] == plan.n_candidates
    np.testing.assert_allclose([result["indices"][k] for k in plan.indices], list(plan.indices.values()), rtol=1e-12)

    # every planned pose inside the joint range and the workspace, outside the keep-out column
    lo, hi = np.array(RANGE_DEG).T
    assert np.all((q_deg >= lo - 1e-9) & (q_deg <= hi + 1e-9))
    p = tcp(robot, q_deg)
    assert np.all((p >= WORKSPACE["lo"]) & (p <= WORKSPACE["hi"])), p
    assert not np.any(np.all((p >= KEEP_OUT[0]["lo"]) & (p <= KEEP_OUT[0]["hi"]), axis=1)), p
    # ... and the filters did bite: without them, the library's plan leaves that space
    free = plan_poses(robot, 12, parameters="full", n_candidates=150, seed=3, joint_range=np.radians(RANGE_DEG))
    p_free = tcp(robot, np.degrees(free.q))
    outside = ~np.all((p_free >= WORKSPACE["lo"]) & (p_free <= WORKSPACE["hi"]), axis=1)
    in_column = np.all((p_free >= KEEP_OUT[0]["lo"]) & (p_free <= KEEP_OUT[0]["hi"]), axis=1)
    assert np.any(outside | in_column)

    # σ: the library's expected σ for these poses, angles in deg
    sigma = expected_sigma(robot, plan.q, parameters="full", noise_mm=0.02, identifiable=plan.names)
    angle = robot.is_angle()[robot.indices(plan.names)]
    assert result["units"] == {n: ("deg" if a else "mm") for n, a in zip(plan.names, angle, strict=True)}
    np.testing.assert_allclose([result["sigma"][n] for n in plan.names],
                               np.where(angle, np.degrees(sigma.sigma), sigma.sigma), rtol=1e-12)
    curve = result["sigma_curve"]
    assert curve["n"] == sorted(set(curve["n"])) and curve["n"][-1] == 12 and len(curve["n"]) >= 2
    assert curve["n"][0] == len(plan.names) // 3 + 1   # the fewest poses whose 3 rows each outnumber the parameters
    n, want = sigma_curve(robot, plan.q, n_values=curve["n"], noise_mm=0.02, identifiable=plan.names)
    assert n.tolist() == curve["n"]
    want = np.where(angle, np.degrees(want), want)
    for j, name in enumerate(plan.names):
        column = np.array([np.nan if v is None else v for v in curve["sigma"][name]])
        np.testing.assert_allclose(column, want[:, j], rtol=1e-12, equal_nan=True)
    assert np.isfinite(want[-1]).all()
    assert result["noise"] == {"mm": 0.02, "deg": None}

    # downloads: CSV in deg (1e-4) and URScript in rad (1e-6) give the same joints back
    assert result["programs"] == ["csv", "urscript"]
    r = client.get(f"/api/plans/{plan_id}/files/csv")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
    assert r.headers["content-disposition"] == f'attachment; filename="plan-{plan_id}.csv"'
    rows = list(csv.DictReader(io.StringIO(r.text)))
    assert [row["pose_id"] for row in rows] == result["pose_ids"]
    np.testing.assert_allclose([[float(row[f"q{j}"]) for j in range(1, 7)] for row in rows], q_deg, rtol=0,
                               atol=0.5e-4 + 1e-9)
    r = client.get(f"/api/plans/{plan_id}/files/urscript")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/plain")
    assert r.headers["content-disposition"] == f'attachment; filename="plan-{plan_id}.script"'
    moves = [[float(v) for v in m.split(",")] for m in re.findall(r"movej\(\[([^\]]*)\]", r.text)]
    np.testing.assert_allclose(moves, np.radians(q_deg), rtol=0, atol=0.5e-6 + 1e-12)
    assert re.findall(r'textmsg\("robocal pose (P\d+)"\)', r.text) == result["pose_ids"]

    # a program the UR5 cannot use, an unknown download, and the listing
    r = client.get(f"/api/plans/{plan_id}/files/kawasaki-as")
    assert r.status_code == 422 and "kawasaki-as" in r.json()["detail"] and "urscript" in r.json()["detail"]
    assert client.get(f"/api/plans/{plan_id}/files/gcode").status_code == 404
    listing = client.get(f"/api/robots/{robot_id}/plans").json()
    assert listing["count"] == 1 and listing["items"][0]["result"]["q_deg"] == result["q_deg"]
    assert listing["items"][0]["request"]["tool"] == TOOL


def test_a_solver_process_plans_6d_a_optimal_and_writes_kawasaki_as(worker_client: TestClient) -> None:
    robot_id = add_robot(worker_client, "rs010n")
    created = post_plan(worker_client, robot_id, n_poses=10, n_candidates=120, seed=1, orientation=True,
                        criterion="A", noise_mm=0.05, noise_deg=0.01, method="greedy")
    job = wait_for_job(worker_client, created["job"]["id"], timeout=120)
    assert job["status"] == "succeeded", job
    result = worker_client.get(f"/api/plans/{created['plan']['id']}").json()["result"]
    robot = load_robot("rs010n")
    plan = plan_poses(robot, 10, n_candidates=120, seed=1, orientation=True, criterion="A", method="greedy")
    q_deg = np.array(result["q_deg"])
    np.testing.assert_allclose(q_deg, np.degrees(plan.q), rtol=0, atol=1e-9)
    assert result["criterion"] == "A" and result["noise"] == {"mm": 0.05, "deg": 0.01}
    sigma = expected_sigma(robot, plan.q, orientation=True, noise_mm=0.05, noise_rad=np.radians(0.01),
                           identifiable=plan.names)
    angle = robot.is_angle()[robot.indices(plan.names)]
    np.testing.assert_allclose([result["sigma"][n] for n in plan.names],
                               np.where(angle, np.degrees(sigma.sigma), sigma.sigma), rtol=1e-12)
    assert result["programs"] == ["csv", "urscript", "kawasaki-as"]   # seed002's controller runs AS
    r = worker_client.get(f"/api/plans/{created['plan']['id']}/files/kawasaki-as")
    assert r.status_code == 200
    assert r.headers["content-disposition"] == f'attachment; filename="plan-{created["plan"]["id"]}.as"'
    moves = [[float(v) for v in m.split(",")] for m in re.findall(r"JMOVE #\[([^\]]*)\]", r.text)]
    np.testing.assert_allclose(moves, q_deg, rtol=0, atol=0.5e-4 + 1e-9)


# --- states, refusals -----------------------------------------------------------------------
def test_downloads_wait_for_the_result_and_ids_must_exist(client: TestClient) -> None:
    robot_id = add_robot(client, "ur5")
    created = post_plan(client, robot_id, n_poses=8, n_candidates=60)
    plan_id = created["plan"]["id"]
    r = client.get(f"/api/plans/{plan_id}/files/csv")
    assert r.status_code == 409 and "queued" in r.json()["detail"], r.text
    got = client.get(f"/api/plans/{plan_id}").json()
    assert got["status"] == "queued" and got["result"] is None
    assert client.get(f"/api/plans/{plan_id}/files/kawasaki-as").status_code == 422   # never, result or not
    for path in ("/api/plans/999", "/api/plans/999/files/csv", "/api/robots/999/plans"):
        r = client.get(path)
        assert r.status_code == 404 and "999" in r.json()["detail"], (path, r.text)
    before = counts(client)
    r = client.post("/api/robots/999/plans", json={"n_poses": 5})
    assert r.status_code == 404 and counts(client) == before


BAD_BODIES = [
    ({"joint_range_deg": RANGE_DEG[:5]}, "joint_range_deg: expected one [lower, upper] per joint"),
    ({"joint_range_deg": [*RANGE_DEG[:2], [-400.0, 100.0], *RANGE_DEG[3:]]}, "joint_range_deg[2]: expected a range "
                                                                            "within joint 3's limits"),
    ({"joint_range_deg": [RANGE_DEG[0], [10.0, -10.0], *RANGE_DEG[2:]]}, "joint_range_deg[1]: expected lower < upper"),
    ({"workspace": {"lo": [0.0, 0.0, 0.0], "hi": [100.0, -5.0, 100.0]}}, "workspace: expected lo < hi"),
    ({"keep_out": [KEEP_OUT[0], {"lo": [0.0, 0.0, 9.0], "hi": [1.0, 1.0, 9.0]}]}, "keep_out[1]: expected lo < hi"),
    ({"workspace": {"lo": [0.0, 0.0], "hi": [1.0, 1.0, 1.0]}}, "workspace.lo"),
    ({"parameters": ["d[1]", "d[9]"]}, "parameters: expected distinct names"),
    ({"parameters": ["d[1]", "d[1]"]}, "parameters: expected distinct names"),
    ({"parameters": []}, "parameters"),
    ({"parameters": "most"}, "parameters"),
    ({"n_poses": 0}, "n_poses"),
    ({"n_poses": 2001}, "n_poses"),
    ({"n_poses": "12"}, "n_poses"),
    ({"n_poses": 60, "n_candidates": 50}, "n_poses: expected at most n_candidates (50)"),
    ({"n_candidates": 10}, "n_candidates"),
    ({"criterion": "E"}, "criterion"),
    ({"method": "random"}, "method"),
    ({"noise_mm": 0.0}, "noise_mm"),
    ({"noise_deg": -1.0}, "noise_deg"),
    ({"tool": {"q": 1.0}}, "tool.q"),
    ({"colour": "red"}, "colour"),
    ({"orientation": 1}, "orientation"),
]


@pytest.mark.parametrize(("change", "message"), BAD_BODIES, ids=[m.split(":")[0] for _, m in BAD_BODIES])
def test_refused_requests_name_the_field_and_store_nothing(client: TestClient, change: dict, message: str) -> None:
    robot_id = add_robot(client, "ur5")
    before = counts(client)
    r = client.post(f"/api/robots/{robot_id}/plans", json={"n_poses": 12, **change})
    assert r.status_code == 422, r.text
    assert message in r.json()["detail"], r.json()["detail"]
    assert counts(client) == before


def test_an_attempt_that_lost_its_job_stores_nothing(client: TestClient) -> None:
    robot_id = add_robot(client, "ur5")
    created = post_plan(client, robot_id, n_poses=8, n_candidates=60)
    factory = client.app.state.session_factory
    claimed = queue.claim(factory, "w1")
    assert claimed is not None
    with pytest.raises(Conflict, match="no longer running under this attempt"):
        execute_plan(JobContext(job_id=claimed.id, kind="plan", payload=claimed.payload, session_factory=factory,
                                report=lambda f, m: False, lease="another-attempt"))
    with factory() as s:
        assert s.get(PlanRow, created["plan"]["id"]).result is None


def test_filters_nothing_passes_fail_the_job_with_the_reason(client: TestClient) -> None:
    robot_id = add_robot(client, "ur5")
    created = post_plan(client, robot_id, n_poses=8, n_candidates=60,
                        workspace={"lo": [5000.0, 5000.0, 5000.0], "hi": [5001.0, 5001.0, 5001.0]})
    factory = client.app.state.session_factory
    claimed = queue.claim(factory, "w1")
    assert claimed is not None
    with pytest.raises(ValueError, match="workspace box"):
        execute_plan(JobContext(job_id=claimed.id, kind="plan", payload=claimed.payload, session_factory=factory,
                                report=lambda f, m: False, lease=claimed.lease))
    with factory() as s:
        assert s.get(PlanRow, created["plan"]["id"]).result is None


def test_a_plan_too_short_for_its_parameters_says_so_with_nulls(client: TestClient) -> None:
    """One pose determines none of the UR5's parameters: σ and the condition number are null
    (JSON has no NaN or infinity), the curve has its one row of nulls, the poses are there."""
    robot_id = add_robot(client, "ur5")
    created = post_plan(client, robot_id, n_poses=1, n_candidates=50)
    run_here(client, created["job"]["id"])
    r = client.get(f"/api/plans/{created['plan']['id']}")
    assert "Infinity" not in r.text and "NaN" not in r.text
    result = r.json()["result"]
    plan = plan_poses(load_robot("ur5"), 1, n_candidates=50)
    assert not np.isfinite(plan.indices["condition_number"])
    assert result["indices"]["condition_number"] is None and len(result["q_deg"]) == 1
    assert set(result["sigma"].values()) == {None}
    assert result["sigma_curve"]["n"] == [1] and all(v == [None] for v in result["sigma_curve"]["sigma"].values())


def test_a_cancel_stops_the_planning_and_stores_nothing(client: TestClient) -> None:
    robot_id = add_robot(client, "ur5")
    created = post_plan(client, robot_id, n_poses=8, n_candidates=60)
    factory = client.app.state.session_factory
    claimed = queue.claim(factory, "w1")
    assert claimed is not None
    seen: list[tuple[float, str]] = []

    def report(fraction: float, message: str) -> bool:   # True: the job was asked to stop
        seen.append((fraction, message))
        return len(seen) > 1

    with pytest.raises(Cancelled):
        execute_plan(JobContext(job_id=claimed.id, kind="plan", payload=claimed.payload, session_factory=factory,
                                report=report, lease=claimed.lease))
    assert len(seen) == 2 and seen[1][0] < 0.9   # stopped inside the planning, before σ and the store
    with factory() as s:
        assert s.get(PlanRow, created["plan"]["id"]).result is None
