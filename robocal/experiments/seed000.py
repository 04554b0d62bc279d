"""Seed 000, simulated: PUMA 560 in MCPC, pose measurements, accuracy vs number of poses.

Protocol (seed 000 §6A): the nominal MCPC model of Table 1; a true robot with errors on
all 30 MCPC link parameters; 25 measured poses inside the joint limits, of which the first
n = 6 … 15 identify the model and 10 others verify it; full-pose measurements with
uniform noise U[−0.1, 0.1] mm and U[−0.001, 0.001] rad. For each n: mean and standard
deviation of the verification position and orientation errors (the paper's Figs. 5 and 6,
model prediction against measured pose) and the observability index O1 of the
identification Jacobian at the estimate (Fig. 7). Averaged over seeded trials; `vs_true`
compares against the noise-free true poses.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..geometry import rotation_error
from ..identify import identify
from ..kinematics import forward_kinematics
from ..library import load_robot
from ..measure.virtual import SEED000_POSE, measure, perturb
from ..plan import sample_regular_joints
from ..robot import Robot
from ..typing import FloatArray

N_RANGE = tuple(range(6, 16))


def nominal_robot() -> Robot:
    return load_robot("puma560_mcpc")


def _errors(model: Robot, q: FloatArray, position: FloatArray, rotation: FloatArray
            ) -> tuple[FloatArray, FloatArray]:
    T = forward_kinematics(model, q)
    return (np.linalg.norm(T[:, :3, 3] - position, axis=1),
            np.linalg.norm(rotation_error(rotation, T[:, :3, :3]), axis=1))


def _ms(x: FloatArray) -> dict[str, float]:
    return {"mean": float(np.mean(x)), "std": float(np.std(x)), "max": float(np.max(x))}


def run_trial(seed: int, *, sigma: tuple[float, float] = (0.5, 0.5e-3)) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    nominal = nominal_robot()
    links = [n for n, g in zip(nominal.param_names, nominal.param_groups, strict=True) if g == "link"]
    true = perturb(nominal, sigma, rng, names=links)
    q = sample_regular_joints(nominal, 25, rng)
    data = measure(true, q, SEED000_POSE, rng)
    ident, verify = data.subset(np.arange(15)), data.subset(np.arange(15, 25))
    T_true = forward_kinematics(true, verify.q)
    R_verify = verify.rotation
    assert R_verify is not None  # SEED000_POSE measures orientations
    rows = []
    for n in N_RANGE:
        res = identify(nominal, ident.subset(np.arange(n)), parameters="full")
        pos, rot = _errors(res.robot, verify.q, verify.position, R_verify)
        pos_t, rot_t = _errors(res.robot, verify.q, T_true[:, :3, 3], T_true[:, :3, :3])
        rows.append({
            "n": n, "position_mm": _ms(pos), "orientation_rad": _ms(rot),
            "vs_true": {"position_mm": _ms(pos_t), "orientation_rad": _ms(rot_t)},
            "O1": float(res.at_estimate.indices.get("O1", 0.0)),
            "rank": int(res.identifiability.rank), "fitted": len(res.fitted),
        })
    pos0, rot0 = _errors(nominal, verify.q, verify.position, R_verify)
    return {"seed": int(seed), "nominal": {"position_mm": _ms(pos0), "orientation_rad": _ms(rot0)},
            "by_n": rows}


def run(trials: int = 10, seed: int = 0, **options: Any) -> dict[str, Any]:
    """Seeded trials and the per-n means over trials."""
    results = [run_trial(seed + i, **options) for i in range(trials)]
    summary = []
    for k, n in enumerate(N_RANGE):
        rows = [t["by_n"][k] for t in results]
        summary.append({
            "n": n,
            "position_mean_mm": float(np.mean([r["position_mm"]["mean"] for r in rows])),
            "position_std_mm": float(np.mean([r["position_mm"]["std"] for r in rows])),
            "orientation_mean_rad": float(np.mean([r["orientation_rad"]["mean"] for r in rows])),
            "orientation_std_rad": float(np.mean([r["orientation_rad"]["std"] for r in rows])),
            "vs_true_position_mean_mm": float(np.mean([r["vs_true"]["position_mm"]["mean"] for r in rows])),
            "O1": float(np.mean([r["O1"] for r in rows])),
        })
    return {"experiment": "seed000", "trials": results, "summary": {"n_trials": trials, "by_n": summary}}
