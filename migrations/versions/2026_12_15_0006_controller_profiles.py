"""Controller profiles: robots keep the URDF text they were imported from (`urdf_source`);
runs record the controller profile of their robot version (`controller`) and the scheme as
that profile labels it (`scheme_label`: "T-10" on an RS010N, "re-identified (24)" on a UR5).

Data: built-in robot rows (`source` "builtin:<name>") stored before robot files named their
profile get the built-in's (ur5 / ur10 → ur, rs010n → seed002, the others dh-table), where
that profile can hold their compensable set; every run gets its robot's profile (default
dh-table) and its scheme's label, n being the size of the robot's compensable set.

The built-ins' profiles, the profiles' label templates and what seed002 and ur hold are a copy
frozen with this revision (robocal/library/robots/*.json `controller`, the profiles'
`SchemeLabels`, `parameter_map`): a migration does not follow later code.

Revision ID: 7b2d94e6c1a8
Revises: 3f8a61c2d9e4
Create Date: 2026-12-15 02:00:00
"""

from __future__ import annotations

from typing import Any

import sqlalchemy as sa
from alembic import op

revision = '7b2d94e6c1a8'
down_revision = '3f8a61c2d9e4'
branch_labels = None
depends_on = None

DEFAULT_CONTROLLER = "dh-table"
BUILTIN_CONTROLLERS = {"puma560_dh": "dh-table", "puma560_mcpc": "dh-table", "rs010n": "seed002", "ur5": "ur",
                       "ur10": "ur"}
# (direct, re-identified) label templates of each profile; n = the size of the compensable set
LABELS = {"dh-table": ("D-{n}", "T-{n}"), "seed002": ("D-{n}", "T-{n}"),
          "ur": ("direct ({n})", "re-identified ({n})")}
PLAIN_LABELS = {"frames": "frames", "full": "full", "target": "target"}   # robocal.schemes.SCHEMES
# the parameters a 6R DH/MDH arm's controller holds, by profile (dh-table: all of its own)
HOLDS = {"seed002": {f"theta_off[{i}]" for i in range(1, 7)} | {"d[4]", "a[1]", "a[2]", "a[3]"},
         "ur": {f"{k}[{i}]" for k in ("theta_off", "a", "d", "alpha") for i in range(1, 7)}}
SEED002_DEFAULT = 10   # robocal's set of a 6R DH/MDH robot file naming none (seed 002's ten)
UR_FULL = 24           # the ur profile fills a set-less robot file with its 24 DH terms

_ROBOTS = sa.table('robots', sa.column('id', sa.Integer), sa.column('source', sa.String),
                   sa.column('spec', sa.JSON))
_RUNS = sa.table('runs', sa.column('id', sa.Integer), sa.column('robot_id', sa.Integer),
                 sa.column('scheme', sa.String), sa.column('controller', sa.String),
                 sa.column('scheme_label', sa.String))


def _six_revolute_dh(spec: dict[str, Any]) -> bool:
    joints = spec.get("joints") or []
    return (spec.get("convention") in ("dh", "mdh") and len(joints) == 6
            and all(isinstance(j, dict) and j.get("type", "revolute") == "revolute" for j in joints))


def builtin_controller(source: str | None, spec: dict[str, Any]) -> str | None:
    """The controller a built-in row gets, or None (not a built-in, names one, or a set the
    built-in's profile cannot hold)."""
    if not isinstance(source, str) or not source.startswith("builtin:") or "controller" in spec:
        return None
    name = BUILTIN_CONTROLLERS.get(source.removeprefix("builtin:"), DEFAULT_CONTROLLER)
    holdable = name not in HOLDS or (_six_revolute_dh(spec) and set(spec.get("compensable") or []) <= HOLDS[name])
    return name if holdable else None


def set_size(spec: dict[str, Any], controller: str) -> int:
    """The size of the compensable set robocal reads from `spec`."""
    if isinstance(spec.get("compensable"), list):
        return len(spec["compensable"])
    if controller == "ur":
        return UR_FULL
    return SEED002_DEFAULT if _six_revolute_dh(spec) else 0


def scheme_label(scheme: str, spec: dict[str, Any], controller: str) -> str:
    if scheme in ("d10", "t10"):
        direct, reidentified = LABELS.get(controller, LABELS[DEFAULT_CONTROLLER])
        return (direct if scheme == "d10" else reidentified).format(n=set_size(spec, controller))
    return PLAIN_LABELS.get(scheme, scheme)


def upgrade() -> None:
    with op.batch_alter_table('robots', schema=None) as batch_op:
        batch_op.add_column(sa.Column('urdf_source', sa.Text(), nullable=True))
    with op.batch_alter_table('runs', schema=None) as batch_op:
        batch_op.add_column(sa.Column('controller', sa.String(length=40), nullable=True))
        batch_op.add_column(sa.Column('scheme_label', sa.String(length=80), nullable=True))

    conn = op.get_bind()
    specs: dict[int, dict[str, Any]] = {}
    for robot_id, source, spec in conn.execute(sa.select(_ROBOTS.c.id, _ROBOTS.c.source, _ROBOTS.c.spec)).all():
        spec = dict(spec) if isinstance(spec, dict) else {}
        name = builtin_controller(source, spec)
        if name is not None:
            spec["controller"] = name
            conn.execute(_ROBOTS.update().where(_ROBOTS.c.id == robot_id).values(spec=spec))
        specs[robot_id] = spec
    for run_id, robot_id, scheme in conn.execute(sa.select(_RUNS.c.id, _RUNS.c.robot_id, _RUNS.c.scheme)).all():
        spec = specs.get(robot_id, {})
        controller = spec.get("controller")
        controller = controller if isinstance(controller, str) and controller else DEFAULT_CONTROLLER
        conn.execute(_RUNS.update().where(_RUNS.c.id == run_id).values(
            controller=controller[:40], scheme_label=scheme_label(scheme, spec, controller)[:80]))

    with op.batch_alter_table('runs', schema=None) as batch_op:
        batch_op.alter_column('controller', existing_type=sa.String(length=40), nullable=False)
        batch_op.alter_column('scheme_label', existing_type=sa.String(length=80), nullable=False)


def downgrade() -> None:
    with op.batch_alter_table('runs', schema=None) as batch_op:
        batch_op.drop_column('scheme_label')
        batch_op.drop_column('controller')
    with op.batch_alter_table('robots', schema=None) as batch_op:
        batch_op.drop_column('urdf_source')
