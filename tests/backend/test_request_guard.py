"""The guard in front of the routes, and answers that say what the OpenAPI document says.

Each test reproduces a finding of the adversarial review of a running server:
* DNS rebinding: any `Host` was answered (now only the allowed names, else 400);
* CSRF without a token: another site's page could upload, close a campaign, cancel a job
  (now a write whose Origin / Sec-Fetch-Site is not this server's own is refused, 403);
* a non-ASCII `Authorization` gave a 500;
* ids >= 2**63 in path, query or body gave 500s (OverflowError); `true` was stored as id 1;
  on PostgreSQL (4-byte integer columns) so did ids >= 2**31;
* `PUT /api/robots/builtin` answered 422 instead of 405; `Allow` named only one route's method;
* the 422 body did not match the declared schema; CSV answers were declared text/plain.
"""

from __future__ import annotations

import re

import pytest
from fastapi.testclient import TestClient

from robocal_workbench.backend.api.security import same_origin, split_host
from robocal_workbench.backend.core.config import Settings
from robocal_workbench.backend.main import create_app
from robocal_workbench.backend.schemas.common import MAX_ID, ErrorBody
from tests.backend.conftest import make_settings, row_counts
from tests.backend.test_campaigns_api import csv_text, ur5_poses

EVIL = "http://evil.example"


counts = row_counts


@pytest.fixture
def campaign(client: TestClient) -> tuple[TestClient, int, int]:
    """A UR5 and an open campaign with 5 poses (made the way a script does: no Origin)."""
    rid = client.post("/api/robots", json={"builtin": "ur5"}).json()["id"]
    cid = client.post("/api/campaigns", json={"name": "c", "robot_id": rid, "instrument": "laser_tracker"}).json()["id"]
    r = client.post(f"/api/campaigns/{cid}/measurements", files={"file": ("a.csv", csv_text(ur5_poses(5, 1)).encode())})
    assert r.status_code == 201, r.text
    return client, rid, cid


# --- Host allow-list -----------------------------------------------------------------------

@pytest.mark.parametrize("host", ["evil.example", "evil.example:8000", "127.0.0.1.evil.example", "", "[::2]:80"])
def test_an_unknown_host_is_refused_for_reads_and_writes(campaign, host: str) -> None:
    c, _rid, cid = campaign
    before = counts(c)
    for method, url in (("GET", "/api/robots"), ("GET", f"/api/campaigns/{cid}/measurements"), ("GET", "/"),
                        ("POST", f"/api/campaigns/{cid}/close"), ("GET", "/openapi.json")):
        r = c.request(method, url, headers={"Host": host})
        assert r.status_code == 400, (method, url, r.text)
        assert "ROBOCAL_ALLOWED_HOSTS" in ErrorBody.model_validate(r.json()).detail
    assert counts(c) == before
    assert c.get(f"/api/campaigns/{cid}").json()["status"] == "open"


@pytest.mark.parametrize("host", ["127.0.0.1:8000", "localhost", "LOCALHOST:1", "[::1]:8000", "testserver"])
def test_the_allowed_names_are_answered(client: TestClient, host: str) -> None:
    assert client.get("/api/health", headers={"Host": host}).status_code == 200


def test_allowed_hosts_from_the_environment_and_the_bind_address(monkeypatch, tmp_path) -> None:
    monkeypatch.setenv("ROBOCAL_ALLOWED_HOSTS", "cell3.plant, 10.0.0.7")
    s = Settings(data_dir=tmp_path)
    assert s.resolved_allowed_hosts() == {"localhost", "127.0.0.1", "::1", "cell3.plant", "10.0.0.7"}
    assert "192.168.1.20" in Settings(data_dir=tmp_path, host="192.168.1.20").resolved_allowed_hosts()
    assert Settings(data_dir=tmp_path, allowed_hosts=["*"]).resolved_allowed_hosts() is None
    with TestClient(create_app(make_settings(tmp_path, allowed_hosts=["*"]))) as c:
        assert c.get("/api/health", headers={"Host": "anything.example"}).status_code == 200


def test_host_header_parsing() -> None:
    assert split_host("Cell3.Plant:8000") == ("cell3.plant", 8000)
    assert split_host("[::1]:80") == ("::1", 80)
    assert split_host("a:b") == ("", None)
    assert same_origin("http://127.0.0.1:8000", "127.0.0.1:8000", "http")
    assert same_origin("https://cell.plant", "cell.plant", "https")
    assert not same_origin("http://127.0.0.1:8001", "127.0.0.1:8000", "http")
    assert not same_origin("null", "127.0.0.1:8000", "http")
    assert not same_origin("http://cell.plant", "cell.plant", "https")  # port 80 vs 443


# --- cross-site writes -------------------------------------------------------------------------

CROSS_SITE = [{"Origin": EVIL}, {"Origin": "null"}, {"Origin": "http://testserver:8080"},
              {"Sec-Fetch-Site": "cross-site"}, {"Sec-Fetch-Site": "same-site"}]


@pytest.mark.parametrize("headers", CROSS_SITE)
def test_cross_site_writes_are_refused_without_a_token(campaign, headers: dict[str, str]) -> None:
    c, rid, cid = campaign
    job = c.post("/api/campaigns/simulate", json={"robot_id": rid, "name": "s", "n_poses": 5}).json()["job"]["id"]
    before = counts(c)
    attacks = [("POST", f"/api/campaigns/{cid}/measurements",
                {"files": {"file": ("x.csv", csv_text(ur5_poses(3, 7, prefix="x")).encode())}}),
               ("POST", f"/api/campaigns/{cid}/close", {}),
               ("POST", f"/api/jobs/{job}/cancel", {}),
               ("POST", "/api/robots", {"json": {"builtin": "rs010n"}}),
               ("PUT", f"/api/robots/{rid}",
                {"json": {"robot_file": c.get(f"/api/robots/{rid}").json()["robot_file"]}})]
    for method, url, kwargs in attacks:
        r = c.request(method, url, headers=headers, **kwargs)
        assert r.status_code == 403, (method, url, r.text)
        assert "cross-origin write refused" in r.json()["detail"]
    assert counts(c) == before
    assert c.get(f"/api/campaigns/{cid}").json()["status"] == "open"
    assert c.get(f"/api/jobs/{job}").json()["status"] == "queued"


def test_same_origin_and_script_writes_pass(campaign) -> None:
    c, rid, _cid = campaign
    for headers in ({"Origin": "http://testserver"}, {"Sec-Fetch-Site": "same-origin"}, {"Sec-Fetch-Site": "none"}, {}):
        r = c.post("/api/campaigns", json={"name": "ok", "robot_id": rid, "instrument": "camera"}, headers=headers)
        assert r.status_code == 201, (headers, r.text)
    # a cross-site page may still read nothing it could not read anyway: reads are not refused
    assert c.get("/api/robots", headers={"Origin": EVIL}).status_code == 200


def test_cross_site_writes_are_refused_with_the_token_too(token_client: TestClient) -> None:
    r = token_client.post("/api/robots", json={"builtin": "ur5"},
                          headers={"Authorization": "Bearer s3cret", "Origin": EVIL})
    assert r.status_code == 403
    assert counts(token_client)["robots"] == 0


# --- the token header ------------------------------------------------------------------------

@pytest.mark.parametrize("value", ["Bearer s3crét".encode(), "Bearer s3crét".encode("latin-1"),
                                   b"Bearer \xff\xfe", "Bearer 秘密".encode(), b"\xc3\xa9 s3cret"])
def test_a_non_ascii_authorization_is_a_401(token_client: TestClient, value: bytes) -> None:
    r = token_client.post("/api/robots", json={"builtin": "ur5"}, headers={"Authorization": value})
    assert r.status_code == 401, r.text
    assert counts(token_client)["robots"] == 0


# --- ids -------------------------------------------------------------------------------------

def _operations(app) -> list[tuple[str, str, list[str], list[str]]]:
    """(method, path, id path params, id query params) of every documented operation."""
    out = []
    for path, ops in app.openapi()["paths"].items():
        for method, op in ops.items():
            params = op.get("parameters", [])
            ids_in = {where: [p["name"] for p in params if p["in"] == where and p["name"].endswith("_id")]
                      for where in ("path", "query")}
            out.append((method.upper(), path, ids_in["path"], ids_in["query"]))
    return out


@pytest.mark.parametrize("big", [MAX_ID + 1, 2**63, 2**64 + 5, 10**30])
def test_ids_past_the_integer_columns_are_a_422_everywhere(campaign, big: int) -> None:
    c, rid, cid = campaign
    before = counts(c)
    tried = 0
    for method, path, in_path, in_query in _operations(c.app):
        for name in in_path:
            url = re.sub(r"\{([^}]+)\}", lambda m, name=name: str(big if m.group(1) == name else cid), path)
            r = c.request(method, url, json={})
            assert r.status_code == 422, (method, url, r.status_code, r.text)
            assert name in r.json()["detail"]
            tried += 1
        for name in in_query:
            if "{" in path:
                continue
            r = c.request(method, path, params={name: big})
            assert r.status_code == 422, (method, path, name, r.text)
            tried += 1
    assert tried >= 15  # the walk found the id parameters (16 in paths, 2 in queries today)
    bodies = [("/api/campaigns", {"name": "x", "robot_id": big, "instrument": "camera"}),
              ("/api/campaigns/simulate", {"robot_id": big, "name": "s"}),
              ("/api/runs", {"robot_id": rid, "campaign_id": big, "scheme": "full"}),
              ("/api/runs", {"robot_id": rid, "campaign_id": cid, "validation_campaign_id": big, "scheme": "full"}),
              ("/api/runs", {"robot_id": rid, "campaign_id": cid, "scheme": "full", "split": {"seed": big}}),
              ("/api/viewer", {"run_id": big})]
    for url, body in bodies:
        r = c.post(url, json=body)
        assert r.status_code == 422, (url, body, r.text)
    r = c.get("/api/runs/compare", params={"ids": f"1,{big}"})
    assert r.status_code == 422 and str(big) in r.json()["detail"]
    assert c.get(f"/api/campaigns/{cid}/iso9283", params={"frame_run_id": big}).status_code == 422
    assert counts(c) == before


@pytest.mark.parametrize("given", [True, False, "1", 1.0, None, [1], {"id": 1}])
def test_body_ids_must_be_json_integers(campaign, given) -> None:
    c, rid, _cid = campaign
    before = counts(c)
    r = c.post("/api/campaigns", json={"name": "x", "robot_id": given, "instrument": "camera"})
    assert r.status_code == 422, (given, r.text)
    assert r.json()["detail"].startswith("robot_id:")
    r = c.post("/api/runs", json={"robot_id": rid, "campaign_id": given, "scheme": "full"})
    assert r.status_code == 422, (given, r.text)
    assert counts(c) == before


def test_numbers_are_not_booleans_in_bodies(campaign) -> None:
    c, rid, _ = campaign
    r = c.post("/api/robots", json={"builtin": "ur5", "tool": {"rz": False}})
    assert r.status_code == 422 and "tool.rz" in r.json()["detail"]
    r = c.post("/api/campaigns/simulate", json={"robot_id": rid, "name": "s", "errors": {"angle_deg": True}})
    assert r.status_code == 422 and "errors.angle_deg" in r.json()["detail"]


@pytest.mark.parametrize("url", ["/api/robots/abc", "/api/robots/-1", "/api/robots/1.5", "/api/runs/x/robot-file",
                                 "/api/robots/١"])
def test_a_path_id_that_is_not_a_number_names_no_resource(client: TestClient, url: str) -> None:
    assert client.get(url).status_code == 404


# --- methods ---------------------------------------------------------------------------------

@pytest.mark.parametrize(("method", "url", "allow"), [
    ("PUT", "/api/robots/builtin", "GET"),
    ("DELETE", "/api/robots/builtin", "GET"),
    ("GET", "/api/campaigns/simulate", "POST"),
    ("OPTIONS", "/api/campaigns", "GET, POST"),
    ("DELETE", "/api/robots/1", "GET, PUT"),
    ("PATCH", "/api/campaigns/1/measurements", "GET, POST"),
    ("POST", "/api/runs/compare", "GET"),
])
def test_a_wrong_method_is_a_405_naming_every_allowed_one(client: TestClient, method: str, url: str,
                                                          allow: str) -> None:
    r = client.request(method, url)
    assert r.status_code == 405, r.text
    assert r.headers["allow"] == allow


# --- the document tells the truth --------------------------------------------------------------

def test_every_error_answer_is_declared_as_the_body_it_is(campaign) -> None:
    c, rid, cid = campaign
    doc = c.app.openapi()
    assert "HTTPValidationError" not in doc["components"]["schemas"]
    for path, ops in doc["paths"].items():
        for method, op in ops.items():
            for code, answer in op["responses"].items():
                if int(code) >= 400:
                    assert answer["content"]["application/json"]["schema"] == {"$ref": "#/components/schemas/ErrorBody"}
            if method.upper() in ("POST", "PUT"):
                assert {"400", "401", "403", "422"} <= set(op["responses"]), (method, path)
    # what the server answers matches: a schema 422, a service 422, a 404, a 409, a 405
    answers = [c.post("/api/campaigns", json={"name": "", "robot_id": rid, "instrument": "x"}),
               c.post(f"/api/campaigns/{cid}/measurements", files={"file": ("a.csv", b"q1\n1\n")}),
               c.get("/api/robots/999"), c.post(f"/api/campaigns/{cid}/close"), c.post(f"/api/campaigns/{cid}/close"),
               c.put("/api/robots/builtin")]
    assert [a.status_code for a in answers] == [422, 422, 404, 200, 409, 405]
    schema_error = ErrorBody.model_validate(answers[0].json())
    assert isinstance(schema_error.detail, str) and {e.loc[-1] for e in schema_error.errors} == {"name", "instrument"}
    for a in answers[1:3] + answers[4:]:
        assert isinstance(ErrorBody.model_validate(a.json()).detail, str)


def test_csv_downloads_are_declared_as_csv(client: TestClient) -> None:
    doc = client.app.openapi()["paths"]
    for path in ("/api/runs/{run_id}/controller-table.csv", "/api/runs/{run_id}/compensated-targets"):
        op = next(iter(doc[path].values()))
        assert list(op["responses"]["200"]["content"]) == ["text/csv"]


def test_links_say_which_answer_feeds_which_path(client: TestClient) -> None:
    doc = client.app.openapi()["paths"]
    links = doc["/api/campaigns"]["post"]["responses"]["201"]["links"]
    upload = doc["/api/campaigns/{campaign_id}/measurements"]["post"]["operationId"]
    assert links[upload]["parameters"] == {"campaign_id": "$response.body#/id"}
    run_links = doc["/api/runs"]["post"]["responses"]["202"]["links"]
    assert {v["parameters"].get("run_id") for v in run_links.values()} >= {"$response.body#/run/id"}


@pytest.mark.databases("sqlite")  # a constant: no database
def test_max_id_is_what_every_databases_integer_column_holds() -> None:
    assert MAX_ID == 2**31 - 1   # PostgreSQL's integer; SQLite's holds 8 bytes
