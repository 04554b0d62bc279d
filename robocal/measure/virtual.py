"""The virtual robot: error injection and instrument simulation for tests, demos and planning.

A simulated campaign (seed 000 §6A, seed 002 §3) is

    robot_true = perturb(robot_nominal)                 Gaussian parameter errors
    q          = sample_joints(robot_nominal, N)        uniform inside the joint limits
    measured   = FK_true(q) ⊕ instrument noise          per-axis position noise (mm) and, for
                                                        a pose instrument, R_meas = exp([n]×)·R_true

The rotation noise n (rad, per axis) is applied in the world frame, the same side as the
residual `log(R_measured · R_modelᵀ)`, so that residual is exactly n on the true robot.
Uniform noise U[−w, w] has standard deviation w/√3; seed 000 uses w = 0.1 mm and 0.001 rad.
Every function takes an explicit `numpy.random.Generator` (or a seed) so runs reproduce.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Literal

import numpy as np
from scipy.spatial.transform import Rotation

from .. import kinematics
from ..robot import JointType, Robot
from ..typing import ArrayLike, FloatArray
from .sets import MeasurementSet

#: Default parameter error σ: 0.5 mm for lengths, 0.5 mrad for angles — the size of the
#: errors seed 002 identifies on real arms (Δd4 ≈ 1 mm, Δθ of a few tenths of a mrad).
DEFAULT_SIGMA: tuple[float, float] = (0.5, 0.5e-3)

RngLike = np.random.Generator | int | None


def _rng(rng: RngLike) -> np.random.Generator:
    return rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)


def sample_joints(robot: Robot, n: int, rng: RngLike, *, margin: float = 0.1) -> FloatArray:
    """Joint vectors drawn uniformly inside the joint limits, kept `margin` away from them.

    Each joint's interval [lower, upper] is shrunk by `margin · (upper − lower)` at *each*
    end (margin = 0.1 samples the middle 80 %). A revolute range wider than 2π (e.g. ±360°)
    is first cut to a 2π window centred on the range (±π for a symmetric range): beyond one
    turn the configurations repeat, and a huge range would put most samples far from zero.

    Args:
        robot: gives the joint types and limits (rad / mm).
        n: number of joint vectors (≥ 1).
        rng: generator or seed.
        margin: fraction of the range kept free at each end, 0 ≤ margin < 0.5.

    Returns:
        (n, n_joints) joint values, rad (mm for prismatic joints).
    """
    if int(n) != n or n < 1:
        raise ValueError(f"expected n >= 1 joint vectors, got {n}")
    if not 0.0 <= margin < 0.5:
        raise ValueError(f"expected 0 <= margin < 0.5, got {margin}")
    lo, hi = robot.joint_limits.T.copy()
    revolute = np.array([t is JointType.REVOLUTE for t in robot.joint_types])
    wide = revolute & (hi - lo > 2.0 * np.pi)
    mid = 0.5 * (lo + hi)
    lo[wide], hi[wide] = mid[wide] - np.pi, mid[wide] + np.pi
    span = hi - lo
    return _uniform(_rng(rng), lo + margin * span, hi - margin * span, int(n))


def _uniform(rng: np.random.Generator, lo: FloatArray, hi: FloatArray, n: int) -> FloatArray:
    """(n, len(lo)) uniform draws in [lo, hi) per column."""
    draws: FloatArray = lo + (hi - lo) * rng.random((n, lo.size))
    return draws


def perturb(
    robot: Robot,
    sigma: Mapping[str, float] | tuple[float, float] | None = None,
    rng: RngLike = None,
    *,
    names: Sequence[str] | None = None,
) -> Robot:
    """A "true" robot: the nominal parameters plus independent Gaussian errors.

    Args:
        robot: the nominal robot.
        sigma: standard deviations. A pair `(length_mm, angle_rad)` sets the defaults per
            quantity (default `DEFAULT_SIGMA` = 0.5 mm, 0.5 mrad); a mapping overrides
            individual parameters by name (`{"d[4]": 1.0}`) and may also carry the keys
            "length" / "angle" to change the per-quantity defaults.
        rng: generator or seed (None: fresh entropy, not reproducible).
        names: the parameters that get errors (default: all, base and tool frames included);
            the others keep their nominal values.

    Returns:
        A new robot (same structure and name) whose `meta["perturbation"]` maps each
        perturbed parameter to its σ.

    Raises:
        ValueError: unknown parameter names, a σ for a parameter outside `names`, σ < 0.
    """
    length_sigma, angle_sigma = DEFAULT_SIGMA
    overrides: dict[str, float] = {}
    if isinstance(sigma, Mapping):
        overrides = {str(k): float(v) for k, v in sigma.items()}
        length_sigma = overrides.pop("length", length_sigma)
        angle_sigma = overrides.pop("angle", angle_sigma)
    elif sigma is not None:
        if len(sigma) != 2:
            raise ValueError(f"expected sigma as (length_mm, angle_rad) or a name -> sigma mapping, got {sigma!r}")
        length_sigma, angle_sigma = (float(s) for s in sigma)
    chosen = robot.param_names if names is None else tuple(names)
    robot.indices(chosen)  # raises ValueError naming an unknown parameter
    robot.indices(overrides)
    outside = sorted(set(overrides) - set(chosen))
    if outside:
        raise ValueError(f"sigma given for parameter(s) {outside} that are not in names")
    sig = np.where(robot.is_angle(), angle_sigma, length_sigma)
    for nm, s in overrides.items():
        sig[robot.index(nm)] = s
    mask = np.zeros(robot.n_params, dtype=bool)
    mask[robot.indices(chosen)] = True
    sig = np.where(mask, sig, 0.0)
    bad = ~np.isfinite(sig) | (sig < 0)
    if bad.any():
        got = {robot.param_names[i]: float(sig[i]) for i in np.nonzero(bad)[0]}
        raise ValueError(f"sigma values must be finite and >= 0, got {got}")
    # Draw for every parameter so the errors of one parameter do not depend on `names`.
    errors = _rng(rng).standard_normal(robot.n_params) * sig
    meta = dict(robot.meta)
    meta["perturbation"] = {nm: float(s) for nm, s, m in zip(robot.param_names, sig, mask, strict=True) if m}
    return robot.replace(params=robot.params + errors, meta=meta)


@dataclass(frozen=True)
class Instrument:
    """A simulated measuring instrument.

    Attributes:
        kind: "tracker" (positions only, e.g. a laser tracker, seed 002) or "pose"
            (position and orientation, e.g. seed 000's stereo camera on a fixture).
        noise: "gaussian" (the σ fields are standard deviations) or "uniform" (the σ fields
            are the half-widths w of U[−w, w], standard deviation w/√3).
        position_sigma_mm: per-axis position noise, mm.
        rotation_sigma_rad: per-axis rotation-vector noise, rad (unused by a tracker).
    """

    kind: Literal["tracker", "pose"] = "pose"
    noise: Literal["gaussian", "uniform"] = "gaussian"
    position_sigma_mm: float = 0.0
    rotation_sigma_rad: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in ("tracker", "pose"):
            raise ValueError(f"expected instrument kind 'tracker' or 'pose', got {self.kind!r}")
        if self.noise not in ("gaussian", "uniform"):
            raise ValueError(f"expected noise 'gaussian' or 'uniform', got {self.noise!r}")
        for name in ("position_sigma_mm", "rotation_sigma_rad"):
            v = float(getattr(self, name))
            if not np.isfinite(v) or v < 0:
                raise ValueError(f"expected {name} finite and >= 0, got {v}")
            object.__setattr__(self, name, v)


#: Seed 000 §6A: pose measurements with U[−0.1, 0.1] mm and U[−0.001, 0.001] rad noise.
SEED000_POSE = Instrument("pose", "uniform", 0.1, 0.001)
#: A position-only laser tracker (seed 002's set-up); 0.01 mm Gaussian is a typical
#: tracker class over a robot's volume, not a number from the seed.
LASER_TRACKER = Instrument("tracker", "gaussian", 0.01, 0.0)


def _noise(noise: str, scale: float, shape: tuple[int, ...], rng: np.random.Generator) -> FloatArray:
    if scale == 0.0:
        return np.zeros(shape)
    if noise == "uniform":
        return rng.uniform(-scale, scale, shape)
    return scale * rng.standard_normal(shape)


def measure(robot_true: Robot, q: ArrayLike, instrument: Instrument, rng: RngLike, *,
            ids: Sequence[str] | None = None) -> MeasurementSet:
    """What `instrument` reads when the true robot stands at joint vectors q.

    Args:
        robot_true: the robot whose exact FK is measured.
        q: (N, n_joints) rad / mm.
        instrument: kind and noise model.
        rng: generator or seed. Position noise is drawn first, then rotation noise.
        ids: optional (N,) pose ids.

    Returns:
        MeasurementSet with positions (mm) and, for a pose instrument, rotations;
        `meta` records the instrument and the robot measured.
    """
    q = np.asarray(q, dtype=float)
    if q.ndim != 2:
        raise ValueError(f"expected q with shape (N, {robot_true.n_joints}), got {q.shape}")
    T = kinematics.forward_kinematics(robot_true, q)
    gen = _rng(rng)
    N = q.shape[0]
    position = T[:, :3, 3] + _noise(instrument.noise, instrument.position_sigma_mm, (N, 3), gen)
    rotation = None
    if instrument.kind == "pose":
        dr = _noise(instrument.noise, instrument.rotation_sigma_rad, (N, 3), gen)
        rotation = Rotation.from_rotvec(dr).as_matrix() @ T[:, :3, :3]
    meta = {"source": "virtual", "robot": robot_true.name, "instrument": asdict(instrument),
            "units": {"position": "mm", "q": "rad (mm for prismatic joints)"}}
    return MeasurementSet(q=q, position=position, rotation=rotation, ids=ids, meta=meta)


def measure_exact(robot: Robot, q: ArrayLike, *, ids: Sequence[str] | None = None) -> MeasurementSet:
    """Noise-free pose measurements (exact FK of `robot`) at q `(N, n_joints)`."""
    q = np.asarray(q, dtype=float)
    if q.ndim != 2:
        raise ValueError(f"expected q with shape (N, {robot.n_joints}), got {q.shape}")
    T = kinematics.forward_kinematics(robot, q)
    meta = {"source": "virtual", "robot": robot.name, "instrument": "exact",
            "units": {"position": "mm", "q": "rad (mm for prismatic joints)"}}
    return MeasurementSet(q=q, position=T[:, :3, 3], rotation=T[:, :3, :3], ids=ids, meta=meta)


def simulate_campaign(
    robot_nominal: Robot,
    *,
    n_poses: int | None = None,
    rng: RngLike,
    sigma: Mapping[str, float] | tuple[float, float] | None = None,
    instrument: Instrument = SEED000_POSE,
    q: ArrayLike | None = None,
    names: Sequence[str] | None = None,
    margin: float = 0.1,
) -> tuple[Robot, MeasurementSet]:
    """A true robot and a simulated campaign on it, in one call.

    Draws, in this order from one generator: the parameter errors (`perturb`), the joint
    vectors (`sample_joints`, unless q is given), the instrument noise (`measure`).

    Args:
        robot_nominal: the nominal robot.
        n_poses: number of poses (may be omitted when q is given; must match it otherwise).
        rng: generator or seed.
        sigma, names: passed to `perturb`.
        instrument: default seed 000's uniform pose instrument.
        q: (N, n_joints) joint vectors to use instead of random ones.
        margin: passed to `sample_joints`.

    Returns:
        (robot_true, measurements).
    """
    gen = _rng(rng)
    if q is None and n_poses is None:
        raise ValueError("expected n_poses or q")
    if q is not None:
        q = np.asarray(q, dtype=float)
        if n_poses is not None and (q.ndim != 2 or q.shape[0] != n_poses):
            raise ValueError(f"expected q with shape ({n_poses}, {robot_nominal.n_joints}), got {q.shape}")
    robot_true = perturb(robot_nominal, sigma, gen, names=names)
    if q is None:
        assert n_poses is not None  # checked on entry
        q = sample_joints(robot_nominal, int(n_poses), gen, margin=margin)
    return robot_true, measure(robot_true, q, instrument, gen)
