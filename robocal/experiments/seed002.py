"""Seed 002, simulated: RS010N MDH, D-10 versus T-10 on a virtual robot.

Protocol (seed 002 §3–4, made virtual so the truth is known):
  * nominal RS010N (Table I) as MDH with β on joint 2, a tracker target (SMR) 100 mm out
    on the flange axis;
  * the true robot: Gaussian errors on all 25 MDH parameters and on the base and tool
    frames (σ 0.5 mm / 0.5 mrad by default);
  * a position-only laser tracker with σ = 0.02 mm; 50 identification and 25 validation
    poses drawn inside the joint limits;
  * compensation judged as on the real robot: a Cartesian validation target is commanded
    through the controller's model (nominal; nominal + identified frames; the full
    identified model; nominal + the 10 D-10 values; nominal + the 10 T-10 values; nominal
    with corrected targets), the *true* robot moves to the joints that controller's IK
    computes, and the tracker measures where the TCP lands (same noise draws for every
    scheme). `true` commands through the true model: what is left is the tracker noise,
    the floor. `vs_true` gives the same statistics without the tracker noise.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..compensate import controller_joints, correct_targets, d10, t10
from ..identify import identify
from ..kinematics import forward_kinematics
from ..library import load_robot
from ..measure.virtual import Instrument, measure, perturb
from ..metrics import error_stats
from ..plan import plan_poses, sample_regular_joints
from ..robot import Robot
from ..typing import FloatArray

SCHEMES = ("nominal", "frames", "full", "d10", "t10", "target", "true")
STAT_KEYS = ("mean", "rms", "std", "max", "p95", "mae_x", "mae_y", "mae_z")


def nominal_robot() -> Robot:
    """RS010N with the tracker SMR 100 mm along the flange axis."""
    return load_robot("rs010n").with_frames(tool={"z": 100.0})


def _stats(errors: FloatArray) -> dict[str, float]:
    d = error_stats(errors).as_dict()
    return {k: float(d[k]) for k in STAT_KEYS}


def run_trial(seed: int, *, n_identify: int = 50, n_validate: int = 25, noise_mm: float = 0.02,
              sigma: tuple[float, float] = (0.5, 0.5e-3)) -> dict[str, Any]:
    """One seeded trial; returns per-scheme validation statistics (mm) and the identification."""
    rng = np.random.default_rng(seed)
    nominal = nominal_robot()
    true = perturb(nominal, sigma, rng)
    tracker = Instrument("tracker", "gaussian", noise_mm, 0.0)
    # the identification poses are planned (DETMAX on O1 over regular candidates), as a
    # calibration engineer would; validation poses are random regular configurations
    q_id = plan_poses(nominal, n_identify, candidates=sample_regular_joints(nominal, 10 * n_identify, rng)).q
    q_val = sample_regular_joints(nominal, n_validate, rng)
    data = measure(true, q_id, tracker, rng)
    landing_noise = noise_mm * rng.standard_normal((n_validate, 3))

    frames = identify(nominal, data, parameters="frames")
    full = identify(nominal, data, parameters="full")
    t10_res = t10(nominal, data)
    controllers = {
        "nominal": nominal, "frames": frames.robot, "full": full.robot,
        "d10": d10(nominal, full), "t10": t10_res.robot, "true": true,
    }
    T_target = forward_kinematics(nominal, q_val)
    p_target = T_target[:, :3, 3]
    schemes: dict[str, Any] = {}
    vs_true: dict[str, Any] = {}
    converged = {}
    for name in SCHEMES:
        if name == "target":
            corr = correct_targets(nominal, full.robot, T_target, q_seed=q_val)
            q_cmd, ok = controller_joints(nominal, corr.T_command, corr.q)
            ok = ok & corr.converged
        else:
            q_cmd, ok = controller_joints(controllers[name], T_target, q_val)
        landed = forward_kinematics(true, q_cmd)[:, :3, 3]
        schemes[name] = _stats(landed + landing_noise - p_target)
        vs_true[name] = _stats(landed - p_target)
        converged[name] = bool(ok.all())
    return {
        "seed": int(seed),
        "schemes": schemes,
        "vs_true": vs_true,
        "ik_converged": converged,
        "identification": {
            "full": {"fitted": list(full.fitted), "fixed": list(full.fixed),
                     "redundant": [r.describe() for r in full.identifiability.redundancies],
                     "unobservable": list(full.identifiability.unobservable),
                     "rms_mm": full.rms_mm, "iterations": full.n_iterations},
            "t10": {"fitted": list(t10_res.fitted), "fixed": list(t10_res.fixed), "rms_mm": t10_res.rms_mm},
        },
    }


def summarize(trials: list[dict[str, Any]]) -> dict[str, Any]:
    """Medians over trials and the seed-002 comparisons."""
    rms = {s: np.array([t["schemes"][s]["rms"] for t in trials]) for s in SCHEMES}
    ratio_full = rms["full"] / rms["true"]
    return {
        "n_trials": len(trials),
        "median": {s: {k: float(np.median([t["schemes"][s][k] for t in trials])) for k in STAT_KEYS}
                   for s in SCHEMES},
        "full_over_true_rms": {"median": float(np.median(ratio_full)), "max": float(ratio_full.max())},
        "t10_beats_d10": int(np.sum(rms["t10"] < rms["d10"])),
        "target_over_full_rms": {"median": float(np.median(rms["target"] / rms["full"])),
                                 "max": float(np.max(rms["target"] / rms["full"]))},
    }


def run(trials: int = 20, seed: int = 0, **options: Any) -> dict[str, Any]:
    """`trials` seeded trials (seeds seed, seed+1, …) and their summary."""
    results = [run_trial(seed + i, **options) for i in range(trials)]
    return {"experiment": "seed002", "trials": results, "summary": summarize(results)}
