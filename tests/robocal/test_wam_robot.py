"""The Barrett WAM 7-DOF robot file against the shared laser-tracker grid `wam_grid_215`.

The dataset's `x_t, y_t, z_t` are the nominal target positions its authors computed for the
commanded joints; the robot file (Barrett's DH table, base and tool fitted to those columns)
must reproduce them, as the UR5 file reproduces `ur5_grid_1000`'s (test_datasets).
"""

from __future__ import annotations

import numpy as np
import pytest

from robocal.identify import identify
from robocal.io.datasets import bundled_dataset_path, load_dataset
from robocal.kinematics import tcp_position
from robocal.library import load_robot
from robocal.measure.sets import MeasurementSet
from robocal.report import validation_stats
from robocal.robot import Convention

D2R = np.pi / 180.0
# measured with the shipped file on all 216 rows: 0.00018 mm mean, 0.0035 mm max (the median is
# 8e-6 mm: the dataset's nominal model is this one, up to the precision of its numbers)
MEAN_MM, MAX_MM = 0.00018, 0.0035


@pytest.fixture(scope="module")
def wam():
    return load_robot("wam")


@pytest.fixture(scope="module")
def grid():
    return load_dataset(bundled_dataset_path("wam_grid_215"))


def nominal_error(robot, grid) -> np.ndarray:
    """|FK − x_t| per pose, mm."""
    return np.linalg.norm(tcp_position(robot, grid.q) - grid.meta["nominal_position"], axis=1)


def test_wam_file_loads_with_barretts_table(wam) -> None:
    assert wam.n_joints == 7 and wam.convention is Convention.DH and wam.controller == "dh-table"
    col = {k: [wam.value(f"{k}[{i}]") for i in range(1, 8)] for k in ("theta_off", "d", "a", "alpha")}
    assert col["d"] == [0, 0, 550, 0, 300, 0, 60] and col["a"] == [0, 0, 45, -45, 0, 0, 0]
    np.testing.assert_allclose(np.array(col["alpha"]) / D2R, [-90, 90, -90, 90, -90, 90, 0], atol=1e-12)
    assert col["theta_off"] == [0] * 7
    np.testing.assert_allclose(wam.joint_limits[3] / D2R, [-50, 180])
    assert all(wam.value(f"base.{c}") == 0 for c in ("x", "y", "z", "rx", "ry", "rz"))
    assert [wam.value(f"tool.{c}") for c in ("x", "y", "z")] == [0, 0, 44]
    assert len(wam.compensable) == 10 and "theta_off[7]" not in wam.compensable
    assert "Barrett" in wam.meta["source"] and "wam_grid_215" in wam.meta["source"]


def test_wam_nominal_fk_reproduces_the_datasets_x_t(wam, grid) -> None:
    assert (grid.n_poses, grid.n_joints) == (216, 7)
    # the commanded joints lie within Barrett's ranges of motion
    assert ((grid.q >= wam.joint_limits[:, 0]) & (grid.q <= wam.joint_limits[:, 1])).all()
    err = nominal_error(wam, grid)
    print(f"\nWAM nominal FK vs x_t: mean {err.mean():.5f} mm, max {err.max():.4f} mm")
    assert err.mean() < 2 * MEAN_MM and err.max() < 2 * MAX_MM
    # a wrong file fails the same bound: one alpha sign-flipped (151 mm, 1451 mm mean), d7 off
    # by 1 mm or the target 1 mm off the flange axis (1.0 mm mean)
    for change in ({"alpha[5]": 90 * D2R}, {"alpha[2]": -90 * D2R}, {"d[7]": 61.0}, {"tool.x": 1.0}):
        bad = nominal_error(wam.with_params(change), grid)
        assert bad.mean() > 100 * MEAN_MM, change
    # and the flipped alpha is not a frame matter: refitting base and tool leaves 26.8 mm mean
    nominal = MeasurementSet(q=grid.q, position=grid.meta["nominal_position"])
    refit = identify(wam.with_params({"alpha[5]": 90 * D2R}), nominal, parameters="frames").robot
    assert nominal_error(refit, grid).mean() > 10.0


def test_wam_full_identification_beats_nominal_on_held_out_poses(wam, grid) -> None:
    ident, valid = grid.split(0.8, seed=0)
    assert (ident.n_poses, valid.n_poses) == (173, 43)
    res = identify(wam, ident)
    before = validation_stats(wam, valid).as_dict()
    registered = validation_stats(res.registered, valid).as_dict() if res.registered is not None else None
    after = validation_stats(res.robot, valid).as_dict()
    print(f"\nWAM held-out 20 % ({valid.n_poses} poses): before mean {before['mean']:.3f} mm, "
          f"RMS {before['rms']:.3f} mm; after full identification ({len(res.fitted)} parameters on "
          f"{ident.n_poses} poses) mean {after['mean']:.3f} mm, RMS {after['rms']:.3f} mm")
    if registered is not None:
        print(f"  (base/tool only: mean {registered['mean']:.3f} mm, RMS {registered['rms']:.3f} mm)")
    # measured: 17.22 / 17.58 before, 2.20 / 2.46 after; the dataset's README reports 17.77 mm
    # uncalibrated and 2.92 mm after its compensation, for an arm repeating to 2 mm
    assert 15.0 < before["mean"] < 20.0
    assert after["mean"] < before["mean"] and after["rms"] < before["rms"]
    assert after["mean"] < 3.0
