"""Tests for robocal.io.robot_file: round trips with units, pasted tables, every error path."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest

from robocal.io.robot_file import (
    read_robot_file,
    robot_from_dh_table,
    robot_from_dict,
    robot_to_dict,
    write_robot_file,
)
from robocal.kinematics import forward_kinematics
from robocal.library import builtin_robot_names, load_robot
from robocal.models.convert import to_dh, to_mcpc
from robocal.robot import Convention, Joint, JointType, Robot

D2R = np.pi / 180.0


def assert_same_robot(a: Robot, b: Robot, atol: float = 1e-12) -> None:
    assert b.name == a.name
    assert b.convention is a.convention
    assert b.param_names == a.param_names
    np.testing.assert_allclose(b.params, a.params, rtol=0, atol=atol)
    assert [j.type for j in b.joints] == [j.type for j in a.joints]
    np.testing.assert_allclose(b.joint_limits, a.joint_limits, rtol=0, atol=atol)
    assert b.compensable == a.compensable
    assert b.beta_joints == a.beta_joints
    assert dict(b.meta) == dict(a.meta)


def mixed_robot() -> Robot:
    """Every kind of value: a prismatic joint, β, non-zero base and tool, extra meta."""
    joints = [Joint(lower=-2.0, upper=2.5), Joint(lower=-1.0, upper=1.0),
              Joint(JointType.PRISMATIC, lower=-50.0, upper=400.0)]
    links = [dict(theta=0.1, d=300.0, a=20.0, alpha=np.pi / 2), dict(theta=-0.2, d=0.0, a=500.0, alpha=0.0, beta=0.003),
             dict(theta=0.7, d=12.5, a=-3.0, alpha=-np.pi / 2)]
    return Robot.from_table("mixed", "mdh", joints, links, beta_joints=[2],
                            base=dict(x=1200.0, y=-30.0, z=5.0, rx=0.01, ry=-0.02, rz=3.0),
                            tool=dict(z=150.0, rx=np.pi, ry=0.1), compensable=["theta_off[1]", "d_off[3]", "beta[2]"],
                            meta={"source": "test", "controller_note": "none", "serial": 42, "tags": ["a", "b"]})


# --- round trips ---------------------------------------------------------------------------------
@pytest.mark.parametrize("units", [("mm", "deg"), ("m", "rad"), ("in", "mrad"), ("cm", "deg")])
@pytest.mark.parametrize("name", [*builtin_robot_names(), "mixed"])
def test_round_trip_through_json_text(name: str, units: tuple[str, str]) -> None:
    robot = mixed_robot() if name == "mixed" else load_robot(name)
    d = robot_to_dict(robot, length_unit=units[0], angle_unit=units[1])
    assert d["units"] == {"length": units[0], "angle": units[1]}
    assert_same_robot(robot, robot_from_dict(json.loads(json.dumps(d))))


@pytest.mark.parametrize("convert", [to_dh, to_mcpc])
def test_round_trip_of_converted_robots(convert) -> None:
    robot = convert(load_robot("rs010n"))
    assert_same_robot(robot, robot_from_dict(json.loads(json.dumps(robot_to_dict(robot)))))


def test_write_and_read_file(tmp_path: Path) -> None:
    robot = mixed_robot()
    path = tmp_path / "robot.json"
    write_robot_file(robot, path, length_unit="m")
    assert json.loads(path.read_text())["units"]["length"] == "m"
    assert_same_robot(robot, read_robot_file(path))


def test_file_values_are_in_the_declared_units() -> None:
    d = robot_to_dict(mixed_robot(), length_unit="m", angle_unit="deg")
    assert d["links"][0] == pytest.approx({"theta": 0.1 / D2R, "d": 0.3, "a": 0.02, "alpha": 90.0})
    assert d["links"][1]["beta"] == pytest.approx(0.003 / D2R)
    assert d["joints"][0]["limits"] == pytest.approx([-2.0 / D2R, 2.5 / D2R])   # revolute: angle unit
    assert d["joints"][2] == {"type": "prismatic", "limits": pytest.approx([-0.05, 0.4])}  # prismatic: length
    assert d["base"] == pytest.approx({"x": 1.2, "y": -0.03, "z": 0.005, "rx": 0.01 / D2R,
                                       "ry": -0.02 / D2R, "rz": 3.0 / D2R})
    assert d["beta_joints"] == [2]
    assert d["source"] == "test" and d["controller_note"] == "none"
    assert d["meta"] == {"serial": 42, "tags": ["a", "b"]}


MM_DEG = {
    "format": "robocal-robot", "version": 1, "name": "two-link", "convention": "dh",
    "units": {"length": "mm", "angle": "deg"},
    "joints": [{"type": "revolute", "limits": [-170, 170]}, {"type": "prismatic", "limits": [0, 250]}],
    "links": [{"theta": 10, "d": 400, "a": 250, "alpha": 90}, {"theta": 0, "d": 30, "a": 0, "alpha": 0}],
    "base": {"z": 800, "rz": 45}, "tool": {"z": 120},
}
M_RAD = {
    **MM_DEG,
    "units": {"length": "m", "angle": "rad"},
    "joints": [{"type": "revolute", "limits": [-170 * D2R, 170 * D2R]}, {"type": "prismatic", "limits": [0, 0.25]}],
    "links": [{"theta": 10 * D2R, "d": 0.4, "a": 0.25, "alpha": np.pi / 2},
              {"theta": 0, "d": 0.03, "a": 0, "alpha": 0}],
    "base": {"z": 0.8, "rz": np.pi / 4}, "tool": {"z": 0.12},
}


def test_mm_and_m_files_give_the_same_robot() -> None:
    a, b = robot_from_dict(MM_DEG), robot_from_dict(M_RAD)
    assert_same_robot(a, b, atol=1e-12)
    assert a.value("base.z") == 800.0 and a.value("theta_off[1]") == pytest.approx(10 * D2R, abs=1e-15)
    assert a.joint_limits[1].tolist() == [0.0, 250.0]
    q = np.array([[0.3, 100.0], [-1.0, 5.0]])
    np.testing.assert_allclose(forward_kinematics(a, q), forward_kinematics(b, q), atol=1e-9)


def test_defaults_missing_frames_and_compensable() -> None:
    robot = robot_from_dict({k: v for k, v in MM_DEG.items() if k not in ("base", "tool")})
    assert robot.value("base.z") == 0.0 and robot.value("tool.z") == 0.0
    assert robot.compensable == ()                                  # 2 joints: no seed-002 default
    six = robot_to_dict(load_robot("rs010n"))
    del six["compensable"]
    assert robot_from_dict(six).compensable == load_robot("rs010n").compensable


# --- errors ----------------------------------------------------------------------------------------
def _broken(path: tuple, value, base: dict | None = None) -> dict:
    d = copy.deepcopy(base or robot_to_dict(load_robot("rs010n")))
    target = d
    for key in path[:-1]:
        target = target[key]
    if value is KeyError:
        del target[path[-1]]
    else:
        target[path[-1]] = value
    return d


@pytest.mark.parametrize("path, value, match", [
    (("format",), "urdf", r"format: expected 'robocal-robot', got 'urdf'"),
    (("version",), 2, r"version: expected 1, got 2"),
    (("name",), 7, r"name: expected a string, got 7"),
    (("convention",), "poe", r"convention: expected one of \['dh', 'mdh', 'mcpc', 'urdf'\], got 'poe'"),
    (("units",), KeyError, r"units: missing"),
    (("units", "length"), "furlong", r"units.length: unknown length unit 'furlong'"),
    (("units", "angle"), "grad", r"units.angle: unknown angle unit 'grad'"),
    (("units", "time"), "s", r"units: unknown key\(s\) \['time'\]"),
    (("joints",), [], r"joints: expected at least one joint"),
    (("joints",), "6R", r"joints: expected a list, got '6R'"),
    (("joints", 1, "type"), "spherical", r"joints\[1\].type: expected 'revolute' or 'prismatic', got 'spherical'"),
    (("joints", 2, "limits"), KeyError, r"joints\[2\].limits: missing"),
    (("joints", 2, "limits"), [1], r"joints\[2\].limits: expected \[lower, upper\], got \[1\]"),
    (("joints", 2, "limits", 0), "low", r"joints\[2\].limits\[0\]: expected a number, got 'low'"),
    (("joints", 0, "limits"), [10, -10], r"joints\[0\].limits: joint limits must be finite with lower < upper"),
    (("beta_joints",), [7], r"beta_joints\[0\]: expected a joint number in 1..6, got 7"),
    (("beta_joints",), [2.0], r"beta_joints\[0\]: expected a joint number in 1..6, got 2.0"),
    (("links",), [{}] * 5, r"links: expected 6 rows \(one per joint\) for a 6-joint mdh robot, got 5"),
    (("links", 3, "alpha"), "x", r"links\[3\].alpha: expected a number, got 'x'"),
    (("links", 3, "alpha"), True, r"links\[3\].alpha: expected a number, got True"),
    (("links", 3, "alpha"), float("nan"), r"links\[3\].alpha: expected a number, got nan"),
    (("links", 0, "beta"), 0.0, r"links\[0\].beta: joint 1 carries no beta"),
    (("links", 4, "r"), 1.0, r"links\[4\]: unknown key\(s\) \['r'\]"),
    (("links", 4), [0, 0, 0, 0], r"links\[4\]: expected an object"),
    (("base", "w"), 1.0, r"base: unknown key\(s\) \['w'\]"),
    (("tool", "z"), "100", r"tool.z: expected a number, got '100'"),
    (("compensable",), ["theta_off[1]", "gamma[6]"], r"compensable: unknown parameter\(s\) \['gamma\[6\]'\]"),
    (("compensable",), [3], r"compensable\[0\]: expected a string, got 3"),
    (("meta",), [1], r"meta: expected an object"),
    (("source",), 12, r"source: expected a string, got 12"),
    (("colour",), "orange", r"robot file: unknown key\(s\) \['colour'\]"),
])
def test_bad_files_name_the_field(path: tuple, value, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        robot_from_dict(_broken(path, value))


def test_bad_files_other_conventions() -> None:
    with pytest.raises(ValueError, match=r"beta_joints: only an mdh robot has beta joints, got \[2\] for dh"):
        robot_from_dict({**MM_DEG, "beta_joints": [2]})
    mcpc = robot_to_dict(load_robot("puma560_mcpc"))
    with pytest.raises(ValueError, match=r"links: expected 7 rows \(one per joint plus the tool link\) "
                                         r"for a 6-joint mcpc robot, got 6"):
        robot_from_dict({**mcpc, "links": mcpc["links"][:6]})
    with pytest.raises(ValueError, match=r"links\[2\]: unknown key\(s\) \['z'\]"):
        robot_from_dict(_broken(("links", 2, "z"), 5.0, mcpc))
    with pytest.raises(ValueError, match=r"robot file: expected an object"):
        robot_from_dict([1, 2])


def test_read_errors_name_the_file(tmp_path: Path) -> None:
    bad_json = tmp_path / "bad.json"
    bad_json.write_text("{not json")
    with pytest.raises(ValueError, match=r"bad.json: not valid JSON"):
        read_robot_file(bad_json)
    bad_field = tmp_path / "field.json"
    bad_field.write_text(json.dumps(_broken(("links", 3, "alpha"), "x")))
    with pytest.raises(ValueError, match=r"field.json: links\[3\].alpha: expected a number, got 'x'"):
        read_robot_file(bad_field)


def test_write_refuses_meta_that_is_not_json() -> None:
    robot = mixed_robot().replace(meta={"callback": object()})
    with pytest.raises(ValueError, match=r"meta: cannot store a object in a robot file"):
        robot_to_dict(robot)
    with pytest.raises(ValueError, match=r"units.length: unknown length unit 'yd'"):
        robot_to_dict(mixed_robot(), length_unit="yd")


# --- pasted DH tables -----------------------------------------------------------------------------
TABLE_I = """Number  θi/°  αi/°  ai/mm  di/mm
(1#)  0    −90   100   0
(2#)  −90  0     650   0
(3#)  0    −90   0     0
(4#)  0    90    0     700
(5#)  90   −90   0     0
(6#)  0    0     0     0
"""


def test_pasted_seed002_table_gives_the_rs010n() -> None:
    """Seed 002 Table I as printed (column order θ, α, a, d; unicode minus; joint labels)."""
    robot = robot_from_dh_table(TABLE_I, convention="mdh", name="Kawasaki RS010N (MDH, seed 002 Table I)")
    library = load_robot("rs010n")
    assert robot.beta_joints == (2,)                                # axes 2 ∥ 3 found from α2 = 0
    np.testing.assert_allclose(robot.params, library.params, atol=1e-12)
    assert robot.compensable == library.compensable


def test_table_rows_as_sequences_mappings_and_metres() -> None:
    rows = [[0, 0.4, 0.25, 90], [10, 0.03, 0, 0]]
    joints = [Joint(lower=-3.0, upper=3.0), Joint(lower=-1.0, upper=1.0)]
    a = robot_from_dh_table(rows, units={"length": "m", "angle": "deg"}, joints=joints, source="sheet")
    b = robot_from_dh_table([dict(theta=0, d=400, a=250, alpha=90), dict(theta=10, d=30)], joints=joints,
                            source="sheet")
    np.testing.assert_allclose(a.params, b.params, atol=1e-12)
    assert a.meta["source"] == "sheet" and a.joint_limits.tolist() == [[-3.0, 3.0], [-1.0, 1.0]]
    c = robot_from_dh_table("0 400 250 90\n10 30 0 0", base={"z": 100, "rz": 90})
    assert c.value("base.z") == 100.0 and c.value("base.rz") == pytest.approx(np.pi / 2)
    np.testing.assert_allclose(c.params[c.indices(b.param_names[6:-6])], b.params[6:-6], atol=1e-12)
    d = robot_from_dh_table("theta, d, a, alpha, beta\n0, 0, 300, 0, 0.5\n0, 0, 200, 0, -\n", convention="mdh")
    assert d.beta_joints == (1,) and d.value("beta[1]") == pytest.approx(0.5 * D2R)
    assert d.convention is Convention.MDH


@pytest.mark.parametrize("rows, kwargs, match", [
    ("0 0 100 x", {}, r"rows\[0\].alpha: expected a number, got 'x'"),
    ("0 0 100", {}, r"rows\[0\]: expected 4 columns"),
    ("", {}, r"rows: the table is empty"),
    ("joint name\n1 2", {}, r"names none of theta, d, a, alpha, beta"),
    ([[0, 0, 100]], {}, r"rows\[0\]: expected 4 values"),
    ([{"theta": 0, "r": 1}], {}, r"rows\[0\]: unknown key\(s\) \['r'\]"),
    ([], {}, r"rows: expected at least one row"),
    ([[0, 0, 100, 90]], {"convention": "mcpc"}, r"convention: expected 'dh' or 'mdh'"),
    ([[0, 0, 100, 90]], {"joints": [Joint(), Joint()]}, r"joints: expected 1 joints"),
    ([[0, 0, 100, 90]], {"units": {"length": "mm", "angle": "turns"}}, r"units.angle: unknown angle unit"),
    ([dict(theta=0, alpha=90, beta=1.0), {}], {"convention": "mdh"}, r"rows\[0\].beta: joint 1 carries no beta"),
    ([dict(theta=0, beta=1.0)], {}, r"rows\[0\].beta: joint 1 carries no beta"),
    ([[0, 0, 100, 90]], {"compensable": ["d[9]"]}, r"compensable: unknown parameter\(s\) \['d\[9\]'\]"),
])
def test_bad_tables_name_the_cell(rows, kwargs, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        robot_from_dh_table(rows, **kwargs)
