"""The pages follow a job on its event stream (`GET /api/jobs/{id}/events`, an EventSource),
not by polling `GET /api/jobs/{id}` — and poll when the stream is refused."""

from __future__ import annotations

from tests.browser.conftest import Workbench
from tests.browser.test_dashboard import RUN_TIMEOUT_MS, UR5_CSV, api_upload, api_ur5_campaign, check


def start_t10_run(bench: Workbench, name: str) -> tuple[int, int]:
    robot_id, campaign_id = api_ur5_campaign(bench, name)
    check(api_upload(bench, campaign_id, UR5_CSV.name, UR5_CSV.read_bytes()), 201)
    with bench.api() as c:
        created = check(c.post("/api/runs", json={"robot_id": robot_id, "campaign_id": campaign_id,
                                                  "scheme": "t10", "split": {"fraction": 0.8, "seed": 0}}), 202)
    return created["run"]["id"], created["job"]["id"]


def follow_run_page(page, bench: Workbench, run_id: int) -> list[str]:
    """Open the run page, wait for its job to finish and its result to show; the URLs it asked for."""
    urls: list[str] = []
    page.on("request", lambda r: urls.append(r.url))
    page.goto(f"{bench.url}/runs/{run_id}")
    page.wait_for_function("""() => { const b = document.getElementById('job-progress');
        return b && b.dataset.status === 'succeeded'; }""", timeout=RUN_TIMEOUT_MS)
    page.wait_for_selector("#result", state="visible", timeout=RUN_TIMEOUT_MS)
    assert page.text_content("#job-percent") == "100 %"
    return urls


def test_the_run_page_follows_its_job_on_the_event_stream(page, page_errors, workbench: Workbench) -> None:
    run_id, job_id = start_t10_run(workbench, "UR5 grid, followed by a stream")
    urls = follow_run_page(page, workbench, run_id)
    assert [u for u in urls if u.endswith(f"/api/jobs/{job_id}/events")], urls
    assert not [u for u in urls if u.endswith(f"/api/jobs/{job_id}")], "the page polled although the stream worked"
    assert page_errors.exceptions == []


def test_the_run_page_polls_when_the_stream_is_refused(page, page_errors, workbench: Workbench) -> None:
    # a proxy that does not pass event streams: the page falls back to polling the job
    page.route("**/api/jobs/*/events", lambda route: route.fulfill(status=503, body="no streams here"))
    run_id, job_id = start_t10_run(workbench, "UR5 grid, followed by polling")
    urls = follow_run_page(page, workbench, run_id)
    assert [u for u in urls if u.endswith(f"/api/jobs/{job_id}/events")], urls
    assert [u for u in urls if u.endswith(f"/api/jobs/{job_id}")], urls
    assert page_errors.exceptions == []


def test_the_home_pages_simulation_follows_its_job_on_the_event_stream(page, page_errors,
                                                                       workbench: Workbench) -> None:
    robot_id, _campaign_id = api_ur5_campaign(workbench, "UR5 for a simulation")
    urls: list[str] = []
    page.on("request", lambda r: urls.append(r.url))
    page.goto(workbench.url + "/")
    page.wait_for_selector(f"#sim-robot option[value='{robot_id}']", state="attached")
    page.select_option("#sim-robot", str(robot_id))
    page.fill("#sim-name", "simulated, followed by a stream")
    page.click("#simulate-form button[type=submit]")
    page.wait_for_function("""() => { const b = document.getElementById('simulate-job-progress');
        return b && b.dataset.status === 'succeeded'; }""", timeout=RUN_TIMEOUT_MS)
    streams = [u for u in urls if u.endswith("/events") and "/api/jobs/" in u]
    assert len(streams) == 1, urls
    job = streams[0].rsplit("/", 2)[-2]
    assert not [u for u in urls if u.endswith(f"/api/jobs/{job}")], "the page polled although the stream worked"
    assert page_errors.exceptions == []
