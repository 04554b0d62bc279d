"""Why no chessboard was found: the census of the visible pattern, and a verdict that is true.

The census is `cv2.findChessboardCornersSBWithMeta` on a 3 × 3 pattern with CALIB_CB_LARGER:
the largest chessboard-like grid of corners in view, (R, C) corners with grid coordinates
i = 0..C−1, j = 0..R−1. On OpenCV's sample images cut by the border about a third of its
grids hold corners off the board or skip a corner line, so only the largest block of corners
within 0.25 square of a homography H (grid -> pixels, RANSAC) with even spacing is kept, if
its squares alternate in colour (not a diagonal lattice), less any outer line that is the
board's edge rather than inner corners (uniform just beyond it).

A cols × rows board laid over that grid (either orientation) lacks corners along an axis when
C < cols (or R < rows). Beyond each end of such an axis lies a band of squares one square
past the last seen corner line — grid i ∈ [−2, −1] beyond the end i = 0 (the squares
i ∈ [−1, 0] are there in any case: a board's outer squares). Mapped by H, the band is

    checker  in view, and its squares alternate like the seen ones (≥ half their contrast):
             the board goes on there and its corners were missed — not the border's doing
    plain    in view (or the part of it in view) uniform: the pattern ends there (the paper
             margin or the background)
    cut      partly outside the image, and its squares in view alternate: the board goes on
             past the border
    out      outside the image (fewer than two squares of each colour in view): the next
             corner line cannot be seen, what lies there cannot be told

An orientation in which an axis lacks corners but both its ends are 'plain' is ruled out.
The board is established as cut by the border (TOO_FEW_POINTS) when, in each orientation
left, every axis that lacks corners has a 'cut' or 'out' end and no 'checker' end. The
reason names the borders the board is seen to run past ('cut' ends) in every orientation,
if any. Otherwise NOT_FOUND, saying what was seen: corners missed in view, or a pattern that
ends inside the image on both sides (a board of another size).
On 130 crops of OpenCV's 26 sample images through the middle of the board, 55 are
established as cut (the rest NOT_FOUND), none past a wrong border; none of the 26 whole
boards (also turned, mirrored, letterboxed) is.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from ...typing import FloatArray
from .detection import Detection, DetectionStatus, to_full

CHECKER_CONTRAST = 0.5   # a band is 'checker' when it alternates by ≥ half the seen squares' contrast


def census(gray: NDArray[np.uint8]) -> FloatArray | None:
    """(R, C, 2) px grid of the largest trusted chessboard pattern ≥ 3 × 3 in view, or None."""
    scale = 0.5 if max(gray.shape) > 1000 else 1.0
    small = gray if scale == 1.0 else cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    ok, corners, meta = cv2.findChessboardCornersSBWithMeta(
        small, (3, 3), cv2.CALIB_CB_LARGER | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not ok or corners is None or meta is None or meta.size != len(corners):
        return None
    grid = to_full(corners.reshape(meta.shape + (2,)).astype(float), scale)   # row-major over meta
    R, C = grid.shape[:2]
    step = float(np.median(np.linalg.norm(np.diff(grid, axis=1), axis=-1)))
    fit: Any = cv2.findHomography(_grid_coords(R, C), grid.reshape(-1, 2), cv2.RANSAC, max(0.25 * step, 1.0))
    mask = fit[1]
    if mask is None:                                 # degenerate: OpenCV's stubs do not say it can be
        return None
    good = mask.reshape(R, C).astype(bool)
    # a census can skip a corner line (seen on the samples); three lines fit a homography
    # whatever their spacing, so also ask consecutive gaps to differ by less than 1.5×
    gap_j = np.linalg.norm(np.diff(grid, axis=0), axis=-1).mean(axis=1)      # (R-1,) between rows
    gap_i = np.linalg.norm(np.diff(grid, axis=1), axis=-1).mean(axis=0)      # (C-1,) between columns

    def even(gaps: FloatArray) -> bool:
        ratio = gaps[1:] / gaps[:-1]
        return bool(np.all((ratio < 1.5) & (ratio > 1 / 1.5)))

    best, box = 0, (0, 0, 0, 0)
    for r0 in range(R):                      # the largest good block; grids are small: brute force
        for r1 in range(r0 + 3, R + 1):
            for c0 in range(C):
                for c1 in range(c0 + 3, C + 1):
                    if ((r1 - r0) * (c1 - c0) > best and good[r0:r1, c0:c1].all()
                            and even(gap_j[r0:r1 - 1]) and even(gap_i[c0:c1 - 1])):
                        best, box = (r1 - r0) * (c1 - c0), (r0, r1, c0, c1)
    r0, r1, c0, c1 = box
    block = grid[r0:r1, c0:c1]
    if not best or not _is_checkered(gray, block):
        return None
    # an outer line can be the board's edge (its outer squares against the paper), not inner
    # corners (seen on right04.jpg): the squares just beyond a line of inner corners alternate
    while True:
        ends = [e for e, (state, _) in band_states(gray, block, reach=1).items() if state == "plain"]
        if not ends:
            return block
        end = ends[0]
        if end[1] == "i" and block.shape[1] > 3:
            block = block[:, 1:] if end[0] == "-" else block[:, :-1]
        elif end[1] == "j" and block.shape[0] > 3:
            block = block[1:] if end[0] == "-" else block[:-1]
        else:
            return None


def _is_checkered(gray: NDArray[np.uint8], grid: FloatArray) -> bool:
    """Whether the squares between the grid's corners alternate in colour, as a chessboard's do.

    The census can also return a lattice through every other corner along the diagonals (seen
    on OpenCV's right11.jpg), whose cells are not squares of one colour each: 90 % of the cells
    must fall on their parity's side of the mid grey, and the two parities differ by at least
    a quarter of the grey range seen.
    """
    centres = 0.25 * (grid[:-1, :-1] + grid[:-1, 1:] + grid[1:, :-1] + grid[1:, 1:])
    step = float(np.median(np.linalg.norm(np.diff(grid, axis=1), axis=-1)))
    smooth = cv2.blur(gray, (max(1, int(0.2 * step)) | 1,) * 2)
    h, w = gray.shape
    uv = np.clip(np.rint(centres).astype(int), 0, [w - 1, h - 1])
    v = smooth[uv[..., 1], uv[..., 0]].astype(float)
    j, i = np.mgrid[0:v.shape[0], 0:v.shape[1]]
    even = (i + j) % 2 == 0
    a, b = v[even].mean(), v[~even].mean()
    light = even if a > b else ~even
    right = np.where(light, v > (a + b) / 2, v < (a + b) / 2)
    return bool(abs(a - b) >= 0.25 * (np.ptp(v) + 1e-9) and right.mean() >= 0.9)


def _grid_coords(R: int, C: int) -> FloatArray:
    j, i = np.mgrid[0:R, 0:C]
    return np.stack([i.ravel(), j.ravel()], axis=1).astype(float)


def band_states(gray: NDArray[np.uint8], seen: FloatArray, reach: int = 2) -> dict[str, tuple[str, str]]:
    """{'-i' | '+i' | '-j' | '+j': (state, border)} of the band beyond each end of `seen`:
    its squares between `reach` − 1 and `reach` squares past the end's corner line.

    state: 'checker' or 'plain' for a band in view; for one partly outside the image, its
    squares in view decide: alternating -> 'cut' (the board goes on past the border), uniform
    -> 'plain' (the pattern ends by the border), fewer than two of each colour -> 'out'
    (cannot tell). border: the image border a 'cut' or 'out' band runs furthest past.
    """
    R, C = seen.shape[:2]
    H, _ = cv2.findHomography(_grid_coords(R, C), seen.reshape(-1, 2))
    h, w = gray.shape
    step = float(np.median(np.linalg.norm(np.diff(seen, axis=1), axis=-1)))
    smooth = cv2.blur(gray, (max(1, int(0.2 * step)) | 1,) * 2).astype(float)

    def to_px(ij: FloatArray) -> FloatArray:
        return np.asarray(cv2.perspectiveTransform(ij.reshape(-1, 1, 2), H), dtype=float).reshape(-1, 2)

    def inside(uv: FloatArray, margin: float) -> NDArray[np.bool_]:
        u, v = uv[:, 0], uv[:, 1]
        return np.asarray((u >= margin) & (u <= w - 1 - margin) & (v >= margin) & (v <= h - 1 - margin), dtype=bool)

    def grey(uv: FloatArray) -> FloatArray:
        px = np.clip(np.rint(uv).astype(int), 0, [w - 1, h - 1])
        return np.asarray(smooth[px[:, 1], px[:, 0]], dtype=float)

    def alternation(ij: FloatArray, uv: FloatArray) -> float:
        """Mean grey of the squares of parity 0 minus parity 1 ((i + j) of a square's first corner)."""
        parity = np.floor(ij).astype(int).sum(axis=1) % 2
        if min((parity == 0).sum(), (parity == 1).sum()) < 2:
            return np.nan
        v = grey(uv)
        return float(v[parity == 0].mean() - v[parity == 1].mean())

    inner = np.array([(i + 0.5, j + 0.5) for j in range(R - 1) for i in range(C - 1)])
    contrast = alternation(inner, to_px(inner)) if len(inner) >= 4 else np.nan
    out = {}
    for end in ("-i", "+i", "-j", "+j"):
        n_along = R if end[1] == "i" else C
        edge = np.arange(-1.0, n_along + 1.0)                          # corner lines −1 .. R (or C)
        far = -float(reach) if end[0] == "-" else (C if end[1] == "i" else R) - 1.0 + reach
        near = far + 1.0 if end[0] == "-" else far - 1.0

        def at(x: float, t: FloatArray, axis: str = end[1]) -> FloatArray:
            return np.stack([np.full_like(t, x), t], 1) if axis == "i" else np.stack([t, np.full_like(t, x)], 1)

        uv = to_px(np.concatenate([at(near, edge), at(far, edge)]))
        past = {"left": -uv[:, 0], "right": uv[:, 0] - (w - 1), "top": -uv[:, 1], "bottom": uv[:, 1] - (h - 1)}
        border = max(past, key=lambda k: float(past[k].max()))
        ij = at(0.5 * (near + far), 0.5 * (edge[:-1] + edge[1:]))       # the band's square centres
        uv_c = to_px(ij)
        seen_c = inside(uv_c, 0.25 * step)
        a = alternation(ij[seen_c], uv_c[seen_c]) / contrast if np.isfinite(contrast) and contrast != 0 else np.nan
        checker = bool(np.isfinite(a) and a >= CHECKER_CONTRAST)
        if past[border].max() <= 0:
            out[end] = ("checker" if checker else "plain", "")
        elif not np.isfinite(a):
            out[end] = ("out", border)
        else:
            out[end] = ("cut", border) if checker else ("plain", "")
    return out


def _where(axes: list[tuple[tuple[str, str], tuple[str, str]]]) -> set[str]:
    """The borders a layout's board is seen to run past: its 'cut' ends' (an 'out' end may be
    where the board ends by chance, two squares from the border)."""
    return {b for pair in axes for s, b in pair if s == "cut"}


def verdict(gray: NDArray[np.uint8], cols: int, rows: int, skipped: str = "") -> Detection:
    """NOT_FOUND, or TOO_FEW_POINTS when the census establishes a board cut by the border.

    Args:
        gray: (H, W) 8-bit image in which neither detector found the board.
        cols, rows: the board's inner corners.
        skipped: a clause to append to a NOT_FOUND reason (a search the budget skipped).
    """
    none = f"no {cols}x{rows} chessboard found"
    seen = census(gray)
    if seen is None:
        return Detection(DetectionStatus.NOT_FOUND, reason=none + skipped)
    R, C = seen.shape[:2]
    n, n_all = R * C, cols * rows
    layouts = [(bc, br) for bc, br in ((cols, rows), (rows, cols)) if bc >= C and br >= R]
    if not layouts:
        return Detection(DetectionStatus.NOT_FOUND, reason=f"{none}: a larger pattern of {C}x{R} corners is in view "
                                                           f"(another board, or the board size is wrong){skipped}")
    bands = band_states(gray, seen)
    missed, possible = False, 0
    cut: list[set[str]] = []          # per possible layout that establishes a cut: the borders seen
    for bc, br in layouts:
        short = [axis for axis, lacking in (("i", bc > C), ("j", br > R)) if lacking]
        ends = [(bands["-" + a], bands["+" + a]) for a in short]
        if any(all(s == "plain" for s, _ in pair) for pair in ends):
            continue                  # corners lacking, yet the pattern ends on both sides: not this way
        possible += 1
        missed |= any(s == "checker" for pair in ends for s, _ in pair)
        if short and all(any(s in ("cut", "out") for s, _ in pair) and not any(s == "checker" for s, _ in pair)
                         for pair in ends):
            cut.append(_where(ends))
    if cut and len(cut) == possible:           # cut whichever way the board can lie over the pattern
        sure = sorted(set.intersection(*cut))
        where = f" past the {' and '.join(sure)} border{'s' if len(sure) > 1 else ''}" if sure else ""
        return Detection(DetectionStatus.TOO_FEW_POINTS,
                         reason=f"found {n} of {n_all} corners: the board runs out of the image{where}")
    ended = possible == 0
    if n >= n_all:
        why = "neither detector could take the board (blur, glare, poor contrast?)"
    elif missed:
        why = "more of it is in view but its corners were missed (blur, glare, poor contrast?)"
    elif ended:
        why = "the pattern ends inside the image: is the board size right?"
    else:
        why = "the rest would be in view (blur, glare, poor contrast?)"
    return Detection(DetectionStatus.NOT_FOUND,
                     reason=f"{none}: {n} of its {n_all} corners are seen ({C}x{R}); {why}{skipped}")
