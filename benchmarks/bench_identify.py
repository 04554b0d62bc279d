"""Benchmark: full identification (MDH + base + tool) on 50 and 1000 poses.

Two comparisons, each against a baseline measured in the same run on the identical
problem (same campaign, same residuals, same fitted parameter set, same start point):

  * solve — the Levenberg–Marquardt solve as robocal runs it (`least_squares` with the
    analytic chain Jacobian) against plain `scipy.optimize.least_squares` (MINPACK LM)
    with its finite-difference Jacobian;
  * pipeline — the whole `identify()` (registration, frames warm start, identifiability at
    the start and at the estimate, LM, covariance) against the same pipeline with every
    Jacobian taken by central differences (`identify(..., finite_differences=True)`).

Medians over repeats; ratio = baseline / robocal. BLAS is pinned to one thread: the
matrices are small, and on a shared 2-core machine BLAS threads only add contention noise.

    python benchmarks/bench_identify.py [--repeats 9] [--json]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse
import json
import time

import numpy as np
from scipy.optimize import least_squares

from robocal.identify import _solve, identify
from robocal.kinematics import forward_kinematics
from robocal.library import load_robot
from robocal.measure.virtual import Instrument, measure, perturb
from robocal.plan import sample_regular_joints
from robocal.registration import register_base
from robocal.residuals import Residuals

TOL = 1e-10


def _campaign(n_poses: int, seed: int):
    rng = np.random.default_rng(seed)
    nominal = load_robot("rs010n").with_frames(tool={"z": 100.0})
    true = perturb(nominal, (0.5, 0.5e-3), rng)
    q = sample_regular_joints(nominal, n_poses, rng)
    data = measure(true, q, Instrument("tracker", "gaussian", 0.02, 0.0), rng)
    return nominal, true, data


def _median_time(fn, repeats: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), out


def bench(n_poses: int, repeats: int, seed: int = 0) -> dict:
    nominal, true, data = _campaign(n_poses, seed)
    t_identify, res = _median_time(lambda: identify(nominal, data), repeats)
    t_identify_fd, res_fd = _median_time(lambda: identify(nominal, data, finite_differences=True),
                                         max(3, repeats // 3))

    fit_idx = nominal.indices(res.fitted)
    x0, L = register_base(nominal, data)
    scale = np.where(nominal.is_angle(), 1.0 / L, 1.0)

    def ours():
        problem = Residuals(nominal, data, rotation_weight=1000.0)  # fresh: no cached states
        return _solve(problem, x0, fit_idx, scale, loss="linear", f_scale=1.0, max_nfev=None,
                      callback=None, progress=(0.0, 1.0), history=[], tol=TOL)[1]

    problem_fd = Residuals(nominal, data, rotation_weight=1000.0)

    def fun(z: np.ndarray) -> np.ndarray:
        x = x0.copy()
        x[fit_idx] = z
        return problem_fd.residual(x).ravel()

    def baseline():
        return least_squares(fun, x0[fit_idx], method="lm", jac="2-point", x_scale=scale[fit_idx],
                             xtol=TOL, ftol=TOL, gtol=TOL)

    t_solve, sol = _median_time(ours, repeats)
    t_base, base = _median_time(baseline, max(3, repeats // 3))
    q_val = sample_regular_joints(nominal, 200, np.random.default_rng(seed + 1))
    p_true = forward_kinematics(true, q_val)[:, :3, 3]

    def err(robot) -> float:
        e = forward_kinematics(robot, q_val)[:, :3, 3] - p_true
        return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))

    return {
        "n_poses": n_poses, "n_fitted": int(fit_idx.size), "repeats": repeats,
        "solve": {"robocal_ms": 1e3 * t_solve, "baseline_fd_ms": 1e3 * t_base, "ratio": t_base / t_solve,
                  "robocal_cost": float(sol.cost), "baseline_cost": float(base.cost),
                  "robocal_nfev": int(sol.nfev), "baseline_nfev": int(base.nfev)},
        "pipeline": {"robocal_ms": 1e3 * t_identify, "baseline_fd_ms": 1e3 * t_identify_fd,
                     "ratio": t_identify_fd / t_identify,
                     "error_vs_true_mm": {"robocal": err(res.robot), "finite_differences": err(res_fd.robot)}},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rows = [bench(n, args.repeats) for n in (50, 1000)]
    if args.json:
        print(json.dumps(rows, indent=1))
        return
    print(f"{'poses':>6}{'fitted':>7} | {'LM solve ms':>11}{'FD lstsq ms':>12}{'ratio':>7} | "
          f"{'identify ms':>11}{'FD identify ms':>15}{'ratio':>7} | {'cost':>10}{'cost FD':>10}")
    for r in rows:
        s, p = r["solve"], r["pipeline"]
        print(f"{r['n_poses']:>6}{r['n_fitted']:>7} | {s['robocal_ms']:11.1f}{s['baseline_fd_ms']:12.1f}"
              f"{s['ratio']:7.1f} | {p['robocal_ms']:11.1f}{p['baseline_fd_ms']:15.1f}{p['ratio']:7.1f} | "
              f"{s['robocal_cost']:10.5g}{s['baseline_cost']:10.5g}")


if __name__ == "__main__":
    main()
