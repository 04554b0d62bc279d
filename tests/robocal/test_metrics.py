"""Tests for robocal.metrics: every expected number is computed independently.

Closed forms on constructed data, published values (seed 002 Tables IX, XI, XII) or plain
per-element Python loops (math module, no numpy reductions of the code under test).
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from robocal import metrics
from robocal.metrics import (
    ErrorStats,
    common_histograms,
    error_stats,
    histogram,
    improvement,
    iso9283,
    orientation_stats,
    position_errors,
)

# ---------------------------------------------------------------- reference implementations


def _ref_stats(errors: list[list[float]]) -> dict[str, float]:
    n = len(errors)
    d = [math.sqrt(x * x + y * y + z * z) for x, y, z in errors]
    mean = sum(d) / n
    out = {
        "mean": mean,
        "rms": math.sqrt(sum(v * v for v in d) / n),
        "std": math.sqrt(sum((v - mean) ** 2 for v in d) / n),
        "max": max(d),
    }
    s = sorted(d)  # numpy "linear" percentile: position q·(n−1) in the sorted values
    pos = 0.95 * (n - 1)
    lo = math.floor(pos)
    hi = min(lo + 1, n - 1)
    out["p95"] = s[lo] + (pos - lo) * (s[hi] - s[lo])
    for a, axis in enumerate("xyz"):
        col = [e[a] for e in errors]
        m = sum(col) / n
        out[f"mae_{axis}"] = sum(abs(v) for v in col) / n
        out[f"mean_{axis}"] = m
        out[f"rms_{axis}"] = math.sqrt(sum(v * v for v in col) / n)
        out[f"std_{axis}"] = math.sqrt(sum((v - m) ** 2 for v in col) / n)
        out[f"max_{axis}"] = max(abs(v) for v in col)
    return out


def _ref_iso(p, c_of, ids):
    """Loop ISO 9283 §7.2.1/§7.2.2: {id: (bary, AP, APxyz, l_mean, S_l, RP)}."""
    out = {}
    for pid in sorted(set(ids)):
        pts = [p[k] for k in range(len(ids)) if ids[k] == pid]
        n = len(pts)
        bary = [sum(q[a] for q in pts) / n for a in range(3)]
        c = c_of(pid)
        ap_xyz = [bary[a] - c[a] for a in range(3)]
        ap = math.sqrt(sum(v * v for v in ap_xyz))
        ls = [math.sqrt(sum((q[a] - bary[a]) ** 2 for a in range(3))) for q in pts]
        lm = sum(ls) / n
        s = math.sqrt(sum((v - lm) ** 2 for v in ls) / (n - 1))
        out[pid] = (bary, ap, ap_xyz, lm, s, lm + 3 * s)
    return out


# seed 002 Table IX (theoretical positions, mm) and Table XI (per-axis errors, mm)
TABLE_IX = np.array([
    [965.6607, 300.6489, 515.6203], [1217.1662, 551.1526, 767.0078],
    [1216.5330, 48.1712, 766.3737], [713.2204, 49.0693, 263.1740],
    [713.3463, 551.6922, 263.9914]])
TABLE_XI_BEFORE = np.array([
    [7.4279, 5.7459, 9.717], [10.7736, 7.5562, 9.1566], [11.019, 5.559, 11.1313],
    [-7.8757, 6.1185, 10.8919], [-7.9969, 6.1171, 10.7204]])
TABLE_XI_T10 = np.array([
    [-0.3542, 0.4168, 0.5056], [-0.792, -0.3261, 0.237], [-1.1628, -0.2398, -0.7838],
    [-0.0068, 0.1724, -0.1244], [0.1211, -0.5574, 0.7725]])


# ---------------------------------------------------------------- position_errors


def test_position_errors_values():
    m = [[1.0, 2.0, 3.0], [-1.0, 0.5, 10.0]]
    p = [[0.5, 2.5, 0.0], [1.0, 0.5, 4.0]]
    np.testing.assert_array_equal(position_errors(m, p), [[0.5, -0.5, 3.0], [-2.0, 0.0, 6.0]])


def test_position_errors_bad_shapes():
    with pytest.raises(ValueError, match=r"p_model with shape \(2, 3\).*got \(3, 3\)"):
        position_errors(np.zeros((2, 3)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match=r"p_measured with shape \(\.\.\., 3\), got \(2, 4\)"):
        position_errors(np.zeros((2, 4)), np.zeros((2, 4)))
    with pytest.raises(ValueError, match=r"p_measured with shape \(N, 3\), N >= 1, got \(3,\)"):
        position_errors(np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match=r"got \(0, 3\)"):
        position_errors(np.zeros((0, 3)), np.zeros((0, 3)))
    with pytest.raises(ValueError, match="p_model must be finite"):
        position_errors(np.zeros((1, 3)), [[0.0, np.nan, 0.0]])


# ---------------------------------------------------------------- error_stats


def test_error_stats_closed_form():
    # norms 5, 12, 10
    s = error_stats([[3.0, 4.0, 0.0], [0.0, 0.0, -12.0], [-6.0, 0.0, 8.0]])
    assert s.n == 3
    assert s.mean == pytest.approx(9.0)
    assert s.rms == pytest.approx(math.sqrt(269.0 / 3.0))
    assert s.std == pytest.approx(math.sqrt(26.0 / 3.0))  # population (ddof=0)
    assert s.max == pytest.approx(12.0)
    assert s.p95 == pytest.approx(11.8)  # 10 + 0.9·(12 − 10)
    assert (s.mae_x, s.mae_y, s.mae_z) == pytest.approx((3.0, 4.0 / 3.0, 20.0 / 3.0))
    assert (s.mean_x, s.mean_y, s.mean_z) == pytest.approx((-1.0, 4.0 / 3.0, -4.0 / 3.0))
    assert (s.rms_x, s.rms_y, s.rms_z) == pytest.approx((math.sqrt(15.0), 4 / math.sqrt(3), math.sqrt(208 / 3)))
    assert (s.max_x, s.max_y, s.max_z) == pytest.approx((6.0, 4.0, 12.0))
    assert s.std_x == pytest.approx(math.sqrt((16 + 1 + 25) / 3.0))


def test_p95_on_0_to_100():
    rng = np.random.default_rng(1)
    k = rng.permutation(101).astype(float)
    dirs = Rotation.random(101, random_state=2).apply([1.0, 0.0, 0.0])
    s = error_stats(dirs * k[:, None])  # norms are exactly 0..100 in random directions
    assert s.p95 == pytest.approx(95.0)
    assert s.max == pytest.approx(100.0)
    assert s.mean == pytest.approx(50.0)
    assert s.rms == pytest.approx(math.sqrt(sum(i * i for i in range(101)) / 101))


def test_p95_matches_numpy_percentile():
    e = np.random.default_rng(3).normal(size=(37, 3)) * [1.0, 2.0, 0.5]
    norms = [math.sqrt(sum(v * v for v in row)) for row in e.tolist()]
    assert error_stats(e).p95 == pytest.approx(np.percentile(norms, 95))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_error_stats_random_vs_loop(seed):
    rng = np.random.default_rng(seed)
    e = rng.normal(size=(int(rng.integers(1, 60)), 3)) * rng.uniform(0.1, 5.0, 3) + rng.normal(size=3)
    got = error_stats(e).as_dict()
    ref = _ref_stats(e.tolist())
    for key, val in ref.items():
        assert got[key] == pytest.approx(val, rel=1e-12, abs=1e-12), key
    assert got["n"] == len(e)


def test_seed002_table_xii_mean_pe():
    # Table XII: average absolute PE over the 5 points before calibration 15.1280 mm, and the
    # per-point T-10 PE values (the text's T-10 average 0.4256 mm does not follow from Table XI)
    before = error_stats(TABLE_XI_BEFORE)
    assert before.mean == pytest.approx(15.1280, abs=1e-3)
    pe_t10 = [error_stats(row[None]).mean for row in TABLE_XI_T10[:3]]
    assert pe_t10 == pytest.approx([0.744857, 0.888692, 1.422656], abs=2e-5)
    assert before.max_x == pytest.approx(11.019)
    assert before.mae_z == pytest.approx((9.717 + 9.1566 + 11.1313 + 10.8919 + 10.7204) / 5)


def test_as_dict_keys_and_types():
    d = error_stats(np.ones((4, 3))).as_dict()
    assert list(d)[:8] == ["mean", "rms", "std", "max", "p95", "mae_x", "mae_y", "mae_z"]
    assert {"mean_x", "mean_y", "mean_z", "rms_x", "rms_y", "rms_z", "n"} <= set(d)
    assert all(type(v) is float for v in d.values())
    assert d["mean"] == pytest.approx(math.sqrt(3.0))
    json.dumps(d)


def test_error_stats_bad_input():
    with pytest.raises(ValueError, match=r"errors with shape \(\.\.\., 3\), got \(4, 2\)"):
        error_stats(np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r"errors with shape \(N, 3\), N >= 1, got \(0, 3\)"):
        error_stats(np.zeros((0, 3)))
    with pytest.raises(ValueError, match="errors must be finite"):
        error_stats([[0.0, 0.0, np.inf]])


def test_orientation_stats_angles():
    angles = [0.01, 0.02, 0.04]
    axes = [[1, 0, 0], [0, 0.6, 0.8], [0, -1, 0]]
    rv = np.array([[a * c for c in ax] for a, ax in zip(angles, axes, strict=True)])
    s = orientation_stats(rv)
    assert s.mean == pytest.approx(sum(angles) / 3)
    assert s.max == pytest.approx(0.04)
    assert s.mae_y == pytest.approx((0.012 + 0.04) / 3)
    with pytest.raises(ValueError, match="rotvec_errors"):
        orientation_stats(np.zeros((3, 4)))


# ---------------------------------------------------------------- improvement


def test_improvement_seed002():
    before, after = error_stats([[16.320, 0.0, 0.0]]), error_stats([[0.0, -0.413, 0.0]])
    assert improvement(before, after) == pytest.approx(97.47, abs=5e-3)  # seed 002 §4
    assert improvement(before, after, key="max") == pytest.approx(100 * (16.320 - 0.413) / 16.320)
    assert improvement(after, before) == pytest.approx(100 * (0.413 - 16.320) / 0.413)  # worse < 0


def test_improvement_errors():
    s = error_stats([[1.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match="unknown statistic 'median'"):
        improvement(s, s, key="median")
    with pytest.raises(ValueError, match="unknown statistic 'n'"):
        improvement(s, s, key="n")
    with pytest.raises(ValueError, match=r"before\.mae_y is 0"):
        improvement(s, s, key="mae_y")


# ---------------------------------------------------------------- histograms


def _manual_count(values, edges):
    counts = [0] * (len(edges) - 1)
    for v in values:
        for i in range(len(counts)):
            last = i == len(counts) - 1
            if edges[i] <= v < edges[i + 1] or (last and v == edges[i + 1]):
                counts[i] += 1
                break
    return counts


def test_histogram_counts():
    v = np.random.default_rng(4).gamma(2.0, 1.0, 200)
    h = histogram(v, bins=7)
    assert h.edges.shape == (8,) and h.counts.shape == (7,)
    assert h.counts.dtype.kind == "i"
    assert int(h.counts.sum()) == 200
    assert h.edges[0] == pytest.approx(v.min()) and h.edges[-1] == pytest.approx(v.max())
    assert h.counts.tolist() == _manual_count(v.tolist(), h.edges.tolist())


def test_histogram_explicit_edges_and_range():
    v = [0.0, 0.5, 1.0, 1.0, 2.5, 3.0, 7.0]
    h = histogram(v, bins=np.array([0.0, 1.0, 2.0, 3.0]))
    assert h.counts.tolist() == [2, 2, 2]  # 7.0 outside; 3.0 in the closed last bin
    h2 = histogram(v, bins=4, range=(0.0, 4.0))
    assert h2.edges.tolist() == [0.0, 1.0, 2.0, 3.0, 4.0]
    assert h2.counts.tolist() == [2, 2, 1, 1]
    assert h2.as_dict() == {"edges": [0.0, 1.0, 2.0, 3.0, 4.0], "counts": [2, 2, 1, 1]}
    json.dumps(h2.as_dict())


def test_histogram_errors():
    with pytest.raises(ValueError, match=r"values with shape \(N,\), N >= 1, got \(2, 3\)"):
        histogram(np.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"got \(0,\)"):
        histogram([])
    with pytest.raises(ValueError, match="bins must be >= 1"):
        histogram([1.0, 2.0], bins=0)
    with pytest.raises(ValueError, match="values must be finite"):
        histogram([1.0, np.nan])


def test_common_histograms_share_edges():
    rng = np.random.default_rng(5)
    data = {"before": rng.uniform(0, 16, 50), "D-10": rng.uniform(0, 3, 50), "T-10": rng.uniform(0, 1, 40)}
    top = max(max(v.tolist()) for v in data.values())
    hs = common_histograms(data, bins=10)
    assert list(hs) == ["before", "D-10", "T-10"]
    for name, h in hs.items():
        np.testing.assert_array_equal(h.edges, hs["before"].edges)
        assert h.edges[0] == 0.0 and h.edges[-1] == pytest.approx(top)
        assert int(h.counts.sum()) == len(data[name])
        assert h.counts.tolist() == _manual_count(data[name].tolist(), h.edges.tolist())
    assert hs["T-10"].counts[1:].sum() == sum(1 for v in data["T-10"] if v >= top / 10)


def test_common_histograms_signed_symmetric():
    data = {"x_before": np.array([-4.0, 1.0, 2.0]), "x_after": np.array([0.5, -0.5])}
    hs = common_histograms(data, bins=4, signed=True)
    assert hs["x_before"].edges.tolist() == [-4.0, -2.0, 0.0, 2.0, 4.0]
    assert hs["x_before"].counts.tolist() == [1, 0, 1, 1]
    assert hs["x_after"].counts.tolist() == [0, 1, 1, 0]


def test_common_histograms_all_zero():
    hs = common_histograms({"a": np.zeros(4), "b": np.zeros(2)}, bins=2)
    assert hs["a"].edges.tolist() == [0.0, 0.5, 1.0]
    assert hs["a"].counts.tolist() == [4, 0] and hs["b"].counts.tolist() == [2, 0]


def test_common_histograms_errors():
    with pytest.raises(ValueError, match="at least one scheme"):
        common_histograms({})
    with pytest.raises(ValueError, match="signed=True"):
        common_histograms({"a": np.array([-1.0, 1.0])})
    with pytest.raises(ValueError, match=r"errors_by_scheme\['b'\] with shape"):
        common_histograms({"a": np.ones(3), "b": np.ones((3, 3))})


# ---------------------------------------------------------------- ISO 9283


def _sphere_dirs(k: int, seed: int) -> np.ndarray:
    """2k unit vectors in ± pairs (so their mean is exactly zero)."""
    u = Rotation.random(k, random_state=seed).apply([0.0, 0.0, 1.0])
    return np.concatenate([u, -u])


def test_iso9283_offset_plus_sphere():
    d = np.array([[2.0, -1.0, 2.0], [0.3, 0.4, 0.0], [-7.0, 0.0, 0.0], [1.0, 1.0, 1.0], [0.0, 0.0, -0.5]])
    r = np.array([0.05, 0.1, 0.02, 0.2, 0.07])
    p, ids = [], []
    for cyc in range(30):
        for k in range(5):
            p.append(TABLE_IX[k] + d[k] + r[k] * _sphere_dirs(15, k)[cyc])
            ids.append(k)
    res = iso9283(np.array(p), TABLE_IX, np.array(ids), cycles=np.repeat(np.arange(30), 5))
    assert [pt.point_id for pt in res.points] == [0, 1, 2, 3, 4]
    ap_expected = [3.0, 0.5, 7.0, math.sqrt(3.0), 0.5]
    for k, pt in enumerate(res.points):
        assert pt.n_cycles == 30
        np.testing.assert_allclose(pt.barycentre, TABLE_IX[k] + d[k], atol=1e-9)
        np.testing.assert_array_equal(pt.commanded, TABLE_IX[k])
        assert pt.AP == pytest.approx(ap_expected[k], abs=1e-9)
        assert (pt.AP_x, pt.AP_y, pt.AP_z) == pytest.approx(tuple(d[k]), abs=1e-9)
        assert pt.l_mean == pytest.approx(r[k], abs=1e-9)
        assert pt.S_l == pytest.approx(0.0, abs=1e-9)
        assert pt.RP == pytest.approx(r[k], abs=1e-8)
        assert pt.AP_abc is None and pt.RP_abc is None
    assert res.AP_max == pytest.approx(7.0, abs=1e-9)
    assert res.RP_max == pytest.approx(0.2, abs=1e-8)


def test_iso9283_known_sample_std():
    # distances 1,1,2,2,3,3 in ± pairs: l̄ = 2, S_l = √(4/5) (n − 1), RP = 2 + 3·√0.8
    off = [[1, 0, 0], [-1, 0, 0], [0, 2, 0], [0, -2, 0], [0, 0, 3], [0, 0, -3]]
    c = np.array([[100.0, 200.0, 300.0]])
    res = iso9283(c + np.array(off, float), c, np.zeros(6, dtype=int))
    pt = res.points[0]
    assert pt.AP == pytest.approx(0.0, abs=1e-12)
    assert pt.l_mean == pytest.approx(2.0)
    assert pt.S_l == pytest.approx(math.sqrt(0.8))
    assert pt.RP == pytest.approx(2.0 + 3.0 * math.sqrt(0.8))


def test_iso9283_seed002_table_xii():
    # attained barycentres = Table IX theoretical + Table XI errors → AP = Table XII PE
    p = np.concatenate([TABLE_IX + TABLE_XI_BEFORE + s for s in (0.01, -0.01)])
    res = iso9283(p, TABLE_IX, np.tile(np.arange(5), 2))
    assert [pt.AP for pt in res.points[:3]] == pytest.approx([13.5133, 16.03153, 16.62007], abs=2e-4)
    assert res.points[0].RP == pytest.approx(math.sqrt(3) * 0.01)  # both at l = √3·0.01, S_l = 0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_iso9283_random_vs_loop(seed):
    rng = np.random.default_rng(seed)
    n_pts = int(rng.integers(1, 6))
    cmd = rng.uniform(-500, 500, (n_pts, 3))
    ids = np.repeat(np.arange(n_pts), rng.integers(2, 31, n_pts))
    ids = ids[rng.permutation(len(ids))]
    p = cmd[ids] + rng.normal(0, 2.0, 3) + rng.normal(0, 0.05, (len(ids), 3))
    ref = _ref_iso(p.tolist(), lambda k: cmd[k].tolist(), ids.tolist())
    for res in (iso9283(p, cmd, ids), iso9283(p, cmd[ids] if len(ids) != n_pts else cmd, ids)):
        assert len(res.points) == len(ref)
        for pt in res.points:
            bary, ap, ap_xyz, lm, s, rp = ref[pt.point_id]
            assert pt.n_cycles == ids.tolist().count(pt.point_id)
            np.testing.assert_allclose(pt.barycentre, bary, rtol=1e-12)
            assert pt.AP == pytest.approx(ap, rel=1e-9)
            assert [pt.AP_x, pt.AP_y, pt.AP_z] == pytest.approx(ap_xyz, rel=1e-9, abs=1e-12)
            assert (pt.l_mean, pt.S_l, pt.RP) == pytest.approx((lm, s, rp), rel=1e-9)
        assert res.AP_max == pytest.approx(max(v[1] for v in ref.values()), rel=1e-9)
        assert res.RP_max == pytest.approx(max(v[5] for v in ref.values()), rel=1e-9)


def test_iso9283_per_pose_commanded_arbitrary_ids():
    c = {7: [10.0, 0.0, 0.0], -3: [0.0, 5.0, 0.0]}
    ids = np.array([7, -3, 7, -3, 7])
    p = np.array([[11, 0, 0], [0, 6, 0], [12, 0, 0], [0, 4, 0], [10, 0, 0]], float)
    res = iso9283(p, np.array([c[i] for i in ids]), ids)
    assert [pt.point_id for pt in res.points] == [-3, 7]
    assert res.points[0].AP == pytest.approx(0.0)
    assert res.points[1].AP == pytest.approx(1.0)  # barycentre (11, 0, 0)
    assert res.points[1].l_mean == pytest.approx(2.0 / 3.0)  # distances 0, 1, 1
    d = res.as_dict()
    json.dumps(d)
    assert d["points"][1]["barycentre"] == pytest.approx([11.0, 0.0, 0.0])


def test_iso9283_orientation():
    eps, delta = 1e-3, np.array([0.002, -0.001, 0.003])
    Rc = Rotation.from_rotvec([0.3, -0.2, 1.1]).as_matrix()
    dev = [[eps, 0, 0], [-eps, 0, 0], [0, eps, 0], [0, -eps, 0]]
    Ra = np.array([Rotation.from_rotvec(v).as_matrix() @ Rotation.from_rotvec(delta).as_matrix() @ Rc
                   for v in dev])
    p = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0]])
    res = iso9283(p, np.zeros((1, 3)), np.zeros(4, dtype=int), R_attained=Ra, R_commanded=Rc[None])
    pt = res.points[0]
    np.testing.assert_allclose(pt.AP_abc, delta, atol=1e-12)
    s = math.sqrt(2 * eps**2 / 3)  # components (ε, −ε, 0, 0), n − 1 = 3
    np.testing.assert_allclose(pt.RP_abc, [3 * s, 3 * s, 0.0], atol=1e-12)
    # per-pose commanded rotations give the same answer
    res2 = iso9283(p, np.zeros((4, 3)), np.zeros(4, dtype=int), R_attained=Ra, R_commanded=np.stack([Rc] * 4))
    np.testing.assert_allclose(res2.points[0].RP_abc, pt.RP_abc, atol=1e-15)


def test_iso9283_errors():
    p, cmd = np.zeros((4, 3)), np.zeros((2, 3))
    with pytest.raises(ValueError, match="point 1 has 1 cycle"):
        iso9283(p, cmd, np.array([0, 0, 0, 1]))
    with pytest.raises(ValueError, match=r"index the 2 commanded points, got range 0\.\.2"):
        iso9283(p, cmd, np.array([0, 0, 2, 2]))
    with pytest.raises(ValueError, match=r"integer target_ids with shape \(4,\)"):
        iso9283(p, cmd, np.array([0, 0, 1]))
    with pytest.raises(ValueError, match="integer target_ids"):
        iso9283(p, cmd, np.array([0.0, 0.0, 1.0, 1.0]))
    with pytest.raises(ValueError, match=r"repeated \(target, cycle\)"):
        iso9283(p, cmd, np.array([0, 0, 1, 1]), cycles=np.array([0, 0, 0, 1]))
    with pytest.raises(ValueError, match=r"cycles with shape \(4,\)"):
        iso9283(p, cmd, np.array([0, 0, 1, 1]), cycles=np.array([0, 1]))
    with pytest.raises(ValueError, match="p_attained with shape"):
        iso9283(np.zeros((4, 2)), cmd, np.array([0, 0, 1, 1]))
    with pytest.raises(ValueError, match="point 1: per-pose commanded positions differ"):
        iso9283(p, np.array([[0, 0, 0], [0, 0, 0], [1, 0, 0], [2, 0, 0]], float), np.array([0, 0, 1, 1]))
    eye = np.eye(3)
    with pytest.raises(ValueError, match="must be given together"):
        iso9283(p, cmd, np.array([0, 0, 1, 1]), R_attained=np.stack([eye] * 4))
    with pytest.raises(ValueError, match=r"R_attained \(4, 3, 3\)"):
        iso9283(p, cmd, np.array([0, 0, 1, 1]), R_attained=np.stack([eye] * 3), R_commanded=np.stack([eye] * 2))
    Rz = Rotation.from_rotvec([0, 0, 0.1]).as_matrix()
    with pytest.raises(ValueError, match="point 0: per-pose commanded rotations differ"):
        iso9283(p, np.zeros((4, 3)), np.array([0, 0, 1, 1]), R_attained=np.stack([eye] * 4),
                R_commanded=np.stack([eye, Rz, eye, eye]))


# ---------------------------------------------------------------- properties


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), shift=st.floats(-1e3, 1e3))
def test_iso9283_rp_invariant_under_rigid_motion(seed, shift):
    """RP and AP are unchanged when attained and commanded points move rigidly together."""
    rng = np.random.default_rng(seed)
    cmd = rng.uniform(-100, 100, (3, 3))
    ids = np.repeat(np.arange(3), 5)
    p = cmd[ids] + rng.normal(0, 0.5, (15, 3))
    R = Rotation.random(random_state=seed % 1000).as_matrix()
    a = iso9283(p, cmd, ids)
    b = iso9283(p @ R.T + shift, cmd @ R.T + shift, ids)
    for pa, pb in zip(a.points, b.points, strict=True):
        assert pb.AP == pytest.approx(pa.AP, rel=1e-6, abs=1e-9)
        assert pb.RP == pytest.approx(pa.RP, rel=1e-6, abs=1e-9)


def test_public_api():
    assert set(metrics.__all__) >= {"ErrorStats", "error_stats", "iso9283", "histogram", "common_histograms"}
    with pytest.raises(dataclasses.FrozenInstanceError, match="cannot assign to field 'mean'"):
        error_stats(np.ones((2, 3))).mean = 0.0  # frozen
    assert isinstance(error_stats(np.ones((2, 3))), ErrorStats)


# ---------------------------------------------------------------- error histograms, ISO at joints


def test_error_histograms_share_edges_per_axis():
    rng = np.random.default_rng(3)
    errors = {"before": rng.normal(0, 2.0, (40, 3)), "after": rng.normal(0, 0.1, (40, 3))}
    hist = metrics.error_histograms(errors, bins=8)
    assert list(hist) == ["norm", "x", "y", "z"]
    norms = {k: [math.sqrt(sum(c * c for c in e)) for e in v.tolist()] for k, v in errors.items()}
    top = max(max(v) for v in norms.values())
    np.testing.assert_allclose(hist["norm"].edges, np.linspace(0.0, top, 9), rtol=0, atol=1e-12)
    for k in errors:
        assert int(hist["norm"].counts[k].sum()) == 40 and int(hist["x"].counts[k].sum()) == 40
    m = max(abs(e[0]) for v in errors.values() for e in v.tolist())
    assert hist["x"].edges[0] == pytest.approx(-m) and hist["x"].edges[-1] == pytest.approx(m)
    d = hist["y"].as_dict()
    assert set(d) == {"edges", "before", "after"} and len(d["before"]) == 8
    json.dumps(d)
    with pytest.raises(ValueError, match=r"expected errors\['after'\] with shape \(N, 3\)"):
        metrics.error_histograms({"before": np.zeros((2, 3)), "after": np.zeros(3)})


def test_commanded_poses_average_the_repeats_of_each_point():
    rng = np.random.default_rng(5)
    ids = np.array([0, 1, 0, 1, 0])
    R = Rotation.from_rotvec(rng.normal(0, 0.01, (5, 3))).as_matrix()
    T = np.tile(np.eye(4), (5, 1, 1))
    T[:, :3, :3] = R
    T[:, :3, 3] = rng.normal(0, 10.0, (5, 3))
    p, Rc = metrics.commanded_poses(T, ids)
    for t in (0, 1):
        rows = [i for i in range(5) if ids[i] == t]
        mean = [sum(T[i, k, 3] for i in rows) / len(rows) for k in range(3)]
        for i in rows:
            np.testing.assert_allclose(p[i], mean, rtol=0, atol=1e-12)
            np.testing.assert_allclose(Rc[i], Rotation.from_matrix(R[rows]).mean().as_matrix(), atol=1e-12)
    with pytest.raises(ValueError, match=r"expected T_model \(N, 4, 4\) and target_ids \(N,\)"):
        metrics.commanded_poses(T, ids[:3])


def test_iso9283_at_joints_in_the_given_frames_and_in_degrees():
    from robocal.library import load_robot
    from robocal.measure.sets import MeasurementSet
    from robocal.measure.virtual import measure_exact, sample_joints

    ur5 = load_robot("ur5")
    true = ur5.with_params({"a[2]": ur5.value("a[2]") + 1.0, "base.x": 500.0, "base.rz": 0.1})
    q = np.repeat(sample_joints(ur5, 4, 7), 3, axis=0)
    exact = measure_exact(true, q)
    rng = np.random.default_rng(1)
    rot = np.array([Rotation.from_rotvec(rng.normal(0, 1e-4, 3)).as_matrix() @ R for R in exact.rotation])
    data = MeasurementSet(q=q, position=exact.position, rotation=rot, cycle=np.tile([0, 1, 2], 4),
                          target=np.repeat(np.arange(4), 3))
    res = metrics.iso9283_at_joints(ur5, data, frames=true)
    # commanded: the nominal kinematics in the true frames, so AP is the kinematic error (a[2])
    nominal_in_frames = ur5.with_params({n: true.value(n) for n in ur5.frame_parameter_names()})
    from robocal.kinematics import forward_kinematics
    points = q[::3]
    want = np.linalg.norm(forward_kinematics(true, points)[:, :3, 3]
                          - forward_kinematics(nominal_in_frames, points)[:, :3, 3], axis=1)
    np.testing.assert_allclose([pt.AP for pt in res.points], want, rtol=1e-9)
    d = res.as_dict()
    for pt, wire in zip(res.points, d["points"], strict=True):
        np.testing.assert_array_equal(wire["AP_abc"], np.degrees(pt.AP_abc))   # rad inside, deg out
        np.testing.assert_array_equal(wire["RP_abc"], np.degrees(pt.RP_abc))
    # without frames: the base fitted to these points (Kabsch), then the same averaging
    from robocal.registration import register_base
    self_fit = metrics.iso9283_at_joints(ur5, data)
    cmd, R_cmd = metrics.commanded_poses(forward_kinematics(ur5.with_params(register_base(ur5, data)[0]), q),
                                         data.target)
    direct = iso9283(data.position, cmd, data.target, cycles=data.cycle, R_attained=rot, R_commanded=R_cmd)
    assert [pt.AP for pt in self_fit.points] == [pt.AP for pt in direct.points]
    assert max(pt.AP for pt in self_fit.points) != pytest.approx(max(want))
    with pytest.raises(ValueError, match="needs 'cycle' and 'target'"):
        metrics.iso9283_at_joints(ur5, MeasurementSet(q=q, position=exact.position))
