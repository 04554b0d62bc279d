"""Compensation schemes on a virtual RS010N whose truth is known."""

from __future__ import annotations

import csv
import io

import numpy as np
import pytest

from robocal.compensate import (
    controller_joints,
    controller_table,
    controller_table_csv,
    correct_targets,
    d10,
    t10,
    t10_from_model,
)
from robocal.identify import identify
from robocal.kinematics import forward_kinematics
from robocal.measure.virtual import Instrument, measure, perturb
from robocal.plan import sample_regular_joints


@pytest.fixture
def campaign(rs010n):
    rng = np.random.default_rng(21)
    true = perturb(rs010n, (0.5, 0.5e-3), rng)
    q = sample_regular_joints(rs010n, 60, rng)
    data = measure(true, q, Instrument("tracker", "gaussian", 0.02, 0.0), rng)
    return true, data, rng


def test_d10_copies_exactly_the_compensable_set_and_frames(rs010n, campaign):
    _true, data, _ = campaign
    full = identify(rs010n, data)
    comp = d10(rs010n, full)
    copied = set(rs010n.compensable) | set(rs010n.frame_parameter_names())
    for i, name in enumerate(rs010n.param_names):
        expected = full.robot.params[i] if name in copied else rs010n.params[i]
        assert comp.params[i] == expected, name
    assert len(rs010n.compensable) == 10


def test_t10_fits_only_compensable_and_frames_and_beats_d10(rs010n, campaign):
    _true, data, _rng = campaign
    res = t10(rs010n, data)
    allowed = set(rs010n.compensable) | set(rs010n.frame_parameter_names())
    assert set(res.fitted) <= allowed
    changed = {n for n, a, b in zip(rs010n.param_names, res.robot.params, rs010n.params, strict=True) if a != b}
    assert changed <= allowed
    # on the identification poses T-10 minimizes the residual over the same 10 + frames that
    # D-10 fills in from the full model, so its fit residual cannot be larger
    full = identify(rs010n, data)
    d = d10(rs010n, full)

    def rms(r):
        return float(np.sqrt(np.mean(np.sum((forward_kinematics(r, data.q)[:, :3, 3] - data.position) ** 2, 1))))

    assert rms(res.robot) <= rms(d) + 1e-9


def test_t10_from_model_absorbs_the_full_model(rs010n, campaign):
    _true, data, rng = campaign
    full = identify(rs010n, data)
    dense = t10_from_model(rs010n, full.robot, n_samples=800, seed=3)
    q_val = sample_regular_joints(rs010n, 200, rng)
    p_full = forward_kinematics(full.robot, q_val)[:, :3, 3]

    def err(r):
        return float(np.sqrt(np.mean(np.sum((forward_kinematics(r, q_val)[:, :3, 3] - p_full) ** 2, 1))))

    assert err(dense.robot) < err(d10(rs010n, full))
    assert err(dense.robot) < err(rs010n)


def test_target_correction_lands_on_target_when_the_model_is_true(rs010n, campaign):
    true, _, rng = campaign
    q = sample_regular_joints(rs010n, 50, rng)
    T_target = forward_kinematics(rs010n, q)
    corr = correct_targets(rs010n, true, T_target, q_seed=q)
    assert corr.converged.all()
    q_cmd, ok = controller_joints(rs010n, corr.T_command, corr.q)
    assert ok.all()
    landed = forward_kinematics(true, q_cmd)
    # the nominal controller, fed corrected targets, moves the true robot onto the targets
    np.testing.assert_allclose(landed[:, :3, 3], T_target[:, :3, 3], atol=1e-6)
    # whereas the uncorrected targets miss by the robot's errors
    q_plain, _ = controller_joints(rs010n, T_target, q)
    miss = np.linalg.norm(forward_kinematics(true, q_plain)[:, :3, 3] - T_target[:, :3, 3], axis=1)
    assert miss.mean() > 0.1


def test_controller_table_in_degrees_and_mm(rs010n, campaign):
    """Rows hold internal units (mm / rad); their edge form, and the CSV, mm / deg."""
    _true, data, _ = campaign
    comp = d10(rs010n, identify(rs010n, data))
    rows = controller_table(rs010n, comp)
    assert [r.name for r in rows[:10]] == list(rs010n.compensable)
    i = rs010n.index("theta_off[2]")
    internal = {r.name: r for r in rows}
    assert internal["theta_off[2]"].unit == "rad"
    assert internal["theta_off[2]"].delta == pytest.approx(comp.params[i] - rs010n.params[i], abs=1e-15)
    edge = [r.as_dict() for r in rows]
    by_name = {r["name"]: r for r in edge}
    assert by_name["theta_off[2]"]["unit"] == "deg"
    assert by_name["theta_off[2]"]["delta"] == pytest.approx(np.degrees(comp.params[i] - rs010n.params[i]))
    assert by_name["theta_off[2]"]["compensated"] == np.degrees(comp.params[i])   # the one converter: numpy's
    assert by_name["d[4]"]["unit"] == "mm" and by_name["d[4]"]["nominal"] == rs010n.value("d[4]")
    assert [type(r).from_dict(d).as_dict() for r, d in zip(rows, edge, strict=True)] == edge  # exact round trip
    parsed = list(csv.DictReader(io.StringIO(controller_table_csv(rows))))
    assert len(parsed) == len(rows)
    assert float(parsed[0]["compensated"]) == pytest.approx(edge[0]["compensated"], rel=1e-8)
    assert {p["name"]: p["unit"] for p in parsed}["theta_off[2]"] == "deg"


def test_bad_input(rs010n, campaign):
    with pytest.raises(ValueError, match=r"expected T_target with shape \(N, 4, 4\)"):
        correct_targets(rs010n, rs010n, np.zeros((3, 3)))
    bare = rs010n.replace(compensable=())
    with pytest.raises(ValueError, match="declares no controller-compensable"):
        t10(bare, campaign[1])
