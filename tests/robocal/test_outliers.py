"""Outlier flags: the robust z-score against its statistics (χ₃ norms of a 3-D Gaussian), bad
input, and the campaign a tracker spoils: a virtual RS010N with 3 % gross 5 mm errors, flagged,
excluded and re-solved back to the accuracy of the clean campaign."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from robocal.experiments.outliers import spoiled_campaign as campaign
from robocal.measure.virtual import Instrument
from robocal.outliers import flag_outliers, noise_floor_mm
from robocal.report import RunResult, prediction_errors, run_result

CHI3_STD = math.sqrt(3.0 - 8.0 / math.pi)   # std of χ₃: E[χ₃²] = 3, E[χ₃] = 2√2/√π
TRACKER = Instrument("tracker", "gaussian", 0.02, 0.0)


def chi3_cdf(x: float) -> float:
    """P(χ₃ ≤ x) = erf(x/√2) − √(2/π)·x·e^(−x²/2)."""
    return math.erf(x / math.sqrt(2.0)) - math.sqrt(2.0 / math.pi) * x * math.exp(-x * x / 2.0)


def bisect(f, lo: float, hi: float) -> float:
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if f(mid) < 0 else (lo, mid)
    return 0.5 * (lo + hi)


CHI3_MEDIAN = bisect(lambda x: chi3_cdf(x) - 0.5, 0.0, 10.0)
CHI3_MAD = bisect(lambda m: chi3_cdf(CHI3_MEDIAN + m) - chi3_cdf(CHI3_MEDIAN - m) - 0.5, 0.0, CHI3_MEDIAN)


def chi3_norms(n: int, sigma: float, seed: int) -> np.ndarray:
    """Norms of n 3-D Gaussian errors with σ per axis (mm)."""
    return np.linalg.norm(np.random.default_rng(seed).normal(0.0, sigma, size=(n, 3)), axis=1)


# --- the statistics -------------------------------------------------------------------------------
def test_noise_floor_is_the_std_of_the_norm_of_a_3d_gaussian():
    assert noise_floor_mm(0.02) == pytest.approx(0.02 * CHI3_STD, rel=1e-12)
    assert 0.673 < CHI3_STD < 0.674
    # and what a sample shows: 200 000 draws give the std to ≈ 0.2 %
    np.testing.assert_allclose(np.std(chi3_norms(200_000, 0.02, 1)), noise_floor_mm(0.02), rtol=0.01)


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("noise", [None, 0.05])
def test_pure_noise_is_rarely_flagged_and_the_scale_is_that_of_the_noise(seed, noise):
    """On χ₃ σ norms, z > 3.5 is a norm beyond ≈ 3.9 σ: P ≈ 0.15 % (< 1 %, with room for the
    sampling error of 5 000 draws, ±0.06 %). The scale is 1.4826·MAD, which for χ₃ is 0.682 σ
    (the std 0.673 σ, 1.3 % less): the sample's agrees with χ₃'s to 5 % (the sampling error
    of a MAD of 5 000 draws is ≈ 1.7 %, so this is 3 standard errors)."""
    sigma = 0.05
    r = chi3_norms(5000, sigma, seed)
    flags = flag_outliers(r, noise_mm=noise)
    assert flags.z.shape == flags.flagged.shape == (5000,) and flags.flagged.dtype == bool
    assert flags.flagged.mean() < 0.01
    np.testing.assert_allclose(1.4826 * CHI3_MAD, CHI3_STD, rtol=0.015)
    np.testing.assert_allclose(flags.scale_mm, sigma * 1.4826 * CHI3_MAD, rtol=0.05)
    np.testing.assert_allclose(flags.median_mm / sigma, CHI3_MEDIAN, rtol=0.03)
    assert flags.threshold == 3.5


def test_gross_errors_are_flagged_and_do_not_move_the_scale():
    sigma = 0.02
    clean = chi3_norms(500, sigma, 7)
    r = np.concatenate([clean, [5.0, 3.0, 1.0, 0.5, 0.25]])   # 0.25 mm: 12 σ
    flags = flag_outliers(r, noise_mm=sigma)
    assert flags.flagged[-5:].all()
    assert flags.flagged[:-5].sum() <= 2
    np.testing.assert_allclose(flags.scale_mm, flag_outliers(clean, noise_mm=sigma).scale_mm, rtol=0.03)


def test_a_small_example_by_hand():
    # median 3, |r − 3| = 2, 1, 0, 1, 97: MAD 1, scale 1.4826
    flags = flag_outliers([1.0, 2.0, 3.0, 4.0, 100.0])
    assert flags.median_mm == 3.0 and flags.scale_mm == pytest.approx(1.4826, rel=1e-12)
    np.testing.assert_allclose(flags.z, np.array([-2, -1, 0, 1, 97]) / 1.4826, rtol=1e-12)
    assert flags.flagged.tolist() == [False, False, False, False, True]
    # a lower threshold flags more, a higher one fewer
    assert flag_outliers([1.0, 2.0, 3.0, 4.0, 100.0], threshold=0.5).flagged.tolist() == [False] * 3 + [True] * 2
    assert not flag_outliers([1.0, 2.0, 3.0, 4.0, 100.0], threshold=100.0).flagged.any()


def test_the_declared_noise_floors_the_scale():
    """A fit far better than the instrument (spread 0.001 mm for σ = 0.02 mm) does not make
    a 0.01 mm residual an outlier: the scale is the noise's, 0.673 σ."""
    r = np.concatenate([0.01 + 0.001 * np.random.default_rng(2).standard_normal(100).clip(-2, 2), [0.03]])
    assert flag_outliers(r).flagged[-1]                                  # MAD alone: 0.03 is 20 scales out
    floored = flag_outliers(r, noise_mm=0.02)
    assert floored.scale_mm == noise_floor_mm(0.02) and not floored.flagged.any()


def test_zero_mad_falls_back_to_the_mean_absolute_deviation_and_equal_norms_flag_nothing():
    r = [1.0] * 6 + [1.5, 9.0]
    flags = flag_outliers(r)   # MAD 0; mean |r − 1| = 8.5 / 8
    assert flags.scale_mm == pytest.approx(math.sqrt(math.pi / 2) * 8.5 / 8, rel=1e-12)
    assert flags.flagged.tolist() == [False] * 7 + [True]
    same = flag_outliers([2.0] * 4)
    assert same.scale_mm == 0.0 and not same.flagged.any() and (same.z == 0).all()


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"residual_norms": []}, r"shape \(N,\), N >= 1, got \(0,\)"),
    ({"residual_norms": [[1.0, 2.0]]}, r"shape \(N,\), N >= 1, got \(1, 2\)"),
    ({"residual_norms": [1.0, math.nan]}, r"finite: NaN or inf at \[1\]"),
    ({"residual_norms": [1.0, math.inf]}, r"finite: NaN or inf at \[1\]"),
    ({"residual_norms": [1.0, -0.5]}, r">= 0 \(norms\): negative at \[1\]"),
    ({"residual_norms": [1.0], "threshold": 0.0}, r"threshold > 0, got 0.0"),
    ({"residual_norms": [1.0], "threshold": -3.5}, r"threshold > 0, got -3.5"),
    ({"residual_norms": [1.0], "threshold": math.nan}, r"threshold > 0, got nan"),
    ({"residual_norms": [1.0], "threshold": True}, r"threshold > 0, got True"),
    ({"residual_norms": [1.0], "noise_mm": 0.0}, r"noise_mm > 0 \(mm\), got 0.0"),
    ({"residual_norms": [1.0], "noise_mm": -1.0}, r"noise_mm > 0 \(mm\), got -1.0"),
])
def test_bad_input_is_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        flag_outliers(**kwargs)


# --- on a spoiled campaign ---------------------------------------------------------------------------
def test_gross_errors_are_flagged_and_the_re_solve_is_as_good_as_the_clean_campaign():
    """5 seeds × 200 poses, 6 of them 5 mm off: ≥ 95 % of those flagged with < 1 % of the
    others; the run excluding the flagged poses validates (on clean held-out poses) within
    1.1 × the RMS of the run on the clean campaign, while the spoiled run does not."""
    hits = false = n_bad = n_good = 0
    for seed in range(5):
        nominal, clean, spoiled, valid, bad = campaign(seed)
        baseline = run_result(nominal, clean, valid, "full").validation
        spoiled_run = run_result(nominal, spoiled, valid, "full", noise_mm=TRACKER.position_sigma_mm)
        assert spoiled_run.outliers is not None and spoiled_run.outliers.noise_mm == 0.02
        flagged = set(spoiled_run.outliers.identification.flagged_ids())
        hits, false = hits + len(flagged & bad), false + len(flagged - bad)
        n_bad, n_good = n_bad + len(bad), n_good + clean.n_poses - len(bad)
        again = run_result(nominal, spoiled, valid, "full", noise_mm=0.02, exclude=sorted(flagged))
        assert again.excluded_pose_ids == tuple(sorted(flagged))
        assert baseline is not None and again.validation is not None and spoiled_run.validation is not None
        assert list(again.validation.pose_ids) == valid.ids.tolist() == list(baseline.pose_ids)   # none excluded
        assert again.validation.after.position.rms <= 1.1 * baseline.after.position.rms, seed
        assert spoiled_run.validation.after.position.rms > 2.0 * baseline.after.position.rms, seed
        assert set(again.outliers.identification.pose_ids) == set(clean.ids.tolist()) - flagged
    assert hits >= 0.95 * n_bad, (hits, n_bad)
    assert false < 0.01 * n_good, (false, n_good)


def test_the_residuals_flagged_are_the_models_errors():
    """Identification: the norm of measured − the identified model's prediction (unweighted
    data); validation: the norm of `errors_after_mm`."""
    nominal, _, spoiled, valid, bad = campaign(11, n=80, n_valid=20, share=0.05)
    result = run_result(nominal, spoiled, valid, "full")
    out = result.outliers
    assert out is not None and out.validation is not None and out.noise_mm is None
    assert out.identification.pose_ids == tuple(spoiled.ids.tolist())
    np.testing.assert_allclose(out.identification.residual_mm,
                               np.linalg.norm(prediction_errors(result.calibrated_robot(), spoiled), axis=1),
                               rtol=0, atol=1e-9)
    assert result.validation is not None
    np.testing.assert_allclose(out.validation.residual_mm, np.linalg.norm(result.validation.errors_after_mm, axis=1),
                               rtol=0, atol=1e-12)
    assert set(out.identification.flagged_ids()) == bad


def test_a_scheme_that_fits_less_flags_against_the_full_model():
    """T-10 cannot absorb every error of this robot: its own residuals keep structured model
    error (on seed 1, 22 of 200 good poses would be flagged by them). The flags measure against
    the full model instead — the same flags as the full run, the spoiled poses and few others."""
    nominal, _, spoiled, valid, bad = campaign(1)
    full = run_result(nominal, spoiled, valid, "full", noise_mm=0.02).outliers
    for scheme in ("t10", "frames"):
        out = run_result(nominal, spoiled, valid, scheme, noise_mm=0.02).outliers
        assert out is not None and full is not None and out.validation is not None
        for mine, theirs in ((out.identification, full.identification), (out.validation, full.validation)):
            # the same flags; the full fit a T-10 run makes for them starts from the T-10 run's
            # own frames-only fit, so its residuals agree to rounding (1e-12 mm), not bitwise
            assert mine.pose_ids == theirs.pose_ids and mine.flagged == theirs.flagged, scheme
            assert np.allclose(mine.residual_mm, theirs.residual_mm, rtol=0, atol=1e-9), scheme
            assert np.allclose(mine.z, theirs.z, rtol=0, atol=1e-7), scheme
    flagged = set(full.identification.flagged_ids())
    assert bad <= flagged and len(flagged - bad) < 0.01 * (spoiled.n_poses - len(bad))


def test_the_outliers_travel_exactly_and_in_strict_json():
    nominal, _, spoiled, valid, _ = campaign(3, n=60, n_valid=15, share=0.05)
    result = run_result(nominal, spoiled, valid, "t10", noise_mm=0.02, exclude=["V03", "P010"])
    d = result.as_dict()
    assert d["excluded_pose_ids"] == ["V03", "P010"]
    o = d["outliers"]
    assert o is not None and o["validation"] is not None
    assert set(o) == {"method", "threshold", "noise_mm", "identification", "validation"}
    assert set(o["identification"]) == {"pose_ids", "residual_mm", "z", "flagged"}
    assert o["threshold"] == 3.5 and o["noise_mm"] == 0.02 and o["method"].startswith("robust z-score")
    assert "V03" not in o["validation"]["pose_ids"] and "P010" not in o["identification"]["pose_ids"]
    assert len(o["validation"]["pose_ids"]) == 14 and d["validation"]["n_poses"] == 14
    again = json.loads(json.dumps(d, allow_nan=False))
    assert RunResult.from_dict(again) == result and RunResult.from_dict(again).as_dict() == d


def test_exclude_refuses_unknown_ids_and_an_empty_side():
    nominal, clean, _, valid, _ = campaign(4, n=30, n_valid=5, share=0.0)
    with pytest.raises(ValueError, match="exclude: pose id 'P017x' is in neither the identification nor the "
                                         "validation poses"):
        run_result(nominal, clean, valid, "full", exclude=["P001", "P017x"])
    with pytest.raises(ValueError, match="leave none of the 5 validation poses"):
        run_result(nominal, clean, valid, "full", exclude=[f"V{i:02d}" for i in range(5)])
    with pytest.raises(ValueError, match="leave none of the 30 identification poses"):
        run_result(nominal, clean, None, "full", exclude=[str(i) for i in clean.ids])
