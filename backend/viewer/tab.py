"""One browser tab's 3D view (`ClientView`): its widgets, its scene nodes, its run, pose and
exaggerations — and the figures of a run it places the scene by (`reach_mm`, `worst_pose`,
`camera_for`). `server.ViewerHandle` makes one per connected tab and runs its work on the
viewer's worker thread; see server.py for the threads and what a tab shows.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from robocal.kinematics import link_frames
from robocal.robot import JointType, Robot
from robocal.units import edge_unit, from_edge, to_edge

from ..errors import NotFound
from .gui import FREE_JOINTS, NO_RUNS, ViewerGui, build_gui, color_scale, home_joints
from .runs import RunView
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

if TYPE_CHECKING:
    from .server import ViewerHandle

log = logging.getLogger("robocal.viewer")

# scene roots (one per thing shown)
NOMINAL, CALIBRATED, MEASURED = "/nominal", "/calibrated", "/measured"
RESIDUALS_CALIBRATED, RESIDUALS_NOMINAL = "/residuals/calibrated", "/residuals/nominal"
SCALE = "/scale"

NOMINAL_OPACITY = 0.4
SELECT_TIMEOUT_S = 60.0
CACHED_RUNS = 8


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
