"""robocal's Levenberg–Marquardt (`robocal.lm`) against MINPACK (`least_squares(method="lm")`)
on the same problems: textbook ones with known minima, and identifications — virtual
robots (tracker and 6D, weighted) and the real UR5 grid — where both must give the same
parameters, σ, identifiability and validation error."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import least_squares

from robocal.identify import identify
from robocal.io.datasets import bundled_dataset_path, load_dataset
from robocal.library import load_robot
from robocal.lm import NormalEquations, levenberg_marquardt
from robocal.measure.sets import MeasurementSet
from robocal.measure.virtual import Instrument, measure, perturb, sample_joints
from robocal.report import validation_stats


def _normal(fun, jac):
    def normal(x: np.ndarray) -> NormalEquations:
        r, J = fun(x), jac(x)
        return NormalEquations(cost=0.5 * float(r @ r), g=J.T @ r, H=J.T @ J)
    return normal


def rosenbrock(x: np.ndarray) -> np.ndarray:
    return np.array([10.0 * (x[1] - x[0] ** 2), 1.0 - x[0]])


def rosenbrock_jac(x: np.ndarray) -> np.ndarray:
    return np.array([[-20.0 * x[0], 10.0], [-1.0, 0.0]])


def test_rosenbrock_from_the_textbook_start() -> None:
    res, ne = levenberg_marquardt(_normal(rosenbrock, rosenbrock_jac), np.array([-1.2, 1.0]), np.ones(2))
    assert res.success and res.status > 0
    assert np.abs(res.x - 1.0).max() < 1e-8
    assert ne.cost < 1e-20
    ref = least_squares(rosenbrock, [-1.2, 1.0], jac=rosenbrock_jac, method="lm", xtol=1e-10, ftol=1e-10, gtol=1e-10)
    assert np.abs(res.x - ref.x).max() < 1e-8


def test_exponential_fit_with_scaled_variables() -> None:
    """Two variables of very different size (an amplitude in thousands, a rate in 1e-3):
    x_scale makes the damping act in comparable units, as MINPACK's `diag` does."""
    t = np.linspace(0, 1000, 60)
    truth = np.array([2500.0, 3e-3])
    y = truth[0] * np.exp(-truth[1] * t) + np.random.default_rng(0).normal(0, 1.0, t.size)

    def fun(x: np.ndarray) -> np.ndarray:
        return x[0] * np.exp(-x[1] * t) - y

    def jac(x: np.ndarray) -> np.ndarray:
        e = np.exp(-x[1] * t)
        return np.column_stack([e, -x[0] * t * e])

    x0 = np.array([1000.0, 1e-3])
    res, _ = levenberg_marquardt(_normal(fun, jac), x0, np.array([1000.0, 1e-3]))
    ref = least_squares(fun, x0, jac=jac, method="lm", x_scale=[1000.0, 1e-3], xtol=1e-10, ftol=1e-10, gtol=1e-10)
    assert res.status > 0
    assert np.allclose(res.x, ref.x, rtol=1e-8)
    assert res.cost == pytest.approx(ref.cost, rel=1e-12)


def test_evaluation_budget_and_stopping_from_the_callback() -> None:
    normal = _normal(rosenbrock, rosenbrock_jac)
    res, _ = levenberg_marquardt(normal, np.array([-1.2, 1.0]), np.ones(2), max_nfev=2)
    assert res.status == 0 and not res.success and res.nfev == 2

    class Stop(Exception):
        pass

    seen: list[float] = []

    def on_accept(x: np.ndarray, ne: NormalEquations) -> None:
        seen.append(ne.cost)
        if len(seen) == 3:
            raise Stop

    with pytest.raises(Stop):
        levenberg_marquardt(normal, np.array([-1.2, 1.0]), np.ones(2), on_accept=on_accept)
    assert seen[0] > seen[1] > seen[2]  # accepted points only: the cost goes down


def _virtual(name: str, n: int, six_d: bool, weighted: bool, seed: int = 0):
    rng = np.random.default_rng(seed)
    nominal = load_robot(name).with_frames(tool={"z": 100.0})
    true = perturb(nominal, (0.5, 0.5e-3), rng)
    inst = Instrument("pose" if six_d else "tracker", "gaussian", 0.02, 2e-5)
    data = measure(true, sample_joints(nominal, n, rng), inst, rng)
    if weighted:
        data = MeasurementSet(data.q, data.position, data.rotation, ids=data.ids,
                              weights=rng.uniform(0.5, 2.0, n), meta=data.meta)
    valid = measure(true, sample_joints(nominal, 300, rng), Instrument("tracker", "gaussian", 0.0), rng)
    return nominal, data, valid


def _same_identification(a, b, nominal, valid) -> None:
    assert a.fitted == b.fitted and a.fixed == b.fixed
    assert a.identifiability.fitted == b.identifiability.fitted
    assert a.identifiability.rank == b.identifiability.rank
    assert np.allclose(a.at_estimate.singular_values, b.at_estimate.singular_values, rtol=1e-7)
    fit = nominal.indices(a.fitted)
    sigma = a.sigma[fit]
    # the same optimum: parameters apart by a negligible fraction of their own σ
    assert (np.abs(a.robot.params[fit] - b.robot.params[fit]) / sigma).max() < 1e-3
    assert np.allclose(a.sigma, b.sigma, rtol=1e-6, atol=1e-15)
    assert a.rms_mm == pytest.approx(b.rms_mm, rel=1e-9)
    va, vb = validation_stats(a.robot, valid).as_dict(), validation_stats(b.robot, valid).as_dict()
    assert va["mean"] == pytest.approx(vb["mean"], rel=1e-6)
    assert a.converged and b.converged


@pytest.mark.parametrize("name, n, six_d, weighted", [
    ("rs010n", 50, False, False), ("rs010n", 1000, False, False), ("ur5", 200, True, False),
    ("puma560_mcpc", 300, False, True), ("ur10", 150, True, True)])
def test_identify_gives_minpacks_answer(name: str, n: int, six_d: bool, weighted: bool) -> None:
    nominal, data, valid = _virtual(name, n, six_d, weighted)
    ours = identify(nominal, data, solver="robocal")
    theirs = identify(nominal, data, solver="minpack")
    _same_identification(ours, theirs, nominal, valid)
    assert identify(nominal, data).robot.params.tobytes() == ours.robot.params.tobytes()  # "auto" is ours


def test_real_ur5_gives_minpacks_answer() -> None:
    ident, valid = load_dataset(bundled_dataset_path("ur5_grid_1000")).split(0.8, seed=0)
    nominal = load_robot("ur5").with_frames(tool={"z": 31.0})
    for parameters in ("full", "compensable+frames"):
        ours = identify(nominal, ident, parameters=parameters, solver="robocal")
        theirs = identify(nominal, ident, parameters=parameters, solver="minpack")
        _same_identification(ours, theirs, nominal, valid)


def test_robust_losses_stay_on_scipy_and_the_solver_name_is_checked() -> None:
    nominal, data, _ = _virtual("rs010n", 60, False, False)
    with pytest.raises(ValueError, match="robocal's LM solves the plain least-squares loss"):
        identify(nominal, data, loss="soft_l1", solver="robocal")
    with pytest.raises(ValueError, match="unknown solver 'gauss'"):
        identify(nominal, data, solver="gauss")
    assert identify(nominal, data, loss="soft_l1").converged  # auto → least_squares' TRF
