"""Large uploads and how measurements are stored.

* A 100k-row tracker CSV is stored whole, each value the float the library read, bit for bit;
  a bad row at its very end is refused by its line and column with nothing stored; a pose id
  already stored, twice in the file, or over the length limit, refuses the whole upload, with
  the same answer on SQLite (one executemany) and PostgreSQL (one binary COPY).
* Joints and rotations are stored as float64 arrays (`FloatArray`), read back exactly through
  the ORM, the listing pages and the bulk readers; a position-only pose has no rotation (NULL).
* The 0010 migration turns the JSON text of the rows stored before it into those arrays (the
  same floats) and its downgrade gives the JSON back; it moves a run's options and result to
  the end of its row (what a listing reads comes before them).
"""

from __future__ import annotations

import io
import json
import struct
from pathlib import Path

import numpy as np
import pytest
from alembic import command
from alembic.config import Config
from fastapi.testclient import TestClient
from numpy.testing import assert_array_equal
from sqlalchemy import inspect, select, text
from sqlalchemy.orm import Session

from robocal.io.datasets import read_tracker_grid
from robocal.io.measurements import measurements_to_json, write_measurements_csv
from robocal.io.upload import read_upload_json
from robocal.library import load_robot
from robocal.measure.virtual import measure_exact, sample_joints
from robocal_workbench.backend.core.db import MIGRATIONS_DIR, FloatArray, float_rows, make_engine
from robocal_workbench.backend.models import CampaignRow, MeasurementRow
from robocal_workbench.backend.services import uploads
from robocal_workbench.backend.services.campaigns import cycle_measurements, load_measurements

from .conftest import Database, stored_state

UR5 = load_robot("ur5").with_frames(tool={"z": 31.0})
BEFORE = "e2f7a9c3d481"   # the revision before measurements held float arrays


def tracker_csv(n: int, seed: int = 0) -> bytes:
    """n UR5 poses in the tracker-grid layout (nominal + deviation, joints in deg)."""
    rng = np.random.default_rng(seed)
    data = measure_exact(UR5, sample_joints(UR5, n, rng))
    dif = rng.normal(0.0, 0.05, (n, 3))
    table = np.column_stack([np.arange(n), data.position - dif, dif, np.degrees(data.q)])
    buf = io.StringIO()
    header = "step_order,x_t,y_t,z_t,x_dif,y_dif,z_dif," + ",".join(f"joint_{k + 1}" for k in range(6))
    np.savetxt(buf, table, delimiter=",", header=header, comments="", fmt=["%d"] + ["%.6f"] * 6 + ["%.9f"] * 6)
    return buf.getvalue().encode()


def new_campaign(client: TestClient) -> int:
    rid = client.post("/api/robots", json={"builtin": "ur5", "tool": {"z": 31.0}}).json()["id"]
    r = client.post("/api/campaigns", json={"name": "bulk", "robot_id": rid, "instrument": "laser_tracker"})
    assert r.status_code == 201, r.text
    return r.json()["id"]


def post_csv(client: TestClient, cid: int, content: bytes, name: str = "grid.csv"):
    return client.post(f"/api/campaigns/{cid}/measurements", files={"file": (name, content, "text/csv")})


@pytest.fixture
def copies(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """The row count of each COPY the uploads run (PostgreSQL's insert path; none on SQLite)."""
    seen: list[int] = []
    real = uploads._copy

    def spy(conn, columns):
        seen.append(len(columns["seq"]))
        real(conn, columns)

    monkeypatch.setattr(uploads, "_copy", spy)
    return seen


def stored_kind(database: Database) -> tuple[str, str]:
    """The SQL of a stored value's type on this database, and the type a `FloatArray` has there."""
    return ("typeof(q)", "blob") if database.name == "sqlite" else ("pg_typeof(q)::text", "bytea")


def test_a_100k_row_upload_is_stored_whole_bit_for_bit(client: TestClient, database: Database) -> None:
    content = tracker_csv(100_000)
    expected = read_tracker_grid(content)
    cid = new_campaign(client)
    r = post_csv(client, cid, content)
    assert r.status_code == 201, r.text[:500]
    assert r.json()["added"] == 100_000 and r.json()["campaign"]["n_poses"] == 100_000
    with client.app.state.session_factory() as s:
        got = load_measurements(s, cid)
        type_sql, stored_type = stored_kind(database)
        raw = s.execute(text(f"SELECT q, {type_sql}, rotation FROM measurements WHERE campaign_id = :c ORDER BY seq "
                             "LIMIT 3"), {"c": cid}).all()
    assert_array_equal(got.q, expected.q)              # the very floats the library read
    assert_array_equal(got.position, expected.position)
    assert_array_equal(got.ids, expected.ids)
    assert got.rotation is None
    for (q, kind, rotation), q_read in zip(raw, expected.q[:3], strict=True):
        assert kind == stored_type and len(q) == 6 * 8 and rotation is None
        assert struct.unpack("<6d", q) == tuple(q_read)
    page = client.get(f"/api/campaigns/{cid}/measurements", params={"after_seq": 99_997}).json()
    assert [m["seq"] for m in page["items"]] == [99_998, 99_999] and page["next_after_seq"] is None
    assert page["items"][-1]["q_deg"] == np.degrees(expected.q[-1]).tolist()


def test_a_bad_row_at_the_end_of_a_large_file_stores_nothing(client: TestClient) -> None:
    cid = new_campaign(client)
    assert post_csv(client, cid, tracker_csv(10, seed=1), "first.csv").status_code == 201
    lines = tracker_csv(50_000, seed=2).decode().splitlines()
    cells = lines[-1].split(",")
    cells[9] = "1.2.3"                             # joint_3 of the last data row
    lines[-1] = ",".join(cells)
    lines = [lines[0]] + [f"{k + 10}," + line.split(",", 1)[1] for k, line in enumerate(lines[1:])]   # new ids
    before = stored_state(client)
    r = post_csv(client, cid, ("\n".join(lines) + "\n").encode(), "big.csv")
    assert r.status_code == 422, r.text[:300]
    assert r.json()["detail"] == "big.csv: line 50001, column 'joint_3': expected a number, got '1.2.3'"
    assert stored_state(client) == before


def test_an_id_already_stored_refuses_the_whole_large_upload(client: TestClient, database: Database,
                                                            copies: list[int]) -> None:
    cid = new_campaign(client)
    assert post_csv(client, cid, tracker_csv(3, seed=3), "first.csv").status_code == 201   # ids 0, 1, 2
    before = stored_state(client)
    content = tracker_csv(40_000, seed=4).decode().replace("\n0,", "\n40000,", 1).replace("\n1,", "\n40001,", 1)
    r = post_csv(client, cid, content.encode(), "second.csv")
    assert r.status_code == 422, r.text[:300]
    assert r.json()["detail"].startswith("second.csv: 1 pose id(s) already stored in campaign")
    assert "'2' (data row 3)" in r.json()["detail"]
    assert stored_state(client) == before
    # PostgreSQL: the unique constraint refused the COPY itself (SQLite: its executemany)
    assert copies == ([] if database.name == "sqlite" else [3, 40_000])


def test_duplicate_ids_in_a_large_upload_or_against_stored_poses_get_the_same_answer_on_every_database(
        client: TestClient, database: Database, copies: list[int]) -> None:
    cid = new_campaign(client)
    assert post_csv(client, cid, tracker_csv(100, seed=9), "first.csv").status_code == 201
    before = stored_state(client)
    lines = tracker_csv(60_000, seed=10).decode().splitlines()
    lines = [lines[0]] + [f"{k + 100}," + line.split(",", 1)[1] for k, line in enumerate(lines[1:])]  # ids 100…
    twice = lines.copy()
    twice[-1] = "150," + twice[-1].split(",", 1)[1]          # id 150 again, in the last data row
    r = post_csv(client, cid, ("\n".join(twice) + "\n").encode(), "twice.csv")
    assert r.status_code == 422, r.text[:300]
    assert r.json()["detail"] == ("twice.csv: line 60001, column 'step_order': duplicate pose ids: '150' on "
                                  "lines 52, 60001")   # refused by the reading, before any insert
    stored = lines.copy()
    stored[30_000], stored[-1] = "7," + stored[30_000].split(",", 1)[1], "99," + stored[-1].split(",", 1)[1]
    r = post_csv(client, cid, ("\n".join(stored) + "\n").encode(), "stored.csv")
    assert r.status_code == 422, r.text[:300]
    assert r.json()["detail"] == (f"stored.csv: 2 pose id(s) already stored in campaign {cid} by an earlier upload: "
                                  "'7' (data row 30000), '99' (data row 60000); pose ids must be unique in a campaign")
    assert stored_state(client) == before
    assert copies == ([] if database.name == "sqlite" else [100, 60_000])   # the second refused by its COPY


def test_a_pose_id_over_the_length_limit_is_refused_by_its_row(client: TestClient) -> None:
    data = measure_exact(UR5, sample_joints(UR5, 5, 7), ids=["a", "b", "c" * 101, "d", "e"])
    buf = io.StringIO()
    write_measurements_csv(data, buf)
    cid = new_campaign(client)
    before = stored_state(client)
    r = post_csv(client, cid, buf.getvalue().encode(), "ids.csv")
    assert r.status_code == 422
    assert r.json()["detail"] == f"ids.csv: data row 3: pose id {'c' * 20!r}… is longer than 100 characters"
    assert stored_state(client) == before


def test_rotations_are_stored_exactly_and_read_back_by_every_reader(client: TestClient) -> None:
    payload = measurements_to_json(measure_exact(UR5, sample_joints(UR5, 40, 8), ids=[f"r{k}" for k in range(40)]))
    for k, pose in enumerate(payload["poses"]):
        pose.update(cycle=k % 5, target=k // 8)
    expected = read_upload_json(payload, joint_types=UR5.joint_types).measurements   # the library's reading
    cid = new_campaign(client)
    r = client.post(f"/api/campaigns/{cid}/measurements", json=payload)
    assert r.status_code == 201, r.text
    with client.app.state.session_factory() as s:
        got = load_measurements(s, cid)
        row = s.scalars(select(MeasurementRow).where(MeasurementRow.campaign_id == cid)
                        .order_by(MeasurementRow.seq)).first()
        campaign = s.get(CampaignRow, cid)
        assert campaign is not None
        cycles = cycle_measurements(s, campaign)
    assert row is not None and row.rotation == expected.rotation[0].ravel().tolist()   # the ORM reads 9 floats
    assert_array_equal(got.q, expected.q)
    assert_array_equal(got.rotation, expected.rotation)
    assert_array_equal(cycles.q, expected.q)
    assert_array_equal(cycles.rotation, expected.rotation)
    assert_array_equal(cycles.cycle, np.arange(40) % 5)
    assert_array_equal(cycles.target, np.arange(40) // 8)
    page = client.get(f"/api/campaigns/{cid}/measurements", params={"limit": 3}).json()["items"]
    assert [m["rotation"] for m in page] == [R.ravel().tolist() for R in expected.rotation[:3]]


@pytest.mark.databases("sqlite")  # the column type's own conversions: no database
def test_float_array_round_trips_and_bulk_decoding_checks_widths() -> None:
    column = FloatArray()
    values = [0.1, -2.5e-300, 1e308, -0.0, 3.0]
    stored = column.process_bind_param(values, None)  # type: ignore[arg-type]
    assert stored == struct.pack("<5d", *values)
    assert column.process_result_value(stored, None) == values  # type: ignore[arg-type]
    assert column.process_bind_param(None, None) is None and column.process_result_value(None, None) is None
    assert column.process_bind_param(stored, None) is stored   # bytes already in the stored form pass as they are
    assert_array_equal(float_rows([stored, stored]), np.array([values, values]))
    with pytest.raises(ValueError, match="expected 2 stored arrays of 5 floats each, got 48 bytes"):
        float_rows([stored, struct.pack("<1d", 1.0)])


# --- the 0010 migration ------------------------------------------------------------------------
def _config(url: str) -> Config:
    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS_DIR))
    cfg.set_main_option("sqlalchemy.url", url)
    return cfg


def test_the_migration_turns_stored_json_into_the_same_floats_and_back(tmp_path: Path, database: Database) -> None:
    url = database.empty_url(tmp_path / "old.db")
    cfg = _config(url)
    command.upgrade(cfg, BEFORE)
    rng = np.random.default_rng(5)
    q = rng.uniform(-3, 3, (25_003, 6))   # more than one conversion batch
    rotation = rng.normal(size=(25_003, 9))
    engine = make_engine(url)
    try:
        with engine.begin() as conn:
            conn.execute(text("INSERT INTO robots (id, name, convention, n_joints, spec, source, locked, version, "
                              "created_at) VALUES (1, 'r', 'dh', 6, '{}', 'test', false, 1, '2026-01-01')"))
            conn.execute(text("INSERT INTO campaigns (id, name, robot_id, instrument, frame_notes, status, n_poses, "
                              "has_orientation, units, meta, created_at) VALUES (1, 'c', 1, 'laser_tracker', '', "
                              "'open', 25003, false, '{}', '{}', '2026-01-01')"))
            rows = [{"seq": k, "pose": f"p{k}", "q": json.dumps(q[k].tolist()),
                     "rotation": "null" if k % 2 else json.dumps(rotation[k].tolist())} for k in range(len(q))]
            conn.execute(text("INSERT INTO measurements (campaign_id, seq, pose_id, q, x, y, z, rotation) "
                              "VALUES (1, :seq, :pose, :q, 1.0, 2.0, 3.0, :rotation)"), rows)
            before = conn.execute(text("SELECT q, rotation FROM measurements ORDER BY seq")).all()
        command.upgrade(cfg, "head")
        with engine.connect() as conn:
            blobs = conn.execute(text("SELECT q, rotation FROM measurements ORDER BY seq")).all()
            indexes = {ix["name"] for ix in inspect(conn).get_indexes("measurements")}
        assert_array_equal(float_rows([b for b, _ in blobs]), q)     # bit for bit
        assert all(r is None for _, r in blobs[1::2])
        assert_array_equal(float_rows([r for _, r in blobs[0::2]]), rotation[0::2])
        assert "ix_measurements_campaign_id" not in indexes
        if database.name == "sqlite":   # SQLite reads a row's columns in order: the big ones last (PostgreSQL: TOAST)
            with engine.connect() as conn:
                run_columns = [c["name"] for c in inspect(conn).get_columns("runs")]
            assert run_columns[-2:] == ["options", "result"], run_columns
        with engine.connect() as conn, Session(conn) as s:   # the ORM reads the converted rows
            first = s.scalars(select(MeasurementRow).order_by(MeasurementRow.seq).limit(2)).all()
        assert first[0].q == q[0].tolist() and first[0].rotation == rotation[0].tolist()
        assert first[1].rotation is None
        command.downgrade(cfg, BEFORE)
        with engine.connect() as conn:
            again = conn.execute(text("SELECT q, rotation FROM measurements ORDER BY seq")).all()
            indexes = {ix["name"] for ix in inspect(conn).get_indexes("measurements")}
        assert again == before   # the JSON text as it was stored
        assert "ix_measurements_campaign_id" in indexes
    finally:
        engine.dispose()
