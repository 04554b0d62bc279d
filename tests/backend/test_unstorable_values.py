"""Values a database cannot store are the request's fault, on SQLite and on PostgreSQL alike: a
422 that says what the database refused, and nothing stored — never a 500. Ids are bounded by
what the schema's integer columns hold on every database."""

from __future__ import annotations

import json

import pytest
from fastapi.testclient import TestClient

from robocal_workbench.backend.schemas.common import MAX_ID

from .conftest import stored_state


def _post_raw(client: TestClient, url: str, body: dict) -> object:
    """POST `body` as JSON text written by Python's json (which escapes a lone surrogate as
    `\\udXXX`, as a hostile client would send it; httpx refuses to encode one)."""
    return client.post(url, content=json.dumps(body).encode(), headers={"content-type": "application/json"})


def test_a_lone_surrogate_in_a_name_is_a_422_and_stores_nothing(client: TestClient) -> None:
    robot_id = client.post("/api/robots", json={"builtin": "ur5"}).json()["id"]
    before = stored_state(client)
    r = _post_raw(client, "/api/campaigns",
                  {"robot_id": robot_id, "name": "cell 3 \ud912", "instrument": "laser_tracker"})
    assert r.status_code == 422, r.text
    assert "not valid Unicode" in r.json()["detail"] and "nothing of this request was stored" in r.json()["detail"]
    assert stored_state(client) == before


@pytest.mark.databases("postgresql")
def test_a_nul_character_postgresql_cannot_store_is_a_422(client: TestClient) -> None:
    """PostgreSQL's text cannot hold NUL (SQLite's can, and keeps it)."""
    robot_id = client.post("/api/robots", json={"builtin": "ur5"}).json()["id"]
    before = stored_state(client)
    r = client.post("/api/campaigns", json={"robot_id": robot_id, "name": "a\x00b", "instrument": "laser_tracker"})
    assert r.status_code == 422, r.text
    assert "NUL" in r.json()["detail"] and "nothing of this request was stored" in r.json()["detail"]
    assert stored_state(client) == before


def test_ids_are_bounded_by_the_integer_columns_of_every_database(client: TestClient) -> None:
    robot_id = client.post("/api/robots", json={"builtin": "ur5"}).json()["id"]
    for path in ("/api/robots/{}", "/api/campaigns/{}", "/api/runs/{}", "/api/jobs/{}"):
        assert client.get(path.format(MAX_ID)).status_code == 404   # a possible id: nobody's
        assert client.get(path.format(MAX_ID + 1)).status_code == 422   # not an id at all
    before = stored_state(client)
    r = client.post("/api/runs", json={"robot_id": robot_id, "campaign_id": MAX_ID + 1, "scheme": "full"})
    assert r.status_code == 422, r.text
    r = client.post("/api/runs", json={"robot_id": robot_id, "campaign_id": MAX_ID, "scheme": "full"})
    assert r.status_code == 404, r.text
    assert stored_state(client) == before
