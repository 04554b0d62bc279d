"""Tests for robocal.library: the built-in robot files hold the published numbers.

Expected values are typed in from the sources (seed 000 Table 1, seed 002 Table I, the UR
DH tables), and the zero poses are worked out by hand from the frames, not from the code.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from robocal.io.robot_file import robot_to_dict
from robocal.kinematics import forward_kinematics
from robocal.library import builtin_robot_names, load_robot
from robocal.robot import Convention, seed002_compensable

D2R = np.pi / 180.0
BUILTINS = ("puma560_dh", "puma560_mcpc", "rs010n", "ur10", "ur5", "wam")


def dh_column(robot, key: str) -> list[float]:
    scale = D2R if key in ("theta_off", "alpha") else 1.0
    return [robot.value(f"{key}[{i}]") / scale for i in range(1, robot.n_joints + 1)]


def test_builtin_names() -> None:
    assert builtin_robot_names() == BUILTINS


@pytest.mark.parametrize("name", BUILTINS)
def test_every_builtin_loads_and_says_where_it_comes_from(name: str) -> None:
    robot = load_robot(name)
    assert robot.n_joints == (7 if name == "wam" else 6)
    assert len(robot.meta["source"]) > 40 and robot.meta["controller_note"]
    assert (robot.joint_limits[:, 0] < 0).all() and (robot.joint_limits[:, 1] > 0).all()
    assert load_robot(name.upper()).params.tolist() == robot.params.tolist()     # case-insensitive


def test_puma560_mcpc_is_seed000_table1() -> None:
    robot = load_robot("puma560_mcpc")
    assert robot.convention is Convention.MCPC
    expected = {"x": [-100, 0, 431.8, -20.32, 0, 0, 0], "alpha": [90, -90, 0, 90, -90, 90, 0],
                "y": [-1000, -700, 0, 149.09, -433.07, 0, 0], "beta": [180, 0, 0, 0, 0, 0, 0]}
    for key, values in expected.items():
        scale = D2R if key in ("alpha", "beta") else 1.0
        np.testing.assert_allclose([robot.value(f"{key}[{i}]") / scale for i in range(7)], values, atol=1e-12)
    assert robot.value("z[6]") == 56.25 and robot.value("gamma[6]") == 0.0
    assert all(robot.value(nm) == 0.0 for nm in robot.param_names if nm.startswith(("base.", "tool.")))
    assert robot.compensable == ()
    np.testing.assert_allclose(robot.joint_limits[1] / D2R, [-45, 225])


def test_puma560_dh_geometry_and_zero_pose() -> None:
    robot = load_robot("puma560_dh")
    assert robot.convention is Convention.DH
    assert dh_column(robot, "alpha") == pytest.approx([90, 0, -90, 90, -90, 0])
    assert dh_column(robot, "a") == [0, 431.8, 20.32, 0, 0, 0]
    assert dh_column(robot, "d") == [0, 0, 149.09, 433.07, 0, 56.25]
    assert dh_column(robot, "theta_off") == [0] * 6
    # q = 0: upper arm along x, shoulder offset d3 along z1 = −y, forearm d4 + d6 up along z.
    T = forward_kinematics(robot, np.zeros(6))
    np.testing.assert_allclose(T[:3, 3], [431.8 + 20.32, -149.09, 433.07 + 56.25], atol=1e-9)
    np.testing.assert_allclose(T[:3, 2], [0, 0, 1], atol=1e-12)


def test_rs010n_is_seed002_table1_as_mdh() -> None:
    robot = load_robot("rs010n")
    assert robot.convention is Convention.MDH and robot.beta_joints == (2,)
    assert robot.value("beta[2]") == 0.0
    assert dh_column(robot, "theta_off") == pytest.approx([0, -90, 0, 0, 90, 0])
    assert dh_column(robot, "alpha") == pytest.approx([-90, 0, -90, 90, -90, 0])
    assert dh_column(robot, "a") == [100, 650, 0, 0, 0, 0]
    assert dh_column(robot, "d") == [0, 0, 0, 700, 0, 0]
    assert robot.compensable == seed002_compensable(6)
    np.testing.assert_allclose(robot.joint_limits / D2R,
                               [[-180, 180], [-105, 145], [-163, 150], [-270, 270], [-145, 145], [-360, 360]])
    # q = 0: a1 = 100 out, upper arm a2 = 650 straight up, forearm d4 = 700 forward along x.
    np.testing.assert_allclose(forward_kinematics(robot, np.zeros(6))[:3, 3], [800.0, 0.0, 650.0], atol=1e-9)


@pytest.mark.parametrize("name, d, a", [
    ("ur5", [89.159, 0, 0, 109.15, 94.65, 82.3], [0, -425, -392.25, 0, 0, 0]),
    ("ur10", [127.3, 0, 0, 163.941, 115.7, 92.2], [0, -612, -572.3, 0, 0, 0]),
])
def test_ur_tables_and_zero_pose(name: str, d: list[float], a: list[float]) -> None:
    robot = load_robot(name)
    assert robot.convention is Convention.MDH and robot.beta_joints == (2, 3)
    assert dh_column(robot, "d") == d and dh_column(robot, "a") == a
    assert dh_column(robot, "alpha") == pytest.approx([90, 0, 0, 90, -90, 0])
    assert robot.compensable == tuple(f"{p}[{i}]" for p in ("theta_off", "d", "a", "alpha") for i in range(1, 7))
    assert "calibration.conf" in robot.meta["controller_note"]
    np.testing.assert_allclose(robot.joint_limits / D2R, [[-360, 360]] * 6)
    # UR zero pose: arm stretched along −x, TCP at (a2 + a3, −(d4 + d6), d1 − d5).
    T = forward_kinematics(robot, np.zeros(6))
    np.testing.assert_allclose(T[:3, 3], [a[1] + a[2], -(d[3] + d[5]), d[0] - d[4]], atol=1e-9)


def test_load_robot_from_a_path(tmp_path: Path) -> None:
    path = tmp_path / "my_arm.json"
    robot = load_robot("ur5").replace(name="my arm")
    path.write_text(json.dumps(robot_to_dict(robot, length_unit="m")))
    loaded = load_robot(path)
    assert loaded.name == "my arm"
    np.testing.assert_allclose(loaded.params, robot.params, atol=1e-12)
    assert load_robot(str(path)).name == "my arm"


def test_unknown_robot_lists_the_builtins() -> None:
    with pytest.raises(ValueError, match=r"unknown robot 'kr16': not a built-in \(puma560_dh, puma560_mcpc, "
                                         r"rs010n, ur10, ur5, wam\) and no such file"):
        load_robot("kr16")
