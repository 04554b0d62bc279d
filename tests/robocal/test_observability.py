"""Tests of `robocal.observability` and of seed 000's linearized MCPC error model.

* `observability_indices` against the definitions, written here with plain loops.
* `analyze` on Jacobians built so that the right answer is known by construction: exact
  multiples, zero columns, a column at a chosen distance from the span of the others (the
  noise-argued threshold crossed from both sides), priority, angle scaling by 1/L, fewer rows
  than columns, and the JSON report.
* Seed 000 §4: Theorem 1 (Eqs. 4.5–4.6, internal link), Theorem 1A (Eqs. 4.10–4.11, the tool
  link with Δγ_n and Δz_n) and Theorem 2 (Eqs. 4.22–4.23, the end-effector error as the sum of
  the link errors carried to the TCP) as closed forms written here, against the kernel —
  both by central differences of the link transform and by `identification_jacobian`.
* The PUMA 560 MCPC model (seed 000 Table 1): 30 link parameters, full rank with pose
  measurements; exactly which parameters are lost with position-only measurements, and why.

Tolerances are argued where they are used. All randomness is seeded.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from robocal.kinematics import identification_jacobian, link_frames
from robocal.library import load_robot
from robocal.observability import PRIOR_LENGTH_MM, Redundancy, analyze, column_scale, observability_indices
from robocal.robot import Joint, Robot

# ============================================================== observability_indices

def _indices_by_definition(s: list[float], q: int) -> dict[str, float]:
    """O1 … O5 and the condition number written out with loops (Sun & Hollerbach's numbering;
    seed 000 Eq. 4.31 for O1 = (σ1⋯σm)^(1/m)/√q)."""
    s_max = s[0]
    s_min = s[0]
    prod = 1.0
    inv_sum = 0.0
    for v in s:
        s_max = max(s_max, v)
        s_min = min(s_min, v)
        prod *= v
        inv_sum += 1.0 / v
    m = len(s)
    return {
        "O1": prod ** (1.0 / m) / math.sqrt(q),
        "O2": s_min / s_max,
        "O3": s_min,
        "O4": s_min * s_min / s_max,
        "O5": 1.0 / inv_sum,
        "condition_number": s_max / s_min,
    }


@pytest.mark.parametrize("seed", range(6))
def test_observability_indices_match_definitions(seed: int) -> None:
    rng = np.random.default_rng(seed)
    m = int(rng.integers(1, 31))
    # log-uniform over four decades, in random (unsorted) order: the function must sort itself
    s = 10.0 ** rng.uniform(-2, 2, m)
    q = int(rng.integers(1, 50))
    got = observability_indices(s, q)
    want = _indices_by_definition(list(s), q)
    assert set(got) == set(want)
    for k in want:
        # Both sides are a handful of float operations on O(1…100) numbers; the product in the
        # reference stays within [1e-60, 1e60] for m ≤ 30, so the only difference is rounding
        # (exp/mean-log vs product-power): relative 1e-12 is ~1e4 ulp of slack.
        assert got[k] == pytest.approx(want[k], rel=1e-12), k


def test_observability_indices_hand_values() -> None:
    # s = (4, 2, 1), q = 4: O1 = 8^(1/3)/2 = 1, O2 = 1/4, O3 = 1, O4 = 1/4, O5 = 1/(1/4+1/2+1) = 4/7
    got = observability_indices(np.array([1.0, 4.0, 2.0]), 4)
    assert got["O1"] == pytest.approx(1.0, rel=1e-14)
    assert got["O2"] == pytest.approx(0.25, rel=1e-14)
    assert got["O3"] == pytest.approx(1.0, rel=1e-14)
    assert got["O4"] == pytest.approx(0.25, rel=1e-14)
    assert got["O5"] == pytest.approx(4.0 / 7.0, rel=1e-14)
    assert got["condition_number"] == pytest.approx(4.0, rel=1e-14)


def test_o1_scales_as_one_over_sqrt_poses() -> None:
    s = np.array([3.0, 2.0, 0.5])
    assert observability_indices(s, 9)["O1"] == pytest.approx(observability_indices(s, 1)["O1"] / 3.0, rel=1e-14)


@pytest.mark.parametrize("s", [np.array([3.0, 1.0, 0.0]), np.zeros(0), np.array([0.0])])
def test_observability_indices_degenerate(s: np.ndarray) -> None:
    got = observability_indices(s, 10)
    for k in ("O1", "O2", "O3", "O4", "O5"):
        assert got[k] == 0.0
    assert got["condition_number"] == math.inf


# ===================================================================== analyze, constructed

def _orthonormal(M: int, k: int, seed: int) -> np.ndarray:
    Q, _ = np.linalg.qr(np.random.default_rng(seed).standard_normal((M, k)))
    return Q


# Row counts exercising the three code paths of `analyze` for P = 3 columns:
# M < P (R = Js itself), P ≤ M ≤ 4P (QR), M > 4P (Gram/eigh route).
ROUTES = pytest.mark.parametrize("M", [10, 60], ids=["qr", "gram"])


@ROUTES
def test_exact_multiple_is_redundant_with_unscaled_coefficient(M: int) -> None:
    """(a) c2 = 2·c0 exactly (both lengths): c2 is fixed as ≡ +2·c0 (Δc2 acts like 2·Δc0)."""
    rng = np.random.default_rng(1)
    c0, c1 = 10.0 * rng.standard_normal((2, M))
    J = np.column_stack([c0, c1, 2.0 * c0])
    info = analyze(J, ["a", "b", "c"], np.zeros(3, bool), n_poses=M // 3, length_scale_mm=1000.0, noise_mm=0.01)
    assert info.fitted == ("a", "b")
    assert info.fixed == ("c",)
    assert info.unobservable == ()
    assert info.rank == 2
    assert info.deficient
    (red,) = info.redundancies
    assert red.parameter == "c"
    assert red.combination == ("a",)
    # exact dependence: the only error is rounding in QR/eigh of a well-conditioned 2-column
    # span (Gram route: eigenvalue error ~eps·λmax, i.e. √eps ~1e-8 relative in R's weak row,
    # which does not enter the fitted columns); 1e-9 relative is comfortably met.
    assert red.coefficients[0] == pytest.approx(2.0, rel=1e-9)
    # the null-space report names the same dependence: Δa − 0.5·Δc = 0 direction, up to sign
    (null,) = info.null_space
    coef = dict(zip(null.combination, null.coefficients, strict=True))
    assert set(coef) == {"a", "c"}
    assert coef["c"] / coef["a"] == pytest.approx(-0.5, rel=1e-7)

    # priority c first: now a is fixed, a ≡ 0.5·c
    info = analyze(J, ["a", "b", "c"], np.zeros(3, bool), n_poses=M // 3, length_scale_mm=1000.0,
                   noise_mm=0.01, priority=[2, 1, 0])
    assert info.fitted == ("b", "c")
    assert info.fixed == ("a",)
    (red,) = info.redundancies
    assert (red.parameter, red.combination) == ("a", ("c",))
    assert red.coefficients[0] == pytest.approx(0.5, rel=1e-9)
    assert red.describe() == "a ≡ +0.5·c"


@ROUTES
def test_zero_and_tiny_columns_are_unobservable(M: int) -> None:
    """(b) a zero column, and one whose norm is below σ_n/τ, do not affect the data enough."""
    Q = _orthonormal(M, 3, 2)
    noise = 0.05  # threshold = noise / 1 mm = 0.05
    J = np.column_stack([50.0 * Q[:, 0], np.zeros(M), 0.5 * noise * Q[:, 1], 30.0 * Q[:, 2]])
    info = analyze(J, ["a", "zero", "tiny", "d"], np.zeros(4, bool), n_poses=M // 3,
                   length_scale_mm=1000.0, noise_mm=noise)
    assert info.threshold == pytest.approx(noise / PRIOR_LENGTH_MM)
    assert info.fitted == ("a", "d")
    assert info.unobservable == ("zero", "tiny")
    assert info.fixed == ("zero", "tiny")
    assert info.redundancies == ()  # unobservable parameters are not "redundant with" anything
    assert info.rank == 2
    assert Redundancy("zero").describe().endswith("(unobservable)")


@ROUTES
@pytest.mark.parametrize("angle", [False, True], ids=["length", "angle"])
@pytest.mark.parametrize("side", [-1, +1], ids=["eps_below_threshold", "eps_above_threshold"])
def test_distance_from_span_decides_against_noise_threshold(M: int, angle: bool, side: int) -> None:
    """(c) Column c2 = δ·q0 + ε·u (scaled units), u ⟂ span(c0, c1), |c0| = |c1| = A ≫ δ.

    Its distance from the span of the fitted columns is exactly ε, and σ_min of the three
    columns is ε·A/√(A² + δ²) = ε·(1 − 5e-7) for A = 1000, δ = 1 — so the distance test and
    the σ_min test agree to 5e-7 and the threshold σ_n/τ can be crossed by ±1 % on both sides.
    The column norm √(δ² + ε²) ≥ 1 ≫ σ_n/τ, so below the threshold it is *redundant* (fixed
    with a combination), not unobservable. An angle column enters scaled by 1/L, so the
    unscaled angle column is L·(δ·q0 + ε·u): its distance in scaled units is still ε.
    """
    Q = _orthonormal(M, 3, 3)
    A, delta, eps, L = 1000.0, 1.0, 0.02, 1500.0
    c2 = delta * Q[:, 0] + eps * Q[:, 2]
    J = np.column_stack([A * Q[:, 0], A * Q[:, 1], (L if angle else 1.0) * c2])
    is_angle = np.array([False, False, angle])
    for prior in (1.0, 2.5):  # τ enters only through σ_n/τ
        noise = eps * prior * (1.0 - 0.01 * side)  # threshold = ε·(1 ∓ 1 %): ε above it for side = +1
        info = analyze(J, ["a", "b", "c"], is_angle, n_poses=M // 3, length_scale_mm=L,
                       noise_mm=noise, prior_mm=prior)
        assert info.threshold == pytest.approx(noise / prior, rel=1e-12)
        if side < 0:  # threshold above ε: c is fixed, redundant with a
            assert info.fitted == ("a", "b")
            assert info.fixed == ("c",) and info.unobservable == ()
            (red,) = info.redundancies
            assert red.combination == ("a",)
            # scaled: c ≈ (δ/A)·a  ->  unscaled: Δc acts like (δ/A)·s_a/s_c·Δa, s_c = 1/L for an angle
            assert red.coefficients[0] == pytest.approx(delta / A * (L if angle else 1.0), rel=1e-9)
            assert info.rank == 2
        else:
            assert info.fitted == ("a", "b", "c")
            assert info.fixed == ()
            assert info.rank == 3
            # the third singular value is the distance ε (to 5e-7, see above)
            assert info.singular_values[-1] == pytest.approx(eps, rel=1e-6)


def test_threshold_is_on_smallest_singular_value_not_only_on_distance() -> None:
    """Two equal-norm, nearly parallel columns c0 and c2 = c0 + ε·u: the distance of c2 from
    span(c0) is ε, but the weak direction (Δc0 − Δc2)/√2 has singular value ε/√2 (to 1e-7 for
    |c0| = 100). The module's rule ("fitted only if every singular value stays above σ_n/τ")
    fixes c2 for ε < √2·σ_n/τ, even though its distance exceeds σ_n/τ. Cross it at ±2 %."""
    Q = _orthonormal(40, 3, 4)
    noise = 0.1
    for factor, fitted in ((math.sqrt(2) * 0.98, False), (math.sqrt(2) * 1.02, True)):
        eps = factor * noise
        J = np.column_stack([100 * Q[:, 0], 100 * Q[:, 1], 100 * Q[:, 0] + eps * Q[:, 2]])
        info = analyze(J, ["a", "b", "c"], np.zeros(3, bool), n_poses=10, length_scale_mm=1e3, noise_mm=noise)
        assert ("c" in info.fitted) is fitted, factor
        assert info.rank == (3 if fitted else 2)


@ROUTES
def test_priority_decides_which_identical_column_is_fixed(M: int) -> None:
    """(d) c0 == c1: the one offered later is fixed as ≡ +1·(the other)."""
    rng = np.random.default_rng(5)
    c, d = 20.0 * rng.standard_normal((2, M))
    J = np.column_stack([c, c, d])
    names = ["first", "second", "other"]
    for priority, fixed, kept in ((None, "second", "first"), ([1, 0, 2], "first", "second"),
                                  ([2, 1, 0], "first", "second"), ([0, 2, 1], "second", "first")):
        info = analyze(J, names, np.zeros(3, bool), n_poses=M // 3, length_scale_mm=1e3,
                       noise_mm=0.01, priority=priority)
        assert info.fixed == (fixed,), priority
        (red,) = info.redundancies
        assert red.combination == (kept,)
        assert red.coefficients[0] == pytest.approx(1.0, rel=1e-9)


@ROUTES
def test_angle_columns_are_scaled_by_one_over_L(M: int) -> None:
    """(e) An angle column equal to L × a length column is redundant with coefficient L
    (Δangle rad moves the data like L·Δangle mm of the length) — and conversely 1/L."""
    L = 1234.5
    rng = np.random.default_rng(6)
    c, d = 5.0 * rng.standard_normal((2, M))
    J = np.column_stack([c, d, L * c])
    names = ["len", "other", "ang"]
    is_angle = np.array([False, False, True])
    np.testing.assert_array_equal(column_scale(is_angle, L), [1.0, 1.0, 1.0 / L])

    info = analyze(J, names, is_angle, n_poses=M // 3, length_scale_mm=L, noise_mm=0.01)
    assert info.fixed == ("ang",)
    (red,) = info.redundancies
    assert red.combination == ("len",)
    assert red.coefficients[0] == pytest.approx(L, rel=1e-9)
    # the singular values are those of the *scaled* Jacobian: the scaled angle column equals c,
    # so the largest one involving c is that of [c, d, c] (independent SVD here)
    expected = np.linalg.svd(np.column_stack([c, d, c]), compute_uv=False)[:2]
    np.testing.assert_allclose(info.singular_values[:2], expected, rtol=1e-9)

    info = analyze(J, names, is_angle, n_poses=M // 3, length_scale_mm=L, noise_mm=0.01, priority=[2, 1, 0])
    assert info.fixed == ("len",)
    (red,) = info.redundancies
    assert red.combination == ("ang",)
    assert red.coefficients[0] == pytest.approx(1.0 / L, rel=1e-9)


def test_singular_values_are_those_of_the_scaled_jacobian() -> None:
    rng = np.random.default_rng(7)
    J = rng.standard_normal((90, 8)) * np.array([1, 1, 1, 800, 800, 1, 800, 1.0])
    is_angle = np.array([0, 0, 0, 1, 1, 0, 1, 0], bool)
    L = 950.0
    for rows in (90, 20, 12):  # Gram, QR, QR (M = 12 ≤ 4·8)
        info = analyze(J[:rows], [f"p{i}" for i in range(8)], is_angle, n_poses=rows // 3,
                       length_scale_mm=L, noise_mm=1e-3)
        s_ref = np.linalg.svd(J[:rows] * np.where(is_angle, 1 / L, 1.0), compute_uv=False)
        # Gram route squares the condition number: relative error ~eps·(s_max/s_i)² ≤ 1e-12 here
        np.testing.assert_allclose(info.singular_values, s_ref, rtol=1e-9)
        assert info.rank == 8 and info.fixed == ()
        assert info.indices["O1"] == pytest.approx(np.exp(np.mean(np.log(s_ref))) / np.sqrt(rows // 3), rel=1e-9)


def test_fewer_rows_than_columns() -> None:
    """(f) 4 rows, 7 columns: rank ≤ 4, three fixed, three null directions, no exception."""
    rng = np.random.default_rng(8)
    J = 10.0 * rng.standard_normal((4, 7))
    names = [f"p{i}" for i in range(7)]
    info = analyze(J, names, np.zeros(7, bool), n_poses=1, length_scale_mm=1e3, noise_mm=0.01)
    assert info.rank == 4
    assert info.singular_values.shape == (4,)
    assert len(info.fitted) == 4 and len(info.fixed) == 3
    assert info.fitted == tuple(names[:4])  # generic columns: the first four span R^4
    assert len(info.null_space) == 3
    # each redundant column is an exact combination of the 4 fitted ones (4 × 4 system, all
    # lengths so no unit conversion); the report keeps the terms ≥ 5 % of the largest weight,
    # each with its exact coefficient
    for red in info.redundancies:
        full = np.linalg.solve(J[:, :4], J[:, names.index(red.parameter)])
        w = np.abs(full)
        kept = [names[j] for j in np.argsort(-w) if w[j] > 0.05 * w.max()]
        assert list(red.combination) == kept
        for n, c in zip(red.combination, red.coefficients, strict=True):
            # solve on a generic 4 × 4 (condition ~10) vs lstsq on the same: ~1e-14 apart
            assert c == pytest.approx(full[names.index(n)], rel=1e-9)


def test_as_dict_is_json_with_listed_keys() -> None:
    """(g) json.dumps with allow_nan=False (strict JSON) works on a normal result."""
    rng = np.random.default_rng(9)
    c = rng.standard_normal((30, 3))
    J = np.column_stack([c, 2 * c[:, 0], np.zeros(30)])
    info = analyze(J, list("abcde"), np.array([0, 1, 0, 0, 1], bool), n_poses=10,
                   length_scale_mm=500.0, noise_mm=0.01)
    d = info.as_dict()
    text = json.dumps(d, allow_nan=False)
    assert set(d) == {"names", "singular_values", "rank", "n_parameters", "threshold", "length_scale_mm",
                      "noise_mm", "fitted", "fixed", "unobservable", "redundant", "null_space",
                      "indices", "n_poses"}
    back = json.loads(text)
    assert back == d  # floats round-trip exactly through repr
    assert back["rank"] == 3 and back["n_parameters"] == 5
    assert back["fixed"] == ["d", "e"] and back["unobservable"] == ["e"]
    (red,) = back["redundant"]
    assert set(red) == {"parameter", "combination", "coefficients", "text"}
    assert red["parameter"] == "d" and red["combination"] == ["a"]
    assert red["coefficients"][0] == pytest.approx(2.0, rel=1e-9)
    assert set(back["indices"]) == {"O1", "O2", "O3", "O4", "O5", "condition_number"}


def test_no_parameters_raises() -> None:
    with pytest.raises(ValueError, match="no parameters"):
        analyze(np.zeros((6, 0)), [], np.zeros(0, bool), n_poses=2, length_scale_mm=1e3, noise_mm=0.1)


def test_priority_must_be_a_permutation() -> None:
    """A repeated index would make a parameter both fitted and fixed; a missing one would
    drop a parameter silently: both are refused."""
    rng = np.random.default_rng(10)
    J = rng.standard_normal((20, 3))
    for priority in ([0, 0, 1, 2], [0, 1]):
        with pytest.raises(ValueError, match=r"priority must be a permutation of 0\.\.2"):
            analyze(J, list("abc"), np.zeros(3, bool), n_poses=5, length_scale_mm=1e3,
                    noise_mm=0.01, priority=priority)
    with pytest.raises(ValueError, match="expected 3 names and is_angle flags for 3 columns"):
        analyze(J, list("ab"), np.zeros(3, bool), n_poses=5, length_scale_mm=1e3, noise_mm=0.01)


# ========================================================= seed 000 §4: the MCPC error model

E1, E2, E3 = np.eye(3)


def _rx(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def theorem1(alpha: float, beta: float, x: float, y: float) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Seed 000 Theorem 1, Eqs. 4.5–4.6: (δ_i, d_i) per unit error of each internal-link parameter.

        δ_i = k_α Δα_i + k_β Δβ_i
        d_i = (k_α × l_i) Δα_i + (k_β × l_i) Δβ_i + k_x Δx_i + k_y Δy_i
        k_α = Rot(y, β_i)ᵀ·[1 0 0]ᵀ,  k_β = [0 1 0]ᵀ,  k_x = [1 0 0]ᵀ,  k_y = [0 1 0]ᵀ,  l_i = [x_i y_i 0]ᵀ

    OCR notes: (4.6a) reads "Rotrly, fli)[l 0 0] 7`" — the "r" is the transpose; Eq. 4.9 of the
    proof ({Rot(y,β)ᵀΩ(e1)Rot(y,β) l_i}Δα_i = Ω(Rot(y,β)ᵀe1) l_i Δα_i) confirms it. In (4.5b)
    the OCR drops the middle of "+ k_x,i Δx_i + k_y,i Δy_i" ("kx. i Ax i … +k>,,i AJi"); (4.6d)
    "k_r,i" is k_y,i. δ_i and d_i are the differential motion of B_i in its own end frame:
    Ω(δ_i) = R_iᵀ dR_i, d_i = R_iᵀ dp_i (Eqs. 4.7–4.8), i.e. [Ω(δ_i) d_i; 0 0] = B_i⁻¹·dB_i
    (the joint motion Q_i in front of B_i is constant and cancels).
    """
    l_i = np.array([x, y, 0.0])
    k_a = _ry(beta).T @ E1
    k_b = E2
    z = np.zeros(3)
    return {"alpha": (k_a, np.cross(k_a, l_i)), "beta": (k_b, np.cross(k_b, l_i)), "x": (z, E1), "y": (z, E2)}


def theorem1a(alpha: float, beta: float, gamma: float, x: float, y: float, z: float
              ) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Seed 000 Theorem 1A (the brief's "Theorem 2 for the tool link"), Eqs. 4.10–4.11:

        δ_n = k_α Δα_n + k_β Δβ_n + k_γ Δγ_n
        d_n = (k_α × l_n) Δα_n + (k_β × l_n) Δβ_n + (k_γ × l_n) Δγ_n + Δl_n
        k_α = Rot(z, γ_n)ᵀ Rot(y, β_n)ᵀ [1 0 0]ᵀ,  k_β = Rot(z, γ_n)ᵀ [0 1 0]ᵀ,  k_γ = [0 0 1]ᵀ,
        l_n = [x_n y_n z_n]ᵀ,  Δl_n = [Δx_n Δy_n Δz_n]ᵀ.

    OCR: (4.11a) "Rotr(z, ?.)Rotr(y, ft.) [1 0 0] r" = Rot(z,γ_n)ᵀRot(y,β_n)ᵀe1; (4.10b) ends
    "+ Al." = + Δl_n. Derived independently: with R_n = Rx(α)Ry(β)Rz(γ), R_nᵀ ∂R_n/∂α =
    Rzᵀ Ryᵀ Ω(e1) Ry Rz = Ω(Rzᵀ Ryᵀ e1), and R_nᵀ ∂(R_n l_n)/∂α = k_α × l_n — the same.
    """
    l_n = np.array([x, y, z])
    k_a = _rz(gamma).T @ _ry(beta).T @ E1
    k_b = _rz(gamma).T @ E2
    k_g = E3
    o = np.zeros(3)
    return {"alpha": (k_a, np.cross(k_a, l_n)), "beta": (k_b, np.cross(k_b, l_n)), "gamma": (k_g, np.cross(k_g, l_n)),
            "x": (o, E1), "y": (o, E2), "z": (o, E3)}


def _closed_forms(robot: Robot) -> dict[str, tuple[int, np.ndarray, np.ndarray]]:
    """parameter name -> (link index, δ_i, d_i) for every MCPC link parameter of `robot`."""
    n = robot.n_joints
    v = robot.value
    out = {}
    for i in range(n + 1):
        if i < n:
            cf = theorem1(v(f"alpha[{i}]"), v(f"beta[{i}]"), v(f"x[{i}]"), v(f"y[{i}]"))
        else:
            cf = theorem1a(v(f"alpha[{i}]"), v(f"beta[{i}]"), v(f"gamma[{i}]"), v(f"x[{i}]"), v(f"y[{i}]"),
                           v(f"z[{i}]"))
        for key, (delta, d) in cf.items():
            out[f"{key}[{i}]"] = (i, delta, d)
    return out


def _mcpc_robots() -> dict[str, Robot]:
    """MCPC chain pieces with generic (non-zero, non-right) angles so every Rot(·)ᵀ term matters."""
    rng = np.random.default_rng(2024)

    def frame(s):
        return dict(zip(("x", "y", "z", "rx", "ry", "rz"),
                        np.concatenate([rng.uniform(-s, s, 3), rng.uniform(-np.pi, np.pi, 3)]), strict=True))

    one = Robot.from_table(
        "1R MCPC", "mcpc", [Joint()],
        [dict(alpha=0.3, beta=-0.7, x=120.0, y=-80.0),
         dict(alpha=-0.4, beta=0.9, gamma=1.1, x=30.0, y=-50.0, z=200.0)],
        base=frame(500.0), tool=frame(100.0))
    pr = Robot.from_table(
        "PR MCPC", "mcpc", [Joint("prismatic", -400.0, 400.0), Joint()],
        [dict(alpha=1.2, beta=0.4, x=-60.0, y=90.0), dict(alpha=-2.0, beta=-1.3, x=250.0, y=15.0),
         dict(alpha=0.2, beta=-0.5, gamma=-2.2, x=-40.0, y=70.0, z=-120.0)],
        base=frame(500.0), tool=frame(100.0))
    puma = load_robot("puma560_mcpc")
    p = puma.params.copy()
    link = np.array([g == "link" for g in puma.param_groups])
    ang = puma.is_angle()
    p[link & ang] += rng.uniform(-0.4, 0.4, int((link & ang).sum()))
    p[link & ~ang] += rng.uniform(-50.0, 50.0, int((link & ~ang).sum()))
    puma = puma.with_params(p).with_frames(base=frame(800.0), tool=frame(150.0))
    return {"1R": one, "PR": pr, "puma560": puma}


ROBOTS = _mcpc_robots()


def _vee(Delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(δ, d) of a differential transform [Ω(δ) d; 0 0]."""
    return np.array([Delta[2, 1], Delta[0, 2], Delta[1, 0]]), Delta[:3, 3]


def _link_transform(robot: Robot, q: np.ndarray, params: np.ndarray, i: int) -> np.ndarray:
    """B_i = F_(i−1)⁻¹ · F_i from the kernel's named frames (F_(−1) = the base frame)."""
    F = link_frames(robot, q, params)
    names = robot.frame_names
    prev = names.index("base" if i == 0 else f"link{i - 1}")
    return np.linalg.inv(F[prev]) @ F[names.index(f"link{i}")]


@pytest.mark.parametrize("robot_key", list(ROBOTS))
def test_theorems_1_and_1a_against_link_transform_differences(robot_key: str) -> None:
    """B_i⁻¹ ∂B_i/∂p by central differences of the kernel's link frames == the closed form.

    Step and tolerance (as in test_chain.py): angles h = 1e-5 rad — truncation h²/6·|B'''| with
    |l| ≲ 1100 mm is ≲ 2e-8 mm, rounding eps·|F|/h with world frames ≲ 2500 mm is ≲ 6e-8 mm;
    lengths h = 1e-3 mm — B is affine in a length, truncation is zero, rounding ≲ 1e-9. So
    atol 1e-6 (mm per unit) on d and 1e-8 (rad per unit; rotation entries are O(1)) on δ.
    """
    robot = ROBOTS[robot_key]
    q = np.random.default_rng(11).uniform(-2.0, 2.0, robot.n_joints)
    closed = _closed_forms(robot)
    assert len(closed) == 4 * robot.n_joints + 6  # seed 000: 4 per internal link, 6 for the tool
    for name, (i, delta, d) in closed.items():
        k = robot.index(name)
        h = 1e-5 if robot.is_angle()[k] else 1e-3
        p_plus, p_minus = robot.params.copy(), robot.params.copy()
        p_plus[k] += h
        p_minus[k] -= h
        B = _link_transform(robot, q, robot.params, i)
        dB = (_link_transform(robot, q, p_plus, i) - _link_transform(robot, q, p_minus, i)) / (2 * h)
        Delta = np.linalg.inv(B) @ dB
        np.testing.assert_allclose(Delta[:3, :3], -Delta[:3, :3].T, atol=1e-8, err_msg=name)  # Ω(δ) is skew
        np.testing.assert_allclose(Delta[3], 0.0, atol=1e-12, err_msg=name)
        got_delta, got_d = _vee(Delta)
        np.testing.assert_allclose(got_delta, delta, atol=1e-8, err_msg=name)
        np.testing.assert_allclose(got_d, d, atol=1e-6, err_msg=name)


@pytest.mark.parametrize("robot_key", list(ROBOTS))
def test_theorem2_link_errors_carried_to_the_tcp_match_identification_jacobian(robot_key: str) -> None:
    """Seed 000 Theorem 2 (Eqs. 4.22–4.23): with U_(i+1) = (R, p) the transform from link i's end
    frame to the end-effector, the end-effector error of a link-i parameter error is

        δ = Rᵀ δ_i,      d = Rᵀ (δ_i × p + d_i)

    (the paper's "Rᵀ Ω(δ_i) p_(i+1) + Rᵀ d_i"). The kernel's column (world dp, world ω) is
    brought to the same end-effector frame: δ = R_Tᵀ ω, d = R_Tᵀ dp. Both sides are analytic;
    the difference is rounding in products of ≲ 3000 mm numbers: atol 1e-8 (mm or rad per unit).
    """
    robot = ROBOTS[robot_key]
    q = np.random.default_rng(12).uniform(-2.0, 2.0, (5, robot.n_joints))
    T, J = identification_jacobian(robot, q)
    F = link_frames(robot, q)
    RT = T[:, :3, :3]
    for name, (i, delta_i, d_i) in _closed_forms(robot).items():
        k = robot.index(name)
        U = np.linalg.inv(F[:, robot.frame_names.index(f"link{i}")]) @ T
        R, p = U[:, :3, :3], U[:, :3, 3]
        want_delta = np.einsum("nji,j->ni", R, delta_i)
        want_d = np.einsum("nji,nj->ni", R, np.cross(delta_i, p) + d_i)
        got_delta = np.einsum("nji,nj->ni", RT, J[:, 3:, k])
        got_d = np.einsum("nji,nj->ni", RT, J[:, :3, k])
        np.testing.assert_allclose(got_delta, want_delta, atol=1e-8, err_msg=name)
        np.testing.assert_allclose(got_d, want_d, atol=1e-8, err_msg=name)


@pytest.mark.parametrize("beta_deg, sign", [(90.0, +1.0), (-90.0, -1.0)])
def test_tool_alpha_gamma_dependent_at_beta_90(beta_deg: float, sign: float) -> None:
    """Seed 000 after Eq. 4.12: "the first and fifth columns [Δα_n and Δγ_n] will be dependent
    whenever β_n = ±90°". Closed form: Rot(y, ±90°)ᵀ e1 = ±e3, so k_α,n = ±Rot(z,γ)ᵀ e3 = ±k_γ,n.
    `analyze` on the PUMA's pose Jacobian then fixes γ_6 as ≡ ±1·α_6 (both angles: no L factor)."""
    cf = theorem1a(0.3, np.radians(beta_deg), 0.7, 10.0, -20.0, 56.25)
    np.testing.assert_allclose(cf["alpha"][0], sign * cf["gamma"][0], atol=1e-15)
    np.testing.assert_allclose(cf["alpha"][1], sign * cf["gamma"][1], atol=1e-12)

    puma = load_robot("puma560_mcpc").with_params({"beta[6]": np.radians(beta_deg)})
    q = _puma_poses(puma)
    names = puma.model_parameter_names()
    info = analyze(*_pose_rows(puma, q, names, 6), n_poses=len(q), length_scale_mm=_lever_length(puma, q),
                   noise_mm=NOISE_MM)
    assert info.rank == 29
    assert info.fixed == ("gamma[6]",)
    (red,) = info.redundancies
    assert red.combination == ("alpha[6]",)
    assert red.coefficients[0] == pytest.approx(sign, rel=1e-9)


# ============================================================ PUMA 560 MCPC: complete, minimal

# Seed 000's simulation protocol: position noise U[−0.1, 0.1] mm and orientation noise
# U[−0.001, 0.001] rad, i.e. σ = 0.1/√3 mm and 0.001/√3 rad; orientation rows are weighted by
# the noise ratio ρ = 100 mm/rad so that every row has σ_n = 0.1/√3 mm.
NOISE_MM = 0.1 / math.sqrt(3.0)
RHO_MM_PER_RAD = 100.0


def _puma_poses(robot: Robot, n: int = 25, seed: int = 0) -> np.ndarray:
    from robocal.plan import sample_regular_joints

    return sample_regular_joints(robot, n, np.random.default_rng(seed))


def _lever_length(robot: Robot, q: np.ndarray) -> float:
    """L: the largest TCP distance from the arm's root over the poses (as in identify): the
    base frame, or for MCPC the frame after B_0 (frame 1), which only places the arm."""
    F = link_frames(robot, q)
    root = 1 if robot.convention.value == "mcpc" else 0
    return float(np.linalg.norm(F[:, -1, :3, 3] - F[:, root, :3, 3], axis=1).max())


def _pose_rows(robot: Robot, q: np.ndarray, names, rows: int) -> tuple[np.ndarray, list[str], np.ndarray]:
    idx = robot.indices(names)
    _, J = identification_jacobian(robot, q)
    J = J.copy()
    J[:, 3:] *= RHO_MM_PER_RAD
    Jr = J[:, :rows][:, :, idx].reshape(-1, len(idx))
    return Jr, list(names), robot.is_angle()[idx]


def test_puma560_mcpc_pose_measurements_full_rank_30() -> None:
    """25 random regular poses, 6D measurements: all 30 MCPC link parameters fitted.

    Measured margin (seed 0): σ_min ≈ 0.124 vs σ_n/τ ≈ 0.058, so rank 30 holds with a factor ≈ 2
    to spare; σ_min/σ_max ≈ 0.015 is far above any numerical rank limit (1e-12), i.e. the 30
    parameters are independent structurally, not only above this noise (minimality)."""
    puma = load_robot("puma560_mcpc")
    names = puma.model_parameter_names()
    assert len(names) == 30
    q = _puma_poses(puma)
    info = analyze(*_pose_rows(puma, q, names, 6), n_poses=25, length_scale_mm=_lever_length(puma, q),
                   noise_mm=NOISE_MM)
    assert info.rank == 30
    assert info.fixed == () and info.redundancies == () and info.null_space == ()
    assert info.fitted == tuple(names)
    assert info.singular_values.min() > 1.5 * info.threshold
    assert info.singular_values.min() / info.singular_values.max() > 1e-3
    assert info.indices["O1"] > 0.0


def test_puma560_mcpc_links_absorb_base_and_tool_frames() -> None:
    """Completeness, the part a Jacobian can show: adding the 6 + 6 base/tool frame parameters
    (links offered first, as identify's MCPC priority does) adds no rank — every frame error
    is already a combination of link errors (B_0 and B_n carry the base and tool)."""
    puma = load_robot("puma560_mcpc")
    names = puma.param_names  # 12 frame + 30 link parameters
    links = [i for i, g in enumerate(puma.param_groups) if g == "link"]
    frames = [i for i, g in enumerate(puma.param_groups) if g != "link"]
    q = _puma_poses(puma)
    info = analyze(*_pose_rows(puma, q, names, 6), n_poses=25, length_scale_mm=_lever_length(puma, q),
                   noise_mm=NOISE_MM, priority=links + frames)
    assert info.rank == 30
    assert info.fitted == puma.model_parameter_names()
    assert set(info.fixed) == {names[i] for i in frames}
    assert info.unobservable == ()
    # e.g. the base rotation about x is the same motion as α_0 (B_0 = Rx(α_0)·…, base = identity)
    red = {r.parameter: r for r in info.redundancies}
    assert red["base.rx"].combination[0] == "alpha[0]"
    assert red["base.rx"].coefficients[0] == pytest.approx(1.0, rel=1e-6)


def test_puma560_mcpc_position_only_loses_exactly_five() -> None:
    """Position-only rows (3 per pose): structural rank 25, not 30. Why, at the Table 1 nominal:

    * the TCP is l_6 = (0, 0, z_6 = 56.25 mm) on joint 6's axis, so a position sensor sees only
      the point's 3 coordinates in frame 6: of α_6, β_6, γ_6, x_6, y_6, z_6 only 3 act —
      k_γ × l_6 = e3 × l_6 = 0 (γ_6 has no effect at all), and α_6 ≡ −z_6·y_6, β_6 ≡ z_6·x_6
      (Theorem 1A: k_α × l = (0, −z_6, 0), k_β × l = (z_6, 0, 0));
    * q_6 does not move that point, so link 5 acts on one fixed point (x_5, y_5, z_6) of its end
      frame: its α_5, β_5 move it like y_5, x_5 (e1 × (0,0,z_6) = (0,−z_6,0), e2 × … = (z_6,0,0)).

    So 3 + 2 = 5 exact zero singular values. With the default (model) order α, β before x, y:
    γ_6 unobservable, x_5, y_5, x_6, y_6 redundant with ±1/z_6 (rad per mm) × β, α. With lengths
    offered first the angles are fixed instead, with ±z_6 (mm per rad). A tiny noise (1e-6 mm)
    isolates the structural deficiency from the weak (σ ≈ 0.02) wrist directions.
    """
    puma = load_robot("puma560_mcpc")
    names = list(puma.model_parameter_names())
    q = _puma_poses(puma)
    L = _lever_length(puma, q)
    J, _, is_angle = _pose_rows(puma, q, names, 3)
    s = np.linalg.svd(J * column_scale(is_angle, L), compute_uv=False)
    assert int(np.sum(s < 1e-10 * s[0])) == 5  # exact zeros are ~1e-17 here
    assert s[-6] > 1e-3 * s[0]  # the next one is a genuine (weak) direction

    z6 = puma.value("z[6]")
    info = analyze(J, names, is_angle, n_poses=25, length_scale_mm=L, noise_mm=1e-6)
    assert info.rank == 25
    assert info.unobservable == ("gamma[6]",)
    assert set(info.fixed) == {"x[5]", "y[5]", "gamma[6]", "x[6]", "y[6]"}
    red = {r.parameter: (r.combination, r.coefficients) for r in info.redundancies}
    assert set(red) == {"x[5]", "y[5]", "x[6]", "y[6]"}
    for param, partner, coef in (("x[5]", "beta[5]", 1 / z6), ("y[5]", "alpha[5]", -1 / z6),
                                 ("x[6]", "beta[6]", 1 / z6), ("y[6]", "alpha[6]", -1 / z6)):
        assert red[param][0] == (partner,)
        assert red[param][1][0] == pytest.approx(coef, rel=1e-7)

    lengths_first = [i for i, a in enumerate(is_angle) if not a] + [i for i, a in enumerate(is_angle) if a]
    info = analyze(J, names, is_angle, n_poses=25, length_scale_mm=L, noise_mm=1e-6, priority=lengths_first)
    assert info.rank == 25
    assert info.unobservable == ("gamma[6]",)
    red = {r.parameter: (r.combination, r.coefficients) for r in info.redundancies}
    assert set(red) == {"alpha[5]", "beta[5]", "alpha[6]", "beta[6]"}
    for param, partner, coef in (("beta[5]", "x[5]", z6), ("alpha[5]", "y[5]", -z6),
                                 ("beta[6]", "x[6]", z6), ("alpha[6]", "y[6]", -z6)):
        assert red[param][0] == (partner,)
        assert red[param][1][0] == pytest.approx(coef, rel=1e-7)


def test_puma560_mcpc_position_only_at_seed_noise_also_loses_weak_wrist_directions() -> None:
    """At the seed's noise (σ_n/τ ≈ 0.058) with 25 poses, weak wrist directions of the
    position-only Jacobian (the TCP is only z_6 = 56 mm from the wrist centre) fall below the
    threshold too, on top of the 5 structural ones: the rank, counted here independently from
    the scaled singular values, is below the structural 25, and the greedy choice fits exactly
    that many. γ_6 stays unobservable."""
    puma = load_robot("puma560_mcpc")
    names = list(puma.model_parameter_names())
    q = _puma_poses(puma)
    L = _lever_length(puma, q)
    J, _, is_angle = _pose_rows(puma, q, names, 3)
    s = np.linalg.svd(J * column_scale(is_angle, L), compute_uv=False)
    info = analyze(J, names, is_angle, n_poses=25, length_scale_mm=L, noise_mm=NOISE_MM)
    structural = int(np.sum(s > s[0] * 1e-10))
    assert structural == 25
    assert info.threshold == pytest.approx(NOISE_MM, rel=1e-12)
    assert info.rank == int(np.sum(s > NOISE_MM)) < structural
    assert len(info.fitted) == info.rank
    assert info.unobservable == ("gamma[6]",)
    assert {"gamma[6]"} <= set(info.fixed)
    # the fitted set itself is above the threshold (the greedy rule's promise)
    Js = (J * column_scale(is_angle, L))[:, [names.index(n) for n in info.fitted]]
    assert np.linalg.svd(Js, compute_uv=False)[-1] > NOISE_MM
