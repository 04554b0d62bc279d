"""Controller profiles in the dashboard (issue 8), in Debian's Chromium against a real `robocal serve`.

A workbench of its own (the engineer's path of test_dashboard.py starts from an empty one): a
UR5 imported through the home page's form, a simulated campaign with a validation campaign,
and a full and a T-n run on them (API).

1. Scheme labels come from the robot: the campaign page's run form offers "direct (24)" /
   "re-identified (24)" on the UR5 (no option says "10"), the run lists (home, campaign,
   compare) and the run page say "re-identified (24)"; an RS010N says "D-10" / "T-10".
2. The run page's "Load into the controller": the export list in the API's order (the UR
   kinematics YAML first), every available file downloads (200, the API's filename; the YAML
   holds `kinematics:`), unavailable ones are greyed with the API's reason; the controller
   table shows the API's rows in the controller's names, and exactly the rows with
   |Δ| < 3σ carry "< 3σ"; its CSV download holds the API's numbers.
3. The robot page's compensable checklist: a name the robot lacks → the server's 422 on the
   page, nothing saved; 6 parameters unchecked and saved → the labels say "(18)" and the API
   holds 18 — edited in place on an unlocked robot (200), as a new version of a locked one
   (201), which the page then opens.
4. URDF import through the form: the KUKA iiwa file → a 7-joint robot page with the URDF
   badge; a URDF with an empty joint range → the server's message naming the joint, and no
   robot stored.
"""

from __future__ import annotations

import csv
import io
import math
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from .conftest import VIEWPORT, Workbench, start_workbench
from .test_dashboard import check, table_rows, wait_for_job

IIWA = Path(__file__).resolve().parents[1] / "data" / "urdf" / "kuka_iiwa.urdf"
IIWA_JOINT_1_LIMIT = 'lower="-2.96705972839" upper="2.96705972839"'
N_POSES, N_VALIDATION = 60, 30


# --- fixtures -----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def bench(browser, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Workbench]:
    """A workbench for this module only (after `browser`: without Chromium nothing starts)."""
    started = start_workbench(tmp_path_factory.mktemp("controller-workbench"), seed_demo=False)
    try:
        yield started
    finally:
        started.stop()


def simulated_campaign(bench: Workbench, robot_id: int, name: str) -> tuple[int, int]:
    """(campaign, validation campaign) simulated for `robot_id`, filled and closed."""
    with bench.api() as c:
        started = check(c.post("/api/campaigns/simulate", json={
            "robot_id": robot_id, "name": name, "n_poses": N_POSES, "seed": 3, "validation_poses": N_VALIDATION}), 202)
    assert wait_for_job(bench, started["job"]["id"])["status"] == "succeeded"
    return started["campaign"]["id"], started["validation_campaign"]["id"]


def start_runs(bench: Workbench, robot_id: int, campaign: int, validation: int, schemes: tuple[str, ...]
               ) -> dict[str, dict]:
    """Runs of `schemes` (validated on `validation`), waited for: {scheme: RunRead}."""
    jobs = {}
    with bench.api() as c:
        for scheme in schemes:
            created = check(c.post("/api/runs", json={"robot_id": robot_id, "campaign_id": campaign,
                                                      "validation_campaign_id": validation, "scheme": scheme}), 202)
            jobs[scheme] = created["job"]["id"], created["run"]["id"]
    for scheme, (job, _) in jobs.items():
        assert wait_for_job(bench, job)["status"] == "succeeded", f"{scheme}: {bench.output()[-3000:]}"
    with bench.api() as c:
        return {scheme: check(c.get(f"/api/runs/{run}"), 200) for scheme, (_, run) in jobs.items()}


@pytest.fixture(scope="module")
def ur5(browser, bench: Workbench) -> dict[str, Any]:
    """A UR5 imported through the home page's form, a simulated campaign and its full and t10 runs."""
    context = browser.new_context(viewport=VIEWPORT)
    try:
        page = context.new_page()
        page.goto(bench.url + "/")
        page.wait_for_selector("#import-builtin-name option[value=ur5]", state="attached")
        page.select_option("#import-builtin-name", "ur5")
        page.fill("#import-display-name", "UR5 controller cell")
        page.click("#robot-import-submit")
        page.wait_for_url(re.compile(r"/robots/\d+$"))
        robot_id = int(page.url.rsplit("/", 1)[1])
    finally:
        context.close()
    with bench.api() as c:
        robot = check(c.get(f"/api/robots/{robot_id}"), 200)
    assert robot["controller"] == "ur" and len(robot["compensable"]) == 24, robot
    campaign, validation = simulated_campaign(bench, robot_id, "UR5 simulated")
    runs = start_runs(bench, robot_id, campaign, validation, ("full", "t10"))
    return {"robot": robot, "campaign": campaign, "validation": validation, "runs": runs}


def scheme_options(page) -> dict[str, str]:
    """The run form's scheme options: {value: text}, once the page labelled them."""
    page.wait_for_selector("#run-form[data-ready='1'] #run-scheme:not([disabled])")
    return page.evaluate("""() => Object.fromEntries(Array.from(document.querySelectorAll('#run-scheme option'))
        .map(o => [o.value, o.textContent.trim()]))""")


def ready(page, url: str) -> None:
    page.goto(url)
    page.wait_for_selector("body[data-ready='1']", timeout=60_000)


# --- 1. scheme labels from the robot ---------------------------------------------------------

def test_ur5_labels_come_from_its_controller(page, page_errors, bench: Workbench, ur5: dict) -> None:
    robot, runs = ur5["robot"], ur5["runs"]
    labels = {s["name"]: s["label"] for s in robot["schemes"]}
    assert (labels["d10"], labels["t10"]) == ("direct (24)", "re-identified (24)"), labels
    t10, full = runs["t10"], runs["full"]
    assert (t10["scheme_label"], full["scheme_label"]) == ("re-identified (24)", "full")

    ready(page, f"{bench.url}/campaigns/{ur5['campaign']}")
    options = scheme_options(page)
    assert list(options) == ["frames", "full", "d10", "t10", "target"], options
    assert options["d10"].startswith("direct (24) — ") and options["t10"].startswith("re-identified (24) — "), options
    assert not [text for text in options.values() if "10" in text], options
    shown = {row[0] for row in table_rows(page, "#campaign-runs-table")}
    assert shown == {f"#{t10['id']} re-identified (24)", f"#{full['id']} full"}, shown

    ready(page, bench.url + "/")
    rows = {row[0]: row[1] for row in table_rows(page, "#runs-table")}
    assert rows[f"#{t10['id']}"] == "re-identified (24)" and rows[f"#{full['id']}"] == "full", rows
    assert "T-10" not in page.text_content("#runs-panel") and "D-10" not in page.text_content("#runs-panel")

    ready(page, f"{bench.url}/compare?ids={full['id']},{t10['id']}")
    assert {row[0] for row in table_rows(page, "#summary-table")} == {
        "before (nominal)", f"#{full['id']} full", f"#{t10['id']} re-identified (24)"}

    ready(page, f"{bench.url}/runs/{t10['id']}")
    page.wait_for_selector("#controller-table")
    assert page.text_content("#run-head h1 .sub") == "re-identified (24) scheme"
    assert page.get_attribute("#run-head h1 .sub", "title").startswith("re-identified (24): ")
    assert "after: re-identified (24)" in page.text_content("#card-after-mean")
    body = page.text_content("#page")
    assert "T-10" not in body and "D-10" not in body
    assert not page_errors.exceptions, page_errors.exceptions


def test_rs010n_keeps_seed_002s_labels(page, page_errors, bench: Workbench) -> None:
    with bench.api() as c:
        robot = check(c.post("/api/robots", json={"builtin": "rs010n"}), 201)
        campaign = check(c.post("/api/campaigns", json={"name": "RS010N cell", "robot_id": robot["id"],
                                                        "instrument": "laser_tracker"}), 201)
    assert robot["controller"] == "seed002" and len(robot["compensable"]) == 10, robot

    ready(page, f"{bench.url}/robots/{robot['id']}")
    schemes = page.locator("#controller-schemes .tag").all_text_contents()
    assert schemes == ["D-10", "T-10"], schemes
    assert page.input_value("#controller-profile") == "seed002"
    checked = page.locator("#compensable-table input[name=compensable]:checked")
    assert sorted(checked.evaluate_all("cs => cs.map(c => c.value)")) == sorted(robot["compensable"])

    ready(page, f"{bench.url}/campaigns/{campaign['id']}")
    options = scheme_options(page)
    assert options["d10"].startswith("D-10 — ") and options["t10"].startswith("T-10 — "), options
    assert not page_errors.exceptions, page_errors.exceptions


# --- 2. load into the controller ---------------------------------------------------------------

def test_run_page_exports_and_controller_table(page, page_errors, bench: Workbench, ur5: dict) -> None:
    run = ur5["runs"]["t10"]
    with bench.api() as c:
        exports = check(c.get(f"/api/runs/{run['id']}/exports"), 200)["items"]
        table = check(c.get(f"/api/runs/{run['id']}/controller-table"), 200)
    assert exports[0]["name"] == "ur-yaml" and exports[0]["available"], exports
    assert table["controller"] == "ur" and table["scheme_label"] == "re-identified (24)"

    ready(page, f"{bench.url}/runs/{run['id']}")
    page.wait_for_selector("#controller-table")
    # the files, in the API's order; the available ones download, the others say why not
    items = page.locator("#exports li")
    assert items.evaluate_all("lis => lis.map(li => li.dataset.export)") == [x["name"] for x in exports]
    for i, x in enumerate(exports):
        item = items.nth(i)
        assert x["title"] in item.text_content()
        if not x["available"]:
            assert item.locator("a").count() == 0 and "unavailable" in item.get_attribute("class")
            assert x["reason"] in item.text_content(), (x, item.text_content())
            continue
        href = item.locator("a").get_attribute("href")
        assert href.endswith(x["url"]), (href, x["url"])
        got = page.request.get(bench.url + href if href.startswith("/") else href)
        assert got.status == 200, (x["name"], got.status, got.text()[:300])
        assert x["filename"] in got.headers.get("content-disposition", ""), got.headers
    with page.expect_download() as caught:
        page.click("#export-ur-yaml")
    download = caught.value
    assert download.suggested_filename == exports[0]["filename"]
    assert "kinematics:" in Path(download.path()).read_text()

    # the table in the controller's names, rows below 3σ marked and only those
    rows = table_rows(page, "#controller-table")
    api_rows = table["rows"]
    assert len(rows) == len(api_rows) >= 24
    assert [r[0] for r in rows] == [r["name"] for r in api_rows]
    assert [r[1] for r in rows] == [r["robocal_name"] for r in api_rows]
    assert any(r["name"].startswith("delta_theta") for r in api_rows), [r["name"] for r in api_rows]
    weak = [r["sigma"] is not None and abs(r["delta"]) < 3 * r["sigma"] for r in api_rows]
    assert weak == [bool(r["below_3sigma"]) for r in api_rows]
    assert 0 < sum(weak) < len(weak), f"expected some changes below 3σ and some above: {weak}"
    assert [r[-1] == "< 3σ" for r in rows] == weak
    marked = page.locator("#controller-table tbody tr.weak")
    assert marked.count() == sum(weak)
    assert "not significant on this campaign" in marked.first.locator(".tag.weak").get_attribute("title")
    for shown, r in zip(rows, api_rows, strict=True):
        assert shown[2] == r["unit"] and r["unit"] in ("mm", "deg")
        assert math.isclose(float(shown[4]), r["calibrated"], abs_tol=10 ** -4 + abs(r["sigma"] or 0))

    with page.expect_download() as caught:
        page.click("#controller-csv-button")
    lines = list(csv.reader(io.StringIO(Path(caught.value.path()).read_text())))
    assert lines[0] == ["name", "robocal_name", "unit", "nominal", "calibrated", "delta", "sigma", "below_3sigma"]
    assert [line[0] for line in lines[1:]] == [r["name"] for r in api_rows]
    for line, r in zip(lines[1:], api_rows, strict=True):
        assert float(line[4]) == r["calibrated"] and float(line[5]) == r["delta"]
        assert line[7] == ("" if r["below_3sigma"] is None else str(int(r["below_3sigma"])))
    assert not page_errors.exceptions, page_errors.exceptions


# --- 3. the compensable set -----------------------------------------------------------------------

def uncheck_and_save(page, n: int) -> list[str]:
    """Uncheck the first `n` checked parameters and press Save: the ones left checked."""
    boxes = page.locator("#compensable-table input[name=compensable]:checked")
    assert boxes.count() == 24
    for _ in range(n):
        boxes.first.uncheck()
    kept = page.locator("#compensable-table input[name=compensable]:checked").evaluate_all(
        "cs => cs.map(c => c.value)")
    assert len(kept) == 24 - n and page.text_content("#compensable-count").startswith(f"{24 - n} of ")
    page.click("#controller-save")
    return kept


def test_compensable_set_is_edited_on_the_robot_page(page, page_errors, bench: Workbench, ur5: dict) -> None:
    # an unlocked UR5: edited in place (200), the page redraws with the new labels
    with bench.api() as c:
        fresh = check(c.post("/api/robots", json={"builtin": "ur5", "name": "UR5 unlocked"}), 201)
    ready(page, f"{bench.url}/robots/{fresh['id']}")
    assert page.locator("#controller-schemes .tag").all_text_contents() == ["direct (24)", "re-identified (24)"]
    assert page.input_value("#controller-profile") == "ur"
    assert "delta_theta" in page.text_content("#controller-note")
    # a name the robot does not have (a checkbox's value changed under the page): the server's 422, nothing saved
    page.evaluate("""() => { const c = document.querySelector('#compensable-table input[name=compensable]');
        c.value = 'nope'; c.dispatchEvent(new Event('change', {bubbles: true})); }""")
    page.click("#controller-save")
    page.wait_for_selector("#controller-error .state.error")
    shown = page.text_content("#controller-error")
    assert "HTTP 422" in shown and "'nope'" in shown, shown
    with bench.api() as c:
        assert len(check(c.get(f"/api/robots/{fresh['id']}"), 200)["compensable"]) == 24
    ready(page, f"{bench.url}/robots/{fresh['id']}")
    kept = uncheck_and_save(page, 6)
    page.wait_for_selector("#controller-saved")
    assert page.locator("#controller-schemes .tag").all_text_contents() == ["direct (18)", "re-identified (18)"]
    assert page.url.endswith(f"/robots/{fresh['id']}")
    with bench.api() as c:
        edited = check(c.get(f"/api/robots/{fresh['id']}"), 200)
    assert sorted(edited["compensable"]) == sorted(kept) and len(edited["compensable"]) == 18
    assert edited["version"] == fresh["version"]
    assert [s["label"] for s in edited["schemes"] if s["needs_compensable"]] == ["direct (18)", "re-identified (18)"]

    # the UR5 its runs locked: saved as a new version (201), which the page opens
    locked = ur5["robot"]
    ready(page, f"{bench.url}/robots/{locked['id']}")
    kept = uncheck_and_save(page, 6)
    page.wait_for_url(re.compile(rf"/robots/(?!{locked['id']}\?)\d+\?created_from={locked['id']}$"))
    page.wait_for_selector("body[data-ready='1'] #controller-new-version")
    new_id = int(page.url.split("/robots/")[1].split("?")[0])
    assert "New version created" in page.text_content("#controller-new-version")
    assert page.locator("#controller-schemes .tag").all_text_contents() == ["direct (18)", "re-identified (18)"]
    with bench.api() as c:
        new = check(c.get(f"/api/robots/{new_id}"), 200)
        old = check(c.get(f"/api/robots/{locked['id']}"), 200)
    assert new["lineage_id"] == old["lineage_id"] and new["version"] == old["version"] + 1
    assert sorted(new["compensable"]) == sorted(kept) and len(new["compensable"]) == 18
    assert len(old["compensable"]) == 24   # the runs' version is untouched
    assert not page_errors.exceptions, page_errors.exceptions


# --- 4. URDF import ------------------------------------------------------------------------------

def choose_urdf(page) -> None:
    page.wait_for_selector("#import-builtin-name option[value=ur5]", state="attached")
    page.click("#robot-import-form label:has(input[value=urdf])")
    page.wait_for_selector("#import-urdf:not([hidden])")


def test_urdf_import_through_the_form(page, page_errors, bench: Workbench) -> None:
    ready(page, bench.url + "/")
    choose_urdf(page)
    page.set_input_files("#import-urdf-input", str(IIWA))
    page.click("#robot-import-submit")
    page.wait_for_url(re.compile(r"/robots/\d+$"))
    robot_id = int(page.url.rsplit("/", 1)[1])
    page.wait_for_selector("body[data-ready='1']")
    with bench.api() as c:
        robot = check(c.get(f"/api/robots/{robot_id}"), 200)
    assert robot["urdf"] is True and robot["n_joints"] == 7, robot
    assert page.text_content("#robot-urdf") == "URDF"
    assert "7 joints" in page.text_content("#robot-head h1 .sub")
    assert len(table_rows(page, "#limits-table")) == 7
    for warning in robot["warnings"]:
        assert warning in page.text_content("#robot-warnings")

    # a joint whose range is empty: the server's message, nothing stored
    with bench.api() as c:
        before = check(c.get("/api/robots"), 200)["count"]
    bad = IIWA.read_text().replace(IIWA_JOINT_1_LIMIT, 'lower="2.96705972839" upper="-2.96705972839"', 1)
    assert bad != IIWA.read_text()
    ready(page, bench.url + "/")
    choose_urdf(page)
    page.fill("#import-urdf-text", bad)
    page.click("#robot-import-submit")
    page.wait_for_selector("#robot-import-error .state.error")
    shown = page.text_content("#robot-import-error")
    assert "HTTP 422" in shown and "lbr_iiwa_joint_1" in shown, shown
    with bench.api() as c:
        refused = c.post("/api/robots", json={"urdf": {"text": bad, "tcp_link": None, "name": None, "as_mdh": False}})
        assert refused.status_code == 422 and refused.json()["detail"] in shown, refused.text
        assert check(c.get("/api/robots"), 200)["count"] == before
    assert page.url.rstrip("/") == bench.url
    assert not page_errors.exceptions, page_errors.exceptions
