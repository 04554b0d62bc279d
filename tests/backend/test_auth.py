"""The write guard: with a token configured, every write needs `Authorization: Bearer <token>`."""

from __future__ import annotations

import re

import pytest

from robocal.io.measurements import measurements_to_json
from tests.backend.conftest import row_counts
from tests.backend.test_campaigns_api import csv_text, ur5_poses

GOOD = {"Authorization": "Bearer s3cret"}
BAD_HEADERS = [{}, {"Authorization": "Bearer wrong"}, {"Authorization": "s3cret"}, {"Authorization": "Basic s3cret"}]
WRITES = {"POST", "PUT", "PATCH", "DELETE"}


counts = row_counts


def write_routes(app) -> list[tuple[str, str]]:
    """(method, path) of every write operation the app documents (all routers, not only ours)."""
    return [(method.upper(), path) for path, ops in app.openapi()["paths"].items()
            for method in ops if method.upper() in WRITES]


@pytest.fixture
def seeded(token_client):
    """A robot and an open campaign with a few poses, made with the token."""
    c = token_client
    rid = c.post("/api/robots", json={"builtin": "ur5"}, headers=GOOD).json()["id"]
    cid = c.post("/api/campaigns", json={"name": "c", "robot_id": rid, "instrument": "laser_tracker"},
                 headers=GOOD).json()["id"]
    r = c.post(f"/api/campaigns/{cid}/measurements", files={"file": ("a.csv", csv_text(ur5_poses(5, 1)).encode())},
               headers=GOOD)
    assert r.status_code == 201, r.text
    return c, rid, cid


def test_every_write_route_refuses_without_the_token(seeded):
    c, rid, cid = seeded
    routes = write_routes(c.app)
    assert ("POST", "/api/robots") in routes and ("PUT", "/api/robots/{robot_id}") in routes
    assert ("POST", "/api/campaigns/{campaign_id}/measurements") in routes
    before = counts(c)
    for method, path in routes:
        url = re.sub(r"\{[^}]+\}", lambda m: str(cid if "campaign" in m.group(0) else rid), path)
        for headers in BAD_HEADERS:
            r = c.request(method, url, json={}, headers=headers)
            assert r.status_code == 401, (method, path, headers, r.text)
            assert r.headers.get("www-authenticate") == "Bearer"
    # the real bodies, too: a full, valid request without the token stores nothing
    valid = [("POST", "/api/robots", {"json": {"builtin": "rs010n"}}),
             ("PUT", f"/api/robots/{rid}", {"json": {"robot_file": c.get(f"/api/robots/{rid}").json()["robot_file"]}}),
             ("POST", "/api/campaigns", {"json": {"name": "x", "robot_id": rid, "instrument": "camera"}}),
             ("POST", f"/api/campaigns/{cid}/measurements",
              {"files": {"file": ("b.csv", csv_text(ur5_poses(3, 2, prefix="b")).encode())}}),
             ("POST", f"/api/campaigns/{cid}/measurements",
              {"json": measurements_to_json(ur5_poses(3, 3, prefix="j"))}),
             ("POST", f"/api/campaigns/{cid}/close", {}),
             ("POST", "/api/campaigns/simulate", {"json": {"robot_id": rid, "name": "v", "n_poses": 5}})]
    for method, url, kwargs in valid:
        for headers in BAD_HEADERS:
            r = c.request(method, url, headers=headers, **kwargs)
            assert r.status_code == 401, (method, url, r.text)
    assert counts(c) == before
    assert c.get(f"/api/campaigns/{cid}").json()["status"] == "open"


def test_writes_with_the_token_succeed(seeded):
    c, rid, cid = seeded
    robot = c.get(f"/api/robots/{rid}").json()
    assert c.post("/api/robots", json={"builtin": "rs010n"}, headers=GOOD).status_code == 201
    assert c.put(f"/api/robots/{rid}", json={"robot_file": robot["robot_file"]}, headers=GOOD).status_code == 200
    assert c.post("/api/campaigns", json={"name": "x", "robot_id": rid, "instrument": "camera"},
                  headers=GOOD).status_code == 201
    r = c.post(f"/api/campaigns/{cid}/measurements", headers=GOOD,
               json=measurements_to_json(ur5_poses(3, 3, prefix="j")))
    assert r.status_code == 201 and r.json()["campaign"]["n_poses"] == 8
    assert c.post(f"/api/campaigns/{cid}/close", headers=GOOD).status_code == 200
    r = c.post("/api/campaigns/simulate", json={"robot_id": rid, "name": "v", "n_poses": 5}, headers=GOOD)
    assert r.status_code == 202 and r.json()["job"]["status"] == "queued"
    assert counts(c)["jobs"] == 1 and counts(c)["campaigns"] == 3


def test_reads_need_no_token(seeded):
    c, rid, cid = seeded
    for url in ("/api/robots/builtin", "/api/robots", f"/api/robots/{rid}", "/api/campaigns",
                f"/api/campaigns/{cid}", f"/api/campaigns/{cid}/measurements"):
        r = c.get(url)
        assert r.status_code == 200, (url, r.text)
    assert c.get(f"/api/campaigns/{cid}/measurements").json()["count"] == 5
