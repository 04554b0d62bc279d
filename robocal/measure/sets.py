"""Measurement sets: joint vectors with the instrument's measured TCP positions or poses.

A set is frozen data: `q` (N, n_joints) in rad (mm for prismatic joints), measured
positions `(N, 3)` mm in the instrument (world) frame and, for 6D instruments, measured
rotations `(N, 3, 3)`. Optional per-pose weights, cycle ids (ISO 9283 repeats) and
target ids (which commanded point a repeat belongs to).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from ..typing import ArrayLike, FloatArray, IntArray, StrArray

_NO_META: Mapping[str, Any] = MappingProxyType({})
_Scalar = TypeVar("_Scalar", bound=np.generic)


def _take(a: NDArray[_Scalar] | None, idx: IntArray) -> NDArray[_Scalar] | None:
    return None if a is None else a[idx]


def _join(a: NDArray[_Scalar] | None, b: NDArray[_Scalar] | None) -> NDArray[_Scalar] | None:
    return None if a is None or b is None else np.concatenate([a, b])


def _check_finite(name: str, arr: FloatArray) -> None:
    bad = ~np.isfinite(arr)
    if bad.any():
        rows = np.unique(np.nonzero(bad)[0])
        raise ValueError(
            f"{name} must be finite: non-finite values in row(s) {rows[:10].tolist()}"
            + (" …" if rows.size > 10 else "")
        )


@dataclass(frozen=True, eq=False, init=False)
class MeasurementSet:
    """Joint vectors and what the instrument measured at each of them.

    Attributes:
        q: (N, n_joints) joint values, rad (mm for prismatic joints).
        position: (N, 3) measured TCP positions in the instrument frame, mm.
        rotation: (N, 3, 3) measured TCP orientations, or None for position-only instruments.
        ids: (N,) unique pose ids (strings).
        weights: (N,) non-negative weights, or None (all ones).
        cycle: (N,) integer cycle/repeat ids, or None.
        target: (N,) integer commanded-point ids (ISO 9283 points), or None.
        meta: free-form provenance (instrument, source file, units as read …).

    The constructor takes array-likes (None: no rotation, ids "0" … "N−1", no weights …) and
    stores read-only arrays of the types below; `meta` is copied.
    """

    q: FloatArray
    position: FloatArray
    rotation: FloatArray | None
    ids: StrArray
    weights: FloatArray | None
    cycle: IntArray | None
    target: IntArray | None
    meta: Mapping[str, Any]

    def __init__(self, q: ArrayLike, position: ArrayLike, rotation: ArrayLike | None = None,
                 ids: ArrayLike | None = None, weights: ArrayLike | None = None, cycle: ArrayLike | None = None,
                 target: ArrayLike | None = None, meta: Mapping[str, Any] = _NO_META) -> None:
        q = np.array(q, dtype=float)
        if q.ndim != 2 or q.shape[0] == 0:
            raise ValueError(f"expected q with shape (N, n_joints), N >= 1, got {q.shape}")
        n = q.shape[0]
        position = np.array(position, dtype=float)
        if position.shape != (n, 3):
            raise ValueError(f"expected position with shape ({n}, 3), got {position.shape}")
        _check_finite("q", q)
        _check_finite("position", position)
        if rotation is not None:
            rotation = np.array(rotation, dtype=float)
            if rotation.shape != (n, 3, 3):
                raise ValueError(f"expected rotation with shape ({n}, 3, 3), got {rotation.shape}")
            _check_finite("rotation", rotation.reshape(n, 9))
            ortho = np.abs(rotation @ np.swapaxes(rotation, -1, -2) - np.eye(3)).max(axis=(1, 2))
            if (ortho > 1e-6).any() or (np.linalg.det(rotation) < 0).any():
                bad = np.nonzero((ortho > 1e-6) | (np.linalg.det(rotation) < 0))[0]
                raise ValueError(f"rotation must be proper orthonormal: rows {bad[:10].tolist()}")
        ids = np.array([str(i) for i in range(n)] if ids is None else ids).astype(str)
        if ids.shape != (n,):
            raise ValueError(f"expected ids with shape ({n},), got {ids.shape}")
        uniq, counts = np.unique(ids, return_counts=True)
        if (counts > 1).any():
            raise ValueError(f"pose ids must be unique: duplicated {uniq[counts > 1][:10].tolist()}")
        if weights is not None:
            weights = np.array(weights, dtype=float)
            if weights.shape != (n,):
                raise ValueError(f"expected weights with shape ({n},), got {weights.shape}")
            _check_finite("weights", weights[:, None])
            if (weights < 0).any():
                raise ValueError(f"weights must be >= 0: rows {np.nonzero(weights < 0)[0][:10].tolist()}")
        cycle = None if cycle is None else np.array(cycle, dtype=int)
        target = None if target is None else np.array(target, dtype=int)
        for name, arr in (("cycle", cycle), ("target", target)):
            if arr is not None and arr.shape != (n,):
                raise ValueError(f"expected {name} with shape ({n},), got {arr.shape}")
        for name, arr in (("q", q), ("position", position), ("rotation", rotation),
                          ("ids", ids), ("weights", weights), ("cycle", cycle), ("target", target)):
            if arr is not None:
                arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "meta", dict(meta))

    @property
    def n_poses(self) -> int:
        return int(self.q.shape[0])

    @property
    def n_joints(self) -> int:
        return int(self.q.shape[1])

    @property
    def has_orientation(self) -> bool:
        return self.rotation is not None

    def __len__(self) -> int:
        return self.n_poses

    def subset(self, index: ArrayLike) -> MeasurementSet:
        """A new set with the poses at `index` (integer indices or a boolean mask)."""
        idx = np.asarray(index)
        if idx.dtype == bool:
            if idx.shape != (self.n_poses,):
                raise ValueError(f"expected a boolean mask of shape ({self.n_poses},), got {idx.shape}")
            idx = np.nonzero(idx)[0]
        if idx.size == 0:
            raise ValueError("subset is empty")
        return MeasurementSet(
            q=self.q[idx], position=self.position[idx], rotation=_take(self.rotation, idx),
            ids=self.ids[idx], weights=_take(self.weights, idx), cycle=_take(self.cycle, idx),
            target=_take(self.target, idx), meta=self.meta,
        )

    def split(self, fraction: float, seed: int) -> tuple[MeasurementSet, MeasurementSet]:
        """Seeded random split into (identification, validation) with `fraction` in the first."""
        if not 0.0 < fraction < 1.0:
            raise ValueError(f"split fraction must be in (0, 1), got {fraction}")
        n_first = round(fraction * self.n_poses)
        if n_first < 1 or n_first >= self.n_poses:
            raise ValueError(f"split {fraction} of {self.n_poses} poses leaves one side empty")
        perm = np.random.default_rng(seed).permutation(self.n_poses)
        return self.subset(np.sort(perm[:n_first])), self.subset(np.sort(perm[n_first:]))

    def position_only(self) -> MeasurementSet:
        """The same poses without orientation (what a position-only tracker would give)."""
        return MeasurementSet(q=self.q, position=self.position, rotation=None, ids=self.ids,
                              weights=self.weights, cycle=self.cycle, target=self.target,
                              meta=self.meta)

    def concatenate(self, other: MeasurementSet) -> MeasurementSet:
        """Poses of both sets (ids must stay unique; orientation kept only if both have it)."""
        return MeasurementSet(
            q=np.concatenate([self.q, other.q]),
            position=np.concatenate([self.position, other.position]),
            rotation=_join(self.rotation, other.rotation), ids=np.concatenate([self.ids, other.ids]),
            weights=_join(self.weights, other.weights), cycle=_join(self.cycle, other.cycle),
            target=_join(self.target, other.target), meta=self.meta,
        )
