"""The 3D viewer: `ViewerHandle` on a running viser server, one `ClientView` per browser tab.

`backend.viewer.start.start_viewer(settings=, factory=)` binds viser on `settings.host` /
`settings.viewer_port` (viser silently takes the next free port when that one is busy: the
real one is read back with `get_port()`) and returns a handle — or None, logged, when viser
cannot start (the app runs on without its 3D view). A tab's view is `tab.py`'s, the widgets `gui.py`'s, what a run
shows is read by `runs.py`, the scene primitives are `scene.py`'s.

Per tab: every browser tab (viser client) gets its own widgets and its own scene nodes
(`client.gui`, `client.scene`), so one engineer's exaggeration, pose, toggles or run choice
never show in another's tab. Only the grid is shared. What a tab shows of a run: the
calibrated arm (orange, solid) and the nominal arm (grey-blue, translucent), drawn as
cylinders between consecutive joint-frame origins with spheres at the joints, at one
validation pose (default: the one with the largest calibrated error), the validation
poses' measured TCPs (magenta) and the error vectors measured − calibrated from each
prediction, coloured by their length (viridis, legend in mm) and exaggerated so that the
median one is a few % of the reach long (1-2-5 steps, "Error ×", overridable), a scale bar
of known error length, and "Arm difference ×" (automatic too) drawing the calibrated arm
that many times as far from the nominal one, so that the two are told apart at a glance.

Choosing the run from outside: viser's client parses only its own URL parameters (camera,
`websocket`, `darkMode`…), not `?run=ID`, and it strips the query string from its websocket
address, so the server never sees a page's query. The API therefore selects the run on the
server (`select_run`: every open tab switches to it, and new tabs open on it) and hands out
the plain address (`url_for`). A tab's own run dropdown changes that tab only.

Threads: every database read and scene update runs on the viewer's own worker thread
(one, so updates never interleave); GUI and connect callbacks, which viser calls on its own
threads, only queue work there. Nothing here runs on the FastAPI event loop.

Safety: names and messages from the database reach the GUI only through `text.SafeGui`
(shown as text, never as HTML or markdown); viser's HTTP and websocket handshake goes
through `guard.ViewerGuard` (Host allow-list, same-site websocket, the API token off loopback).
"""

from __future__ import annotations

import ipaddress
import logging
import threading
from collections import OrderedDict
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import TypeVar, TypeVarTuple

import viser
from sqlalchemy.orm import Session, sessionmaker

from ..core.config import Settings
from ..errors import Conflict, NotFound
from .gui import Syncing
from .runs import RunView, finished_run_labels, load_run_view
from .tab import SELECT_TIMEOUT_S, ClientView, camera_for

log = logging.getLogger("robocal.viewer")

CACHED_RUNS = 8

T = TypeVar("T")
Ts = TypeVarTuple("Ts")


class ViewerHandle:
    """A running viewer: select a run (for every tab), hand out the address, stop.
    `views` holds one `ClientView` per connected tab."""

    def __init__(self, server: viser.ViserServer, *, factory: sessionmaker[Session], settings: Settings,
                 token_required: bool = False) -> None:
        self.server = server
        self.token_required = token_required   # the page asks for the API token (see guard.py)
        self._factory = factory
        self._settings = settings
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="robocal-viewer")
        self.local = threading.local()    # .syncing: our own GUI writes, not a user's
        self._stopped = False
        self.labels: dict[str, int] = {}
        self._run: RunView | None = None
        self._cache: OrderedDict[int, RunView] = OrderedDict()
        self._views: dict[int, ClientView] = {}
        server.scene.add_grid("/grid", width=4.0, height=4.0, cell_size=0.1, section_size=0.5)
        server.gui.configure_theme(control_width="medium", show_share_button=False)
        server.on_client_connect(lambda client: self.queue(self._connect, client))
        server.on_client_disconnect(lambda client: self.queue(self._disconnect, client.client_id))
        self.submit(self.reread_runs)   # and show the newest finished run, if any

    # --- public API (any thread) ------------------------------------------------------------
    @property
    def port(self) -> int:
        """The port viser actually bound (not necessarily `settings.viewer_port`)."""
        return int(self.server.get_port())

    @property
    def run(self) -> RunView | None:
        """The run selected for every tab (new tabs open on it), or None."""
        return self._run

    @property
    def views(self) -> dict[int, ClientView]:
        """client id -> that tab's view (a copy)."""
        return dict(self._views)

    def url_for(self, run_id: int | None = None, *, host: str | None = None,
                timeout: float = SELECT_TIMEOUT_S) -> str:
        """`http://{host}:{port}/`, after selecting `run_id` (when given) for every tab.

        `host`: the name the browser should use (the API passes the one it was reached
        by); default the bind address, 127.0.0.1 for a wildcard bind.
        Raises NotFound / Conflict (unknown run / no result) from the selection.
        """
        if run_id is not None:
            self.select_run(run_id, timeout=timeout)
        return f"http://{url_host(host or self._settings.host)}:{self.port}/"

    def select_run(self, run_id: int, *, wait: bool = True, timeout: float = SELECT_TIMEOUT_S
                   ) -> RunView | Future[RunView]:
        """Show run `run_id` in every tab (and in tabs opened later). `wait=False` returns the
        Future. Raises NotFound / Conflict."""
        fut = self.submit(self._select, int(run_id))
        return fut.result(timeout) if wait else fut

    def refresh_runs(self, *, timeout: float = SELECT_TIMEOUT_S) -> dict[str, int]:
        """Re-read the finished runs into every tab's selector; returns label -> run id."""
        return self.submit(self.reread_runs).result(timeout)

    def wait_idle(self, timeout: float = SELECT_TIMEOUT_S) -> None:
        """Block until the work queued so far (GUI events included) is done."""
        self.submit(lambda: None).result(timeout)

    def stop(self) -> None:
        """Stop the worker thread and the viser server (idempotent)."""
        if self._stopped:
            return
        self._stopped = True
        self._executor.shutdown(wait=True, cancel_futures=True)
        try:
            self.server.stop()
        except Exception:  # shutting down: log, never raise
            log.exception("stopping the 3D viewer failed")

    # --- worker thread ------------------------------------------------------------------------
    def submit(self, fn: Callable[[*Ts], T], *args: *Ts) -> Future[T]:
        """Queue `fn(*args)` on the viewer's worker thread (GUI callbacks and API calls alike)."""
        def run() -> T:
            try:
                return fn(*args)
            except (NotFound, Conflict, ValueError):   # the caller's mistake: its Future says so
                raise
            except Exception:
                log.exception("3D viewer: %s failed", getattr(fn, "__name__", "a task"))
                raise

        try:
            if not self._stopped:
                return self._executor.submit(run)
        except RuntimeError:    # shut down meanwhile
            pass
        fut: Future[T] = Future()
        fut.set_exception(RuntimeError("the 3D viewer is stopped"))
        return fut

    def queue(self, fn: Callable[[*Ts], object], *args: *Ts) -> None:
        """`submit` for a callback, which has no use for the Future (failures are logged)."""
        self.submit(fn, *args)

    def syncing(self) -> Syncing:
        """While active: GUI callbacks ignore the values this thread writes."""
        return Syncing(self.local)

    def is_syncing(self) -> bool:
        return bool(getattr(self.local, "syncing", False))

    def load(self, run_id: int, *, fresh: bool = False) -> RunView:
        """The run's view, read once and kept for the last `CACHED_RUNS` runs (worker thread)."""
        if not fresh and run_id in self._cache:
            self._cache.move_to_end(run_id)
            return self._cache[run_id]
        with self._factory() as session:
            view = load_run_view(session, run_id)
            self.labels = finished_run_labels(session)
        self._cache[run_id] = view
        while len(self._cache) > CACHED_RUNS:
            self._cache.popitem(last=False)
        return view

    def _connect(self, client: viser.ClientHandle) -> None:
        if client.client_id in self._views:
            return
        view = ClientView(self, client)
        self._views[client.client_id] = view
        with self._factory() as session:
            self.labels = finished_run_labels(session)
        view.set_labels()
        if self._run is not None:
            view.show_reporting(self._run.run_id)

    def _disconnect(self, client_id: int) -> None:
        self._views.pop(client_id, None)

    def reread_runs(self) -> dict[str, int]:
        """Re-read the finished runs into every tab's selector (worker thread)."""
        with self._factory() as session:
            self.labels = finished_run_labels(session)
        for view in self._views.values():
            view.set_labels()
        if self._run is None and self.labels:
            try:
                self._select(next(iter(self.labels.values())))
            except (NotFound, Conflict) as exc:
                log.warning("3D viewer: the newest run could not be shown: %s", exc)
        return dict(self.labels)

    def _select(self, run_id: int) -> RunView:
        view = self.load(run_id, fresh=True)
        self._run = view
        self._aim_initial_camera(view)
        for client_view in list(self._views.values()):
            client_view.set_labels()
            client_view.show(view)
        log.info("3D viewer: showing run %d (%s, %s)", view.run_id, view.scheme, view.nominal.name)
        return view

    def _aim_initial_camera(self, view: RunView) -> None:
        center, position = camera_for(view)
        self.server.initial_camera.look_at = center
        self.server.initial_camera.position = position


def url_host(host: str) -> str:
    """A host for a URL: wildcard binds become loopback; IPv6 literals get brackets."""
    if host in ("", "0.0.0.0"):
        return "127.0.0.1"
    if host == "::":
        return "[::1]"
    try:
        if ipaddress.ip_address(host).version == 6:
            return f"[{host}]"
    except ValueError:
        pass
    return host
