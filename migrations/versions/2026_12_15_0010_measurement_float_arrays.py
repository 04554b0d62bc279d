"""Measurements store their joints and rotation as float64 arrays, not JSON text: `q` and
`rotation` become binary columns of 8-byte little-endian floats (`backend.core.db.FloatArray`;
a rotation is its 9 values row-major, none is NULL), and the index on `campaign_id` alone is
dropped (the unique (campaign_id, pose_id) and (campaign_id, seq) indexes serve every lookup
by campaign). Formatting and parsing the JSON text of every value was most of a large
upload's time; the stored values are the same floats, bit for bit.

On SQLite, `runs.options` and `runs.result` become the last columns of their table: it reads a row's
columns in order, so a column stored after a result of megabytes (the summary, the labels, the
times) was reached by walking the result's overflow pages, and a listing that never reads the
result paid for it.

Revision ID: b3d5f7a9c1e2
Revises: e2f7a9c3d481
Create Date: 2026-12-15 08:00:00
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from typing import Any

import sqlalchemy as sa
from alembic import op

revision = 'b3d5f7a9c1e2'
down_revision = 'e2f7a9c3d481'
branch_labels = None
depends_on = None

BATCH = 10_000  # rows converted per statement


def _to_bytes(values: list[float] | None) -> bytes | None:
    """A JSON array of numbers as float64 bytes; JSON null -> None (SQL NULL)."""
    return None if values is None else struct.pack(f"<{len(values)}d", *values)


def _to_list(value: bytes | None) -> list[float] | None:
    """float64 bytes as the list the JSON column held; NULL -> None (JSON null, as it was stored)."""
    return None if value is None else list(struct.unpack(f"<{len(value) // 8}d", value))


def _convert(source: tuple[str, str], target: tuple[str, str], kind: type[sa.types.TypeEngine[Any]],
             convert: Callable[[Any], Any]) -> None:
    """Fill the columns `target` (q, rotation) from the columns `source` of every measurement,
    `BATCH` rows at a time in id order; values are read and written as `kind` (JSON or binary)."""
    conn = op.get_bind()
    read = (sa.text(f"SELECT id, {source[0]} AS q, {source[1]} AS rotation FROM measurements WHERE id > :last "
                    f"ORDER BY id LIMIT {BATCH}").columns(sa.column("id", sa.Integer), sa.column("q", kind),
                                                          sa.column("rotation", kind)))
    new_kind = sa.LargeBinary if kind is sa.JSON else sa.JSON
    write = sa.text(f"UPDATE measurements SET {target[0]} = :q, {target[1]} = :rotation WHERE id = :id"
                    ).bindparams(sa.bindparam("q", type_=new_kind), sa.bindparam("rotation", type_=new_kind))
    last = 0
    while True:
        rows = conn.execute(read, {"last": last}).all()
        if not rows:
            return
        conn.execute(write, [{"id": i, "q": convert(q), "rotation": convert(r)} for i, q, r in rows])
        last = rows[-1][0]


#: the columns of `runs` in their new order: the options (up to 100 000 excluded pose ids) and
#: the result last
RUN_COLUMNS = ('id', 'robot_id', 'campaign_id', 'validation_campaign_id', 'split_fraction', 'split_seed', 'scheme',
               'controller', 'scheme_label', 'job_id', 'summary', 'created_at', 'finished_at', 'options', 'result')


def upgrade() -> None:
    with op.batch_alter_table('measurements', schema=None) as batch_op:
        batch_op.add_column(sa.Column('q_f8', sa.LargeBinary(), nullable=True))
        batch_op.add_column(sa.Column('rotation_f8', sa.LargeBinary(), nullable=True))
    _convert(('q', 'rotation'), ('q_f8', 'rotation_f8'), sa.JSON, _to_bytes)
    with op.batch_alter_table('measurements', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_measurements_campaign_id'))
        batch_op.drop_column('q')
        batch_op.drop_column('rotation')
        batch_op.alter_column('q_f8', new_column_name='q', existing_type=sa.LargeBinary(), nullable=False)
        batch_op.alter_column('rotation_f8', new_column_name='rotation', existing_type=sa.LargeBinary())
    if op.get_bind().dialect.name == 'sqlite':
        # PostgreSQL keeps a large value out of its row (TOAST): the order costs it nothing, and
        # it could only be changed by copying the table under its foreign keys
        with op.batch_alter_table('runs', schema=None, recreate='always', partial_reordering=[RUN_COLUMNS]):
            pass


def downgrade() -> None:   # the runs' column order stays: it is no part of the schema
    with op.batch_alter_table('measurements', schema=None) as batch_op:
        batch_op.add_column(sa.Column('q_json', sa.JSON(), nullable=True))
        batch_op.add_column(sa.Column('rotation_json', sa.JSON(), nullable=True))
    _convert(('q', 'rotation'), ('q_json', 'rotation_json'), sa.LargeBinary, _to_list)
    with op.batch_alter_table('measurements', schema=None) as batch_op:
        batch_op.drop_column('q')
        batch_op.drop_column('rotation')
        batch_op.alter_column('q_json', new_column_name='q', existing_type=sa.JSON(), nullable=False)
        batch_op.alter_column('rotation_json', new_column_name='rotation', existing_type=sa.JSON())
        batch_op.create_index(batch_op.f('ix_measurements_campaign_id'), ['campaign_id'], unique=False)
