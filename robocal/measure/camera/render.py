"""Synthetic images of a planar board through a known camera, for tests and demos.

Per camera, once: the exact undistorted normalized ray (x, y, 1) of every pixel corner
(u ± ½, v ± ½) by `cv2.undistortPoints` (50 iterations), and s × s stratified jittered
sub-pixel positions. A sub-pixel ray is the bilinear blend of its pixel's four corner rays;
the distortion map is smooth, and for k1 = −0.25, k2 = 0.12 at 1280 × 960 this is within
2e-4 px of the exact undistortion (measured in the tests).

Per image: the ray through (x, y) meets the board plane z_board = 0 where (homogeneous)

    (X_b, Y_b, W)ᵀ = [r1 r2 t]⁻¹ · (x, y, 1)ᵀ,   board point (X_b/W, Y_b/W)

with r1, r2 the first two columns of R_cam_board and t its translation (a homography,
applied by `cv2.perspectiveTransform`); W ≤ 0 means the plane is behind the camera. The
board's reflectance there (its checker or dot lookup) is evaluated at the pixel corners;
pixels whose corners (and neighbours' corners) all agree are uniform and take that value,
the others — the ~5 % of pixels on an edge — average their s² sub-pixel samples. That is
exactly the supersampled image, at a fraction of the cost. The light level scales it, an
optional Gaussian blur (σ px) stands for the lens' point-spread function, Gaussian pixel
noise is added and the result rounded to 8 bits.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

from ...geometry import check_shape
from ...typing import ArrayLike, FloatArray
from .model import CameraIntrinsics
from .targets import Board

BACKGROUND = 0.30  # reflectance of what is behind the board (a grey table)


def corner_rays(intrinsics: CameraIntrinsics) -> FloatArray:
    """(H+1, W+1, 2) undistorted normalized coordinates of the pixel corners (u ± ½, v ± ½), exact."""
    W, H = intrinsics.image_size
    u, v = np.meshgrid(np.arange(W + 1.0) - 0.5, np.arange(H + 1.0) - 0.5)
    return intrinsics.normalized(np.stack([u, v], axis=-1))


def subpixel_offsets(supersample: int, n_patterns: int = 64, seed: int = 0) -> NDArray[np.float32]:
    """(n_patterns, 2, s²) float32 sub-pixel sample positions (fx, fy) ∈ [0, 1)² inside a pixel,
    measured from its top-left corner: one uniform position in each of the s² strata.

    A regular grid would quantize the coverage of an edge parallel to the pixel rows to steps
    of 1/s and bias its imaged position by up to 1/(2s) px; jittered strata make the estimate
    unbiased. Pixels cycle through `n_patterns` fixed patterns so that the residual error
    differs from pixel to pixel along an edge and averages out in a corner fit.
    """
    s = int(supersample)
    if s != supersample or s < 1:
        raise ValueError(f"expected an integer supersample >= 1, got {supersample}")
    b, a = (g.ravel() for g in np.meshgrid(np.arange(s), np.arange(s), indexing="ij"))
    jitter = np.random.default_rng(seed).random((n_patterns, 2, s * s)) if s > 1 else np.full((n_patterns, 2, 1), 0.5)
    return np.stack([(a + jitter[:, 0]) / s, (b + jitter[:, 1]) / s], axis=1).astype(np.float32)


@dataclass(eq=False)
class Renderer:
    """Renders `board` through `intrinsics` with s × s supersampling.

    Attributes:
        intrinsics: the camera.
        board: the target (anything with `reflectance(x, y)` in mm, NaN off the paper).
        supersample: s, sub-pixels per pixel side (stratified, jittered).
        light: grey value of a white reflectance of 1 (8-bit counts).
        blur_px: σ of a Gaussian point-spread function, px (0: none).
    """

    intrinsics: CameraIntrinsics
    board: Board
    supersample: int = 6
    light: float = 255.0
    blur_px: float = 0.0
    _corners: NDArray[np.float32] = field(init=False, repr=False)
    _offsets: NDArray[np.float32] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not np.isfinite(self.light) or self.light <= 0 or not np.isfinite(self.blur_px) or self.blur_px < 0:
            raise ValueError(f"expected light > 0 and blur_px >= 0, got {self.light} and {self.blur_px}")
        self._offsets = subpixel_offsets(self.supersample)
        self._corners = corner_rays(self.intrinsics).astype(np.float32)

    def subpixel_rays(self, pixels: ArrayLike) -> NDArray[np.float32]:
        """(K, s², 2) normalized coordinates of the sub-pixel samples of flat pixel indices (K,):
        bilinear between the pixel's four exact corner rays,
        r = r00 + fx·(r10 − r00) + fy·(r01 − r00) + fx·fy·(r11 − r10 − r01 + r00)."""
        W = self.intrinsics.width
        pixels = np.asarray(pixels, dtype=np.int64)
        v, u = np.divmod(pixels, W)
        c = self._corners
        r00, r10, r01, r11 = c[v, u], c[v, u + 1], c[v + 1, u], c[v + 1, u + 1]          # (K, 2)
        off = self._offsets[(pixels * 7919) % len(self._offsets)]                       # (K, 2, s²)
        fx, fy = off[:, 0], off[:, 1]
        fxy = fx * fy
        out = np.empty(fx.shape + (2,), dtype=np.float32)
        for d in (0, 1):
            a1, a2 = (r10[:, d] - r00[:, d])[:, None], (r01[:, d] - r00[:, d])[:, None]
            a3 = (r11[:, d] - r10[:, d] - r01[:, d] + r00[:, d])[:, None]
            out[..., d] = r00[:, d, None] + fx * a1 + fy * a2 + fxy * a3
        return out

    def _lookup(self, H_board_ray: FloatArray, rays: NDArray[np.float32]) -> NDArray[np.float32]:
        """Reflectance where rays (..., 2) meet the board; BACKGROUND off the paper or behind."""
        if rays.size == 0:                      # cv2.perspectiveTransform returns None for no points
            return np.zeros(rays.shape[:-1], dtype=np.float32)
        h = H_board_ray
        front = (h[2, 0] * rays[..., 0] + h[2, 1] * rays[..., 1] + h[2, 2]) > 0
        board = cv2.perspectiveTransform(np.ascontiguousarray(rays, dtype=np.float32).reshape(-1, 1, 2), h)
        xy = np.asarray(board, dtype=np.float32).reshape(rays.shape)  # float32 already: no copy
        refl = self.board.reflectance(xy[..., 0], xy[..., 1])
        seen: NDArray[np.float32] = np.where(front & np.isfinite(refl), refl, np.float32(BACKGROUND))
        return seen

    def reflectance(self, T_cam_board: ArrayLike) -> NDArray[np.float32]:
        """(H, W) float32 mean reflectance per pixel for one board pose (4, 4) mm, noise-free.

        Pixels whose four corners see the same grey, and whose neighbours do too, are uniform
        and take that grey; the others average their s² sub-pixels. The one-pixel margin
        catches a square's tip or a dot's arc that enters a pixel between its corners (it
        crosses a corner-separating edge in a neighbouring pixel).
        """
        T = check_shape("T_cam_board", T_cam_board, (4, 4))
        if T.shape != (4, 4):
            raise ValueError(f"expected one pose with shape (4, 4), got {T.shape}")
        H_board_ray = np.linalg.inv(np.column_stack([T[:3, 0], T[:3, 1], T[:3, 3]]))
        at_corners = self._lookup(H_board_ray, self._corners)
        a, b, c, d = at_corners[:-1, :-1], at_corners[:-1, 1:], at_corners[1:, :-1], at_corners[1:, 1:]
        mixed = ((a != b) | (a != c) | (a != d)).astype(np.uint8)
        mixed = cv2.dilate(mixed, np.ones((3, 3), np.uint8))
        out = np.ascontiguousarray(a)
        idx = np.flatnonzero(mixed)
        out.reshape(-1)[idx] = self._lookup(H_board_ray, self.subpixel_rays(idx)).mean(axis=1)
        return out

    def render(self, T_cam_board: ArrayLike, *, noise: float = 1.0,
               rng: np.random.Generator | int | None = None) -> NDArray[np.uint8]:
        """One 8-bit grey image (H, W) of the board at `T_cam_board` (4, 4) mm.

        Args:
            noise: σ of the Gaussian pixel noise, 8-bit counts.
            rng: generator or seed for the noise.
        """
        img = self.reflectance(T_cam_board) * np.float32(self.light)
        if self.blur_px > 0:
            img = np.asarray(cv2.GaussianBlur(img, (0, 0), self.blur_px), dtype=np.float32)  # float32: no copy
        if noise > 0:
            gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
            img += gen.standard_normal(img.shape, dtype=np.float32) * np.float32(noise)
        image: NDArray[np.uint8] = np.clip(np.rint(img), 0, 255).astype(np.uint8)
        return image


def look_at(eye: ArrayLike, target: ArrayLike, up: ArrayLike, roll: ArrayLike = 0.0) -> FloatArray:
    """Camera poses `T_world_cam` (..., 4, 4) looking from `eye` at `target` (both (..., 3) mm).

    The camera's z axis points at the target and its y axis (image down) along −up made
    orthogonal to z, so `up` appears at the top of the image; then the camera is turned by
    `roll` (rad, (...) or scalar) about its z axis.

    Raises:
        ValueError: eye = target, or the viewing direction parallel to `up`.
    """
    eye = check_shape("eye", eye, (3,))
    target = check_shape("target", target, (3,))
    up = check_shape("up", up, (3,))
    z = target - eye
    nz = np.linalg.norm(z, axis=-1, keepdims=True)
    if np.any(nz < 1e-9):
        raise ValueError("expected eye and target apart, got the same point")
    z = z / nz
    down = -np.broadcast_to(up, z.shape)
    y = down - np.sum(down * z, axis=-1, keepdims=True) * z
    ny = np.linalg.norm(y, axis=-1, keepdims=True)
    if np.any(ny < 1e-9 * np.linalg.norm(down, axis=-1, keepdims=True)):
        raise ValueError("expected the viewing direction not parallel to 'up'")
    y = y / ny
    x = np.cross(y, z)
    c, s = np.cos(roll), np.sin(roll)
    c, s = np.asarray(c)[..., None], np.asarray(s)[..., None]
    x, y = c * x + s * y, -s * x + c * y
    T = np.zeros(z.shape[:-1] + (4, 4))
    T[..., :3, 0], T[..., :3, 1], T[..., :3, 2], T[..., :3, 3] = x, y, z, eye
    T[..., 3, 3] = 1.0
    return T
