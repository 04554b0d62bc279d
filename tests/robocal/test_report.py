"""The run result: one typed object built once (`run_result`), its wire form in mm / deg
(`as_dict`) read back exactly (`from_dict`), the calibrated robot inside it, and the
"registered" model taken from the identification itself — equal to a separate frames-only
identification on the same poses."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from robocal.identify import Cancelled, identify
from robocal.io.datasets import bundled_dataset_path, load_dataset
from robocal.library import load_robot
from robocal.measure.virtual import Instrument, measure, simulate_campaign
from robocal.plan import sample_regular_joints
from robocal.report import RunResult, prediction_errors, run_result, validation_stats
from robocal.schemes import SCHEME_NAMES, run_scheme
from robocal.units import DEG_PER_RAD, edge_unit, from_edge, to_edge

TRACKER = Instrument("tracker", "gaussian", 0.02, 0.0)
POSE = Instrument("pose", "gaussian", 0.02, 1e-4)


@pytest.fixture(scope="module")
def ur5_real():
    nominal = load_robot("ur5").with_frames(tool={"z": 31.0})
    ident, valid = load_dataset(bundled_dataset_path("ur5_grid_1000")).split(0.8, seed=0)
    return nominal, ident, valid


def rs010n_virtual(instrument: Instrument = TRACKER, n: int = 60, seed: int = 4):
    nominal = load_robot("rs010n").with_frames(tool={"z": 100.0})
    true, ident = simulate_campaign(nominal, n_poses=n, rng=seed, sigma=(0.5, math.radians(0.03)),
                                    instrument=instrument)
    rng = np.random.default_rng(seed + 1)
    valid = measure(true, sample_regular_joints(nominal, 25, rng), instrument, rng, ids=[f"V{i}" for i in range(25)])
    return nominal, ident, valid


@pytest.fixture(scope="module")
def rs010n():
    return rs010n_virtual()


# --- the unit converter -------------------------------------------------------------------------
def test_to_edge_is_numpy_degrees_and_from_edge_its_exact_inverse_on_edge_values():
    x = np.random.default_rng(0).normal(size=20000) * np.repeat([1e-6, 1e-3, 1.0, 100.0], 5000)
    y = to_edge(x, "rad")
    np.testing.assert_array_equal(y, np.degrees(x))
    np.testing.assert_array_equal(to_edge(from_edge(y, "deg"), "rad"), y)   # stored, read back, written again
    np.testing.assert_allclose(from_edge(y, "deg"), x, rtol=4.5e-16, atol=0)
    np.testing.assert_array_equal(to_edge(x, "mm"), x)
    assert to_edge(1.0, "rad") == DEG_PER_RAD and isinstance(to_edge(1.0, "rad"), float)
    q = np.array([[0.5, 100.0]])
    np.testing.assert_array_equal(to_edge(q, ["rad", "mm"]), [[np.degrees(0.5), 100.0]])
    assert edge_unit("rad") == "deg" and edge_unit("mm") == "mm"
    with pytest.raises(ValueError, match="unknown internal unit 'deg'"):
        to_edge(1.0, "deg")
    with pytest.raises(ValueError, match="unknown edge unit 'rad'"):
        from_edge(1.0, "rad")
    with pytest.raises(ValueError, match="unknown internal unit 'm'"):
        edge_unit("m")


# --- the result and its wire form -------------------------------------------------------------------
@pytest.mark.parametrize("scheme", SCHEME_NAMES)
def test_round_trip_is_exact_and_strict_json(rs010n, scheme):
    nominal, ident, valid = rs010n
    result = run_result(nominal, ident, valid, scheme)
    d = result.as_dict()
    assert RunResult.from_dict(d) == result
    assert RunResult.from_dict(d).as_dict() == d
    again = json.loads(json.dumps(d, allow_nan=False))   # what the database column and the API hold
    assert RunResult.from_dict(again) == result
    assert "histograms" not in d["validation"]
    assert d["scheme"] == scheme and d["robot"] == nominal.name


def test_no_radian_reaches_the_wire(rs010n):
    """Every angle of the wire form is numpy.degrees of the internal value; the internal
    values are the identified model's (a rad value on the wire would be 57× off)."""
    nominal, ident, valid = rs010n
    model, res = run_scheme(nominal, ident, "d10")
    result = run_result(nominal, ident, valid, "d10")
    d = result.as_dict()
    assert [p["name"] for p in d["parameters"]] == list(res.selected)
    seen = set()
    for row, wire in zip(result.parameters, d["parameters"], strict=True):
        i = nominal.index(row.name)
        seen.add(wire["unit"])
        if row.unit == "rad":
            assert wire["unit"] == "deg"
            for key in ("nominal", "identified", "delta", "sigma"):
                assert wire[key] == np.degrees(getattr(row, key)), (row.name, key)
            np.testing.assert_allclose(wire["identified"], np.degrees(model.params[i]), rtol=1e-15, atol=1e-13)
            np.testing.assert_allclose(wire["nominal"], np.degrees(nominal.params[i]), rtol=1e-15, atol=1e-13)
        else:
            assert wire["unit"] == "mm" and row.unit == "mm"
            assert wire["identified"] == row.identified == model.params[i]
        if wire["status"] == "fitted":
            sigma = res.sigma[i] * (180.0 / np.pi if row.unit == "rad" else 1.0)
            np.testing.assert_allclose(wire["sigma"], sigma, rtol=1e-14)
    assert seen == {"mm", "deg"}
    statuses = {p["status"] for p in d["parameters"]}
    assert "not compensated" in statuses and "fitted" in statuses   # D-10 keeps only the compensable set
    for row in d["controller_table"]:
        i = nominal.index(row["name"])
        want = np.degrees(model.params[i]) if row["unit"] == "deg" else model.params[i]
        np.testing.assert_allclose(row["compensated"], want, rtol=1e-15, atol=1e-12)
    # the calibrated robot file is the scheme's model, in mm / deg
    assert d["calibrated_robot_file"]["units"] == {"length": "mm", "angle": "deg"}
    np.testing.assert_allclose(result.calibrated_robot().params, model.params, rtol=0, atol=1e-12)
    assert result.calibrated_robot().param_names == nominal.param_names


def test_identifiability_coefficients_carry_edge_units(rs010n):
    """A redundancy's coefficients are unit of the parameter per unit of the member: an
    angle per length or a length per angle changes by 180/π, like units not at all."""
    nominal, ident, valid = rs010n
    result = run_result(nominal, ident, valid, "full", parameters=[*nominal.model_parameter_names()])
    units = result.units()
    d = result.as_dict()
    checked = 0
    for internal, wire in zip(result.identifiability.redundant, d["identifiability"]["redundant"], strict=True):
        for name, c, w in zip(internal.combination, internal.coefficients, wire["coefficients"], strict=True):
            p, m = units[internal.parameter], units[name]
            expected = c if p == m else c * DEG_PER_RAD if p == "rad" else c / DEG_PER_RAD
            assert w == expected, (internal.parameter, name)
            checked += 1
        assert wire["text"].startswith(internal.parameter)
    for internal, wire in zip(result.identifiability.null_space, d["identifiability"]["null_space"], strict=True):
        for name, c, w in zip(internal.combination, internal.coefficients, wire["coefficients"], strict=True):
            assert w == to_edge(c, units[name])
            checked += 1
    assert checked, "the campaign shows no redundancy to check"
    ident_d = d["identifiability"]
    assert ident_d["singular_values"] == list(result.identifiability.singular_values)   # scaled space: as is
    assert ident_d["n_parameters"] == len(ident_d["names"])


def test_orientation_statistics_are_degrees():
    nominal, ident, valid = rs010n_virtual(POSE, n=40, seed=9)
    result = run_result(nominal, ident, valid, "full")
    stats = validation_stats(result.calibrated_robot(), valid)
    assert stats.orientation_mean is not None and 0 < stats.orientation_mean < 1e-2   # rad inside
    after = result.as_dict()["validation"]["after"]
    assert after["orientation_mean_deg"] == np.degrees(result.validation.after.orientation_mean)
    np.testing.assert_allclose(after["orientation_mean_deg"], np.degrees(stats.orientation_mean), rtol=1e-9)
    position_only = run_result(*rs010n_virtual(n=30, seed=2), "frames").as_dict()["validation"]["after"]
    assert position_only["orientation_mean_deg"] is None and position_only["orientation_max_deg"] is None


def test_validation_errors_and_key(rs010n):
    nominal, ident, valid = rs010n
    a, b = (run_result(nominal, ident, valid, s) for s in ("full", "t10"))
    model, _ = run_scheme(nominal, ident, "t10")
    np.testing.assert_allclose(b.validation.errors_after_mm, prediction_errors(model, valid), rtol=0, atol=1e-9)
    np.testing.assert_array_equal(a.validation.errors_before_mm, prediction_errors(nominal, valid))
    assert a.validation_key() == b.validation_key() and len(a.validation_key()) == 16
    other = run_result(nominal, ident, valid.subset(np.arange(20)), "full")
    assert other.validation_key() != a.validation_key()
    assert run_result(nominal, ident, None, "frames").validation_key() is None


def test_from_dict_refuses_what_is_not_a_result(rs010n):
    nominal, ident, valid = rs010n
    d = run_result(nominal, ident, valid, "frames").as_dict()
    with pytest.raises(ValueError, match="not a run result of this version"):
        RunResult.from_dict({k: v for k, v in d.items() if k != "calibrated_robot_file"})
    bad = json.loads(json.dumps(d))
    bad["parameters"][0]["unit"] = "rad"
    with pytest.raises(ValueError, match="unknown edge unit 'rad'"):
        RunResult.from_dict(bad)
    bad = json.loads(json.dumps(d))
    bad["validation"]["pose_ids"].pop()
    with pytest.raises(ValueError, match="of one length"):
        RunResult.from_dict(bad)


def test_progress_and_cancel(rs010n):
    nominal, ident, valid = rs010n
    seen: list[float] = []
    run_result(nominal, ident, valid, "full", callback=lambda f, m: seen.append(f))
    assert min(seen) >= 0.02 and seen[-2] == pytest.approx(0.90) and seen[-1] == pytest.approx(0.92)
    with pytest.raises(Cancelled):
        run_result(nominal, ident, valid, "full", callback=lambda f, m: f < 0.5)
    with pytest.raises(ValueError, match="unknown scheme 'magic'"):
        run_result(nominal, ident, valid, "magic")
    with pytest.raises(ValueError, match="t10 identifies the compensable parameters"):
        run_result(nominal, ident, valid, "t10", parameters=["d[4]"])


# --- "registered" comes from the identification itself -----------------------------------------------
def _registered_against_a_separate_frames_fit(nominal, ident, valid, scheme):
    result = run_result(nominal, ident, valid, scheme)
    separate = identify(nominal, ident, parameters="frames")
    want = validation_stats(separate.robot, valid).as_dict()
    got = result.as_dict()["validation"]["registered"]
    for key in ("mean", "rms", "std", "max", "p95", "mae_x", "mae_y", "mae_z"):
        assert got[key] == pytest.approx(want[key], abs=1e-6), (scheme, key)
    _, res = run_scheme(nominal, ident, scheme)
    frames = nominal.indices(nominal.frame_parameter_names())
    np.testing.assert_allclose(res.registered.params[frames], separate.robot.params[frames], rtol=0, atol=1e-9)
    others = np.setdiff1d(np.arange(nominal.n_params), frames)
    np.testing.assert_array_equal(res.registered.params[others], nominal.params[others])   # nominal kinematics
    return got


@pytest.mark.parametrize("scheme", ["full", "d10", "t10", "frames"])
def test_registered_equals_a_frames_only_identification_on_the_ur5_data(ur5_real, scheme):
    got = _registered_against_a_separate_frames_fit(*ur5_real, scheme)
    assert 0.5 < got["rms"] < 1.0   # the UR5 grid: ~0.71 mm with the frames registered, 2.6 mm nominal


@pytest.mark.parametrize("scheme", ["full", "d10", "t10", "frames"])
def test_registered_equals_a_frames_only_identification_on_a_virtual_rs010n(rs010n, scheme):
    _registered_against_a_separate_frames_fit(*rs010n, scheme)


def test_registered_without_a_warm_start_or_from_another_start(rs010n):
    nominal, ident, _ = rs010n
    assert identify(nominal, ident, warm_start=False).registered is None
    frames_only = identify(nominal, ident, parameters="frames", warm_start=False)
    assert frames_only.registered is frames_only.robot
    start = nominal.with_params({"a[2]": nominal.value("a[2]") + 0.3})
    res = identify(nominal, ident, start=start)
    separate = identify(nominal, ident, parameters="frames")
    np.testing.assert_allclose(res.registered.params, separate.robot.params, rtol=0, atol=1e-9)
