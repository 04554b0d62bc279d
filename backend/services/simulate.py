"""Simulated campaigns: a virtual true robot measured by a virtual instrument (a job).

`start_simulation` creates the campaign rows (instrument `simulated`) and queues a
`simulate` job in the same transaction. The job body `execute_simulation` draws, from one
generator seeded by the request, in this order: the parameter errors
(`robocal.measure.virtual.perturb`), the identification joints, the validation joints
(`robocal.plan.sample_regular_joints`), then the instrument noise of each campaign
(`robocal.measure.virtual.measure`). It is idempotent: it replaces the campaigns'
measurements and records the truth in `campaign.meta["simulated"]` in one transaction,
then closes the campaigns, so a re-run after a crash stores the same data once.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from sqlalchemy import delete, insert, select
from sqlalchemy.orm import Session

from robocal.measure.sets import MeasurementSet
from robocal.measure.virtual import Instrument, measure, perturb
from robocal.plan import sample_regular_joints
from robocal.robot import Robot
from robocal.units import from_edge, to_edge

from ..core.config import Settings
from ..core.db import table_of, utcnow
from ..errors import Conflict, NotFound
from ..models import CampaignRow, CampaignStatus, JobRow, MeasurementRow
from ..models import Instrument as InstrumentName
from ..schemas.campaigns import SimulateCreate
from ..worker.queue import enqueue
from ..worker.tasks import JobContext
from .robots import load_robot_model


def _instrument(spec: dict[str, Any]) -> Instrument:
    return Instrument(kind=spec["kind"], noise=spec["noise"], position_sigma_mm=spec["position_sigma_mm"],
                      rotation_sigma_rad=from_edge(float(spec["rotation_sigma_deg"]), "deg"))


def start_simulation(session: Session, *, settings: Settings,
                     body: SimulateCreate) -> tuple[CampaignRow, CampaignRow | None, JobRow]:
    """Create the simulated campaign(s), open and empty, and queue the job that fills them.

    Raises:
        NotFound: unknown robot id. (Instrument and σ ranges are checked by the schema.)
    """
    load_robot_model(session, body.robot_id)
    instrument = body.instrument.model_dump()   # mm / deg, as the campaign's meta shows it
    _instrument(instrument)  # robocal's own checks, before anything is stored
    truth = {"seed": body.seed, "errors": body.errors.model_dump(), "instrument": instrument}

    def campaign(name: str, role: str, n: int) -> CampaignRow:
        row = CampaignRow(name=name, robot_id=body.robot_id, instrument=InstrumentName.SIMULATED,
                          frame_notes="virtual instrument: world frame = robot base frame",
                          status=CampaignStatus.OPEN, n_poses=0, has_orientation=body.instrument.kind == "pose",
                          units={"length": "mm", "angle": "rad"}, created_at=utcnow(),
                          meta={"simulated": {**truth, "role": role, "n_poses": n, "state": "queued"}})
        session.add(row)
        return row

    main = campaign(body.name, "identification", body.n_poses)
    valid = (campaign(f"{body.name} (validation)", "validation", body.validation_poses)
             if body.validation_poses else None)
    session.flush()
    job = enqueue(session, kind="simulate", max_attempts=settings.max_attempts, payload={
        "robot_id": body.robot_id, "campaign_id": main.id, "validation_campaign_id": valid.id if valid else None,
        "n_poses": body.n_poses, "validation_poses": body.validation_poses, "seed": body.seed,
        "errors": body.errors.model_dump(), "instrument": instrument})
    for row in (main, valid):
        if row is not None:
            row.meta = {"simulated": {**row.meta["simulated"], "job_id": job.id,
                                      "paired_campaign_id": (valid.id if row is main else main.id) if valid else None}}
    session.commit()
    return main, valid, job


def _rows(campaign_id: int, data: MeasurementSet) -> list[dict[str, Any]]:
    q, pos = data.q.tolist(), data.position.tolist()
    rot = data.rotation.reshape(data.n_poses, 9).tolist() if data.rotation is not None else [None] * data.n_poses
    return [{"campaign_id": campaign_id, "seq": i, "pose_id": str(pid), "q": q[i], "x": pos[i][0], "y": pos[i][1],
             "z": pos[i][2], "rotation": rot[i], "weight": None, "cycle": None, "target": None}
            for i, pid in enumerate(data.ids.tolist())]


def _true_parameters(robot: Robot) -> dict[str, float]:
    """Parameter name -> value in mm / deg."""
    return dict(zip(robot.param_names, to_edge(robot.params, robot.param_units).tolist(), strict=True))


def execute_simulation(ctx: JobContext) -> None:
    """Job body of kind `simulate` (see the module docstring)."""
    p = ctx.payload
    targets = [(int(p["campaign_id"]), int(p["n_poses"]))]
    if p.get("validation_campaign_id") is not None:
        targets.append((int(p["validation_campaign_id"]), int(p["validation_poses"])))
    ctx.progress(0.0, "loading the robot")
    with ctx.session_factory() as session:
        nominal = load_robot_model(session, int(p["robot_id"]))
        for campaign_id, _ in targets:
            row = session.get(CampaignRow, campaign_id)
            if row is None:
                raise NotFound(f"campaign {campaign_id} does not exist")
            if (row.meta.get("simulated") or {}).get("job_id") != ctx.job_id:
                raise Conflict(f"campaign {campaign_id} is not filled by job {ctx.job_id}")
    rng = np.random.default_rng(int(p["seed"]))
    errors, instrument = p["errors"], _instrument(p["instrument"])
    true = perturb(nominal, (float(errors["length_mm"]), from_edge(float(errors["angle_deg"]), "deg")), rng)
    ctx.progress(0.1, "sampling regular poses")
    joints = [sample_regular_joints(nominal, n, rng) for _, n in targets]
    sets = []
    for k, ((campaign_id, n), q) in enumerate(zip(targets, joints, strict=True)):
        ctx.progress(0.3 + 0.4 * k / len(targets), f"measuring {n} poses for campaign {campaign_id}")
        sets.append(measure(true, q, instrument, rng, ids=[str(i) for i in range(n)]))
    ctx.progress(0.8, "storing the measurements")
    truth_params = _true_parameters(true)
    with ctx.session_factory() as session:
        ids = [c for c, _ in targets]
        session.execute(delete(MeasurementRow).where(MeasurementRow.campaign_id.in_(ids)))
        for (campaign_id, _), data in zip(targets, sets, strict=True):
            session.execute(insert(table_of(MeasurementRow)), _rows(campaign_id, data))
            row = session.get(CampaignRow, campaign_id)
            assert row is not None
            sim = {**row.meta["simulated"], "state": "done", "true_parameters": truth_params,
                   "units": {"true_parameters": "mm / deg", "errors": "mm / deg (standard deviations)"}}
            row.meta = {**row.meta, "simulated": sim}
            row.n_poses, row.has_orientation = data.n_poses, data.has_orientation
            row.status, row.closed_at = CampaignStatus.CLOSED, row.closed_at or utcnow()
        # only while this attempt owns the job: checked after the writes, in their transaction
        # (which holds SQLite's write lock by now), so a recovered attempt stores nothing
        if not session.scalar(select(ctx.owns_job())):
            raise Conflict(f"job {ctx.job_id} is no longer running under this attempt (recovered or cancelled): "
                           f"the poses of campaign(s) {ids} were not stored")
        session.commit()
    ctx.progress(1.0, f"simulated {sum(n for _, n in targets)} poses")
