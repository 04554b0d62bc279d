"""The 3D viewer's GUI: one set of widgets per browser tab (viser's `client.gui`), the legend
with the error colour scale, and the helper the views use to write their own values into
the widgets without taking them for a user's."""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

import numpy as np
import viser

from robocal.robot import Robot

from .scene import CALIBRATED_COLOR, MEASURED_COLOR, NOMINAL_COLOR, error_colors
from .text import Dropdown, Markdown, MarkdownPanel, SafeGui

NO_RUNS = "(no finished run yet)"
FREE_JOINTS = "(sliders)"
MAX_EXAGGERATION = 1e5

LEGEND = Markdown(f"""\
<span style="color:rgb{CALIBRATED_COLOR}">■</span> calibrated arm (solid) ·
<span style="color:rgb{NOMINAL_COLOR}">■</span> nominal arm (translucent) ·
<span style="color:rgb{MEASURED_COLOR}">●</span> measured TCP (validation poses)

Error lines start at the calibrated model's predicted TCP and point toward the measurement
(measured − calibrated), "Error ×" times longer, coloured by their true length (scale above).
The black bar on the floor is the length of the error it names at that exaggeration.
"Arm difference ×" draws the calibrated arm k times as far from the nominal one (1: true).
Scene lengths are metres; the grid's cells are 0.1 m.
""")


@dataclass
class ViewerGui:
    """One tab's viser GUI handles."""

    run: Dropdown
    refresh: viser.GuiButtonHandle
    info: MarkdownPanel
    exaggeration: viser.GuiNumberHandle[float]
    auto: viser.GuiButtonHandle
    arm_exaggeration: viser.GuiNumberHandle[float]
    scale: MarkdownPanel
    show_nominal: viser.GuiCheckboxHandle
    show_calibrated: viser.GuiCheckboxHandle
    show_measured: viser.GuiCheckboxHandle
    show_residuals_calibrated: viser.GuiCheckboxHandle
    show_residuals_nominal: viser.GuiCheckboxHandle
    pose: Dropdown
    pose_info: MarkdownPanel
    zero: viser.GuiButtonHandle
    joints_folder: viser.GuiFolderHandle
    joints: list[viser.GuiSliderHandle[float]] = field(default_factory=list)


def build_gui(gui: SafeGui) -> ViewerGui:
    """Add one tab's widgets (its view wires their callbacks)."""
    gui.configure_theme(control_width="medium", show_share_button=False)  # no internet on a cell PC
    gui.add_markdown(Markdown("**robocal** · nominal vs calibrated arm"))
    run = gui.add_dropdown("Run", [NO_RUNS], hint="finished identification runs, newest first (this tab only)")
    refresh = gui.add_button("Refresh runs", hint="re-read the finished runs from the database")
    info = gui.add_markdown("No run selected.")
    with gui.add_folder("Display"):
        exaggeration = gui.add_number("Error ×", initial_value=100.0, min=1.0, max=MAX_EXAGGERATION, step=1.0,
                                      hint="error vectors are drawn this many times longer (set from the run: "
                                           "the median error is a few % of the reach)")
        auto = gui.add_button("Automatic error ×", hint="back to the run's automatic exaggeration")
        arm_exaggeration = gui.add_number(
            "Arm difference ×", initial_value=1.0, min=1.0, max=MAX_EXAGGERATION, step=1.0,
            hint="1: both arms true to their models; k: the calibrated arm drawn k times as far from the nominal")
        scale = gui.add_markdown("")
        show_nominal = gui.add_checkbox("Nominal arm", True)
        show_calibrated = gui.add_checkbox("Calibrated arm", True)
        show_measured = gui.add_checkbox("Measured points", True)
        show_res_cal = gui.add_checkbox("Errors: measured − calibrated", True)
        show_res_nom = gui.add_checkbox("Errors: measured − nominal", False,
                                        hint="before calibration: at the same ×, usually much longer")
    joints_folder = gui.add_folder("Pose")
    with joints_folder:
        pose = gui.add_dropdown("Pose", [FREE_JOINTS], hint="put both arms at a validation pose")
        pose_info = gui.add_markdown("")
        zero = gui.add_button("Zero joints")
    gui.add_markdown(LEGEND)
    return ViewerGui(run=run, refresh=refresh, info=info, exaggeration=exaggeration, auto=auto,
                     arm_exaggeration=arm_exaggeration, scale=scale, show_nominal=show_nominal,
                     show_calibrated=show_calibrated, show_measured=show_measured,
                     show_residuals_calibrated=show_res_cal, show_residuals_nominal=show_res_nom,
                     pose=pose, pose_info=pose_info, zero=zero, joints_folder=joints_folder)


def color_scale(top_mm: float, *, median_mm: float, max_mm: float, exaggeration: float, bar_mm: float) -> Markdown:
    """The legend of the error colours: swatches at 0, ¼ … 1 of `top_mm`, with their mm values."""
    stops = np.linspace(0.0, top_mm, 5)
    swatches = Markdown(" ".join(
        Markdown('<span style="background:rgb({},{},{});color:{};padding:1px 5px;border-radius:2px">{:.3g}</span>')
        .format(int(c[0]), int(c[1]), int(c[2]), Markdown("#fff" if i < 3 else "#000"), float(v))
        for i, (c, v) in enumerate(zip(error_colors(stops, top_mm), stops, strict=True))))
    return Markdown("**Error colour** in mm (≥ {:.3g}: the top colour)  \n{}  \nmedian {:.3g} mm · max {:.3g} mm · "
                    "scale bar: {:.3g} mm of error at ×{:g}").format(
        float(top_mm), swatches, float(median_mm), float(max_mm), float(bar_mm), float(exaggeration))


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
