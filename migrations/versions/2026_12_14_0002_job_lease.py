"""Jobs carry the lease token of their current attempt: every heartbeat, result write and
final status of an attempt is guarded by it, so a zombie attempt (a stopped or partitioned
solver whose job was recovered) cannot write over the attempt that replaced it. They also
carry the pid of the solver process running the attempt, written by that process's first
heartbeat: the worker that holds the job stops heartbeating for it from then on, and kills
that process when it falls silent.

Revision ID: a7d3e0c41b02
Revises: c2b71543e9ef
Create Date: 2026-12-14 22:30:00
"""

from __future__ import annotations

from alembic import op
import sqlalchemy as sa


revision = 'a7d3e0c41b02'
down_revision = 'c2b71543e9ef'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('jobs', schema=None) as batch_op:
        batch_op.add_column(sa.Column('lease', sa.String(length=32), nullable=True))
        batch_op.add_column(sa.Column('solver_pid', sa.Integer(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table('jobs', schema=None) as batch_op:
        batch_op.drop_column('solver_pid')
        batch_op.drop_column('lease')
