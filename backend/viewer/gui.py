"""The 3D viewer's GUI: the widgets (shared by every tab) and the helpers the handle uses
to write its own values into them without taking them for a user's."""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

import numpy as np
import viser

from robocal.robot import Robot

from .scene import CALIBRATED_COLOR, MEASURED_COLOR, NOMINAL_COLOR
from .text import Dropdown, Markdown, MarkdownPanel, SafeGui

NO_RUNS = "(no finished run yet)"
FREE_JOINTS = "(sliders)"
DEFAULT_EXAGGERATION = 100.0

LEGEND = Markdown(f"""\
<span style="color:rgb{NOMINAL_COLOR}">■</span> nominal model ·
<span style="color:rgb{CALIBRATED_COLOR}">■</span> calibrated model ·
<span style="color:rgb{MEASURED_COLOR}">●</span> measured TCP (validation poses)

Error lines start at each model's predicted TCP and point toward the measurement,
× the exaggeration (orange: measured − calibrated, grey-blue: measured − nominal).
Lengths in the scene are metres. The arms are true to their models (they differ by
millimetres) unless "Arm difference ×" moves the calibrated one k times as far from the nominal.
""")


@dataclass
class ViewerGui:
    """The viser GUI handles (shared by every tab)."""

    run: Dropdown
    refresh: viser.GuiButtonHandle
    info: MarkdownPanel
    exaggeration: viser.GuiSliderHandle[float]
    arm_exaggeration: viser.GuiSliderHandle[float]
    show_nominal: viser.GuiCheckboxHandle
    show_calibrated: viser.GuiCheckboxHandle
    show_measured: viser.GuiCheckboxHandle
    show_residuals_calibrated: viser.GuiCheckboxHandle
    show_residuals_nominal: viser.GuiCheckboxHandle
    pose: Dropdown
    zero: viser.GuiButtonHandle
    joints_folder: viser.GuiFolderHandle
    joints: list[viser.GuiSliderHandle[float]] = field(default_factory=list)


def build_gui(gui: SafeGui, server: viser.ViserServer) -> ViewerGui:
    """Add the viewer's widgets (the handle wires their callbacks)."""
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
    server.scene.add_grid("/grid", width=4.0, height=4.0, cell_size=0.1, section_size=0.5)

    g = ViewerGui(run=run, refresh=refresh, info=info, exaggeration=exaggeration,
                  arm_exaggeration=arm_exaggeration, show_nominal=show_nominal,
                  show_calibrated=show_calibrated, show_measured=show_measured,
                  show_residuals_calibrated=show_res_cal, show_residuals_nominal=show_res_nom,
                  pose=pose, zero=zero, joints_folder=joints_folder)
    return g


class Syncing:
    """While active on this thread, GUI callbacks ignore the values we write ourselves
    (viser calls `on_update` synchronously when Python assigns `.value`)."""

    def __init__(self, local: threading.local) -> None:
        self._local = local

    def __enter__(self) -> None:
        self._before = getattr(self._local, "syncing", False)
        self._local.syncing = True

    def __exit__(self, *_exc: object) -> None:
        self._local.syncing = self._before


def home_joints(robot: Robot) -> np.ndarray:
    """Zero joints, moved into the limits where zero lies outside them."""
    lo, hi = robot.joint_limits[:, 0], robot.joint_limits[:, 1]
    return np.where((lo <= 0) & (hi >= 0), 0.0, 0.5 * (lo + hi))
