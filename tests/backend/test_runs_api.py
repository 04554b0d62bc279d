"""Runs end to end: create → solve in a worker → result equals the library's; compare,
exports, progress and cancel, refused input, the demo seed."""

from __future__ import annotations

import csv
import io
import math
import time
from dataclasses import asdict
from datetime import timedelta

import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import func, insert, select, update

import robocal
from robocal.geometry import frame_from_xyz_rxyz, xyz_rxyz_from_frame
from robocal.io.robot_file import robot_from_dict, robot_to_dict
from robocal.measure.sets import MeasurementSet
from robocal.measure.virtual import Instrument, measure, simulate_campaign
from robocal.plan import sample_regular_joints
from robocal.report import RunResult, prediction_errors, run_result
from robocal.schemes import run_scheme
from robocal_workbench.backend.core.db import utcnow
from robocal_workbench.backend.main import create_app
from robocal_workbench.backend.models import (
    CampaignRow,
    CampaignStatus,
    JobRow,
    JobStatus,
    MeasurementRow,
    RobotRow,
    RunRow,
)
from robocal_workbench.backend.models import Instrument as InstrumentKind
from robocal_workbench.backend.services.campaigns import load_measurements
from robocal_workbench.backend.worker import queue
from robocal_workbench.backend.worker.tasks import JobContext

from .conftest import make_settings, wait_for_job

TRACKER = Instrument("tracker", "gaussian", 0.02, 0.0)


# --- fixtures built from ORM rows (independent of the robots/campaigns endpoints) -----------------
def nominal_robot() -> robocal.Robot:
    return robocal.load_robot("rs010n").with_frames(tool={"z": 100.0})


def add_robot(factory, robot: robocal.Robot, *, name: str | None = None, lineage_of: int | None = None) -> int:
    """A robot row: version 1 of a new lineage, or (`lineage_of`: a robot id) the next version of that one's."""
    with factory() as s:
        version = 1
        if lineage_of is not None:
            lineage_of = s.get(RobotRow, lineage_of).lineage_id
            version = s.scalar(select(func.max(RobotRow.version)).where(RobotRow.lineage_id == lineage_of)) + 1
        row = RobotRow(name=name or robot.name, convention=robot.convention.value, n_joints=robot.n_joints,
                       spec=robot_to_dict(robot), source="test", version=version, locked=False, created_at=utcnow(),
                       lineage_id=lineage_of)
        s.add(row)
        s.flush()
        row.lineage_id = row.lineage_id or row.id
        s.commit()
        return row.id


def add_campaign(factory, robot_id: int, data: MeasurementSet | None, name: str = "c",
                 instrument: Instrument | None = TRACKER) -> int:
    """A closed simulated campaign with `data` (rad / mm) as measurement rows (None: empty)."""
    n = 0 if data is None else data.n_poses
    meta = {"simulated": {"instrument": asdict(instrument), "job_id": None}} if instrument else {}
    with factory() as s:
        row = CampaignRow(name=name, robot_id=robot_id, instrument=InstrumentKind.SIMULATED, frame_notes="",
                          status=CampaignStatus.CLOSED, n_poses=n, has_orientation=False, units={}, meta=meta,
                          created_at=utcnow(), closed_at=utcnow())
        s.add(row)
        s.flush()
        if data is not None:
            s.execute(insert(MeasurementRow), [
                {"campaign_id": row.id, "seq": i, "pose_id": str(pid), "q": data.q[i].tolist(),
                 "x": float(data.position[i, 0]), "y": float(data.position[i, 1]), "z": float(data.position[i, 2])}
                for i, pid in enumerate(data.ids)])
        s.commit()
        return row.id


SIGMA = (0.5, math.radians(0.03))   # tracker noise: mm, rad


def simulated(robot: robocal.Robot, n_ident: int, n_valid: int, seed: int = 0,
              sigma=SIGMA) -> tuple[MeasurementSet, MeasurementSet]:
    true, ident = simulate_campaign(robot, n_poses=n_ident, rng=seed, sigma=sigma, instrument=TRACKER)
    rng = np.random.default_rng(seed + 1000)
    valid = measure(true, sample_regular_joints(robot, n_valid, rng), TRACKER, rng,
                    ids=[f"V{i}" for i in range(n_valid)])
    return ident, valid


def counts(factory) -> dict[str, int]:
    with factory() as s:
        out = {t.__tablename__: s.scalar(select(func.count()).select_from(t))
               for t in (RobotRow, CampaignRow, MeasurementRow, RunRow, JobRow)}
        out["locked"] = s.scalar(select(func.count()).select_from(RobotRow).where(RobotRow.locked))
        return out


def run_in_process(factory, job_id: int) -> None:
    """Claim and execute one job here (no worker), as the pool would."""
    from robocal_workbench.backend.services.runs import execute_run

    claimed = queue.claim(factory, "test")
    assert claimed is not None and claimed.id == job_id
    execute_run(JobContext(job_id=job_id, kind="identify", payload=claimed.payload, session_factory=factory,
                           report=lambda f, m: False, lease=claimed.lease))
    queue.finish(factory, job_id, JobStatus.SUCCEEDED, lease=claimed.lease, message="done")


def post_run(client: TestClient, **body) -> dict:
    r = client.post("/api/runs", json=body)
    assert r.status_code == 202, r.text
    return r.json()


# --- the main flow --------------------------------------------------------------------------------
def test_runs_match_library_compare_and_exports(worker_client: TestClient) -> None:
    factory = worker_client.app.state.session_factory
    nominal = nominal_robot()
    robot_id = add_robot(factory, nominal)
    ident, valid = simulated(nominal, 60, 25)
    cid, vid = add_campaign(factory, robot_id, ident), add_campaign(factory, robot_id, valid, "validation")
    created = {s: post_run(worker_client, robot_id=robot_id, campaign_id=cid, validation_campaign_id=vid, scheme=s)
               for s in ("full", "d10", "t10")}
    split_run = post_run(worker_client, robot_id=robot_id, campaign_id=cid, scheme="full")
    assert split_run["run"]["split"] == {"fraction": 0.8, "seed": 0}
    assert created["full"]["run"]["status"] == "queued" and created["full"]["run"]["result"] is None
    assert worker_client.get(f"/api/robots/{robot_id}").json()["locked"] is True
    for c in (*created.values(), split_run):
        job = wait_for_job(worker_client, c["job"]["id"], timeout=90)
        assert job["status"] == "succeeded", job

    with factory() as s:   # the same data the service reads, solved here by the library directly
        data, vdata = load_measurements(s, cid), load_measurements(s, vid)
        spec = s.get(RobotRow, robot_id).spec
    stored_nominal = robot_from_dict(spec)
    models = {}
    for scheme, c in [*created.items(), ("split", split_run)]:
        run = worker_client.get(f"/api/runs/{c['run']['id']}").json()
        assert run["status"] == "succeeded" and run["finished_at"] is not None
        res_json = run["result"]
        id_set, v_set = data.split(0.8, 0) if scheme == "split" else (data, vdata)
        lib_scheme = "full" if scheme == "split" else scheme
        model, res = run_scheme(stored_nominal, id_set, lib_scheme)
        models[scheme] = model
        # the service stores the library's result as it serialises it: the same data, key for key
        expected = run_result(stored_nominal, id_set, v_set, lib_scheme).as_dict()
        assert res_json == expected, scheme
        assert RunResult.from_dict(res_json).as_dict() == res_json
        assert [p["name"] for p in res_json["parameters"]] == list(res.selected)
        for p in res_json["parameters"]:   # mm and deg on the wire
            i = stored_nominal.index(p["name"])
            want = np.degrees(model.params[i]) if p["unit"] == "deg" else model.params[i]
            assert p["unit"] == ("deg" if stored_nominal.is_angle()[i] else "mm")
            assert p["identified"] == pytest.approx(want, rel=1e-15, abs=1e-12), p["name"]
        assert res_json["fit"]["iterations"] == res.n_iterations
        assert res_json["identifiability"]["fitted"] == list(res.identifiability.fitted)
        v = res_json["validation"]
        assert v["n_poses"] == v_set.n_poses and v["pose_ids"] == [str(i) for i in v_set.ids]
        assert "histograms" not in v
        np.testing.assert_allclose(v["errors_after_mm"], prediction_errors(model, v_set), atol=1e-9)
        np.testing.assert_allclose(v["errors_before_mm"], prediction_errors(stored_nominal, v_set), atol=1e-9)
        assert res_json["controller_table"] == [r.as_dict() for r in robocal.controller_table(stored_nominal, model)]
        np.testing.assert_allclose(robot_from_dict(res_json["calibrated_robot_file"]).params, model.params,
                                   rtol=0, atol=1e-12)
        assert run["validation_key"] == RunResult.from_dict(res_json).validation_key()
    # d10 is the nominal model plus copied parameters: worse than full, better than nominal
    after = {s: worker_client.get(f"/api/runs/{c['run']['id']}").json()["result"]["validation"]["after"]["rms"]
             for s, c in created.items()}
    assert after["full"] < min(after["d10"], after["t10"])

    ids = [created[s]["run"]["id"] for s in ("full", "d10", "t10")]
    listed = worker_client.get("/api/runs", params={"robot_id": robot_id, "campaign_id": cid}).json()
    assert listed["count"] == 4 and [r["id"] for r in listed["items"]][:3] == ids

    comp = worker_client.get("/api/runs/compare", params={"ids": ",".join(map(str, ids))})
    assert comp.status_code == 200, comp.text
    comp = comp.json()
    assert [r["scheme"] for r in comp["runs"]] == ["full", "d10", "t10"]
    keys = {worker_client.get(f"/api/runs/{i}").json()["validation_key"] for i in ids}
    assert keys == {comp["validation_key"]}            # one key: what compare accepts
    assert {r["validation_key"] for r in listed["items"][:3]} == keys
    assert listed["items"][3]["validation_key"] not in keys   # the split run validates elsewhere
    assert comp["pose_ids"] == [str(i) for i in vdata.ids]
    assert set(comp["errors_mm"]) == {"before", *map(str, ids)}
    for axis in ("norm", "x", "y", "z"):
        h = comp["histograms"][axis]
        assert set(h) == {"edges", "before", *map(str, ids)}
        for key in ("before", *map(str, ids)):
            assert len(h[key]) == len(h["edges"]) - 1 and sum(h[key]) == vdata.n_poses
    top = max(np.abs(np.array(e)[:, 0]).max() for e in comp["errors_mm"].values())
    assert comp["histograms"]["x"]["edges"][0] == -comp["histograms"]["x"]["edges"][-1] == pytest.approx(-top)
    for r in comp["runs"]:
        run = worker_client.get(f"/api/runs/{r['id']}").json()
        assert r["stats"] == run["result"]["validation"]["after"]
    assert comp["before"] == worker_client.get(f"/api/runs/{ids[0]}").json()["result"]["validation"]["before"]

    # exports: robot file, controller table, compensated targets
    for scheme in ("full", "d10", "t10"):
        run_id = created[scheme]["run"]["id"]
        rf = worker_client.get(f"/api/runs/{run_id}/robot-file")
        assert rf.status_code == 200
        back = robot_from_dict(rf.json())
        assert rf.json()["units"] == {"length": "mm", "angle": "deg"}
        np.testing.assert_allclose(back.params, models[scheme].params, rtol=0, atol=1e-9)
        table = worker_client.get(f"/api/runs/{run_id}/controller-table.csv")
        assert table.status_code == 200 and table.headers["content-type"].startswith("text/csv")
        rows = list(csv.DictReader(io.StringIO(table.text)))
        assert len(rows) == len(nominal.compensable) + len(nominal.frame_parameter_names())
        assert [r["name"] for r in rows[:len(nominal.compensable)]] == list(nominal.compensable)

    calibrated = models["full"]
    full_id = created["full"]["run"]["id"]
    lo, hi = nominal.joint_limits.T
    rng = np.random.default_rng(7)
    q_any = sample_regular_joints(nominal, 12, rng)                       # any branch: joints given
    q_mid = 0.5 * (lo + hi) + rng.uniform(-0.4, 0.4, (12, 6))             # near the centre: branch chosen
    for q0, with_joints in ((q_any, True), (q_mid, False)):
        T = robocal.forward_kinematics(nominal, q0)
        xyz, rxyz = xyz_rxyz_from_frame(T)
        cols = [*(xyz / 1000.0).T, *np.degrees(rxyz).T] + ([*np.degrees(q0).T] if with_joints else [])
        header = "id,x,y,z,rx,ry,rz" + (",q1,q2,q3,q4,q5,q6" if with_joints else "")
        text = header + "\n" + "".join(f"T{k}," + ",".join(repr(float(c[k])) for c in cols) + "\n"
                                       for k in range(len(T)))
        r = worker_client.post(f"/api/runs/{full_id}/compensated-targets",
                               files={"file": ("targets.csv", text, "text/csv")},
                               data={"length_unit": "m", "angle_unit": "deg"})
        assert r.status_code == 200, r.text
        assert r.headers["content-type"].startswith("text/csv")
        out = list(csv.DictReader(io.StringIO(r.text)))
        assert list(out[0]) == ["id", "x", "y", "z", "rx", "ry", "rz", "converged"]
        assert [o["id"] for o in out] == [f"T{k}" for k in range(len(T))]
        assert all(o["converged"] == "true" for o in out)
        cmd_xyz = np.array([[float(o[c]) for c in "xyz"] for o in out]) * 1000.0   # answered in m
        cmd_rxyz = np.radians([[float(o[c]) for c in ("rx", "ry", "rz")] for o in out])
        T_cmd = frame_from_xyz_rxyz(cmd_xyz, cmd_rxyz)
        assert np.abs(T_cmd[:, :3, 3] - T[:, :3, 3]).max() > 1e-3   # the correction is not nothing
        q_ctrl = robocal.inverse_kinematics(nominal, T_cmd, q0)      # what the controller does
        assert q_ctrl.all_converged
        landed = robocal.forward_kinematics(calibrated, q_ctrl.q)
        assert np.abs(landed[:, :3, 3] - T[:, :3, 3]).max() < 1e-6, with_joints
    bad = worker_client.post(f"/api/runs/{ids[0]}/compensated-targets",
                             files={"file": ("t.csv", "id,x,y,z,rx,ry,rz\nA,1,2,oops,0,0,0\n", "text/csv")})
    assert bad.status_code == 422 and "line 2" in bad.json()["detail"] and "z" in bad.json()["detail"]


def test_progress_moves_and_cancel_stops_the_solve(worker_client: TestClient) -> None:
    factory = worker_client.app.state.session_factory
    nominal = nominal_robot()
    robot_id = add_robot(factory, nominal)
    # a long solve: many poses, large errors and a robust loss (TRF, ~25 iterations, seconds)
    ident, valid = simulated(nominal, 5000, 50, seed=3, sigma=(3.0, math.radians(0.5)))
    cid, vid = add_campaign(factory, robot_id, ident), add_campaign(factory, robot_id, valid)
    created = post_run(worker_client, robot_id=robot_id, campaign_id=cid, validation_campaign_id=vid,
                       scheme="full", options={"loss": "soft_l1"})
    job_id, run_id = created["job"]["id"], created["run"]["id"]
    seen: set[float] = set()
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        job = worker_client.get(f"/api/jobs/{job_id}").json()
        assert job["status"] in ("queued", "running"), job
        if job["status"] == "running" and job["message"].startswith("iteration") and 0 < job["progress"] < 1:
            seen.add(job["progress"])
            if len(seen) >= 2:
                break
        time.sleep(0.03)
    assert len(seen) >= 2, f"progress did not move during the solve: {seen}"
    r = worker_client.post(f"/api/jobs/{job_id}/cancel")
    assert r.status_code == 200 and r.json()["cancel_requested"] is True
    job = wait_for_job(worker_client, job_id, timeout=30)
    assert job["status"] == "cancelled", job
    run = worker_client.get(f"/api/runs/{run_id}").json()
    assert run["status"] == "cancelled" and run["result"] is None
    with factory() as s:
        assert s.get(RunRow, run_id).result is None
    assert worker_client.get(f"/api/runs/{run_id}/robot-file").status_code == 409


def test_refused_requests_change_nothing(client: TestClient) -> None:
    factory = client.app.state.session_factory
    nominal = nominal_robot()
    robot_id = add_robot(factory, nominal)
    ident, valid = simulated(nominal, 30, 10)
    cid, vid = add_campaign(factory, robot_id, ident), add_campaign(factory, robot_id, valid)
    empty = add_campaign(factory, robot_id, None, "empty")
    odd = add_campaign(factory, robot_id, MeasurementSet(q=np.zeros((4, 5)), position=np.zeros((4, 3))), "5 joints")
    before = counts(factory)
    base = {"robot_id": robot_id, "campaign_id": cid, "validation_campaign_id": vid, "scheme": "full"}
    cases = [
        (404, {**base, "robot_id": 999}, "robot"),
        (404, {**base, "campaign_id": 999}, "campaign"),
        (404, {**base, "validation_campaign_id": 999}, "campaign"),
        (422, {**base, "campaign_id": odd}, "joint"),
        (422, {**base, "campaign_id": empty}, "no poses"),
        (422, {**base, "scheme": "magic"}, "scheme"),
        (422, {**base, "split": {"fraction": 0.5, "seed": 1}}, "either"),
        (422, {**base, "validation_campaign_id": cid}, "validation_campaign_id"),
        (422, {**base, "scheme": "t10", "options": {"parameters": ["d[4]"]}}, "parameters"),
        (422, {**base, "options": {"parameters": ["no_such"]}}, "parameters"),
        (422, {"robot_id": robot_id, "campaign_id": cid, "scheme": "full", "split": {"fraction": 0.01}}, "split"),
    ]
    for code, body, word in cases:
        r = client.post("/api/runs", json=body)
        assert r.status_code == code, (body, r.text)
        assert word in str(r.json()["detail"]), (word, r.json())
    assert counts(factory) == before   # nothing stored, the robot not locked
    assert client.get("/api/runs/999").status_code == 404

    # compare: runs validated on different poses; a run without result
    a = post_run(client, **base)
    b = post_run(client, robot_id=robot_id, campaign_id=cid, scheme="d10")   # split of the campaign
    queued = client.get("/api/runs/compare", params={"ids": f"{a['run']['id']},{b['run']['id']}"})
    assert queued.status_code == 409
    for c in (a, b):
        run_in_process(factory, c["job"]["id"])
    assert client.get(f"/api/runs/{a['run']['id']}").json()["status"] == "succeeded"
    before = counts(factory)
    r = client.get("/api/runs/compare", params={"ids": f"{a['run']['id']},{b['run']['id']}"})
    assert r.status_code == 422 and "validation poses" in r.json()["detail"]
    assert client.get("/api/runs/compare", params={"ids": "1,x"}).status_code == 422
    assert client.get("/api/runs/compare", params={"ids": "999"}).status_code == 404
    assert client.get("/api/runs/compare", params={"ids": str(a["run"]["id"])}).status_code == 200
    assert counts(factory) == before


def test_validation_on_another_robots_campaign_is_refused(client: TestClient) -> None:
    """A validation campaign must be measured on the run's robot: any version of its lineage,
    never another robot with the same joint count (its poses say nothing about this one)."""
    factory = client.app.state.session_factory
    nominal = nominal_robot()
    mine = add_robot(factory, nominal, name="RS010N cell 1")
    other = add_robot(factory, nominal, name="RS010N cell 2")     # same model and joints, another robot
    mine_v2 = add_robot(factory, nominal, name="RS010N cell 1", lineage_of=mine)
    ident, valid = simulated(nominal, 30, 10)
    cid = add_campaign(factory, mine, ident, "identify")
    on_other = add_campaign(factory, other, valid, "cell 2 validation")
    on_v2 = add_campaign(factory, mine_v2, valid, "cell 1 v2 validation")
    before = counts(factory)
    for robot_id in (mine, mine_v2):
        r = client.post("/api/runs", json={"robot_id": robot_id, "campaign_id": cid,
                                           "validation_campaign_id": on_other, "scheme": "full"})
        assert r.status_code == 422, r.text
        detail = r.json()["detail"]
        version = 1 if robot_id == mine else 2
        assert detail.startswith(f"validation_campaign_id: campaign {on_other} ('cell 2 validation')"), detail
        assert f"#{other} RS010N cell 2 v1" in detail, detail
        assert f"the run's robot #{robot_id} RS010N cell 1 v{version}" in detail, detail
    assert counts(factory) == before   # nothing stored, no robot locked

    # another version of the same robot (lineage) is the same robot: accepted, either way round
    for robot_id, vid in ((mine, on_v2), (mine_v2, on_v2)):
        created = post_run(client, robot_id=robot_id, campaign_id=cid, validation_campaign_id=vid, scheme="full")
        assert created["run"]["validation_campaign_id"] == vid
        assert created["run"]["robot_id"] == robot_id
    after = counts(factory)
    assert after[RunRow.__tablename__] == before[RunRow.__tablename__] + 2
    assert after[JobRow.__tablename__] == before[JobRow.__tablename__] + 2


def test_execute_run_is_idempotent(client: TestClient) -> None:
    """A job re-run after a lost worker stores its result on the run's own row and finishes the
    job in the same transaction; an execution whose job is not running (finished, an old
    attempt, someone else's) stores nothing."""
    from robocal_workbench.backend.errors import Conflict
    from robocal_workbench.backend.services.runs import execute_run

    factory = client.app.state.session_factory
    nominal = nominal_robot()
    robot_id = add_robot(factory, nominal)
    ident, valid = simulated(nominal, 30, 10, seed=5)
    cid = add_campaign(factory, robot_id, ident)
    c = post_run(client, robot_id=robot_id, campaign_id=cid, scheme="full", split={"fraction": 0.7, "seed": 2})
    run_id, job_id = c["run"]["id"], c["job"]["id"]
    with factory() as s:   # poses uploaded after the run was created are not part of it
        s.execute(insert(MeasurementRow), [
            {"campaign_id": cid, "seq": 30 + i, "pose_id": f"late{i}", "q": valid.q[i].tolist(),
             "x": float(valid.position[i, 0]), "y": float(valid.position[i, 1]), "z": float(valid.position[i, 2])}
            for i in range(10)])
        s.commit()
        payload = s.get(JobRow, job_id).payload
    assert payload == {"run_id": run_id, "poses": 30, "validation_poses": None}

    def ctx(lease: str, jid: int = job_id) -> JobContext:
        return JobContext(job_id=jid, kind="identify", payload=payload, session_factory=factory,
                          report=lambda f, m: False, lease=lease)

    first_attempt = queue.claim(factory, "w1")   # lost mid-solve: it stored nothing
    assert first_attempt.id == job_id
    with factory() as s:
        s.execute(update(JobRow).where(JobRow.id == job_id).values(heartbeat_at=utcnow() - timedelta(seconds=60)))
        s.commit()
    assert queue.recover_stale(factory, 10) == [job_id]
    n = counts(factory)
    second = queue.claim(factory, "w2")
    assert second.attempts == 2
    execute_run(ctx(second.lease))          # the result and the job's success, in one transaction
    assert counts(factory) == n
    run = client.get(f"/api/runs/{run_id}").json()
    first = run["result"]
    assert run["status"] == "succeeded" and first is not None
    assert first["validation"]["n_poses"] == 9   # 30 − round(0.7 · 30): the 10 late poses left out
    assert not any(p.startswith("late") for p in first["validation"]["pose_ids"])
    for lease, jid in ((second.lease, job_id), (first_attempt.lease, job_id), (second.lease, job_id + 100)):
        with pytest.raises(Conflict):       # finished job, an old attempt, a foreign job: nothing stored
            execute_run(ctx(lease, jid))
    assert client.get(f"/api/runs/{run_id}").json()["result"] == first and counts(factory) == n


def test_demo_seeds_an_empty_database_once(tmp_path) -> None:
    settings = make_settings(tmp_path, seed_demo=True, workers=1)
    with TestClient(create_app(settings)) as c:
        robots, campaigns, runs = (c.get(f"/api/{k}").json() for k in ("robots", "campaigns", "runs"))
        assert robots["count"] == 2 and all(r["locked"] for r in robots["items"])
        rs010n, ur5 = robots["items"]
        assert (rs010n["name"], rs010n["controller"], ur5["name"], ur5["controller"]) == (
            "RS010N", "seed002", "UR5", "ur")
        assert {p["name"]: p["value"] for p in ur5["parameters"]}["tool.z"] == 31.0
        assert campaigns["count"] == 5 and all(x["status"] == "closed" for x in campaigns["items"])
        assert [x["n_poses"] for x in campaigns["items"]] == [50, 25, 150, 30, 1000]  # + ISO cycles, verification
        assert campaigns["items"][4]["instrument"] == "laser_tracker"
        assert [r["scheme"] for r in runs["items"]] == ["full", "d10", "t10"] * 2
        assert [r["scheme_label"] for r in runs["items"]] == ["full", "D-10", "T-10",
                                                             "full", "direct (24)", "re-identified (24)"]
        first, second = runs["items"][:3], runs["items"][3:]
        assert len({r["validation_campaign_id"] for r in first}) == 1
        assert all(r["split"] == {"fraction": 0.8, "seed": 0} and r["robot_id"] == ur5["id"] for r in second)
        for r in runs["items"]:
            assert wait_for_job(c, r["job_id"], timeout=90)["status"] == "succeeded"
        for group in (first, second):
            comp = c.get("/api/runs/compare", params={"ids": ",".join(str(r["id"]) for r in group)})
            assert comp.status_code == 200 and len(comp.json()["runs"]) == 3
        exports = c.get(f"/api/runs/{second[1]['id']}/exports").json()["items"]
        assert exports[0]["name"] == "ur-yaml" and exports[0]["available"] is True
        # the real tracker data, 200 held-out poses: the full model validates well below the nominal's error
        after = c.get(f"/api/runs/{second[0]['id']}").json()["result"]["validation"]
        assert after["n_poses"] == 200 and after["after"]["mean"] < 0.2 < after["before"]["mean"]
        factory = c.app.state.session_factory
        first = counts(factory)
    with TestClient(create_app(make_settings(tmp_path, seed_demo=True, workers=0))) as c:
        assert counts(c.app.state.session_factory) == first


# --- the result in the OpenAPI document -----------------------------------------------------------
def _conforms(value, schema: dict, components: dict, path: str = "result") -> None:
    """`value` against an OpenAPI schema (the subset the document uses: $ref, anyOf, type,
    properties/required, items, enum, const); an object may hold no property its schema
    does not declare (so a stray field — old histograms, say — fails)."""
    if "$ref" in schema:
        return _conforms(value, components[schema["$ref"].rsplit("/", 1)[1]], components, path)
    if "anyOf" in schema:
        errors = []
        for option in schema["anyOf"]:
            try:
                return _conforms(value, option, components, path)
            except AssertionError as exc:
                errors.append(str(exc))
        raise AssertionError(f"{path}: matches none of anyOf: {errors}")
    if "enum" in schema:
        assert value in schema["enum"], f"{path}: {value!r} not in {schema['enum']}"
    if "const" in schema:
        assert value == schema["const"], f"{path}: {value!r} != {schema['const']!r}"
    kind = schema.get("type")
    checks = {"object": dict, "array": list, "string": str, "boolean": bool, "null": type(None)}
    if kind in checks:
        assert isinstance(value, checks[kind]), f"{path}: expected {kind}, got {type(value).__name__}"
    elif kind == "integer":
        assert isinstance(value, int) and not isinstance(value, bool), f"{path}: expected an integer, got {value!r}"
    elif kind == "number":
        assert isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value), \
            f"{path}: expected a finite number, got {value!r}"
    if kind == "object" and "properties" in schema:
        props = schema["properties"]
        missing = [k for k in schema.get("required", []) if k not in value]
        assert not missing, f"{path}: missing {missing}"
        extra = [k for k in value if k not in props]
        assert not extra, f"{path}: undeclared {extra}"
        for k, v in value.items():
            _conforms(v, props[k], components, f"{path}.{k}")
    if kind == "array" and "items" in schema:
        for i, v in enumerate(value):
            _conforms(v, schema["items"], components, f"{path}[{i}]")


def test_openapi_declares_the_run_result_and_a_real_result_conforms(client: TestClient) -> None:
    doc = client.get("/openapi.json").json()
    components = doc["components"]["schemas"]
    assert "RunResult" in components and "RunResultDict" not in components
    read = components["RunRead"]["properties"]["result"]
    assert {"$ref": "#/components/schemas/RunResult"} in read["anyOf"]
    unit = components["ParameterRow"]["properties"]["unit"]
    assert unit["enum"] == ["mm", "deg"]                       # no rad on the wire
    assert "scaled space" in components["IdentifiabilityReport"]["description"].lower()
    assert "mm" in components["Stats"]["description"]
    scheme_enum = components["SchemeRead"]["properties"]["name"]["enum"]
    assert scheme_enum == [s["name"] for s in client.get("/api/schemes").json()["items"]]

    factory = client.app.state.session_factory
    nominal = nominal_robot()
    robot_id = add_robot(factory, nominal)
    ident, valid = simulated(nominal, 30, 10, seed=2)
    cid, vid = add_campaign(factory, robot_id, ident), add_campaign(factory, robot_id, valid, "validation")
    created = post_run(client, robot_id=robot_id, campaign_id=cid, validation_campaign_id=vid, scheme="d10")
    run_in_process(factory, created["job"]["id"])
    run = client.get(f"/api/runs/{created['run']['id']}").json()
    _conforms(run["result"], {"$ref": "#/components/schemas/RunResult"}, components)
    _conforms(run, {"$ref": "#/components/schemas/RunRead"}, components, "run")
    listed = client.get("/api/runs", params={"include_parameters": True}).json()
    _conforms(listed, {"$ref": "#/components/schemas/RunList"}, components, "list")
    with pytest.raises(AssertionError, match="undeclared"):   # the check can fail
        _conforms({**run["result"], "histograms": {}}, {"$ref": "#/components/schemas/RunResult"}, components)
    with pytest.raises(AssertionError, match="not in"):
        bad = {**run["result"], "parameters": [{**run["result"]["parameters"][0], "unit": "rad"}]}
        _conforms(bad, {"$ref": "#/components/schemas/RunResult"}, components)


def test_schemes_come_from_the_library(client: TestClient) -> None:
    from robocal.schemes import SCHEMES

    got = client.get("/api/schemes").json()
    assert got["count"] == len(SCHEMES)
    assert [(s["name"], s["label"], s["title"]) for s in got["items"]] == [(s.name, s.label, s.title) for s in SCHEMES]
    assert [s["name"] for s in got["items"] if s["needs_compensable"]] == ["d10", "t10"]
