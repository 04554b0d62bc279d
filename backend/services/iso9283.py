"""ISO 9283 pose accuracy AP and repeatability RP of a campaign with cycle data.

The service loads the rows (and, given a frame run, that run's calibrated robot from its
stored result); robocal computes (`robocal.metrics.iso9283_at_joints`: commanded poses
from the nominal model at the recorded joints, averaged per point, then §7.2). Lengths in
mm, orientation terms in deg.
"""

from __future__ import annotations

from typing import Any

from sqlalchemy import exists, or_, select
from sqlalchemy.orm import Session

from robocal.metrics import iso9283_at_joints

from ..errors import BadInput
from ..models import MeasurementRow
from .campaigns import campaign_row, cycle_measurements
from .robots import load_robot_model
from .runs import finished_result


def iso9283_report(session: Session, *, campaign_id: int, frame_run_id: int | None = None) -> dict[str, Any]:
    """ISO 9283 AP and RP per commanded point (mm; deg for the orientation terms), from a
    campaign with `cycle` and `target` columns.

    The commanded pose of a point is the nominal model at the recorded joints of its
    repeats (averaged), expressed in the tracker frame by the base and tool frames of
    `frame_run_id`'s calibrated robot (a run on a campaign of the same set-up, which
    registers the tracker to the robot over the whole workspace). Without it the base is
    fitted to these few points themselves, which absorbs most of the kinematic error: AP
    then understates the absolute error, and the answer says so.

    Raises:
        NotFound, BadInput (no cycle data; a point measured only once; a frame run of
        another robot or without a result).
    """
    campaign = campaign_row(session, campaign_id)
    M = MeasurementRow
    no_cycle = BadInput(f"campaign {campaign_id} has no cycle data: ISO 9283 needs 'cycle' and 'target' "
                        f"columns on every pose")
    # one lookup along the campaign's rows (the first pose without them answers), no row loaded
    if session.scalar(select(exists().where(M.campaign_id == campaign_id, or_(M.cycle.is_(None), M.target.is_(None))))):
        raise no_cycle
    data = cycle_measurements(session, campaign)
    if data.cycle is None or data.target is None:  # an upload without them arrived meanwhile
        raise no_cycle
    robot = load_robot_model(session, campaign.robot_id)
    frames = None
    if frame_run_id is not None:
        run, result = finished_result(session, run_id=frame_run_id)
        if run.robot_id != campaign.robot_id:
            raise BadInput(f"run {frame_run_id} is of robot {run.robot_id}, the campaign of robot {campaign.robot_id}")
        frames = result.calibrated_robot()
        commanded_note = f"nominal model at the recorded joints, in the frames registered by run {frame_run_id}"
    else:
        commanded_note = ("nominal model at the recorded joints, base fitted to these points themselves: "
                          "AP understates the absolute error (give frame_run_id)")
    try:
        result_iso = iso9283_at_joints(robot, data, frames)
    except ValueError as exc:
        raise BadInput(f"campaign {campaign_id}: {exc}") from None
    out = result_iso.as_dict()
    out.update(campaign_id=campaign_id, units={"length": "mm", "angle": "deg"}, commanded=commanded_note,
               frame_run_id=frame_run_id)
    return out
