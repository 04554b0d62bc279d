"""The 3D viewer: `ViewerHandle` on a running viser server, one `ClientView` per browser tab.

`backend.viewer.start.start_viewer(settings=, factory=)` binds viser on `settings.host` /
`settings.viewer_port` (viser silently takes the next free port when that one is busy: the
real one is read back with `get_port()`) and returns a handle — or None, logged, when viser
cannot start (the app runs on without its 3D view). The widgets are `gui.py`'s, what a run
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
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any, TypeVar, TypeVarTuple

import numpy as np
import viser
from sqlalchemy.orm import Session, sessionmaker

from robocal.kinematics import link_frames
from robocal.robot import JointType, Robot
from robocal.units import edge_unit, from_edge, to_edge

from ..core.config import Settings
from ..errors import Conflict, NotFound
from .gui import FREE_JOINTS, NO_RUNS, Syncing, ViewerGui, build_gui, color_scale, home_joints
from .runs import RunView, finished_run_labels, load_run_view
from .scene import (
    CALIBRATED_COLOR,
    MEASURED_COLOR,
    NOMINAL_COLOR,
    ArmScene,
    Target,
    auto_exaggeration,
    color_top_mm,
    error_colors,
    exaggerate_frames,
    nice_step,
    to_scene_m,
)
from .text import Markdown, SafeGui, to_plain

log = logging.getLogger("robocal.viewer")

# scene roots (one per thing shown)
NOMINAL, CALIBRATED, MEASURED = "/nominal", "/calibrated", "/measured"
RESIDUALS_CALIBRATED, RESIDUALS_NOMINAL = "/residuals/calibrated", "/residuals/nominal"
SCALE = "/scale"

NOMINAL_OPACITY = 0.4
SELECT_TIMEOUT_S = 60.0
CACHED_RUNS = 8

T = TypeVar("T")
Ts = TypeVarTuple("Ts")


def reach_mm(view: RunView) -> float:
    """How far the arm reaches: the largest distance from the base origin to a measured TCP
    (to a nominal TCP at zero joints when the run has no validation poses)."""
    base = link_frames(view.nominal, home_joints(view.nominal))
    points = view.measured_mm if len(view.measured_mm) else base[-1:, :3, 3]
    return float(np.linalg.norm(points - base[0, :3, 3], axis=1).max())


def worst_pose(view: RunView) -> int | None:
    """The row of the validation pose with the largest calibrated error (None without poses)."""
    if not len(view.q):
        return None
    return int(np.argmax(np.linalg.norm(view.measured_mm - view.calibrated_mm, axis=1)))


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


def camera_for(view: RunView) -> tuple[np.ndarray, np.ndarray]:
    """(look-at, camera position) in m: the arm and its points from the front-right, above."""
    p = to_scene_m(link_frames(view.nominal, home_joints(view.nominal))[:, :3, 3])
    if len(view.measured_mm):
        p = np.vstack([p, to_scene_m(view.measured_mm)])
    center = 0.5 * (p.min(axis=0) + p.max(axis=0))
    size = max(float(np.ptp(p, axis=0).max()), 0.5)
    return center, center + size * np.array([0.55, -0.7, 0.4])


class ClientView:
    """One tab's view: its widgets, its scene nodes, its run, pose and exaggerations.

    Runs on the handle's worker thread (its GUI callbacks only queue work there)."""

    def __init__(self, handle: ViewerHandle, target: Target) -> None:
        self.handle = handle
        self.target = target
        self.gui_api = SafeGui(target.gui)      # all GUI text goes through text.py
        self.scene = ArmScene(target)
        self.run: RunView | None = None
        self.q = np.zeros(0)
        self.auto_exaggeration = 1.0
        self.auto_arm_exaggeration = 1.0
        self.exaggeration_overridden = False
        self._joint_key: tuple[tuple[JointType, ...], bytes] | None = None   # joint types and limits
        self._pending_lock = threading.Lock()
        self._joints_pending = False
        self.gui = self._build_gui()

    # --- public (any thread): queue on the worker -------------------------------------------
    @property
    def joints(self) -> np.ndarray:
        """The joint values both arms are drawn at (rad / mm)."""
        return self.q.copy()

    def set_joints(self, q: Sequence[float] | np.ndarray, *, timeout: float = SELECT_TIMEOUT_S) -> None:
        """Move both arms (and the sliders) to `q` (n_joints,) rad / mm, clipped to the limits."""
        self.handle.submit(self._set_joints, np.array(q, dtype=float)).result(timeout)

    # --- worker thread ------------------------------------------------------------------------
    def set_labels(self) -> None:
        labels = self.handle.labels
        with self.handle.syncing():
            self.gui.run.options = list(labels) or [NO_RUNS]
            current = self._label_of(self.run.run_id) if self.run else None
            self.gui.run.value = current or (next(iter(labels)) if labels else NO_RUNS)

    def _label_of(self, run_id: int) -> str | None:
        return next((lbl for lbl, rid in self.handle.labels.items() if rid == run_id), None)

    def show(self, view: RunView) -> None:
        """Show `view` in this tab at its worst pose, exaggerations automatic unless overridden."""
        robot = view.nominal
        key = (tuple(j.type for j in robot.joints), robot.joint_limits.tobytes())
        self.run = view
        reach = reach_mm(view)
        self.auto_exaggeration = auto_exaggeration(view.measured_mm - view.calibrated_mm, reach)
        self.auto_arm_exaggeration = auto_exaggeration(view.calibrated_mm - view.nominal_mm, reach)
        worst = worst_pose(view)
        with self.handle.syncing():
            self.gui.run.value = self._label_of(view.run_id) or self.gui.run.options[0]
            self.gui.pose.options = [FREE_JOINTS, *view.pose_ids]
            self.gui.pose.value = FREE_JOINTS if worst is None else view.pose_ids[worst]
            if key != self._joint_key:
                self._rebuild_joint_sliders(robot)
                self._joint_key = key
            self.q = home_joints(robot) if worst is None else view.q[worst].copy()
            self._write_sliders()
            if not self.exaggeration_overridden:
                self.gui.exaggeration.value = self.auto_exaggeration  # type: ignore[misc]  # viser's setter
            self.gui.arm_exaggeration.value = self.auto_arm_exaggeration  # type: ignore[misc]
            self.gui.info.content = view.summary()
            self._write_pose_info()
        with self.target.atomic():
            self._draw_arms()
            self._draw_measurements()

    def show_reporting(self, run_id: int, *, fresh: bool = False) -> None:
        """Show a run (`fresh`: re-read, as when chosen in this tab): failures go to its info panel (and the log)."""
        try:
            self.show(self.handle.load(run_id, fresh=fresh))
        except Exception as exc:  # noqa: BLE001 — shown in the info panel: the GUI stays usable
            log.warning("3D viewer: run %d could not be shown: %s", run_id, exc)
            with self.handle.syncing():
                self.gui.info.content = Markdown("Run #{} could not be shown: {}").format(run_id, exc)

    def _set_joints(self, q: np.ndarray) -> None:
        if self.run is None:
            raise NotFound("no run is shown: select a run before moving the joints")
        robot = self.run.nominal
        if q.shape != (robot.n_joints,) or not np.isfinite(q).all():
            raise ValueError(f"expected {robot.n_joints} finite joint values (rad / mm), got shape {q.shape}")
        self.q = np.clip(q, robot.joint_limits[:, 0], robot.joint_limits[:, 1])
        with self.handle.syncing():
            self._write_sliders()
            self.gui.pose.value = FREE_JOINTS
            self._write_pose_info()
        with self.target.atomic():
            self._draw_arms()

    def _joints_from_sliders(self) -> None:
        with self._pending_lock:
            self._joints_pending = False
        if self.run is None or len(self.gui.joints) != self.run.nominal.n_joints:
            return
        values = np.array([s.value for s in self.gui.joints], dtype=float)
        self.q = from_edge(values, [edge_unit(u) for u in self.run.nominal.joint_units])
        with self.handle.syncing():
            self.gui.pose.value = FREE_JOINTS
            self._write_pose_info()
        with self.target.atomic():
            self._draw_arms()

    def _go_to_pose(self, shown: str) -> None:
        view = self.run
        if view is None:
            return
        rows = [i for i, p in enumerate(view.pose_ids) if to_plain(p) == shown]
        if not rows:   # FREE_JOINTS, or a pose of a run no longer shown
            return
        self.q = view.q[rows[0]].copy()
        with self.handle.syncing():
            self._write_sliders()
            self._write_pose_info()
        with self.target.atomic():
            self._draw_arms()

    def _zero(self) -> None:
        if self.run is not None:
            self._set_joints(home_joints(self.run.nominal))

    def _exaggeration_typed(self) -> None:
        self.exaggeration_overridden = float(self.gui.exaggeration.value) != self.auto_exaggeration
        self._redraw_measurements()

    def _automatic(self) -> None:
        self.exaggeration_overridden = False
        with self.handle.syncing():
            self.gui.exaggeration.value = self.auto_exaggeration  # type: ignore[misc]  # viser's setter
        self._redraw_measurements()

    def _redraw_arms(self) -> None:
        if self.run is not None:
            with self.target.atomic():
                self._draw_arms()

    def _redraw_measurements(self) -> None:
        if self.run is not None:
            with self.target.atomic():
                self._draw_measurements()

    def apply_visibility(self) -> None:
        g = self.gui
        for root, box in ((NOMINAL, g.show_nominal), (CALIBRATED, g.show_calibrated), (MEASURED, g.show_measured),
                          (RESIDUALS_CALIBRATED, g.show_residuals_calibrated),
                          (RESIDUALS_NOMINAL, g.show_residuals_nominal), (SCALE, g.show_residuals_calibrated)):
            self.scene.set_visible(root, box.value)

    # --- drawing (worker thread) ------------------------------------------------------------
    def exaggeration(self) -> float:
        """The error exaggeration in use (the widget's value, at least 1)."""
        k = float(self.gui.exaggeration.value)
        return k if np.isfinite(k) and k >= 1.0 else 1.0

    def arm_exaggeration(self) -> float:
        k = float(self.gui.arm_exaggeration.value)
        return k if np.isfinite(k) and k >= 1.0 else 1.0

    def _draw_arms(self) -> None:
        view = self.run
        assert view is not None
        nominal = link_frames(view.nominal, self.q)
        calibrated = exaggerate_frames(nominal, link_frames(view.calibrated, self.q), self.arm_exaggeration())
        self.scene.show_arm(NOMINAL, nominal, NOMINAL_COLOR, radius_scale=1.15, opacity=NOMINAL_OPACITY)
        self.scene.show_arm(CALIBRATED, calibrated, CALIBRATED_COLOR)
        self.apply_visibility()

    def _draw_measurements(self) -> None:
        view = self.run
        assert view is not None
        k = self.exaggeration()
        measured, calibrated, nominal = view.measured_mm, view.calibrated_mm, view.nominal_mm
        e_cal, e_nom = measured - calibrated, measured - nominal
        size = np.linalg.norm(e_cal, axis=1)
        top = color_top_mm(size)
        self.scene.show_points(MEASURED, measured, MEASURED_COLOR)
        self.scene.show_residuals(RESIDUALS_CALIBRATED, calibrated, e_cal, k, error_colors(size, top))
        self.scene.show_residuals(RESIDUALS_NOMINAL, nominal, e_nom, k,
                                  error_colors(np.linalg.norm(e_nom, axis=1), top), px=1.5)
        median = float(np.median(size)) if len(size) else 0.0
        bar = nice_step(median) if median > 0 else top
        if len(measured):
            base = link_frames(view.nominal, self.q)[0, :3, 3]
            lo = measured.min(axis=0)
            start = np.array([lo[0], lo[1] - 150.0, base[2]])
            self.scene.show_scale_bar(SCALE, start, k * bar, f"{bar:g} mm error at ×{k:g} = {k * bar:g} mm")
        with self.handle.syncing():
            self.gui.scale.content = color_scale(top, median_mm=median, max_mm=float(size.max()) if len(size) else 0.0,
                                                 exaggeration=k, bar_mm=bar)
        self.apply_visibility()

    def _write_pose_info(self) -> None:
        view = self.run
        if view is None:
            return
        rows = [i for i, p in enumerate(view.pose_ids) if to_plain(p) == self.gui.pose.value]
        if not rows:
            self.gui.pose_info.content = Markdown("joints from the sliders")
            return
        i = rows[0]
        e_cal = float(np.linalg.norm(view.measured_mm[i] - view.calibrated_mm[i]))
        e_nom = float(np.linalg.norm(view.measured_mm[i] - view.nominal_mm[i]))
        worst = Markdown(" (the largest)" if i == worst_pose(view) else "")
        self.gui.pose_info.content = Markdown(
            "at this pose: |error| {:.3f} mm calibrated{} · {:.3f} mm nominal").format(e_cal, worst, e_nom)

    # --- GUI ----------------------------------------------------------------------------------
    def _build_gui(self) -> ViewerGui:
        g = build_gui(self.gui_api)
        run, pose, h = g.run, g.pose, self.handle

        def run_chosen(_event: Any) -> None:
            if h.is_syncing():
                return
            run_id = h.labels.get(run.value)
            if run_id is not None and (self.run is None or self.run.run_id != run_id):
                h.submit(lambda: self.show_reporting(run_id, fresh=True))

        def later(fn: Callable[[], object]) -> Callable[[Any], None]:
            return lambda _e: None if h.is_syncing() else h.queue(fn)

        run.on_update(run_chosen)
        g.refresh.on_click(lambda _e: h.queue(h.reread_runs))
        g.exaggeration.on_update(later(self._exaggeration_typed))
        g.auto.on_click(lambda _e: h.queue(self._automatic))
        g.arm_exaggeration.on_update(later(self._redraw_arms))
        for box in (g.show_nominal, g.show_calibrated, g.show_measured, g.show_residuals_calibrated,
                    g.show_residuals_nominal):
            box.on_update(later(self.apply_visibility))
        pose.on_update(lambda _e: None if h.is_syncing() else h.queue(self._go_to_pose, pose.value))
        g.zero.on_click(lambda _e: h.queue(self._zero))
        return g

    def _rebuild_joint_sliders(self, robot: Robot) -> None:
        for s in self.gui.joints:
            s.remove()
        self.gui.joints = []
        home = home_joints(robot)
        with self.gui.joints_folder:
            for i, (unit, (lo, hi), q0) in enumerate(zip(robot.joint_units, robot.joint_limits, home, strict=True)):
                slider = self.gui_api.add_slider(
                    f"J{i + 1} ({edge_unit(unit)})", min=to_edge(float(lo), unit), max=to_edge(float(hi), unit),
                    step=0.1, initial_value=to_edge(float(q0), unit))
                slider.on_update(self._on_joint_slider)
                self.gui.joints.append(slider)

    def _on_joint_slider(self, _event: Any) -> None:
        if self.handle.is_syncing():
            return
        with self._pending_lock:     # a drag sends many events: one redraw per batch
            if self._joints_pending:
                return
            self._joints_pending = True
        self.handle.queue(self._joints_from_sliders)

    def _write_sliders(self) -> None:
        assert self.run is not None
        values = to_edge(self.q, self.run.nominal.joint_units)
        for slider, v in zip(self.gui.joints, values, strict=False):  # after a failed rebuild: those there are
            slider.value = float(v)  # type: ignore[misc]  # viser's `value` has a setter that mypy does not see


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
