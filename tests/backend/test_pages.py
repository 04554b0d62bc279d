"""Dashboard pages: every page answers HTML with its scripts, every asset is served locally
(Plotly from the installed package, never a CDN or a committed copy), and the element ids
the scripts and the browser tests rely on exist."""

from __future__ import annotations

import re
import shutil
import subprocess
from importlib import resources
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from robocal_workbench.backend.api.routes.pages import PLOTLY_ROUTE
from robocal_workbench.backend.main import create_app
from robocal_workbench.frontend import STATIC_DIR, TEMPLATES_DIR

# page URL -> (page script, uses Plotly, ids the page must contain)
PAGES = {
    "/": ("home.js", False, ["runs-list", "compare-links", "robots-list", "campaigns-list", "campaign-form",
                             "simulate-form", "simulate-error", "campaign-error", "robot-import-form",
                             "robot-import-error"]),
    "/robots/1": ("robot.js", False, ["robot-head", "params-table-box", "compensable-box", "limits-box",
                                      "robot-import-form"]),
    "/campaigns/1": ("campaign.js", True, ["campaign-head", "plot-points3d", "before-box", "run-form", "run-scheme",
                                           "run-validation-split", "run-validation-campaign", "run-split-fraction",
                                           "run-split-seed", "run-validation-select", "run-submit", "run-error",
                                           "upload-form", "upload-file", "upload-format", "upload-delimiter",
                                           "upload-decimal", "upload-length-unit", "upload-angle-unit",
                                           "upload-map-columns", "upload-columns", "upload-preview", "upload-submit",
                                           "upload-error", "upload-result", "points-box", "points-prev",
                                           "points-next"]),
    "/campaigns/1/iso": ("iso.js", True, ["iso-error", "iso-result", "plot-iso", "iso-table-box"]),
    "/runs/1": ("run.js", True, ["run-head", "job-box", "result-empty", "result", "plot-residuals", "params-box",
                                 "plot-singular", "obs-indices", "redundant-list", "unobservable-list",
                                 "viewer-box", "exports", "targets-form", "controller-box"]),
    "/compare?ids=1,2,3": ("compare.js", True, ["compare-error", "compare-result", "hist-norm", "hist-x", "hist-y",
                                                "hist-z", "plot-mae", "summary-box", "points-box", "compare-form"]),
}
SCHEMES = ("frames", "full", "d10", "t10", "target")
EXTERNAL = re.compile(r"https?://", re.IGNORECASE)


def _static_files() -> list[Path]:
    return sorted(p for p in STATIC_DIR.iterdir() if p.is_file())


def _template_files() -> list[Path]:
    return sorted(TEMPLATES_DIR.glob("*.html"))


@pytest.mark.parametrize("url", list(PAGES))
def test_page_answers_html_with_its_scripts(client: TestClient, url: str) -> None:
    script, plots, ids = PAGES[url]
    resp = client.get(url)
    assert resp.status_code == 200
    assert resp.headers["content-type"].startswith("text/html")
    html = resp.text
    assert '<script src="/static/api.js"></script>' in html
    assert f'<script src="/static/{script}"></script>' in html
    assert ('<script src="/static/vendor/plotly.min.js"></script>' in html) is plots
    assert html.index("/static/api.js") < html.index(f"/static/{script}")  # api.js first: pages use window.RC
    if plots:
        assert html.index("plotly.min.js") < html.index(f"/static/{script}")
    assert '<link rel="stylesheet" href="/static/app.css">' in html
    for element_id in ["token-form", "token-input", "token-save", "token-state", "page", *ids]:
        assert f'id="{element_id}"' in html, element_id


def test_every_page_template_is_routed(client: TestClient) -> None:
    """Each page template (not partials / the base) is rendered by some route above."""
    rendered = {PAGES[u][0] for u in PAGES}
    pages = {p.stem for p in _template_files() if not p.stem.startswith("_") and p.stem != "base"}
    assert {f"{p}.js" for p in pages} == rendered


def test_page_shells_carry_the_path_ids(client: TestClient) -> None:
    assert 'data-robot-id="7"' in client.get("/robots/7").text
    assert 'data-campaign-id="12"' in client.get("/campaigns/12").text
    assert 'data-campaign-id="12"' in client.get("/campaigns/12/iso").text
    assert 'data-run-id="42"' in client.get("/runs/42").text
    # unknown ids still get the page, whose script shows the API's 404 detail
    assert client.get("/runs/999999").status_code == 200
    assert client.get("/runs/not-a-number").status_code == 404   # a path that names no run
    assert client.get("/compare").status_code == 200


def test_query_text_is_escaped(client: TestClient) -> None:
    html = client.get("/compare", params={"ids": '"><script>alert(1)</script>'}).text
    assert "<script>alert(1)</script>" not in html
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in html


def test_plotly_bundle_is_served_from_the_installed_package(client: TestClient) -> None:
    bundle = Path(str(resources.files("plotly") / "package_data" / "plotly.min.js"))
    resp = client.get(PLOTLY_ROUTE)
    assert resp.status_code == 200
    assert resp.headers["content-type"].startswith("text/javascript")
    assert resp.content == bundle.read_bytes()
    assert b"plotly.js v" in resp.content[:200]
    # never a copy committed next to the dashboard's own assets
    assert not any(p.name.startswith("plotly") for p in STATIC_DIR.rglob("*"))


@pytest.mark.parametrize("url", list(PAGES))
def test_every_asset_a_page_references_is_served(client: TestClient, url: str) -> None:
    html = client.get(url).text
    refs = re.findall(r'(?:src|href)="(/static/[^"]+)"', html)
    assert refs
    for ref in refs:
        resp = client.get(ref)
        assert resp.status_code == 200, ref
        kind = "css" if ref.endswith(".css") else "javascript"
        assert kind in resp.headers["content-type"], (ref, resp.headers["content-type"])


@pytest.mark.parametrize("url", list(PAGES))
def test_rendered_pages_reference_no_external_url(client: TestClient, url: str) -> None:
    html = client.get(url).text
    assert not EXTERNAL.search(html), EXTERNAL.findall(html)
    assert not re.search(r'(?:src|href)="//', html)  # protocol-relative URLs would leave the cell PC too


def test_static_files_and_templates_reference_no_external_url() -> None:
    """The viewer iframe's URL comes from the API at runtime; nothing else points outside."""
    files = _static_files() + _template_files()
    assert files
    offenders = [f"{p.name}: {m}" for p in files for m in EXTERNAL.findall(p.read_text(encoding="utf-8"))]
    assert offenders == []


def test_static_directory_is_flat_js_and_css() -> None:
    """The package data patterns are static/*.js, static/*.css and templates/*.html."""
    assert all(p.suffix in (".js", ".css") for p in _static_files())
    assert not [p for p in STATIC_DIR.iterdir() if p.is_dir()]
    assert {"api.js", "app.css", "home.js", "robot.js", "campaign.js", "run.js", "compare.js", "iso.js"} <= {
        p.name for p in _static_files()}


def test_pages_work_behind_a_path_prefix(settings) -> None:
    """Behind a reverse proxy at /robocal, assets and API calls carry the prefix."""
    with TestClient(create_app(settings), root_path="/robocal") as c:
        html = c.get("/runs/1").text
    assert '<meta name="robocal-root" content="/robocal">' in html
    assert '<script src="/robocal/static/api.js"></script>' in html
    assert '<script src="/robocal/static/vendor/plotly.min.js"></script>' in html


def _ids_used(js: str) -> set[str]:
    calls = r"(?:byId|fill|empty|showError|clear|loading|plot)\(\s*\"([\w-]+)\""
    return set(re.findall(calls, js)) | set(re.findall(r"getElementById\(\s*'([\w-]+)'", js))


def _ids_created(js: str) -> set[str]:
    return set(re.findall(r"\bid: \"([\w-]+)\"", js)) | set(re.findall(r"\bid: `([\w-]+)`", js))


@pytest.mark.parametrize("url", list(PAGES))
def test_ids_the_scripts_use_exist(client: TestClient, url: str) -> None:
    """Every literal element id a page's scripts look up is in the page or made by a script."""
    html = client.get(url).text
    scripts = [STATIC_DIR / Path(s).name for s in re.findall(r'<script src="/static/([^"]+\.js)"', html)
               if not s.startswith("vendor/")]
    js = {p.name: p.read_text(encoding="utf-8") for p in scripts}
    present = set(re.findall(r'\bid="([\w-]+)"', html))
    created = set().union(*(_ids_created(t) for t in js.values()))
    prefixed = {f"{prefix}-{part}" for prefix in re.findall(r'jobBox\("([\w-]+)"\)', "".join(js.values()))
                for part in ("progress", "percent", "status", "message", "error", "box")}
    missing = {name: sorted(_ids_used(text) - present - created - prefixed) for name, text in js.items()}
    assert all(not m for m in missing.values()), missing


def test_comparison_histograms_have_stable_ids_and_trace_names() -> None:
    """The contract browser tests use: hist-<norm|x|y|z>, one bar trace per series named
    "before" or the run id, y = the API's counts."""
    js = (STATIC_DIR / "compare.js").read_text(encoding="utf-8")
    assert 'RC.plot(`hist-${key}`' in js
    assert 'renderHistogram("norm"' in js and "AXES.forEach((a) => renderHistogram(a" in js
    assert 'name: s.key' in js and 'y: hist[s.key]' in js
    assert 'key: "before"' in js and "key: String(r.id)" in js


def test_run_form_offers_every_scheme(client: TestClient) -> None:
    html = client.get("/campaigns/1").text
    form = html[html.index('id="run-scheme"'):html.index("</select>", html.index('id="run-scheme"'))]
    assert re.findall(r'<option value="(\w+)"', form) == list(SCHEMES)


@pytest.mark.skipif(shutil.which("node") is None, reason="node is not installed: JavaScript syntax not checked")
@pytest.mark.parametrize("script", sorted(p.name for p in STATIC_DIR.glob("*.js")))
def test_scripts_parse(script: str) -> None:
    done = subprocess.run(["node", "--check", str(STATIC_DIR / script)], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
