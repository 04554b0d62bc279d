"""Scene helper of the 3D view: robocal arrays (mm) in, viser scene nodes (m) out.

`ArmScene(target)` draws on a `viser.ViserServer` (shared by every browser tab) or on one
`viser.ClientHandle` (that tab only). It takes plain numpy arrays from robocal — world
transforms from `robocal.kinematics.link_frames`, positions and errors in mm — never ORM
rows. It is the one place where

- millimetres become metres (viser's grid, camera and default sizes suit metres), and
- rotation matrices become quaternions: viser wants scalar-first `wxyz`, scipy's default
  is scalar-last; `wxyz_from_matrix` is the only conversion.

One root node per thing shown, children replaced on every update (viser swaps a node
re-added under the same name):

    <arm root>/links      line segments between consecutive frame origins
    <arm root>/frames     batched axes, one per frame (all but the TCP)
    <arm root>/tcp        a frame at the TCP (float64 pose, origin in the arm's colour)
    <points root>/points  point cloud (float32)
    <residual root>/segments  line segments  start -> start + exaggeration * error
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation
from viser import ClientHandle, FrameHandle, ViserServer

Target = ViserServer | ClientHandle
Rgb = tuple[int, int, int]

MM_TO_M = 1e-3

NOMINAL_COLOR: Rgb = (96, 125, 170)      # grey-blue
CALIBRATED_COLOR: Rgb = (245, 130, 20)   # orange
MEASURED_COLOR: Rgb = (30, 160, 70)      # green

_MIN_SEGMENT_M = 1e-9   # coincident frame origins (a = d = 0) draw no link


def to_scene_m(x_mm: np.ndarray) -> np.ndarray:
    """Lengths of the workbench (mm) as scene lengths (m), float64, same shape."""
    return np.asarray(x_mm, dtype=float) * MM_TO_M


def wxyz_from_matrix(R: np.ndarray) -> np.ndarray:
    """Rotation matrices `(..., 3, 3)` -> viser quaternions `(..., 4)` scalar-first (w, x, y, z)."""
    R = np.asarray(R, dtype=float)
    if R.ndim < 2 or R.shape[-2:] != (3, 3):
        raise ValueError(f"expected rotation matrices with shape (..., 3, 3), got {R.shape}")
    flat: np.ndarray = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat(scalar_first=True)
    return flat.reshape(*R.shape[:-2], 4)


def scene_frames(frames_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World transforms `(F, 4, 4)` (mm) -> (positions `(F, 3)` m, orientations `(F, 4)` wxyz)."""
    T = _check(frames_mm, (4, 4), "frames_mm", "(F, 4, 4)")
    return to_scene_m(T[:, :3, 3]), wxyz_from_matrix(T[:, :3, :3])


def link_segments(positions_m: np.ndarray) -> np.ndarray:
    """Segments `(S, 2, 3)` between consecutive frame origins `(F, 3)`, coincident ones dropped."""
    p = np.asarray(positions_m, dtype=float)
    seg = np.stack([p[:-1], p[1:]], axis=1)
    keep = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1) > _MIN_SEGMENT_M
    kept: np.ndarray = seg[keep]
    return kept


def residual_segments(start_mm: np.ndarray, error_mm: np.ndarray, exaggeration: float) -> np.ndarray:
    """Segments `(N, 2, 3)` in m from each start to `start + exaggeration * error`."""
    start = _check(start_mm, (3,), "start_mm", "(N, 3)")
    error = _check(error_mm, (3,), "error_mm", "(N, 3)")
    if error.shape != start.shape:
        raise ValueError(f"expected error_mm with the shape of start_mm {start.shape}, got {error.shape}")
    k = float(exaggeration)
    if not np.isfinite(k) or k <= 0:
        raise ValueError(f"expected a finite exaggeration > 0, got {exaggeration!r}")
    return to_scene_m(np.stack([start, start + k * error], axis=1))


def exaggerate_frames(reference_mm: np.ndarray, frames_mm: np.ndarray, factor: float) -> np.ndarray:
    """Frames `(F, 4, 4)` mm moved `factor` times as far from `reference_mm` (same shape):
    p_ref + k (p - p_ref) and R_ref exp(k log(R_refᵀ R)). k = 1 returns `frames_mm` itself."""
    ref = _check(reference_mm, (4, 4), "reference_mm", "(F, 4, 4)")
    T = _check(frames_mm, (4, 4), "frames_mm", "(F, 4, 4)")
    if T.shape != ref.shape:
        raise ValueError(f"expected frames_mm with the shape of reference_mm {ref.shape}, got {T.shape}")
    k = float(factor)
    if not np.isfinite(k) or k <= 0:
        raise ValueError(f"expected a finite factor > 0, got {factor!r}")
    if k == 1.0:
        return T
    R_ref = Rotation.from_matrix(ref[:, :3, :3])
    delta = (R_ref.inv() * Rotation.from_matrix(T[:, :3, :3])).as_rotvec()
    out = T.copy()
    out[:, :3, :3] = (R_ref * Rotation.from_rotvec(k * delta)).as_matrix()
    out[:, :3, 3] = ref[:, :3, 3] + k * (T[:, :3, 3] - ref[:, :3, 3])
    return out


def _check(a: np.ndarray, tail: tuple[int, ...], name: str, expected: str) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.ndim != 1 + len(tail) or a.shape[1:] != tail:
        raise ValueError(f"expected {name} with shape {expected}, got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"expected finite {name}, got NaN or inf")
    return a


class ArmScene:
    """Nominal / calibrated arms, measured points and error vectors on one viser target.

    Not thread-safe: call it from one thread (the viewer's worker thread).
    """

    def __init__(self, target: Target, *, link_thickness_m: float = 0.012, axes_length_m: float = 0.06,
                 axes_radius_m: float = 0.004, point_size_m: float = 0.02, residual_px: float = 2.5) -> None:
        self.target = target
        self.link_thickness_m = link_thickness_m
        self.axes_length_m = axes_length_m
        self.axes_radius_m = axes_radius_m
        self.point_size_m = point_size_m
        self.residual_px = residual_px
        self.roots: dict[str, FrameHandle] = {}   # root name -> frame handle

    # --- roots -----------------------------------------------------------------------------
    def _root(self, root: str) -> None:
        if not root.startswith("/") or root.endswith("/") or root == "/":
            raise ValueError(f"expected a root node name such as '/nominal', got {root!r}")
        if root not in self.roots:
            self.roots[root] = self.target.scene.add_frame(root, show_axes=False)

    def set_visible(self, root: str, visible: bool) -> None:
        """Show or hide everything under `root` (no-op for a root never drawn)."""
        handle = self.roots.get(root)
        if handle is not None:
            handle.visible = bool(visible)

    def clear(self, root: str) -> None:
        """Remove the children of `root` (the root stays, keeping its visibility)."""
        for child in ("links", "frames", "tcp", "points", "segments"):
            self.target.scene.remove_by_name(f"{root}/{child}")

    # --- drawing ---------------------------------------------------------------------------
    def show_arm(self, root: str, frames_mm: np.ndarray, color: Rgb, *, thickness_m: float | None = None) -> None:
        """Draw an arm from its world frames `(F, 4, 4)` mm (`link_frames` order, last = TCP)."""
        positions, wxyz = scene_frames(frames_mm)
        if positions.shape[0] < 2:
            raise ValueError(f"expected at least 2 frames (base ... tcp), got {positions.shape[0]}")
        self._root(root)
        scene = self.target.scene
        with self.target.atomic():
            segments = link_segments(positions)
            if len(segments):
                scene.add_line_segments(f"{root}/links", segments, color,
                                        thickness=thickness_m or self.link_thickness_m)
            else:
                scene.remove_by_name(f"{root}/links")
            scene.add_batched_axes(f"{root}/frames", wxyz[:-1], positions[:-1],
                                   axes_length=self.axes_length_m, axes_radius=self.axes_radius_m)
            scene.add_frame(f"{root}/tcp", axes_length=1.5 * self.axes_length_m, axes_radius=self.axes_radius_m,
                            origin_radius=2.5 * self.axes_radius_m, origin_color=color,
                            wxyz=wxyz[-1], position=positions[-1])

    def show_points(self, root: str, points_mm: np.ndarray, color: Rgb) -> None:
        """Draw points `(N, 3)` mm (none: the node is removed)."""
        points = to_scene_m(_check(points_mm, (3,), "points_mm", "(N, 3)"))
        self._root(root)
        if len(points) == 0:
            self.target.scene.remove_by_name(f"{root}/points")
            return
        self.target.scene.add_point_cloud(f"{root}/points", points, color, point_size=self.point_size_m,
                                          point_shape="circle", precision="float32")

    def show_residuals(self, root: str, start_mm: np.ndarray, error_mm: np.ndarray, exaggeration: float,
                       color: Rgb = CALIBRATED_COLOR) -> None:
        """Draw errors `(N, 3)` mm as segments from `start_mm` `(N, 3)` to start + exaggeration · error."""
        segments = residual_segments(start_mm, error_mm, exaggeration)
        self._root(root)
        if len(segments) == 0:
            self.target.scene.remove_by_name(f"{root}/segments")
            return
        self.target.scene.add_line_segments(f"{root}/segments", segments, color, thickness=self.residual_px,
                                            thickness_units="screen")
