"""`GET /api/viewer`: the 3D viewer's address; `POST /api/viewer`: show a run in it first.

The dashboard embeds the answer's `url` in an `<iframe>`. viser's client does not pass a
page's query string to the server, so the run is selected here, on the server side
(`ViewerHandle.select_run`), and the address is the viewer's plain root. Selecting changes
what every open viewer tab shows: a write (POST), behind the write guard and the same-origin
check like every other write; GET only reads.
"""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Request, status
from pydantic import BaseModel, Field

from ...core.config import Settings
from ...schemas.common import REQUEST_CONFIG, RowId
from ..deps import SettingsDep, WriteGuard
from ..openapi import Responses
from ..routing import IdRoute

router = APIRouter(route_class=IdRoute, tags=["viewer"])


class ViewerLocation(BaseModel):
    """Where the 3D viewer listens (and what it shows)."""

    url: str = Field(description="http://<host>:<port>/ — the viewer's page, for an iframe or a link")
    port: int = Field(description="the port viser actually bound (the next free one if viewer_port was taken)")
    run_id: int | None = Field(default=None, description="the run now shown, when one was asked for")
    token_required: bool = Field(default=False, description="the viewer asks for the API token (bound to a "
                                 "non-loopback address with a token set): open `url` with `?token=<token>` once, "
                                 "it then keeps a cookie")


class ViewerSelection(BaseModel):
    """Which run the 3D viewer shows (in every open tab)."""

    model_config = REQUEST_CONFIG

    run_id: RowId = Field(description="a finished run")


_RESPONSES: Responses = {404: {"description": "unknown run id"}, 409: {"description": "the run has no result yet"},
                         503: {"description": "the viewer is off or failed to start"}}


@router.get("/api/viewer", summary="The 3D viewer's address", response_model=ViewerLocation,
            responses={503: _RESPONSES[503]})
def viewer_location(request: Request, settings: SettingsDep) -> ViewerLocation:
    """The viewer's URL and port (and the run it shows). The URL's host is the one this
    request reached the API by, so it works from another PC when the app listens on 0.0.0.0."""
    return _show(request, settings, None)


@router.post("/api/viewer", summary="Show a run in the 3D viewer", response_model=ViewerLocation,
             dependencies=[WriteGuard], responses=_RESPONSES)
def viewer_show(request: Request, settings: SettingsDep, body: ViewerSelection) -> ViewerLocation:
    """Show the finished run `run_id` in the viewer (in every open tab), then answer its address."""
    return _show(request, settings, body.run_id)


def _show(request: Request, settings: Settings, run_id: int | None) -> ViewerLocation:
    viewer = getattr(request.app.state, "viewer", None)
    if viewer is None:
        why = ("it is off (ROBOCAL_VIEWER=false)" if not settings.viewer
               else "it failed to start (see the server log: port or address problem)")
        raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE, f"the 3D viewer is not running: {why}")
    # sync routes: run in the threadpool; the selection itself runs on the viewer's thread
    url = viewer.url_for(run_id, host=request.url.hostname)
    return ViewerLocation(url=url, port=viewer.port, run_id=run_id, token_required=viewer.token_required)
