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

    <arm root>/links      one mesh: a closed cylinder between each pair of consecutive frame origins
    <arm root>/joints     batched spheres at the frame origins (all but the TCP)
    <arm root>/frames     batched axes, one per frame (all but the TCP)
    <arm root>/tcp        a frame at the TCP (float64 pose, origin in the arm's colour)
    <points root>/points  point cloud (float32)
    <residual root>/segments  line segments  start -> start + exaggeration * error, each coloured
                          by |error| on `error_colors` (viridis)
    <scale root>/bar, /label  a bar of known length with its length as error at the exaggeration

Sizes for the eye (`nice_step`, `auto_exaggeration`): the error vectors are exaggerated so
that the median one is drawn `AUTO_FRACTION` of the arm's reach long, rounded to 1-2-5.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation
from viser import ClientHandle, FrameHandle, ViserServer

Target = ViserServer | ClientHandle
Rgb = tuple[int, int, int]

MM_TO_M = 1e-3

NOMINAL_COLOR: Rgb = (96, 125, 170)      # grey-blue (drawn translucent)
CALIBRATED_COLOR: Rgb = (245, 130, 20)   # orange
MEASURED_COLOR: Rgb = (200, 30, 150)     # magenta: no hue of the error colormap

_MIN_SEGMENT_M = 1e-9   # coincident frame origins (a = d = 0) draw no link

# viridis (matplotlib's, sampled at 0, 1/8, ..., 1), cut at 0.9: its last yellow is unreadable on white
VIRIDIS: np.ndarray = np.array([
    (68, 1, 84), (71, 45, 123), (59, 82, 139), (44, 114, 142), (33, 145, 140),
    (40, 174, 128), (94, 201, 98), (173, 220, 48), (253, 231, 37)], dtype=float)
COLORMAP_TOP = 0.9
AUTO_FRACTION = 0.04      # the median error vector is drawn this fraction of the reach long


def nice_step(x: float) -> float:
    """The 1-2-5 value (…, 0.5, 1, 2, 5, 10, …) nearest to `x` > 0 on a log scale."""
    x = float(x)
    if not np.isfinite(x) or x <= 0:
        raise ValueError(f"expected a finite value > 0, got {x!r}")
    decade = 10.0 ** np.floor(np.log10(x))
    steps = np.array([1.0, 2.0, 5.0, 10.0]) * decade
    return float(steps[np.argmin(np.abs(np.log(steps / x)))])


def auto_exaggeration(error_mm: np.ndarray, reach_mm: float, *, fraction: float = AUTO_FRACTION,
                      lo: float = 1.0, hi: float = 1e5) -> float:
    """The factor that draws the median of |error| `(N, 3)` mm `fraction` of `reach_mm` long,
    rounded to 1-2-5 and clipped to [lo, hi]; `lo` when there is no error to show."""
    e = _check(error_mm, (3,), "error_mm", "(N, 3)")
    median = float(np.median(np.linalg.norm(e, axis=1))) if len(e) else 0.0
    if median <= 0 or not np.isfinite(reach_mm) or reach_mm <= 0:
        return lo
    return float(np.clip(nice_step(fraction * reach_mm / median), lo, hi))


def error_colors(magnitude_mm: np.ndarray, top_mm: float) -> np.ndarray:
    """Colours `(N, 3)` uint8 of magnitudes `(N,)` mm on viridis: 0 -> dark purple, `top_mm`
    (and beyond) -> yellow-green (`COLORMAP_TOP` of the map)."""
    m = np.asarray(magnitude_mm, dtype=float).reshape(-1)
    if not np.isfinite(top_mm) or top_mm <= 0:
        raise ValueError(f"expected a finite colour scale top > 0 mm, got {top_mm!r}")
    t = np.clip(m / top_mm, 0.0, 1.0) * COLORMAP_TOP * (len(VIRIDIS) - 1)
    i = np.minimum(np.floor(t).astype(int), len(VIRIDIS) - 2)
    f = (t - i)[:, None]
    out: np.ndarray = np.rint((1 - f) * VIRIDIS[i] + f * VIRIDIS[i + 1]).astype(np.uint8)
    return out


def color_top_mm(magnitude_mm: np.ndarray) -> float:
    """The colour scale's top: the smallest 1-2-5 value at or above the largest magnitude (1 mm if none)."""
    m = np.asarray(magnitude_mm, dtype=float)
    big = float(m.max()) if m.size else 0.0
    if not np.isfinite(big) or big <= 0:
        return 1.0
    decade = 10.0 ** np.floor(np.log10(big))
    return float(next(s * decade for s in (1.0, 2.0, 5.0, 10.0) if s * decade >= big * (1 - 1e-12)))


def cylinder_mesh(segments_m: np.ndarray, radius_m: float, sides: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """One mesh of closed cylinders, one per segment `(S, 2, 3)` m of radius `radius_m`.

    Returns vertices `(S * (2 sides + 2), 3)` float32 (per segment: the ring at the start, the
    ring at the end, the two cap centres) and faces `(S * 4 sides, 3)` uint32, outward."""
    seg = np.asarray(segments_m, dtype=float)
    if seg.ndim != 3 or seg.shape[1:] != (2, 3):
        raise ValueError(f"expected segments_m with shape (S, 2, 3), got {seg.shape}")
    axis = seg[:, 1] - seg[:, 0]
    length = np.linalg.norm(axis, axis=1, keepdims=True)
    if np.any(length <= _MIN_SEGMENT_M):
        raise ValueError("expected segments of non-zero length")
    z = axis / length
    helper = np.where(np.abs(z[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    x = np.cross(z, helper)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross(z, x)
    phi = np.linspace(0.0, 2 * np.pi, sides, endpoint=False)
    ring = radius_m * (np.cos(phi)[None, :, None] * x[:, None] + np.sin(phi)[None, :, None] * y[:, None])
    verts = np.concatenate([seg[:, :1] + ring, seg[:, 1:] + ring, seg[:, :1], seg[:, 1:]], axis=1)
    n = 2 * sides + 2
    k = np.arange(sides)
    k1 = (k + 1) % sides
    a, b, c, d = k, k1, sides + k, sides + k1
    local = np.concatenate([
        np.stack([a, b, d], axis=1), np.stack([a, d, c], axis=1),                    # the side
        np.stack([np.full(sides, 2 * sides), b, a], axis=1),                          # the start cap
        np.stack([np.full(sides, 2 * sides + 1), c, d], axis=1)])                     # the end cap
    faces = (local[None] + n * np.arange(len(seg))[:, None, None]).reshape(-1, 3)
    return verts.reshape(-1, 3).astype(np.float32), faces.astype(np.uint32)


def sphere_mesh(radius_m: float, rings: int = 8, sides: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """A UV sphere about the origin: vertices `(V, 3)` float32, faces `(F, 3)` uint32."""
    theta = np.linspace(0.0, np.pi, rings + 1)[1:-1]
    phi = np.linspace(0.0, 2 * np.pi, sides, endpoint=False)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    body = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], axis=-1).reshape(-1, 3)
    verts = radius_m * np.vstack([[0.0, 0.0, 1.0], body, [0.0, 0.0, -1.0]])
    top, bottom = 0, len(verts) - 1
    faces = []
    for j in range(sides):
        j1 = (j + 1) % sides
        faces.append((top, 1 + j, 1 + j1))
        for r in range(rings - 2):
            a, b = 1 + r * sides + j, 1 + r * sides + j1
            c, d = a + sides, b + sides
            faces += [(a, c, d), (a, d, b)]
        base = 1 + (rings - 2) * sides
        faces.append((bottom, base + j1, base + j))
    return verts.astype(np.float32), np.array(faces, dtype=np.uint32)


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

    def __init__(self, target: Target, *, link_radius_m: float = 0.022, joint_radius_m: float = 0.034,
                 axes_length_m: float = 0.06, axes_radius_m: float = 0.003, point_size_m: float = 0.012,
                 residual_px: float = 5.0) -> None:
        self.target = target
        self.link_radius_m = link_radius_m
        self.joint_radius_m = joint_radius_m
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
        for child in ("links", "joints", "frames", "tcp", "points", "segments", "bar", "label"):
            self.target.scene.remove_by_name(f"{root}/{child}")

    # --- drawing ---------------------------------------------------------------------------
    def show_arm(self, root: str, frames_mm: np.ndarray, color: Rgb, *, radius_scale: float = 1.0,
                 opacity: float | None = None) -> None:
        """Draw an arm from its world frames `(F, 4, 4)` mm (`link_frames` order, last = TCP):
        cylinders between consecutive origins, spheres at the joints, small axes, the TCP frame."""
        positions, wxyz = scene_frames(frames_mm)
        if positions.shape[0] < 2:
            raise ValueError(f"expected at least 2 frames (base ... tcp), got {positions.shape[0]}")
        self._root(root)
        scene = self.target.scene
        with self.target.atomic():
            segments = link_segments(positions)
            if len(segments):
                vertices, faces = cylinder_mesh(segments, self.link_radius_m * radius_scale)
                scene.add_mesh_simple(f"{root}/links", vertices, faces, color=color, opacity=opacity)
            else:
                scene.remove_by_name(f"{root}/links")
            sv, sf = sphere_mesh(self.joint_radius_m * radius_scale)
            n = len(positions) - 1
            scene.add_batched_meshes_simple(f"{root}/joints", sv, sf, np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)),
                                            positions[:-1], batched_colors=color, opacity=opacity, lod="off")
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
                       color: Rgb | np.ndarray = CALIBRATED_COLOR, *, px: float | None = None) -> None:
        """Draw errors `(N, 3)` mm as segments from `start_mm` `(N, 3)` to start + exaggeration · error,
        in one colour or one per segment (`color` `(N, 3)` uint8)."""
        segments = residual_segments(start_mm, error_mm, exaggeration)
        self._root(root)
        if len(segments) == 0:
            self.target.scene.remove_by_name(f"{root}/segments")
            return
        colors = np.asarray(color, dtype=np.uint8)
        if colors.ndim == 2:
            if colors.shape != (len(segments), 3):
                raise ValueError(f"expected one colour per error ({len(segments)}, 3), got {colors.shape}")
            colors = np.repeat(colors[:, None, :], 2, axis=1)
        self.target.scene.add_line_segments(f"{root}/segments", segments, colors, thickness=px or self.residual_px,
                                            thickness_units="screen")

    def show_scale_bar(self, root: str, start_mm: np.ndarray, length_mm: float, text: str,
                       color: Rgb = (40, 40, 40)) -> None:
        """A bar from `start_mm` `(3,)` along +x, `length_mm` long (scene length), labelled `text`."""
        p0 = to_scene_m(_check(np.reshape(start_mm, (1, 3)), (3,), "start_mm", "(3,)"))[0]
        if not np.isfinite(length_mm) or length_mm <= 0:
            raise ValueError(f"expected a scale bar length > 0 mm, got {length_mm!r}")
        p1 = p0 + np.array([float(length_mm) * MM_TO_M, 0.0, 0.0])
        tick = np.array([0.0, 0.0, 0.015])
        bar = np.array([[p0, p1], [p0 - tick, p0 + tick], [p1 - tick, p1 + tick]])
        self._root(root)
        with self.target.atomic():
            self.target.scene.add_line_segments(f"{root}/bar", bar, color, thickness=4.0, thickness_units="screen")
            self.target.scene.add_label(f"{root}/label", text, position=0.5 * (p0 + p1) + 2 * tick,
                                        anchor="bottom-center", font_screen_scale=0.9)
