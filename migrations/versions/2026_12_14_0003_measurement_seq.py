"""Measurements are unique and indexed by (campaign_id, seq): pages in upload order are an
index range, and two uploads can never store the same sequence number.

Revision ID: 5e9b2f17c803
Revises: a7d3e0c41b02
Create Date: 2026-12-14 22:30:01
"""

from __future__ import annotations

from alembic import op


revision = '5e9b2f17c803'
down_revision = 'a7d3e0c41b02'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('measurements', schema=None) as batch_op:
        batch_op.create_unique_constraint(batch_op.f('uq_measurements_campaign_id_seq'), ['campaign_id', 'seq'])


def downgrade() -> None:
    with op.batch_alter_table('measurements', schema=None) as batch_op:
        batch_op.drop_constraint(batch_op.f('uq_measurements_campaign_id_seq'), type_='unique')
