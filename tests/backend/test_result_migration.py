"""Run results stored by the previous version (angles in rad, histograms inside, no
calibrated robot file) are rewritten by the 0005 migration into the typed result's format:
exactly what this version would store for the same identification, readable by
`RunResult.from_dict`, served by the API, and back again by its downgrade."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import sqlalchemy as sa
from alembic import command
from alembic.config import Config
from fastapi.testclient import TestClient
from sqlalchemy import text

from robocal.compensate import controller_table
from robocal.geometry import wrap_angle
from robocal.io.robot_file import robot_from_dict, robot_to_dict
from robocal.library import load_robot
from robocal.measure.virtual import Instrument, measure, simulate_campaign
from robocal.metrics import common_histograms, error_stats
from robocal.plan import sample_regular_joints
from robocal.report import RunResult, prediction_errors, run_result
from robocal.schemes import run_scheme
from robocal_workbench.backend.core.db import MIGRATIONS_DIR, make_engine, utcnow
from robocal_workbench.backend.main import create_app
from robocal_workbench.backend.models import CampaignRow, JobRow, RobotRow, RunRow
from robocal_workbench.backend.schemas.runs import ResultSummary

from .conftest import Database, make_settings

BEFORE_0005 = "9c41d6e2a5f7"
TRACKER = Instrument("tracker", "gaussian", 0.02, 0.0)


def _config(url: str) -> Config:
    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS_DIR))
    cfg.set_main_option("sqlalchemy.url", url)
    return cfg


def previous_format(nominal, scheme: str, ident, valid) -> dict[str, Any]:
    """The result as the previous version stored it (`services.runs.build_result` of then):
    parameter rows and identifiability coefficients in mm / rad, stats with a float `n`,
    histograms inside, the controller table in mm / deg, no robot file."""
    model, res = run_scheme(nominal, ident, scheme)
    rows = []
    for name in res.selected:
        i = nominal.index(name)
        transferred = model.params[i] == res.robot.params[i]
        status = ("fitted" if transferred else "not compensated") if name in res.fitted else "fixed"
        d = float(model.params[i] - nominal.params[i])
        rows.append({"name": name, "nominal": float(nominal.params[i]), "identified": float(model.params[i]),
                     "delta": float(wrap_angle(d)) if nominal.is_angle()[i] else d,
                     "sigma": float(res.sigma[i]) if status == "fitted" else 0.0, "unit": nominal.param_units[i],
                     "status": status})
    before, after = prediction_errors(nominal, valid), prediction_errors(model, valid)
    histograms = {}
    for key, axis in (("norm", None), ("x", 0), ("y", 1), ("z", 2)):
        values = {k: (np.linalg.norm(e, axis=1) if axis is None else e[:, axis]) for k, e in
                  (("before", before), ("after", after))}
        hist = common_histograms(values, 20, signed=axis is not None)
        histograms[key] = {"edges": hist["before"].edges.tolist(), **{k: h.counts.tolist() for k, h in hist.items()}}
    return {"scheme": scheme, "robot": nominal.name, "parameters": rows,
            "identifiability": res.identifiability.as_dict(), "identifiability_at_estimate": res.at_estimate.as_dict(),
            "fit": {"rms_mm": res.rms_mm, "iterations": res.n_iterations, "converged": res.converged,
                    "history": list(res.history), "warnings": list(res.warnings)},
            "validation": {"n_poses": valid.n_poses, "pose_ids": [str(i) for i in valid.ids],
                           "before": error_stats(before).as_dict(),
                           "registered": error_stats(prediction_errors(res.registered, valid)).as_dict(),
                           "after": error_stats(after).as_dict(), "errors_before_mm": before.tolist(),
                           "errors_after_mm": after.tolist(), "histograms": histograms},
            "controller_table": [r.as_dict() for r in controller_table(nominal, model)]}


def _loaded(value: str | dict | None) -> Any:
    """A JSON column read by raw SQL: SQLite's driver gives its text, psycopg the parsed value."""
    return json.loads(value) if isinstance(value, str) else value


def previous_summary(result: dict[str, Any]) -> dict[str, Any]:
    v, f = result["validation"], result["fit"]
    return {"validation": {"n_poses": v["n_poses"], "before": v["before"], "registered": v["registered"],
                           "after": v["after"]},
            "fit": {k: f[k] for k in ("rms_mm", "iterations", "converged")}, "parameters": result["parameters"]}


def test_results_of_the_previous_format_are_rewritten(tmp_path: Path, database: Database) -> None:
    # an empty database (not the migrated copy a test gets): it is migrated to an old revision below
    settings = make_settings(tmp_path, database_url=database.empty_url(tmp_path / "data" / "robocal.db"))
    url = settings.resolved_database_url()
    cfg = _config(url)
    make_engine(url).dispose()   # creates the data directory
    command.upgrade(cfg, BEFORE_0005)
    nominal = load_robot("rs010n").with_frames(tool={"z": 100.0})
    spec = robot_to_dict(nominal)
    stored_nominal = robot_from_dict(spec)   # what the service identifies with
    true, ident = simulate_campaign(stored_nominal, n_poses=40, rng=3, sigma=(0.5, math.radians(0.03)),
                                    instrument=TRACKER)
    rng = np.random.default_rng(4)
    valid = measure(true, sample_regular_joints(stored_nominal, 15, rng), TRACKER, rng,
                    ids=[f"V{i}" for i in range(15)])
    old = {s: previous_format(stored_nominal, s, ident, valid) for s in ("full", "d10")}
    assert old["full"]["parameters"][0]["unit"] in ("mm", "rad") and "histograms" in old["full"]["validation"]
    engine = make_engine(url)
    try:
        # rows as the revision before stores them: Core inserts naming that schema's columns only
        # (the models have the later revisions' columns too)
        with engine.begin() as conn:
            def add(table, **values) -> int:
                return conn.execute(sa.insert(table).values(**values).returning(table.c.id)).scalar_one()

            robot_id = add(RobotRow.__table__, name=nominal.name, convention="mdh", n_joints=6, spec=spec,
                           source="test", version=1, locked=True, created_at=utcnow())
            sim = {"instrument": {"kind": "pose", "noise": "gaussian", "position_sigma_mm": 0.02,
                                  "rotation_sigma_deg": 0.01, "rotation_sigma_rad": math.radians(0.01)}, "seed": 0}
            campaign_id = add(CampaignRow.__table__, name="c", robot_id=robot_id, instrument="simulated",
                              frame_notes="", status="closed", n_poses=0, has_orientation=False, units={},
                              meta={"simulated": sim}, created_at=utcnow())
            camera_id = add(CampaignRow.__table__, name="cam", robot_id=robot_id, instrument="camera",
                            frame_notes="", status="open", n_poses=0, has_orientation=True, units={},
                            meta={"pose_noise": {"position_sigma_mm": 0.1, "rotation_sigma_rad": 2e-4}},
                            created_at=utcnow())
            ids = {}
            for scheme, result in (*old.items(), ("queued", None)):
                job_id = add(JobRow.__table__, kind="identify", payload={},
                             status="queued" if result is None else "succeeded")
                ids[scheme] = add(RunRow.__table__, robot_id=robot_id, campaign_id=campaign_id,
                                  validation_campaign_id=None, scheme="full" if result is None else scheme,
                                  options={}, job_id=job_id, result=result,
                                  summary=None if result is None else previous_summary(result),
                                  created_at=utcnow(), finished_at=None if result is None else utcnow())
        command.upgrade(cfg, "head")
        with engine.connect() as conn:
            rows = {i: tuple(_loaded(x) for x in (r, m))
                    for i, r, m in conn.execute(text("SELECT id, result, summary FROM runs")).all()}
            metas = {name: _loaded(m) for name, m in conn.execute(text("SELECT name, meta FROM campaigns")).all()}
    finally:
        engine.dispose()

    assert rows[ids["queued"]] == (None, None)
    # campaign noise records: deg on the wire, as every angle
    assert metas["c"]["simulated"]["instrument"] == {"kind": "pose", "noise": "gaussian", "position_sigma_mm": 0.02,
                                                     "rotation_sigma_deg": 0.01}
    assert metas["cam"]["pose_noise"] == {"position_sigma_mm": 0.1, "rotation_sigma_deg": 2e-4 * np.degrees(1.0)}
    for scheme in ("full", "d10"):
        result, summary = rows[ids[scheme]]
        # exactly what this version stores for the same identification, but the outlier flags
        # (0008: a result stored before has none)
        assert result == {**run_result(stored_nominal, ident, valid, scheme).as_dict(), "outliers": None}, scheme
        typed = RunResult.from_dict(result)
        assert typed.as_dict() == result
        assert summary == ResultSummary.of(typed).model_dump()
        assert summary["validation_key"] == typed.validation_key()
        for before, after in zip(old[scheme]["parameters"], result["parameters"], strict=True):
            assert after["unit"] == ("deg" if before["unit"] == "rad" else "mm")
            k = np.degrees(1.0) if before["unit"] == "rad" else 1.0
            assert after["identified"] == before["identified"] * k
        np.testing.assert_allclose(typed.calibrated_robot().params,
                                   run_scheme(stored_nominal, ident, scheme)[0].params, rtol=0, atol=1e-12)

    # the service serves them, in the RunResult schema, and exports from the stored robot file
    with TestClient(create_app(settings)) as client:
        with client.app.state.session_factory() as s:   # and robocal still reads rad
            from robocal_workbench.backend.services.campaigns import internal_noise
            row = s.get(CampaignRow, camera_id)
            assert internal_noise(row.meta["pose_noise"])["rotation_sigma_rad"] == pytest.approx(2e-4, rel=1e-15)
        for scheme in ("full", "d10"):
            run = client.get(f"/api/runs/{ids[scheme]}")
            assert run.status_code == 200, run.text
            assert run.json()["result"]["calibrated_robot_file"]["units"] == {"length": "mm", "angle": "deg"}
            assert client.get(f"/api/runs/{ids[scheme]}/robot-file").status_code == 200
        listed = client.get("/api/runs").json()["items"]
        keys = {r["id"]: r["validation_key"] for r in listed}
        assert keys[ids["full"]] == keys[ids["d10"]] is not None and keys[ids["queued"]] is None
        assert client.get("/api/runs/compare", params={"ids": f"{ids['full']},{ids['d10']}"}).status_code == 200

    # and the downgrade gives the previous format back
    command.downgrade(cfg, BEFORE_0005)
    engine = make_engine(url)
    try:
        with engine.connect() as conn:
            back = _loaded(conn.execute(text("SELECT result FROM runs WHERE id = :i"), {"i": ids["full"]}).scalar())
    finally:
        engine.dispose()
    want = old["full"]
    assert set(back) == set(want) and set(back["validation"]) == set(want["validation"])
    assert back["validation"]["histograms"] == want["validation"]["histograms"]
    assert back["validation"]["before"] == want["validation"]["before"]
    for b, w in zip(back["parameters"], want["parameters"], strict=True):
        assert b["unit"] == w["unit"] and b["identified"] == pytest.approx(w["identified"], rel=1e-15, abs=1e-15)
    command.upgrade(cfg, "head")


BEFORE_0008 = "a91c3e5f2b07"
REVISION_0008 = "c4e8b1d07f35"


def test_0008_gives_stored_results_no_exclusions_and_no_outlier_flags(tmp_path: Path, database: Database) -> None:
    """A result stored before 0008 (this version's format without `excluded_pose_ids` and
    `outliers`) gets `[]` and null: readable by `RunResult.from_dict`, served, and the
    downgrade takes both keys away again."""
    # an empty database (not the migrated copy a test gets): it is migrated to an old revision below
    settings = make_settings(tmp_path, database_url=database.empty_url(tmp_path / "data" / "robocal.db"))
    url = settings.resolved_database_url()
    cfg = _config(url)
    make_engine(url).dispose()
    command.upgrade(cfg, BEFORE_0008)
    nominal = load_robot("rs010n").with_frames(tool={"z": 100.0})
    spec = robot_to_dict(nominal)
    _, ident = simulate_campaign(robot_from_dict(spec), n_poses=30, rng=5, sigma=(0.5, math.radians(0.03)),
                                 instrument=TRACKER)
    current = run_result(robot_from_dict(spec), *ident.split(0.8, 0), "full").as_dict()
    old = {k: v for k, v in current.items() if k not in ("excluded_pose_ids", "outliers")}
    engine = make_engine(url)
    try:
        with engine.begin() as conn:
            def add(table, **values) -> int:
                return conn.execute(sa.insert(table).values(**values).returning(table.c.id)).scalar_one()

            robot_id = add(RobotRow.__table__, name=nominal.name, convention="mdh", n_joints=6, spec=spec,
                           source="test", version=1, locked=True, created_at=utcnow())
            campaign_id = add(CampaignRow.__table__, name="c", robot_id=robot_id, instrument="simulated",
                              frame_notes="", status="closed", n_poses=0, has_orientation=False, units={}, meta={},
                              created_at=utcnow())
            ids = {}
            for key, result in (("old", old), ("queued", None)):
                job_id = add(JobRow.__table__, kind="identify", payload={},
                             status="queued" if result is None else "succeeded")
                ids[key] = add(RunRow.__table__, robot_id=robot_id, campaign_id=campaign_id, scheme="full",
                               controller="seed002", scheme_label="full", options={}, job_id=job_id,
                               split_fraction=0.8, split_seed=0, result=result,
                               summary=None if result is None else ResultSummary.of(
                                   RunResult.from_dict(current)).model_dump(),
                               created_at=utcnow(), finished_at=None if result is None else utcnow())
        command.upgrade(cfg, REVISION_0008)

        def stored() -> dict[int, Any]:
            with engine.connect() as conn:
                return {i: _loaded(r) for i, r in conn.execute(text("SELECT id, result FROM runs")).all()}

        upgraded = stored()
        assert upgraded[ids["queued"]] is None
        assert upgraded[ids["old"]] == {**old, "excluded_pose_ids": [], "outliers": None}
        assert RunResult.from_dict(upgraded[ids["old"]]).as_dict() == upgraded[ids["old"]]
        command.downgrade(cfg, BEFORE_0008)
        assert stored()[ids["old"]] == old
        command.upgrade(cfg, "head")
    finally:
        engine.dispose()
    with TestClient(create_app(settings)) as client:   # served in the RunResult schema
        run = client.get(f"/api/runs/{ids['old']}")
        assert run.status_code == 200, run.text
        assert run.json()["result"]["outliers"] is None and run.json()["result"]["excluded_pose_ids"] == []
