"""The service under concurrency and at scale, on a real SQLite file:

* parallel uploads into one campaign: each is stored whole, in one block of sequence numbers,
  and together they number the poses 0 … total − 1 without a gap or a duplicate;
* measurement pages by offset and by the keyset cursor are the same pages, in upload order,
  and SQLite answers them from the (campaign_id, seq) index without sorting;
* the run listing holds summaries whose size does not grow with the number of poses, and
  reads no result column, nor the excluded pose ids (counted by the database), in one SELECT;
* pages deep into a 200 000-pose campaign are index ranges, by offset and by keyset;
* ISO 9283 refuses a campaign without cycle data before loading its measurements.
"""

from __future__ import annotations

import io
import json
import re
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from alembic import command
from alembic.config import Config
from fastapi.testclient import TestClient
from sqlalchemy import event, insert, select, text

from robocal.io.measurements import measurements_to_json, write_measurements_csv
from robocal.library import load_robot
from robocal.measure.sets import MeasurementSet
from robocal.measure.virtual import measure_exact, sample_joints
from robocal_workbench.backend.core.db import MIGRATIONS_DIR, make_engine
from robocal_workbench.backend.main import create_app
from robocal_workbench.backend.models import CampaignRow, MeasurementRow, RunRow

from .conftest import make_settings
from .test_runs_api import add_campaign, add_robot, nominal_robot, post_run, run_in_process, simulated

UR5 = load_robot("ur5")


def ur5_poses(n: int, seed: int, prefix: str = "p") -> MeasurementSet:
    return measure_exact(UR5, sample_joints(UR5, n, seed), ids=[f"{prefix}{i}" for i in range(n)]).position_only()


def csv_text(data: MeasurementSet) -> str:
    buf = io.StringIO()
    write_measurements_csv(data, buf)
    return buf.getvalue()


def new_campaign(client: TestClient) -> int:
    rid = client.post("/api/robots", json={"builtin": "ur5"}).json()["id"]
    r = client.post("/api/campaigns", json={"name": "cell 3", "robot_id": rid, "instrument": "laser_tracker"})
    assert r.status_code == 201, r.text
    return r.json()["id"]


@contextmanager
def statements(client: TestClient) -> Iterator[list[tuple[str, object]]]:
    """Every SQL statement (and its parameters) the app's engine runs inside the block."""
    seen: list[tuple[str, object]] = []

    def record(_conn, _cursor, statement, parameters, _context, _many) -> None:
        seen.append((statement, parameters))

    engine = client.app.state.engine
    event.listen(engine, "before_cursor_execute", record)
    try:
        yield seen
    finally:
        event.remove(engine, "before_cursor_execute", record)


def stored(client: TestClient, campaign_id: int) -> list[tuple[int, str]]:
    with client.app.state.session_factory() as s:
        return [tuple(r) for r in s.execute(select(MeasurementRow.seq, MeasurementRow.pose_id)
                                            .where(MeasurementRow.campaign_id == campaign_id)
                                            .order_by(MeasurementRow.seq))]


# --- concurrent uploads ---------------------------------------------------------------------
N_UPLOADS = 6
POSES_PER_UPLOAD = 1500


def test_parallel_uploads_number_the_poses_without_gaps_or_duplicates(tmp_path: Path) -> None:
    """Six uploads released together (three CSVs with their own ids, three JSON bodies whose
    ids the service generates), each through its own client on one app and one SQLite file:
    every one answers 201 and is stored whole, as one block of sequence numbers."""
    app = create_app(make_settings(tmp_path))
    with TestClient(app) as main:
        cid = new_campaign(main)
        explicit = {k: ur5_poses(POSES_PER_UPLOAD, seed=k, prefix=f"u{k}-") for k in range(0, N_UPLOADS, 2)}
        generated = {k: measurements_to_json(ur5_poses(POSES_PER_UPLOAD, seed=k)) for k in range(1, N_UPLOADS, 2)}
        for payload in generated.values():
            for pose in payload["poses"]:
                del pose["id"]
        start = threading.Barrier(N_UPLOADS)
        answers: dict[int, tuple[int, dict]] = {}

        def send(k: int) -> None:
            client = TestClient(app)  # its own connection to the app; the lifespan is main's
            start.wait()
            if k in explicit:
                r = client.post(f"/api/campaigns/{cid}/measurements",
                                files={"file": (f"u{k}.csv", csv_text(explicit[k]).encode(), "text/csv")})
            else:
                r = client.post(f"/api/campaigns/{cid}/measurements", json=generated[k])
            answers[k] = (r.status_code, r.json())

        threads = [threading.Thread(target=send, args=(k,)) for k in range(N_UPLOADS)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(120)
        assert {k: code for k, (code, _) in answers.items()} == dict.fromkeys(range(N_UPLOADS), 201), answers
        assert all(body["added"] == POSES_PER_UPLOAD for _, body in answers.values())

        rows = stored(main, cid)
        total = N_UPLOADS * POSES_PER_UPLOAD
        seqs = [s for s, _ in rows]
        ids = [p for _, p in rows]
        assert seqs == list(range(total))  # unique and gap-free
        assert len(set(ids)) == total
        campaign = main.get(f"/api/campaigns/{cid}").json()
        assert campaign["n_poses"] == total
        assert len(campaign["meta"]["uploads"]) == N_UPLOADS  # no upload's record was lost
        seq_of = {p: s for s, p in rows}
        for k, data in explicit.items():  # one block per upload, in file order
            block = [seq_of[str(p)] for p in data.ids]
            assert block == list(range(block[0], block[0] + POSES_PER_UPLOAD)) and block[0] % POSES_PER_UPLOAD == 0, k
        generated_rows = [(s, p) for s, p in rows if not p.startswith("u")]
        assert len(generated_rows) == len(generated) * POSES_PER_UPLOAD
        assert all(p == str(s) for s, p in generated_rows)  # generated ids are the sequence numbers


# --- paging -----------------------------------------------------------------------------------
def _offset_pages(client: TestClient, cid: int, limit: int) -> list[list[dict]]:
    pages, offset = [], 0
    while True:
        page = client.get(f"/api/campaigns/{cid}/measurements", params={"offset": offset, "limit": limit}).json()
        if not page["items"]:
            return pages
        pages.append(page["items"])
        offset += limit


def _keyset_pages(client: TestClient, cid: int, limit: int) -> list[list[dict]]:
    pages, after = [], None
    while True:
        params = {"limit": limit} if after is None else {"limit": limit, "after_seq": after}
        page = client.get(f"/api/campaigns/{cid}/measurements", params=params).json()
        assert "next_after_seq" in page, page.keys()
        if page["items"]:
            pages.append(page["items"])
        if page["next_after_seq"] is None:
            return pages
        assert page["next_after_seq"] == page["items"][-1]["seq"]
        after = page["next_after_seq"]


def _dialect(client: TestClient) -> str:
    return client.app.state.engine.dialect.name


def _plan(client: TestClient, sql: str, parameters: object) -> str:
    """The database's plan of `sql`, its steps joined by " | "."""
    explain = "EXPLAIN QUERY PLAN" if _dialect(client) == "sqlite" else "EXPLAIN"
    with client.app.state.engine.connect() as conn:
        rows = conn.exec_driver_sql(f"{explain} {sql}", parameters).all()
    return " | ".join(str(r[-1]).strip() for r in rows)


def assert_index_range_plan(client: TestClient, sql: str, parameters: object) -> None:
    """`sql` reads measurements as a range of the (campaign_id, seq) index: no scan of the
    table, no sort; a page (LIMIT) from the seq it starts at."""
    plan = _plan(client, sql, parameters)
    if _dialect(client) == "postgresql":
        # an index scan (or a bitmap of it, for the count) on the index, never a Seq Scan or a Sort
        assert "uq_measurements_campaign_id_seq" in plan, (sql, plan)
        assert "Seq Scan" not in plan and "Sort" not in plan, (sql, plan)
        if "LIMIT" in sql:
            assert "Index Scan using uq_measurements_campaign_id_seq" in plan and "seq >" in plan, (sql, plan)
        return
    index = _seq_index(client)
    searches = [step for step in plan.split(" | ") if "measurements" in step]
    assert searches and all(step.startswith("SEARCH measurements USING ") and f"INDEX {index} (campaign_id=?"
                            in step for step in searches), (sql, plan)
    assert "SCAN" not in plan and "TEMP B-TREE" not in plan, (sql, plan)
    if "LIMIT" in sql:   # a page: the range of seq from where it starts
        assert f"INDEX {index} (campaign_id=? AND seq>?)" in plan, (sql, plan)


def _seq_index(client: TestClient) -> str:
    """SQLite's name of the index on measurements (campaign_id, seq): the unique constraint's
    automatic index."""
    with client.app.state.engine.connect() as conn:
        for index in conn.exec_driver_sql("PRAGMA index_list(measurements)").all():
            columns = [c[2] for c in conn.exec_driver_sql(f"PRAGMA index_info('{index[1]}')").all()]
            if columns == ["campaign_id", "seq"]:
                return index[1]
    raise AssertionError("no index on measurements (campaign_id, seq)")


def test_offset_and_keyset_pages_are_the_upload_order_from_the_index(client: TestClient) -> None:
    cid = new_campaign(client)
    uploads = [ur5_poses(n, seed=k, prefix=f"c{k}-") for k, n in enumerate((120, 37, 93))]
    for data in uploads:
        r = client.post(f"/api/campaigns/{cid}/measurements", files={"file": ("u.csv", csv_text(data), "text/csv")})
        assert r.status_code == 201, r.text
    order = [str(p) for data in uploads for p in data.ids]
    with statements(client) as seen:
        by_offset = _offset_pages(client, cid, 40)
        by_key = _keyset_pages(client, cid, 40)
    assert by_offset == by_key
    assert [m["pose_id"] for page in by_key for m in page] == order
    assert [m["seq"] for page in by_key for m in page] == list(range(len(order)))
    assert [len(p) for p in by_key] == [40] * 6 + [10]
    page = client.get(f"/api/campaigns/{cid}/measurements", params={"offset": 240, "limit": 40}).json()
    assert page["count"] == 250 and page["next_after_seq"] is None and len(page["items"]) == 10
    assert client.get(f"/api/campaigns/{cid}/measurements", params={"offset": 40, "after_seq": 3}).status_code == 422

    pages = [(sql, p) for sql, p in seen if "FROM measurements" in sql and "LIMIT" in sql]
    assert pages, "no paging query seen"
    # offset k is the range seq >= k here (SQLite's and psycopg's parameter styles)
    assert any(re.search(r"measurements\.seq >= (\?|%\()", sql) for sql, _ in pages)
    if _dialect(client) == "sqlite":   # PostgreSQL's planner scans a table of 250 rows: see the 200k test
        index = _seq_index(client)
        for sql, parameters in pages:
            plan = _plan(client, sql, parameters)
            assert f"USING INDEX {index} " in plan and "TEMP B-TREE" not in plan, (sql, plan)


def test_offset_pages_stay_right_where_seq_has_gaps(client: TestClient) -> None:
    """Sequence numbers with gaps (rows replaced by a later camera import, say): offset k is
    still the k-th pose in seq order."""
    cid = new_campaign(client)
    seqs = [*range(10), *range(25, 40), *range(100, 105)]
    with client.app.state.session_factory() as s:
        s.execute(insert(MeasurementRow), [{"campaign_id": cid, "seq": q, "pose_id": f"g{q}", "q": [0.1] * 6,
                                            "x": 1.0, "y": 2.0, "z": 3.0} for q in seqs])
        s.execute(CampaignRow.__table__.update().where(CampaignRow.id == cid).values(n_poses=len(seqs)))
        s.commit()
    by_offset = [m["seq"] for page in _offset_pages(client, cid, 7) for m in page]
    by_key = [m["seq"] for page in _keyset_pages(client, cid, 7) for m in page]
    assert by_offset == by_key == seqs
    page = client.get(f"/api/campaigns/{cid}/measurements", params={"offset": 12, "limit": 3}).json()
    assert [m["seq"] for m in page["items"]] == [27, 28, 29] and page["next_after_seq"] == 29


# --- runs listing -----------------------------------------------------------------------------
def test_run_listing_holds_summaries_of_a_size_independent_of_the_poses(client: TestClient) -> None:
    factory = client.app.state.session_factory
    robot = nominal_robot()
    rid = add_robot(factory, robot)
    runs = {}
    for n in (200, 2000):
        ident, valid = simulated(robot, n, n, seed=n)
        body = {"robot_id": rid, "campaign_id": add_campaign(factory, rid, ident, name=f"i{n}"),
                "validation_campaign_id": add_campaign(factory, rid, valid, name=f"v{n}"), "scheme": "frames"}
        created = post_run(client, **body)
        run_in_process(factory, created["job"]["id"])
        runs[n] = created["run"]["id"]
    with statements(client) as seen:
        listed = client.get("/api/runs").json()
    assert listed["count"] == 2
    items = {n: next(i for i in listed["items"] if i["id"] == runs[n]) for n in runs}
    sizes = {n: len(json.dumps(item)) for n, item in items.items()}
    # 1800 more validation poses would add ~200 kB of per-pose errors; the float digits of the
    # summary statistics differ by a few bytes each
    assert abs(sizes[2000] - sizes[200]) < 100, sizes
    assert max(sizes.values()) < 3000, sizes
    assert not any("runs.result" in sql for sql, _ in seen), [sql for sql, _ in seen]
    for n, item in items.items():
        assert "result" not in item and item["status"] == "succeeded" and item["scheme"] == "frames"
        full = client.get(f"/api/runs/{runs[n]}").json()
        v = full["result"]["validation"]
        assert len(v["errors_after_mm"]) == n  # the single run keeps its whole result
        s = item["summary"]
        assert s["validation"]["n_poses"] == n
        for part in ("before", "registered", "after"):
            assert s["validation"][part] == v[part]
        assert s["fit"] == {k: full["result"]["fit"][k] for k in ("rms_mm", "iterations", "converged")}
    with_params = client.get("/api/runs", params={"include_parameters": True}).json()["items"]
    for item in with_params:
        full = client.get(f"/api/runs/{item['id']}").json()
        assert item["summary"]["parameters"] == full["result"]["parameters"]
    # a run stored without a summary (by an earlier version) is summarised from its result
    with factory() as s:
        s.execute(RunRow.__table__.update().where(RunRow.id == runs[200]).values(summary=None))
        s.commit()
    again = client.get("/api/runs", params={"include_parameters": True}).json()["items"]
    assert again == with_params


def test_run_listing_counts_excluded_poses_without_reading_them(client: TestClient) -> None:
    """A run excluding many poses: the listing's SELECT leaves the ids in the database (it
    counts them there) and the summary's parameter table too; the run's own URL has both."""
    factory = client.app.state.session_factory
    robot = nominal_robot()
    rid = add_robot(factory, robot)
    ident, valid = simulated(robot, 400, 50, seed=4)
    excluded = [str(p) for p in ident.ids[:150]]
    created = post_run(client, robot_id=rid, campaign_id=add_campaign(factory, rid, ident, name="i"),
                       validation_campaign_id=add_campaign(factory, rid, valid, name="v"), scheme="frames",
                       options={"exclude_pose_ids": excluded})
    run_in_process(factory, created["job"]["id"])
    queued = post_run(client, robot_id=rid, campaign_id=created["run"]["campaign_id"], scheme="full")
    with statements(client) as seen:
        listed = client.get("/api/runs").json()
    selects = [sql for sql, _ in seen if "FROM runs" in sql]
    assert len(selects) == 1, selects        # one SELECT: the runs, their jobs' status
    drops = {"sqlite": ("json_remove(runs.options", "json_remove(runs.summary"),   # in the database
             "postgresql": ("CAST(runs.options AS JSONB) -", "CAST(runs.summary AS JSONB) -")}[_dialect(client)]
    assert all(part in selects[0] for part in drops), selects[0]
    assert "runs.result" not in selects[0] and "JOIN jobs" in selects[0]
    done, waiting = listed["items"]
    assert waiting["id"] == queued["run"]["id"] and waiting["status"] == "queued" and waiting["summary"] is None
    assert waiting["options"]["n_excluded_poses"] == 0
    assert done["options"] == {"loss": "linear", "noise_mm": None, "parameters": None, "parent_run_id": None,
                               "n_excluded_poses": 150}
    assert done["summary"]["parameters"] is None and done["summary"]["validation"]["n_poses"] == 50
    assert done["validation_key"] == done["summary"]["validation_key"] is not None
    full = client.get(f"/api/runs/{done['id']}").json()
    assert full["options"]["exclude_pose_ids"] == excluded
    assert {k: v for k, v in full.items() if k not in ("result", "options")} == \
        {k: v for k, v in done.items() if k not in ("summary", "options")}
    with_params = client.get("/api/runs", params={"include_parameters": True, "robot_id": rid}).json()["items"]
    assert with_params[0]["summary"]["parameters"] == full["result"]["parameters"]
    # campaign_id filters by the identification campaign
    assert client.get("/api/runs", params={"campaign_id": full["validation_campaign_id"]}).json()["count"] == 0


def test_the_runs_listing_has_what_the_pages_read(client: TestClient) -> None:
    """The fields the dashboard's pages and the 3D view's run selector read of a listed run."""
    factory = client.app.state.session_factory
    robot = nominal_robot()
    rid = add_robot(factory, robot)
    ident, valid = simulated(robot, 60, 20, seed=6)
    created = post_run(client, robot_id=rid, campaign_id=add_campaign(factory, rid, ident, name="i"),
                       validation_campaign_id=add_campaign(factory, rid, valid, name="v"), scheme="full")
    run_in_process(factory, created["job"]["id"])
    item = client.get("/api/runs").json()["items"][0]
    for key in ("id", "robot_id", "campaign_id", "validation_campaign_id", "split", "scheme", "scheme_label",
                "status", "validation_key", "created_at", "finished_at"):
        assert key in item, key
    v = item["summary"]["validation"]
    for part in ("before", "after"):
        assert {"mean", "rms", "std", "max", "p95", "mae_x", "mae_y", "mae_z"} <= set(v[part]), part
    assert v["n_poses"] == 20 and v["registered"] is not None
    assert set(item["summary"]["fit"]) == {"rms_mm", "iterations", "converged"}
    from robocal_workbench.backend.viewer.runs import finished_run_labels

    with factory() as s:
        labels = finished_run_labels(s)
    assert labels == {f"#{item['id']} full · {robot.name} · {v['after']['rms']:.3f} mm": item["id"]}


# --- a campaign of 200 k poses ------------------------------------------------------------------
def test_pages_of_a_200k_pose_campaign_are_index_ranges(client: TestClient) -> None:
    """Offset and keyset pages deep into 200 000 poses are answered from the (campaign_id, seq)
    index (no scan, no sort), and the count of the offset check too."""
    cid = new_campaign(client)
    n, q = 200_000, [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]
    with client.app.state.session_factory() as s:
        s.execute(insert(MeasurementRow), [{"campaign_id": cid, "seq": k, "pose_id": f"p{k}", "q": q,
                                            "x": float(k), "y": 0.0, "z": 0.0} for k in range(n)])
        s.execute(CampaignRow.__table__.update().where(CampaignRow.id == cid).values(n_poses=n))
        s.commit()
    with statements(client) as seen:
        by_offset = client.get(f"/api/campaigns/{cid}/measurements", params={"offset": 150_000, "limit": 100}).json()
        by_key = client.get(f"/api/campaigns/{cid}/measurements", params={"after_seq": 149_999, "limit": 100}).json()
    assert by_offset == by_key
    assert by_key["items"][0]["seq"] == 150_000 and by_key["items"][0]["x_mm"] == 150_000.0
    assert by_key["count"] == n and by_key["next_after_seq"] == 150_099
    if _dialect(client) == "postgresql":
        with client.app.state.engine.begin() as conn:   # as autovacuum would after a bulk load
            conn.exec_driver_sql("ANALYZE measurements")
    measured = [(sql, p) for sql, p in seen if "FROM measurements" in sql]
    assert len(measured) == 3, [sql for sql, _ in measured]   # the offset's check of the seq range, two pages
    for sql, parameters in measured:
        assert_index_range_plan(client, sql, parameters)


def test_the_migration_summarises_the_results_stored_before_it(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'old.db'}"
    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS_DIR))
    cfg.set_main_option("sqlalchemy.url", url)
    command.upgrade(cfg, "5e9b2f17c803")  # the revision before runs had a summary
    stats = {"mean": 0.1, "rms": 0.2, "max": 0.3}
    result = {"parameters": [{"name": "a[1]", "identified": 1.0}], "fit": {"rms_mm": 0.03, "iterations": 7,
              "converged": True, "history": [1.0, 0.5]},
              "validation": {"n_poses": 3, "pose_ids": ["a", "b", "c"], "before": stats, "registered": None,
                             "after": stats, "errors_before_mm": [[0.1, 0.0, 0.0]] * 3}}
    engine = make_engine(url)
    try:
        with engine.begin() as conn:
            conn.execute(text("INSERT INTO robots (id, name, convention, n_joints, spec, source, locked, version, "
                              "created_at) VALUES (1, 'r', 'dh', 6, '{}', 'test', 1, 1, '2026-01-01')"))
            conn.execute(text("INSERT INTO campaigns (id, name, robot_id, instrument, frame_notes, status, n_poses, "
                              "has_orientation, units, meta, created_at) VALUES (1, 'c', 1, 'simulated', '', "
                              "'closed', 0, 0, '{}', '{}', '2026-01-01')"))
            for run_id, res in ((1, json.dumps(result)), (2, None)):
                conn.execute(text("INSERT INTO runs (id, robot_id, campaign_id, scheme, options, result, created_at) "
                                  "VALUES (:id, 1, 1, 'full', '{}', :result, '2026-01-01')"),
                             {"id": run_id, "result": res})
        command.upgrade(cfg, "9c41d6e2a5f7")  # the revision that adds the summary
        with engine.connect() as conn:
            summaries = dict(conn.execute(text("SELECT id, summary FROM runs ORDER BY id")).all())
    finally:
        engine.dispose()
    assert summaries[2] is None
    assert json.loads(summaries[1]) == {   # the summary format of that revision
        "validation": {"n_poses": 3, "before": stats, "registered": None, "after": stats},
        "fit": {"rms_mm": 0.03, "iterations": 7, "converged": True}, "parameters": result["parameters"]}


# --- ISO 9283 ---------------------------------------------------------------------------------
def test_iso9283_refuses_a_campaign_without_cycle_data_before_loading_it(client: TestClient) -> None:
    cid = new_campaign(client)
    data = ur5_poses(300, seed=3)
    r = client.post(f"/api/campaigns/{cid}/measurements", files={"file": ("u.csv", csv_text(data), "text/csv")})
    assert r.status_code == 201, r.text
    with statements(client) as seen:
        r = client.get(f"/api/campaigns/{cid}/iso9283")
    assert r.status_code == 422 and "no cycle data" in r.json()["detail"]
    on_measurements = [sql for sql, _ in seen if "measurements" in sql]
    assert len(on_measurements) == 1, on_measurements
    assert "EXISTS" in on_measurements[0].upper() and "measurements.q" not in on_measurements[0]
    empty = new_campaign(client)
    r = client.get(f"/api/campaigns/{empty}/iso9283")
    assert r.status_code == 422 and "has no measurements yet" in r.json()["detail"]


@pytest.mark.parametrize("missing", ["cycle", "target"])
def test_iso9283_needs_cycle_and_target_on_every_pose(client: TestClient, missing: str) -> None:
    cid = new_campaign(client)
    q = np.repeat(sample_joints(UR5, 3, 5), 2, axis=0)
    data = measure_exact(UR5, q, ids=[f"t{i}" for i in range(6)]).position_only()
    full = MeasurementSet(q=data.q, position=data.position, ids=data.ids, cycle=np.tile([0, 1], 3),
                          target=np.repeat([0, 1, 2], 2))
    assert client.post(f"/api/campaigns/{cid}/measurements",
                       files={"file": ("a.csv", csv_text(full), "text/csv")}).status_code == 201
    with client.app.state.session_factory() as s:  # one pose loses its value
        s.execute(text(f"UPDATE measurements SET {missing} = NULL WHERE campaign_id = :c AND pose_id = 't3'"),
                  {"c": cid})
        s.commit()
    r = client.get(f"/api/campaigns/{cid}/iso9283")
    assert r.status_code == 422 and "no cycle data" in r.json()["detail"]
