"""Benchmark: identification speed and memory, with its baselines measured in the same run.

The problem (as issue 12 states it): seed 002's RS010N with a 100 mm tool, errors of
0.5 mm / 0.5 mrad, regular joints, a laser tracker with σ = 0.02 mm, position only; the
full model (MDH + β + base + tool) identified. BLAS is pinned to one thread: the matrices
are small, and on a shared 2-core machine BLAS threads only add contention noise.

  (a) `identify()` — the whole pipeline (checks, registration, frames warm start,
      identifiability at the start and at the estimate, LM, σ) — at 50 and 1000 poses,
      against, on the identical campaign:
        * reference — a plain two-pass finite-difference identification written with numpy
          and scipy alone (benchmarks/reference_fd.py);
        * minpack — the same pipeline with scipy's MINPACK LM on robocal's analytic
          Jacobian (`identify(..., solver="minpack")`);
        * fd — the same pipeline with central-difference Jacobians.
      ratio = baseline / robocal; validation RMS against the noise-free truth on 500
      other poses, robocal and reference (the same accuracy is part of the claim).
  (b) scaling, 50 → 100 k poses: median time, µs per pose, and peak memory per pose of one
      identification (tracemalloc, in a run of its own).

Medians over repeats (wall time; robocal's own at least 2000 / poses repeats, the baselines
at least three). The header says the machine and its load.

    python benchmarks/bench_identify.py [--repeats 9] [--sizes 50,1000] [--scaling 50,...]
                                        [--no-scaling] [--json]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse
import json
import platform
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np
import scipy

sys.path.insert(0, str(Path(__file__).resolve().parent))
from reference_fd import identify_fd

from robocal.identify import identify
from robocal.kinematics import forward_kinematics
from robocal.library import load_robot
from robocal.measure.virtual import Instrument, measure, perturb
from robocal.plan import sample_regular_joints

SCALING = (50, 200, 1000, 5000, 20000, 100000)


def machine() -> dict:
    """Where and under what load the numbers were taken."""
    return {"cpus": os.cpu_count(), "load_average": [round(v, 2) for v in os.getloadavg()],
            "python": platform.python_version(), "numpy": np.__version__, "scipy": scipy.__version__,
            "platform": platform.platform(), "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS")}


def campaign(n_poses: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    nominal = load_robot("rs010n").with_frames(tool={"z": 100.0})
    true = perturb(nominal, (0.5, 0.5e-3), rng)
    q = sample_regular_joints(nominal, n_poses, rng)
    data = measure(true, q, Instrument("tracker", "gaussian", 0.02, 0.0), rng)
    return nominal, true, data


def median_time(fn, repeats: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), out


def _validation_rms(true, seed: int):
    q_val = sample_regular_joints(true, 500, np.random.default_rng(seed + 1))
    p_true = forward_kinematics(true, q_val)[:, :3, 3]

    def rms(params: np.ndarray) -> float:
        e = forward_kinematics(true, q_val, params)[:, :3, 3] - p_true
        return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))
    return rms


def compare(n_poses: int, repeats: int, seed: int = 0) -> dict:
    nominal, true, data = campaign(n_poses, seed)
    identify(nominal, data)  # warm caches (imports, first allocations)
    # a short solve's time is bimodal on a shared machine (a neighbour on the sibling core):
    # enough repeats that the median is the typical run, not the luck of nine
    t_ours, res = median_time(lambda: identify(nominal, data), max(repeats, 2000 // n_poses))
    few = max(3, repeats // 3)
    t_minpack, _ = median_time(lambda: identify(nominal, data, solver="minpack"), few)
    t_fd, _ = median_time(lambda: identify(nominal, data, finite_differences=True), few)
    frames = nominal.indices(nominal.frame_parameter_names())
    selected = nominal.indices(nominal.model_parameter_names())
    t_ref, (x_ref, keep) = median_time(
        lambda: identify_fd(nominal.chain, nominal.params.copy(), nominal.is_angle(), frames, selected,
                            data.q, data.position, 0.02), few)
    rms = _validation_rms(true, seed)
    return {
        "n_poses": n_poses, "fitted": len(res.fitted), "reference_fitted": int(keep.size),
        "robocal_ms": 1e3 * t_ours,
        "reference_ms": 1e3 * t_ref, "minpack_ms": 1e3 * t_minpack, "fd_ms": 1e3 * t_fd,
        "ratio_reference": t_ref / t_ours, "ratio_minpack": t_minpack / t_ours, "ratio_fd": t_fd / t_ours,
        "validation_rms_mm": {"robocal": rms(res.robot.params), "reference": rms(x_ref)},
    }


def scaling(sizes: tuple[int, ...], repeats: int) -> list[dict]:
    rows = []
    for n in sizes:
        nominal, _, data = campaign(n)
        identify(nominal, data)
        reps = max(1, min(200, 20000 // n))
        t, res = median_time(lambda nominal=nominal, data=data: identify(nominal, data), reps)
        tracemalloc.start()
        identify(nominal, data)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        rows.append({"n_poses": n, "repeats": reps, "ms": 1e3 * t, "us_per_pose": 1e6 * t / n,
                     "peak_bytes_per_pose": peak / n, "rms_mm": res.rms_mm})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--sizes", default="50,1000", help="pose counts of the comparison rows")
    ap.add_argument("--scaling", default=",".join(map(str, SCALING)), help="pose counts of the scaling table")
    ap.add_argument("--no-scaling", action="store_true")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    before = machine()
    rows = [compare(int(n), args.repeats) for n in args.sizes.split(",")]
    table = [] if args.no_scaling else scaling(tuple(int(n) for n in args.scaling.split(",")), args.repeats)
    out = {"machine": before, "load_average_after": [round(v, 2) for v in os.getloadavg()],
           "comparison": rows, "scaling": table}
    if args.json:
        print(json.dumps(out, indent=1))
        return
    m = before
    print(f"# {m['cpus']} CPUs, load average {m['load_average']} (after: {out['load_average_after']}), "
          f"python {m['python']}, numpy {m['numpy']}, scipy {m['scipy']}, BLAS threads {m['blas_threads']}")
    print(f"{'poses':>6}{'fitted':>7} | {'robocal ms':>10}{'reference':>10}{'ratio':>7} | {'minpack':>8}{'ratio':>6} | "
          f"{'FD ms':>8}{'ratio':>6} | {'val RMS mm':>10}{'reference':>10}")
    for r in rows:
        v = r["validation_rms_mm"]
        print(f"{r['n_poses']:>6}{r['fitted']:>7} | {r['robocal_ms']:10.1f}{r['reference_ms']:10.1f}"
              f"{r['ratio_reference']:7.1f} | {r['minpack_ms']:8.1f}{r['ratio_minpack']:6.2f} | "
              f"{r['fd_ms']:8.1f}{r['ratio_fd']:6.1f} | {v['robocal']:10.5f}{v['reference']:10.5f}")
    if table:
        print(f"\n{'poses':>7} | {'identify ms':>11} | {'µs/pose':>8} | {'peak B/pose':>11}")
        for r in table:
            print(f"{r['n_poses']:>7} | {r['ms']:11.1f} | {r['us_per_pose']:8.2f} | {r['peak_bytes_per_pose']:11.0f}")


if __name__ == "__main__":
    main()
