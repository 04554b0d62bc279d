"""What the 3D viewer shows of a run: its nominal and calibrated robots and validation poses,
read through the services (never ORM rows in the scene code)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from robocal.kinematics import tcp_position
from robocal.robot import Robot

from ..models import JobStatus, RobotRow
from ..services.campaigns import load_measurements
from ..services.robots import load_robot_model
from ..services.runs import finished_result, list_runs
from .text import Markdown, to_plain


@dataclass(frozen=True, eq=False)
class RunView:
    """One finished run, ready to draw: robots and the validation poses (rad / mm)."""

    run_id: int
    scheme: str
    nominal: Robot
    calibrated: Robot
    pose_ids: tuple[str, ...]
    q: np.ndarray              # (N, n_joints) rad / mm
    measured_mm: np.ndarray    # (N, 3) measured TCP positions
    rms_before_mm: float | None = None
    rms_after_mm: float | None = None
    missing_pose_ids: tuple[str, ...] = ()

    @property
    def nominal_mm(self) -> np.ndarray:
        """(N, 3) TCP positions the nominal model predicts at the validation poses."""
        return tcp_position(self.nominal, self.q) if len(self.q) else np.zeros((0, 3))

    @property
    def calibrated_mm(self) -> np.ndarray:
        """(N, 3) TCP positions the calibrated model predicts at the validation poses."""
        return tcp_position(self.calibrated, self.q) if len(self.q) else np.zeros((0, 3))

    def summary(self) -> Markdown:
        rms = Markdown("")
        if self.rms_before_mm is not None and self.rms_after_mm is not None:
            rms = Markdown(" · RMS {:.3f} → {:.3f} mm").format(self.rms_before_mm, self.rms_after_mm)
        missing = Markdown(" ({} no longer stored)" if self.missing_pose_ids else "").format(len(self.missing_pose_ids))
        return Markdown("**Run #{}** · {} · {}  \nvalidation: {} poses{}{}").format(
            self.run_id, self.scheme, self.nominal.name, len(self.pose_ids), missing, rms)


def load_run_view(session: Session, run_id: int) -> RunView:
    """The run's nominal and calibrated robots and its validation poses.

    Raises:
        NotFound: unknown run. Conflict: the run has no result (not succeeded).
    """
    run, result = finished_result(session, run_id=run_id)
    nominal = load_robot_model(session, run.robot_id)
    validation = result.validation
    wanted = list(validation.pose_ids) if validation is not None else []
    # the validation poses: the validation campaign's, or the held-out part of the split
    data = load_measurements(session, run.validation_campaign_id or run.campaign_id)
    index = {str(pid): i for i, pid in enumerate(data.ids)}
    found = [p for p in wanted if p in index]
    rows = np.array([index[p] for p in found], dtype=int)
    return RunView(run_id=run.id, scheme=run.scheme, nominal=nominal, calibrated=result.calibrated_robot(),
                   pose_ids=tuple(found), q=data.q[rows].reshape(len(rows), nominal.n_joints),
                   measured_mm=data.position[rows].reshape(len(rows), 3),
                   rms_before_mm=None if validation is None else _finite(validation.before.position.rms),
                   rms_after_mm=None if validation is None else _finite(validation.after.position.rms),
                   missing_pose_ids=tuple(p for p in wanted if p not in index))


def finished_run_labels(session: Session) -> dict[str, int]:
    """Dropdown label (as the selector shows it) -> run id of every succeeded run, newest first."""
    out: dict[str, int] = {}
    # the listing's summaries: the results themselves (their size grows with the poses) stay unread
    done = [run for run in reversed(list_runs(session)) if run.status is JobStatus.SUCCEEDED and run.summary]
    names: dict[int, str] = dict(session.execute(
        select(RobotRow.id, RobotRow.name).where(RobotRow.id.in_({run.robot_id for run in done}))).all())
    for run in done:
        assert run.summary is not None
        validation = run.summary.validation
        rms = None if validation is None else _finite(validation.after.get("rms"))
        tail = "" if rms is None else f" · {rms:.3f} mm"
        out[to_plain(f"#{run.id} {run.scheme} · {names[run.robot_id]}{tail}")] = run.id
    return out


def _finite(x: Any) -> float | None:
    return float(x) if isinstance(x, (int, float)) and math.isfinite(x) else None
