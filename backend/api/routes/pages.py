"""Dashboard pages: Jinja2 shells that fetch their data from the REST API in the browser.

A page route only renders its template with the ids from the path; the numbers come from
`/api/...` (see `backend/API.md`), so the pages show exactly what a script would read.
Every asset is local: `frontend/static` is mounted at `/static` by `create_app`, and
Plotly's bundle is served from the installed `plotly` package (a cell PC has no internet;
no copy of the bundle lives in the repository).
"""

from __future__ import annotations

from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import FileResponse, HTMLResponse
from fastapi.templating import Jinja2Templates

from robocal.schemes import SCHEMES
from robocal_workbench.frontend import TEMPLATES_DIR  # type: ignore[import-not-found]  # editable install: mypy cannot follow its import hook

from ..params import CampaignIdPath, RobotIdPath, RunIdPath
from ..routing import IdRoute

router = APIRouter(route_class=IdRoute, include_in_schema=False)
templates = Jinja2Templates(directory=str(TEMPLATES_DIR))

PLOTLY_ROUTE = "/static/vendor/plotly.min.js"


@lru_cache(maxsize=1)
def plotly_bundle() -> Path | None:
    """Path of `plotly.min.js` inside the installed `plotly` package (None if absent)."""
    try:
        path = Path(str(resources.files("plotly") / "package_data" / "plotly.min.js"))
    except ModuleNotFoundError:
        return None
    return path if path.is_file() else None


def _page(request: Request, template: str, title: str, *, plots: bool = False, **context: Any) -> HTMLResponse:
    """Render `template`; `root` prefixes every URL so the pages work behind a path-prefix proxy."""
    root = request.scope.get("root_path", "").rstrip("/")
    return templates.TemplateResponse(request, template, {"title": title, "root": root, "plots": plots, **context})


@router.get(PLOTLY_ROUTE)
def plotly_js() -> FileResponse:
    """Plotly's JavaScript bundle, as shipped inside the `plotly` Python package."""
    path = plotly_bundle()
    if path is None:
        raise HTTPException(404, "plotly.min.js not found: install the service extra (pip install 'robocal[service]')")
    return FileResponse(path, media_type="text/javascript; charset=utf-8",
                        headers={"Cache-Control": "public, max-age=86400"})


@router.get("/", response_class=HTMLResponse)
def home(request: Request) -> HTMLResponse:
    return _page(request, "home.html", "Workbench")


@router.get("/robots/{robot_id}", response_class=HTMLResponse)
def robot_page(request: Request, robot_id: RobotIdPath) -> HTMLResponse:
    return _page(request, "robot.html", f"Robot {robot_id}", robot_id=robot_id)


@router.get("/campaigns/{campaign_id}", response_class=HTMLResponse)
def campaign_page(request: Request, campaign_id: CampaignIdPath) -> HTMLResponse:
    return _page(request, "campaign.html", f"Campaign {campaign_id}", plots=True, campaign_id=campaign_id,
                 schemes=SCHEMES)


@router.get("/campaigns/{campaign_id}/iso", response_class=HTMLResponse)
def iso_page(request: Request, campaign_id: CampaignIdPath) -> HTMLResponse:
    return _page(request, "iso.html", f"ISO 9283 — campaign {campaign_id}", plots=True, campaign_id=campaign_id)


@router.get("/runs/{run_id}", response_class=HTMLResponse)
def run_page(request: Request, run_id: RunIdPath) -> HTMLResponse:
    return _page(request, "run.html", f"Run {run_id}", plots=True, run_id=run_id)


@router.get("/compare", response_class=HTMLResponse)
def compare_page(request: Request, ids: str = "") -> HTMLResponse:
    """`ids` is read by the page's script (the API validates it and explains a bad list)."""
    return _page(request, "compare.html", "Compare schemes", plots=True, ids=ids)
