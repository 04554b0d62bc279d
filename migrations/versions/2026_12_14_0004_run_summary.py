"""Runs carry the summary of their result (validation statistics, fit, parameter table; no
per-pose array), written with the result: the run listing reads it instead of the result,
whose size grows with the number of validation poses. Existing results are summarised here.

Revision ID: 9c41d6e2a5f7
Revises: 5e9b2f17c803
Create Date: 2026-12-14 23:00:00
"""

from __future__ import annotations

from typing import Any

import sqlalchemy as sa
from alembic import op


revision = '9c41d6e2a5f7'
down_revision = '5e9b2f17c803'
branch_labels = None
depends_on = None


def _summary(result: dict[str, Any]) -> dict[str, Any]:
    """The summary of a stored result, as `backend.schemas.runs.ResultSummary` dumps it
    (a copy frozen with this revision: a migration does not follow later code)."""
    v, f = result.get("validation"), result.get("fit")
    return {"validation": None if v is None else {"n_poses": v["n_poses"], "before": v["before"],
                                                  "registered": v.get("registered"), "after": v["after"]},
            "fit": None if f is None else {k: f[k] for k in ("rms_mm", "iterations", "converged")},
            "parameters": result.get("parameters")}


def upgrade() -> None:
    with op.batch_alter_table('runs', schema=None) as batch_op:
        batch_op.add_column(sa.Column('summary', sa.JSON(), nullable=True))
    runs = sa.table('runs', sa.column('id', sa.Integer), sa.column('result', sa.JSON), sa.column('summary', sa.JSON))
    conn = op.get_bind()
    ids = conn.execute(sa.select(runs.c.id).where(runs.c.result.is_not(None))).scalars().all()
    for run_id in ids:  # one result in memory at a time
        result = conn.execute(sa.select(runs.c.result).where(runs.c.id == run_id)).scalar_one()
        if isinstance(result, dict):
            conn.execute(runs.update().where(runs.c.id == run_id).values(summary=_summary(result)))


def downgrade() -> None:
    with op.batch_alter_table('runs', schema=None) as batch_op:
        batch_op.drop_column('summary')
