"""The 3D viewer: a viser server started with the workbench, one identification run at a time.

`start_viewer(settings=, factory=)` binds viser on `settings.host` / `settings.viewer_port`
(viser silently takes the next free port when that one is busy: the real one is read back
with `get_port()`), builds the GUI and returns a `ViewerHandle` — or None, logged, when
viser cannot start (the app runs on without its 3D view).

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
import math
import socket
import threading
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np
import viser
from sqlalchemy.orm import Session, sessionmaker

from robocal.kinematics import link_frames, tcp_position
from robocal.robot import Robot
from robocal.units import edge_unit, from_edge, to_edge

from ..core.config import Settings
from ..errors import Conflict, NotFound
from ..models import JobStatus
from ..services.campaigns import load_measurements
from ..services.robots import load_robot_model
from ..services.runs import finished_result, list_runs
from .guard import ViewerGuard, start_guarded_viser
from .scene import CALIBRATED_COLOR, MEASURED_COLOR, NOMINAL_COLOR, ArmScene, exaggerate_frames, to_scene_m
from .text import Markdown, SafeGui, to_plain

log = logging.getLogger("robocal.viewer")

# scene roots (one per thing shown)
NOMINAL, CALIBRATED, MEASURED = "/nominal", "/calibrated", "/measured"
RESIDUALS_CALIBRATED, RESIDUALS_NOMINAL = "/residuals/calibrated", "/residuals/nominal"

NO_RUNS = "(no finished run yet)"
FREE_JOINTS = "(sliders)"
START_TIMEOUT_S = 15.0
SELECT_TIMEOUT_S = 60.0
DEFAULT_EXAGGERATION = 100.0

LEGEND = Markdown("""\
<span style="color:rgb{n}">■</span> nominal model ·
<span style="color:rgb{c}">■</span> calibrated model ·
<span style="color:rgb{m}">●</span> measured TCP (validation poses)

Error lines start at each model's predicted TCP and point toward the measurement,
× the exaggeration (orange: measured − calibrated, grey-blue: measured − nominal).
Lengths in the scene are metres. The arms are true to their models (they differ by
millimetres) unless "Arm difference ×" moves the calibrated one k times as far from the nominal.
""".format(n=NOMINAL_COLOR, c=CALIBRATED_COLOR, m=MEASURED_COLOR))


# --- what a run shows (read through the services) -------------------------------------------
@dataclass(frozen=True, eq=False)
class RunView:
    """One finished run, ready to draw: robots and the validation poses (rad / mm)."""

    run_id: int
    scheme: str
    nominal: Robot
    calibrated: Robot
    pose_ids: tuple[str, ...]
    q: np.ndarray              # (N, n_joints) rad / mm
    measured_mm: np.ndarray    # (N, 3) measured TCP positions
    rms_before_mm: float | None = None
    rms_after_mm: float | None = None
    missing_pose_ids: tuple[str, ...] = ()

    @property
    def nominal_mm(self) -> np.ndarray:
        """(N, 3) TCP positions the nominal model predicts at the validation poses."""
        return tcp_position(self.nominal, self.q) if len(self.q) else np.zeros((0, 3))

    @property
    def calibrated_mm(self) -> np.ndarray:
        """(N, 3) TCP positions the calibrated model predicts at the validation poses."""
        return tcp_position(self.calibrated, self.q) if len(self.q) else np.zeros((0, 3))

    def summary(self) -> Markdown:
        rms = Markdown("")
        if self.rms_before_mm is not None and self.rms_after_mm is not None:
            rms = Markdown(" · RMS {:.3f} → {:.3f} mm").format(self.rms_before_mm, self.rms_after_mm)
        missing = Markdown(" ({} no longer stored)" if self.missing_pose_ids else "").format(len(self.missing_pose_ids))
        return Markdown("**Run #{}** · {} · {}  \nvalidation: {} poses{}{}").format(
            self.run_id, self.scheme, self.nominal.name, len(self.pose_ids), missing, rms)


def load_run_view(session: Session, run_id: int) -> RunView:
    """The run's nominal and calibrated robots and its validation poses.

    Raises:
        NotFound: unknown run. Conflict: the run has no result (not succeeded).
    """
    run, result = finished_result(session, run_id=run_id)
    nominal = load_robot_model(session, run.robot_id)
    validation = result.validation
    wanted = list(validation.pose_ids) if validation is not None else []
    # the validation poses: the validation campaign's, or the held-out part of the split
    data = load_measurements(session, run.validation_campaign_id or run.campaign_id)
    index = {str(pid): i for i, pid in enumerate(data.ids)}
    found = [p for p in wanted if p in index]
    rows = np.array([index[p] for p in found], dtype=int)
    return RunView(run_id=run.id, scheme=run.scheme, nominal=nominal, calibrated=result.calibrated_robot(),
                   pose_ids=tuple(found), q=data.q[rows].reshape(len(rows), nominal.n_joints),
                   measured_mm=data.position[rows].reshape(len(rows), 3),
                   rms_before_mm=None if validation is None else _finite(validation.before.position.rms),
                   rms_after_mm=None if validation is None else _finite(validation.after.position.rms),
                   missing_pose_ids=tuple(p for p in wanted if p not in index))


def finished_run_labels(session: Session) -> dict[str, int]:
    """Dropdown label (as the selector shows it) -> run id of every succeeded run, newest first."""
    out: dict[str, int] = {}
    for run in reversed(list_runs(session)):
        if run.job is None or run.job.status is not JobStatus.SUCCEEDED or run.result is None:
            continue
        rms = _finite(((run.result.get("validation") or {}).get("after") or {}).get("rms"))
        tail = "" if rms is None else f" · {rms:.3f} mm"
        out[to_plain(f"#{run.id} {run.scheme} · {run.result.get('robot', run.robot_id)}{tail}")] = run.id
    return out


def _finite(x: Any) -> float | None:
    return float(x) if isinstance(x, (int, float)) and math.isfinite(x) else None


# --- GUI -----------------------------------------------------------------------------------
@dataclass
class ViewerGui:
    """The viser GUI handles (shared by every tab)."""

    run: Any
    refresh: Any
    info: Any
    exaggeration: Any
    arm_exaggeration: Any
    show_nominal: Any
    show_calibrated: Any
    show_measured: Any
    show_residuals_calibrated: Any
    show_residuals_nominal: Any
    pose: Any
    zero: Any
    joints_folder: Any
    joints: list[Any] = field(default_factory=list)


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
        self._joint_key: tuple | None = None
        self.scene = ArmScene(server)
        self.gui = self._build_gui()
        server.on_client_connect(lambda _client: self._submit(self._refresh_runs))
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
        return f"http://{_url_host(host or self._settings.host)}:{self.port}/"

    def select_run(self, run_id: int, *, wait: bool = True, timeout: float = SELECT_TIMEOUT_S
                   ) -> RunView | Future:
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
        except Exception:  # noqa: BLE001 — shutting down: log, never raise
            log.exception("stopping the 3D viewer failed")

    # --- worker thread ------------------------------------------------------------------------
    def _submit(self, fn: Callable[..., Any], *args: Any) -> Future:
        """Queue `fn(*args)` on the viewer's worker thread (GUI callbacks and API calls alike)."""
        def run() -> Any:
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
        fut: Future = Future()
        fut.set_exception(RuntimeError("the 3D viewer is stopped"))
        return fut

    def _sync(self) -> "_Syncing":
        return _Syncing(self._local)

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
                self._q = _home(robot)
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
        rows = [i for i, p in enumerate(view.pose_ids) if to_plain(p) == shown] if view is not None else []
        if not rows:   # FREE_JOINTS, or a pose of a run no longer shown
            return
        self._q = view.q[rows[0]].copy()
        with self._sync():
            self._write_sliders()
        with self.server.atomic():
            self._draw_arms()

    def _zero(self) -> None:
        if self._run is not None:
            self._set_joints(_home(self._run.nominal))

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
        gui = self._gui_api
        gui.configure_theme(control_width="medium", show_share_button=False)  # no internet on a cell PC
        gui.add_markdown(Markdown("**robocal** · nominal vs calibrated arm"))
        run = gui.add_dropdown("Run", [NO_RUNS], hint="finished identification runs, newest first")
        refresh = gui.add_button("Refresh runs", hint="re-read the finished runs from the database")
        info = gui.add_markdown("No run selected.")
        with gui.add_folder("Display"):
            exaggeration = gui.add_slider("Error ×", min=1.0, max=1000.0, step=1.0,
                                          initial_value=DEFAULT_EXAGGERATION,
                                          hint="error vectors are drawn this many times longer")
            arm_exaggeration = gui.add_slider(
                "Arm difference ×", min=1.0, max=1000.0, step=1.0, initial_value=1.0,
                hint="1: both arms true to their models; k: the calibrated arm drawn k times as far from the nominal")
            show_nominal = gui.add_checkbox("Nominal arm", True)
            show_calibrated = gui.add_checkbox("Calibrated arm", True)
            show_measured = gui.add_checkbox("Measured points", True)
            show_res_cal = gui.add_checkbox("Errors: measured − calibrated", True)
            show_res_nom = gui.add_checkbox("Errors: measured − nominal", True)
        joints_folder = gui.add_folder("Joints")
        with joints_folder:
            pose = gui.add_dropdown("Pose", [FREE_JOINTS], hint="put both arms at a validation pose")
            zero = gui.add_button("Zero joints")
        gui.add_markdown(LEGEND)
        self.server.scene.add_grid("/grid", width=4.0, height=4.0, cell_size=0.1, section_size=0.5)

        g = ViewerGui(run=run, refresh=refresh, info=info, exaggeration=exaggeration,
                      arm_exaggeration=arm_exaggeration, show_nominal=show_nominal,
                      show_calibrated=show_calibrated, show_measured=show_measured,
                      show_residuals_calibrated=show_res_cal, show_residuals_nominal=show_res_nom,
                      pose=pose, zero=zero, joints_folder=joints_folder)

        @run.on_update
        def _(_event: Any) -> None:
            if self._syncing():
                return
            run_id = self._labels.get(run.value)
            if run_id is not None and (self._run is None or self._run.run_id != run_id):
                self._submit(self._select_reporting, run_id)

        refresh.on_click(lambda _e: self._submit(self._refresh_runs))
        exaggeration.on_update(lambda _e: None if self._syncing() else self._submit(self._redraw_measurements))
        arm_exaggeration.on_update(lambda _e: None if self._syncing() else self._submit(self._redraw_arms))
        for box in (show_nominal, show_calibrated, show_measured, show_res_cal, show_res_nom):
            box.on_update(lambda _e: None if self._syncing() else self._submit(self._apply_visibility))
        pose.on_update(lambda _e: None if self._syncing() else self._submit(self._go_to_pose, pose.value))
        zero.on_click(lambda _e: self._submit(self._zero))
        return g

    def _select_reporting(self, run_id: int) -> None:
        """A selection from the GUI: failures go to the info panel (and the log)."""
        try:
            self._select(run_id)
        except Exception as exc:  # noqa: BLE001
            log.warning("3D viewer: run %d could not be shown: %s", run_id, exc)
            with self._sync():
                self.gui.info.content = Markdown("Run #{} could not be shown: {}").format(run_id, exc)

    def _rebuild_joint_sliders(self, robot: Robot) -> None:
        for s in self.gui.joints:
            s.remove()
        self.gui.joints = []
        home = _home(robot)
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
        for slider, v in zip(self.gui.joints, values):
            slider.value = float(v)

    def _syncing(self) -> bool:
        return bool(getattr(self._local, "syncing", False))


class _Syncing:
    """While active on this thread, GUI callbacks ignore the values we write ourselves
    (viser calls `on_update` synchronously when Python assigns `.value`)."""

    def __init__(self, local: threading.local) -> None:
        self._local = local

    def __enter__(self) -> None:
        self._before = getattr(self._local, "syncing", False)
        self._local.syncing = True

    def __exit__(self, *_exc: object) -> None:
        self._local.syncing = self._before


def _home(robot: Robot) -> np.ndarray:
    """Zero joints, moved into the limits where zero lies outside them."""
    lo, hi = robot.joint_limits[:, 0], robot.joint_limits[:, 1]
    return np.where((lo <= 0) & (hi >= 0), 0.0, 0.5 * (lo + hi))


def _url_host(host: str) -> str:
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


# --- start ---------------------------------------------------------------------------------
def _can_bind(host: str) -> OSError | None:
    """None when `host` is an address of this machine (checked on an ephemeral port)."""
    try:
        infos = socket.getaddrinfo(host or None, 0, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
        family, kind, proto, _, addr = infos[0]
        with socket.socket(family, kind, proto) as sock:
            sock.bind(addr)
    except OSError as exc:
        return exc
    return None


def _start_viser(host: str, port: int, timeout: float, guard: ViewerGuard) -> viser.ViserServer:
    """`viser.ViserServer(host, port)` behind `guard`, in a helper thread: viser's start waits
    forever when its port search fails without an OSError, so give up after `timeout` seconds."""
    box: dict[str, Any] = {}

    def start() -> None:
        try:
            box["server"] = start_guarded_viser(guard, host=host, port=port, label="robocal 3D view",
                                                lock_timeout=timeout)
        except BaseException as exc:  # noqa: BLE001 — reported to the caller
            box["error"] = exc

    thread = threading.Thread(target=start, name="robocal-viewer-start", daemon=True)
    thread.start()
    thread.join(timeout)
    if "error" in box:
        raise box["error"]
    if "server" not in box:
        raise TimeoutError(f"viser did not start on {host}:{port} within {timeout:.0f} s")
    return box["server"]


def start_viewer(*, settings: Settings, factory: sessionmaker[Session], start_timeout: float = START_TIMEOUT_S,
                 guard: ViewerGuard | None = None) -> ViewerHandle | None:
    """Start the 3D viewer on `settings.host` / `settings.viewer_port` (next free port if
    taken), behind `guard` (default `ViewerGuard.from_settings(settings)`). Returns None,
    logged, when it cannot start: the app runs without it."""
    guard = guard or ViewerGuard.from_settings(settings)
    host, port = settings.host, settings.viewer_port
    problem = _can_bind(host)
    if problem is not None:
        log.error("3D viewer not started: cannot bind %s (%s); the app runs without it", host, problem)
        return None
    try:
        server = _start_viser(host, port, start_timeout, guard)
    except Exception as exc:  # noqa: BLE001
        log.error("3D viewer not started on %s:%s (%s); the app runs without it", host, port, exc)
        return None
    try:
        handle = ViewerHandle(server, factory=factory, settings=settings, token_required=guard.token is not None)
    except Exception:
        log.exception("3D viewer not started: building its GUI failed; the app runs without it")
        server.stop()
        return None
    if port and handle.port != port:
        log.warning("3D viewer: port %d is taken, viser took %d instead", port, handle.port)
    log.info("3D viewer at http://%s:%d/%s", _url_host(host), handle.port,
             " (asks for the API token: ?token=…)" if handle.token_required else "")
    return handle
