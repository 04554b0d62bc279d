"""The 3D viewer: `ViewerHandle`, one identification run at a time on a running viser server.

`backend.viewer.start.start_viewer(settings=, factory=)` binds viser on `settings.host` /
`settings.viewer_port` (viser silently takes the next free port when that one is busy: the
real one is read back with `get_port()`) and returns a handle — or None, logged, when viser
cannot start (the app runs on without its 3D view). The widgets are `gui.py`'s, what a run
shows is read by `runs.py`, the scene primitives are `scene.py`'s.

What a browser sees (state shared by every tab — viser's default):
  run selector (finished runs, refreshed from the database on every connection and on
  "Refresh"), the nominal arm (grey-blue) and the calibrated arm (orange) at the joint
  sliders' values (degrees; mm for prismatic joints; one set of sliders moves both arms),
  the validation poses' measured TCP positions (green) and error vectors from each model's
  prediction toward the measurement (measured − calibrated orange, measured − nominal
  grey-blue), scaled by the "Error ×" slider, with toggles for each layer. The two arms
  differ by millimetres: "Arm difference ×" (default 1, true) draws the calibrated arm k
  times as far from the nominal one.

Choosing the run from outside: viser's client parses only its own URL parameters (camera,
`websocket`, `darkMode`…), not `?run=ID`, and it strips the query string from its websocket
address, so the server never sees a page's query. The API therefore selects the run on the
server (`select_run`) and hands out the plain address (`url_for`); as the scene is shared,
the selection shows in every open tab — the last selection wins.

Threads: every database read and scene update runs on the viewer's own worker thread
(one, so updates never interleave); GUI callbacks, which viser calls on its own threads,
only queue work there. Nothing here runs on the FastAPI event loop.

Safety: names and messages from the database reach the GUI only through `text.SafeGui`
(shown as text, never as HTML or markdown); viser's HTTP and websocket handshake goes
through `guard.ViewerGuard` (Host allow-list, same-site websocket, the API token off loopback).
"""

from __future__ import annotations

import ipaddress
import logging
import threading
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
from .gui import FREE_JOINTS, NO_RUNS, Syncing, ViewerGui, build_gui, home_joints
from .runs import RunView, finished_run_labels, load_run_view
from .scene import CALIBRATED_COLOR, MEASURED_COLOR, NOMINAL_COLOR, ArmScene, exaggerate_frames, to_scene_m
from .text import Markdown, SafeGui, to_plain

log = logging.getLogger("robocal.viewer")

# scene roots (one per thing shown)
NOMINAL, CALIBRATED, MEASURED = "/nominal", "/calibrated", "/measured"
RESIDUALS_CALIBRATED, RESIDUALS_NOMINAL = "/residuals/calibrated", "/residuals/nominal"

SELECT_TIMEOUT_S = 60.0

T = TypeVar("T")
Ts = TypeVarTuple("Ts")


class ViewerHandle:
    """A running viewer: select a run, move the joints, hand out the address, stop."""

    def __init__(self, server: viser.ViserServer, *, factory: sessionmaker[Session], settings: Settings,
                 token_required: bool = False) -> None:
        self.server = server
        self.token_required = token_required   # the page asks for the API token (see guard.py)
        self._gui_api = SafeGui(server.gui)      # all GUI text goes through text.py
        self._factory = factory
        self._settings = settings
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="robocal-viewer")
        self._local = threading.local()    # .syncing: our own GUI writes, not a user's
        self._pending_lock = threading.Lock()
        self._joints_pending = False
        self._stopped = False
        self._labels: dict[str, int] = {}
        self._run: RunView | None = None
        self._q = np.zeros(0)
        self._joint_key: tuple[tuple[JointType, ...], bytes] | None = None   # joint types and limits
        self.scene = ArmScene(server)
        self.gui = self._build_gui()
        server.on_client_connect(lambda _client: self._queue(self._refresh_runs))
        self._submit(self._refresh_runs)   # and show the newest finished run, if any

    # --- public API (any thread) ------------------------------------------------------------
    @property
    def port(self) -> int:
        """The port viser actually bound (not necessarily `settings.viewer_port`)."""
        return int(self.server.get_port())

    @property
    def run(self) -> RunView | None:
        """The run shown, or None."""
        return self._run

    @property
    def joints(self) -> np.ndarray:
        """The joint values both arms are drawn at (rad / mm)."""
        return self._q.copy()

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
        """Show run `run_id` (both arms at the current joints, its validation points and
        errors). `wait=False` returns the Future. Raises NotFound / Conflict."""
        fut = self._submit(self._select, int(run_id))
        return fut.result(timeout) if wait else fut

    def set_joints(self, q: Sequence[float] | np.ndarray, *, wait: bool = True,
                   timeout: float = SELECT_TIMEOUT_S) -> None:
        """Move both arms (and the sliders) to `q` (n_joints,) rad / mm, clipped to the limits."""
        fut = self._submit(self._set_joints, np.array(q, dtype=float))
        if wait:
            fut.result(timeout)

    def refresh_runs(self, *, timeout: float = SELECT_TIMEOUT_S) -> dict[str, int]:
        """Re-read the finished runs into the selector; returns label -> run id."""
        return self._submit(self._refresh_runs).result(timeout)

    def wait_idle(self, timeout: float = SELECT_TIMEOUT_S) -> None:
        """Block until the work queued so far (GUI events included) is done."""
        self._submit(lambda: None).result(timeout)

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
    def _submit(self, fn: Callable[[*Ts], T], *args: *Ts) -> Future[T]:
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

    def _queue(self, fn: Callable[[*Ts], object], *args: *Ts) -> None:
        """`_submit` for a GUI callback, which has no use for the Future (failures are logged)."""
        self._submit(fn, *args)

    def _sync(self) -> Syncing:
        return Syncing(self._local)

    def _refresh_runs(self) -> dict[str, int]:
        with self._factory() as session:
            labels = finished_run_labels(session)
        self._labels = labels
        with self._sync():
            self.gui.run.options = list(labels) or [NO_RUNS]
            current = self._label_of(self._run.run_id) if self._run else None
            self.gui.run.value = current or (next(iter(labels)) if labels else NO_RUNS)
        if self._run is None and labels:
            self._select_reporting(next(iter(labels.values())))
        return dict(labels)

    def _label_of(self, run_id: int) -> str | None:
        return next((lbl for lbl, rid in self._labels.items() if rid == run_id), None)

    def _select(self, run_id: int) -> RunView:
        with self._factory() as session:
            view = load_run_view(session, run_id)
            self._labels = finished_run_labels(session)
        robot = view.nominal
        key = (tuple(j.type for j in robot.joints), robot.joint_limits.tobytes())
        self._run = view
        with self._sync():
            self.gui.run.options = list(self._labels) or [NO_RUNS]
            self.gui.run.value = self._label_of(run_id) or self.gui.run.options[0]
            self.gui.pose.options = [FREE_JOINTS, *view.pose_ids]
            self.gui.pose.value = FREE_JOINTS
            if key != self._joint_key:
                self._rebuild_joint_sliders(robot)
                self._joint_key = key
                self._q = home_joints(robot)
            self._q = np.clip(self._q, robot.joint_limits[:, 0], robot.joint_limits[:, 1])
            self._write_sliders()
            self.gui.info.content = view.summary()
        with self.server.atomic():
            self._draw_arms()
            self._draw_measurements()
        self._aim_camera()
        log.info("3D viewer: showing run %d (%s, %s)", view.run_id, view.scheme, robot.name)
        return view

    def _set_joints(self, q: np.ndarray) -> None:
        if self._run is None:
            raise NotFound("no run is shown: select a run before moving the joints")
        robot = self._run.nominal
        if q.shape != (robot.n_joints,) or not np.isfinite(q).all():
            raise ValueError(f"expected {robot.n_joints} finite joint values (rad / mm), got shape {q.shape}")
        self._q = np.clip(q, robot.joint_limits[:, 0], robot.joint_limits[:, 1])
        with self._sync():
            self._write_sliders()
            self.gui.pose.value = FREE_JOINTS
        with self.server.atomic():
            self._draw_arms()

    def _joints_from_sliders(self) -> None:
        with self._pending_lock:
            self._joints_pending = False
        if self._run is None or len(self.gui.joints) != self._run.nominal.n_joints:
            return
        values = np.array([s.value for s in self.gui.joints], dtype=float)
        self._q = from_edge(values, [edge_unit(u) for u in self._run.nominal.joint_units])
        with self._sync():
            self.gui.pose.value = FREE_JOINTS
        with self.server.atomic():
            self._draw_arms()

    def _go_to_pose(self, shown: str) -> None:
        view = self._run
        if view is None:
            return
        rows = [i for i, p in enumerate(view.pose_ids) if to_plain(p) == shown]
        if not rows:   # FREE_JOINTS, or a pose of a run no longer shown
            return
        self._q = view.q[rows[0]].copy()
        with self._sync():
            self._write_sliders()
        with self.server.atomic():
            self._draw_arms()

    def _zero(self) -> None:
        if self._run is not None:
            self._set_joints(home_joints(self._run.nominal))

    def _redraw_arms(self) -> None:
        if self._run is not None:
            with self.server.atomic():
                self._draw_arms()

    def _redraw_measurements(self) -> None:
        if self._run is not None:
            self._draw_measurements()

    def _apply_visibility(self) -> None:
        g = self.gui
        for root, box in ((NOMINAL, g.show_nominal), (CALIBRATED, g.show_calibrated), (MEASURED, g.show_measured),
                          (RESIDUALS_CALIBRATED, g.show_residuals_calibrated),
                          (RESIDUALS_NOMINAL, g.show_residuals_nominal)):
            self.scene.set_visible(root, box.value)

    # --- drawing (worker thread) ------------------------------------------------------------
    def _draw_arms(self) -> None:
        view = self._run
        assert view is not None
        nominal = link_frames(view.nominal, self._q)
        calibrated = exaggerate_frames(nominal, link_frames(view.calibrated, self._q),
                                       float(self.gui.arm_exaggeration.value))
        # the arms differ by millimetres: the calibrated one (the result) is drawn thicker, on top
        self.scene.show_arm(NOMINAL, nominal, NOMINAL_COLOR, thickness_m=0.008)
        self.scene.show_arm(CALIBRATED, calibrated, CALIBRATED_COLOR, thickness_m=0.014)
        self._apply_visibility()

    def _draw_measurements(self) -> None:
        view = self._run
        assert view is not None
        k = float(self.gui.exaggeration.value)
        measured = view.measured_mm
        with self.server.atomic():
            self.scene.show_points(MEASURED, measured, MEASURED_COLOR)
            calibrated, nominal = view.calibrated_mm, view.nominal_mm
            self.scene.show_residuals(RESIDUALS_CALIBRATED, calibrated, measured - calibrated, k, CALIBRATED_COLOR)
            self.scene.show_residuals(RESIDUALS_NOMINAL, nominal, measured - nominal, k, NOMINAL_COLOR)
            self._apply_visibility()

    def _aim_camera(self) -> None:
        """New tabs (and "reset view") look at the arm from the front-right, above."""
        view = self._run
        assert view is not None
        p = to_scene_m(link_frames(view.nominal, self._q)[:, :3, 3])
        if len(view.measured_mm):
            p = np.vstack([p, to_scene_m(view.measured_mm)])
        center = 0.5 * (p.min(axis=0) + p.max(axis=0))
        size = max(float(np.ptp(p, axis=0).max()), 0.5)
        self.server.initial_camera.look_at = center
        self.server.initial_camera.position = center + size * np.array([0.8, -0.8, 0.5])

    # --- GUI ----------------------------------------------------------------------------------
    def _build_gui(self) -> ViewerGui:
        g = build_gui(self._gui_api, self.server)
        run, pose = g.run, g.pose

        def run_chosen(_event: Any) -> None:
            if self._syncing():
                return
            run_id = self._labels.get(run.value)
            if run_id is not None and (self._run is None or self._run.run_id != run_id):
                self._submit(self._select_reporting, run_id)

        run.on_update(run_chosen)
        g.refresh.on_click(lambda _e: self._queue(self._refresh_runs))
        g.exaggeration.on_update(lambda _e: None if self._syncing() else self._queue(self._redraw_measurements))
        g.arm_exaggeration.on_update(lambda _e: None if self._syncing() else self._queue(self._redraw_arms))
        for box in (g.show_nominal, g.show_calibrated, g.show_measured, g.show_residuals_calibrated,
                    g.show_residuals_nominal):
            box.on_update(lambda _e: None if self._syncing() else self._queue(self._apply_visibility))
        pose.on_update(lambda _e: None if self._syncing() else self._queue(self._go_to_pose, pose.value))
        g.zero.on_click(lambda _e: self._queue(self._zero))
        return g

    def _select_reporting(self, run_id: int) -> None:
        """A selection from the GUI: failures go to the info panel (and the log)."""
        try:
            self._select(run_id)
        except Exception as exc:  # noqa: BLE001 — shown in the info panel: the GUI stays usable
            log.warning("3D viewer: run %d could not be shown: %s", run_id, exc)
            with self._sync():
                self.gui.info.content = Markdown("Run #{} could not be shown: {}").format(run_id, exc)

    def _rebuild_joint_sliders(self, robot: Robot) -> None:
        for s in self.gui.joints:
            s.remove()
        self.gui.joints = []
        home = home_joints(robot)
        with self.gui.joints_folder:
            for i, (unit, (lo, hi), q0) in enumerate(zip(robot.joint_units, robot.joint_limits, home, strict=True)):
                slider = self._gui_api.add_slider(
                    f"J{i + 1} ({edge_unit(unit)})", min=to_edge(float(lo), unit), max=to_edge(float(hi), unit),
                    step=0.1, initial_value=to_edge(float(q0), unit))
                slider.on_update(self._on_joint_slider)
                self.gui.joints.append(slider)

    def _on_joint_slider(self, _event: Any) -> None:
        if self._syncing():
            return
        with self._pending_lock:     # a drag sends many events: one redraw per batch
            if self._joints_pending:
                return
            self._joints_pending = True
        self._submit(self._joints_from_sliders)

    def _write_sliders(self) -> None:
        assert self._run is not None
        values = to_edge(self._q, self._run.nominal.joint_units)
        for slider, v in zip(self.gui.joints, values, strict=False):  # after a failed rebuild: those there are
            slider.value = float(v)  # type: ignore[misc]  # viser's `value` has a setter that mypy does not see

    def _syncing(self) -> bool:
        return bool(getattr(self._local, "syncing", False))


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
