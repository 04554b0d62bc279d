"""URDF in and out (robocal.io.urdf, robocal.models.urdf), checked against an independent library.

The truth is not robocal's: two real third-party URDFs (the KUKA iiwa and the Franka Panda of
the `pybullet` wheel, copied to tests/data/urdf with their licences) and a hand-written one with
arbitrary axes, and their forward kinematics from `yourdfpy` (its own parser, trimesh's
transformations). Tolerances: positions 1e-9 mm on arms of ≈ 1300 mm (rounding is ≈ 1e-13 mm,
the two libraries compose the same matrices in other orders), rotations 1e-12.

* import: FK at 1000 random joint vectors equals yourdfpy's FK of the same file;
* the analytic identification and joint Jacobians of URDF robots against central differences
  (the helpers and step sizes argued in test_chain.py);
* round trips: URDF → robot → URDF (no change) is the same text and the same XML tree, unknown
  tags, attributes and comments included; robot file ↔ robot exact;
* a virtual calibration of the iiwa, written back into its own URDF: yourdfpy's FK of the
  written file equals the calibrated model to 1e-9 mm, and nothing but joint origins changed;
* a fresh URDF of DH / MDH / MCPC robots (`urdf_from_robot`) has the robot's FK;
* every class of bad URDF raises ValueError naming the joint or link.
"""

from __future__ import annotations

import io
import json
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import yourdfpy

from robocal.identify import identify
from robocal.io.robot_file import read_robot_file, robot_from_dict, robot_to_dict, write_robot_file
from robocal.io.urdf import calibrated_urdf, read_urdf, robot_from_urdf, urdf_from_robot, write_urdf
from robocal.kinematics import forward_kinematics, link_frames
from robocal.library import load_robot
from robocal.measure.virtual import Instrument, measure, perturb, sample_joints
from robocal.models.urdf import UrdfJoint, rpy_from_matrix, rpy_matrix
from robocal.robot import Convention, Joint, Robot
from tests.robocal.test_chain import RTOL, identification_mismatch, joint_mismatch

DATA = Path(__file__).resolve().parents[1] / "data" / "urdf"
IIWA = DATA / "kuka_iiwa.urdf"
PANDA = DATA / "franka_panda.urdf"
POS_TOL_MM = 1e-9
ROT_TOL = 1e-12

# Arbitrary axes (not normalised in the file, negative, oblique), a prismatic joint along an
# oblique axis, a continuous joint, fixed joints with and without an axis, a joint with no
# <origin>, origins with only one attribute, a pitch of exactly 90°, and things robocal does not
# know: a namespaced attribute, <transmission>, <gazebo>, <safety_controller>, comments.
SYNTHETIC = """<?xml version="1.0"?>
<!-- a test arm -->
<robot name="oblique" xmlns:acme="http://example.com/acme" acme:serial="A-17">
  <link name="root"><acme:paint colour="blue"/></link>
  <joint name="mount" type="fixed">
    <parent link="root"/><child link="base_link"/>
    <origin xyz="0.1 -0.2 0.05" rpy="0.3 -0.2 1.1"/>
  </joint>
  <link name="base_link"/>
  <joint name="j1" type="revolute" acme:gear="100">
    <parent link="base_link"/><child link="l1"/>
    <origin xyz="0 0 0.3"/>
    <axis xyz="0.3 -0.5 0.8"/>
    <limit lower="-2.5" upper="2.5" effort="10" velocity="1"/>
    <safety_controller k_velocity="1"/>
  </joint>
  <link name="l1"><inertial><mass value="3"/></inertial></link>
  <joint name="j2" type="continuous">
    <parent link="l1"/><child link="l2"/>
    <origin rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 -1"/>
  </joint>
  <link name="l2"/>
  <!-- the slide -->
  <joint name="j3" type="prismatic">
    <parent link="l2"/><child link="l3"/>
    <origin xyz="0.4 0.02 -0.01" rpy="0 1.5707963267948966 0.4"/>
    <axis xyz="0.6 0 -0.8"/>
    <limit lower="-0.1" upper="0.25" effort="100" velocity="0.5"/>
  </joint>
  <link name="l3"/>
  <joint name="elbow_fixed" type="fixed">
    <parent link="l3"/><child link="l3b"/>
    <origin xyz="0 0.05 0" rpy="0 0 0.7"/>
    <axis xyz="0 0 0"/>
  </joint>
  <link name="l3b"/>
  <joint name="j4" type="revolute">
    <parent link="l3b"/><child link="l4"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1" upper="1.5" effort="1" velocity="1"/>
  </joint>
  <link name="l4"/>
  <joint name="j5" type="revolute">
    <parent link="l4"/><child link="l5"/>
    <origin xyz="0.08 0 0.02" rpy="-0.4 0.3 0.2"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/>
  </joint>
  <link name="l5"/>
  <joint name="j6" type="revolute">
    <parent link="l5"/><child link="flange"/>
    <origin xyz="0 0 0.1"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/>
  </joint>
  <link name="flange"/>
  <transmission name="t1"><type>transmission_interface/SimpleTransmission</type>
    <joint name="j1"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>
  </transmission>
  <gazebo reference="l1"><material>Gazebo/Blue</material></gazebo>
</robot>
"""


# ------------------------------------------------------------------------------ helpers

def _load(source: Path | str | bytes) -> yourdfpy.URDF:
    if isinstance(source, Path):
        source = source.read_bytes()
    data = source.encode() if isinstance(source, str) else source
    return yourdfpy.URDF.load(io.BytesIO(data), load_meshes=False, load_collision_meshes=False,
                              build_collision_scene_graph=False)


def reference_fk(source: Path | str | bytes, robot: Robot, q: np.ndarray, tcp: str, root: str,
                 fresh: bool = False) -> np.ndarray:
    """yourdfpy's T_root_tcp (mm) at robocal joint vectors q (rad, mm), one pose at a time.

    The file's joints are the robot's URDF joints, or `joint1` … `jointN` for a `fresh` URDF."""
    urdf = _load(source)
    names = ([f"joint{j + 1}" for j in range(robot.n_joints)] if fresh else
             [uj.name for uj in robot.urdf_joints if uj.type.is_movable])
    to_si = np.array([1.0 if u == "rad" else 1e-3 for u in robot.joint_units])
    out = []
    for qi in q:
        urdf.update_cfg(dict(zip(names, qi * to_si, strict=True)))
        out.append(np.array(urdf.get_transform(tcp, root)))
    T = np.array(out)
    T[:, :3, 3] *= 1000.0
    return T


def random_q(robot: Robot, n: int, seed: int) -> np.ndarray:
    lim = robot.joint_limits
    return np.random.default_rng(seed).uniform(lim[:, 0], lim[:, 1], (n, robot.n_joints))


def assert_same_pose(T: np.ndarray, T_ref: np.ndarray, pos_tol: float = POS_TOL_MM, rot_tol: float = ROT_TOL) -> None:
    np.testing.assert_allclose(T[..., :3, 3], T_ref[..., :3, 3], rtol=0, atol=pos_tol)
    np.testing.assert_allclose(T[..., :3, :3], T_ref[..., :3, :3], rtol=0, atol=rot_tol)


def tree(source: str | bytes) -> ET.Element:
    """The XML tree with comments and processing instructions kept."""
    parser = ET.XMLParser(target=ET.TreeBuilder(insert_comments=True, insert_pis=True))
    parser.feed(source)
    return parser.close()


def differences(a: ET.Element, b: ET.Element, path: str = "") -> list[tuple[str, str]]:
    """Every difference between two trees — tag, attribute dict, text, tail, child order —
    as (path, what); the path names joints and links by name."""
    label = f"{path}/{a.tag if isinstance(a.tag, str) else 'comment'}"
    if a.get("name"):
        label += f"[{a.get('name')}]"
    out = []
    if a.tag != b.tag:
        return [(label, f"tag {a.tag} != {b.tag}")]
    if a.attrib != b.attrib:
        keys = sorted(k for k in set(a.attrib) | set(b.attrib) if a.get(k) != b.get(k))
        out += [(label, f"@{k}") for k in keys]
    if (a.text or "").strip() != (b.text or "").strip() or (a.tail or "").strip() != (b.tail or "").strip():
        out.append((label, "text"))
    if [c.tag for c in a] != [c.tag for c in b]:
        return out + [(label, "children")]
    for ca, cb in zip(a, b, strict=True):
        out += differences(ca, cb, label)
    return out


def origin_names(robot: Robot) -> list[str]:
    return [nm for nm in robot.param_names if nm.startswith("origin[")]


@pytest.fixture(scope="module")
def iiwa() -> Robot:
    return read_urdf(IIWA).robot


# ------------------------------------------------------------------------------ import

@pytest.mark.parametrize("source, tcp, n_joints", [
    (IIWA, None, 7), (PANDA, None, 7), (PANDA, "panda_grasptarget", 7), (PANDA, "panda_leftfinger", 8),
    (SYNTHETIC, None, 6), (SYNTHETIC, "l3", 3)])
def test_forward_kinematics_matches_yourdfpy(source, tcp, n_joints: int) -> None:
    text = source.read_bytes() if isinstance(source, Path) else source
    imported = robot_from_urdf(text, tcp_link=tcp)
    robot = imported.robot
    assert robot.convention is Convention.URDF and robot.n_joints == n_joints
    q = random_q(robot, 1000, seed=n_joints)
    T = forward_kinematics(robot, q)
    assert_same_pose(T, reference_fk(text, robot, q, imported.tcp_link, imported.root_link))
    # the link frames are the URDF's link frames
    frames = link_frames(robot, q[:20])
    for k, uj in enumerate(robot.urdf_joints):
        ref = reference_fk(text, robot, q[:20], uj.child, imported.root_link)
        assert_same_pose(frames[:, robot.frame_names.index(f"link[{uj.child}]")], ref)
        assert robot.frame_names[k + 1] == f"link[{uj.child}]"


def test_iiwa_parameters_and_defaults(iiwa: Robot) -> None:
    imported = read_urdf(IIWA)
    assert (imported.root_link, imported.tcp_link, imported.left_out, imported.warnings) == (
        "lbr_iiwa_link_0", "lbr_iiwa_link_7", (), ())
    assert iiwa.name == "lbr_iiwa" and iiwa.n_params == 6 + 7 * 6 + 6
    assert iiwa.param_names[6:12] == tuple(f"origin[lbr_iiwa_joint_1].{c}"
                                           for c in ("x", "y", "z", "yaw", "pitch", "roll"))
    assert iiwa.param_units[6:12] == ("mm",) * 3 + ("rad",) * 3
    assert iiwa.value("origin[lbr_iiwa_joint_2].z") == 202.5          # 0.2025 m
    assert iiwa.value("origin[lbr_iiwa_joint_2].roll") == 1.57079632679
    assert iiwa.value("origin[lbr_iiwa_joint_2].yaw") == 3.14159265359
    assert iiwa.compensable == ()
    np.testing.assert_array_equal(iiwa.joint_limits[0], [-2.96705972839, 2.96705972839])
    assert all(v == 0.0 for nm, v in iiwa.as_dict().items() if nm.startswith(("base.", "tool.")))


def test_branches_are_left_out_with_a_warning() -> None:
    imported = read_urdf(PANDA)
    assert imported.tcp_link == "panda_hand"      # the last link before the tree branches
    assert imported.left_out == ("panda_leftfinger", "panda_rightfinger", "panda_grasptarget")
    assert any("left out 3 link(s)" in w and "panda_leftfinger" in w for w in imported.warnings)
    assert [uj.name for uj in imported.robot.urdf_joints][-2:] == ["panda_joint8", "panda_hand_joint"]
    tip = read_urdf(PANDA, tcp_link="panda_grasptarget")
    assert tip.left_out == ("panda_leftfinger", "panda_rightfinger")
    assert tip.robot.meta["urdf_left_out"] == ["panda_leftfinger", "panda_rightfinger"]


def test_arbitrary_axes_continuous_joints_and_normalised_axes() -> None:
    imported = robot_from_urdf(SYNTHETIC)
    robot = imported.robot
    by_name = {uj.name: uj for uj in robot.urdf_joints}
    np.testing.assert_allclose(by_name["j1"].axis, np.array([0.3, -0.5, 0.8]) / np.sqrt(0.98), rtol=0, atol=1e-15)
    assert by_name["j2"].axis == (0.0, 0.0, -1.0)
    assert [j.type.value for j in robot.joints] == ["revolute", "revolute", "prismatic", "revolute", "revolute",
                                                    "revolute"]
    np.testing.assert_array_equal(robot.joint_limits[1], [-2 * np.pi, 2 * np.pi])     # continuous: ±2π
    np.testing.assert_array_equal(robot.joint_limits[2], [-100.0, 250.0])              # prismatic: mm
    assert "joint 'j2' is continuous: limits set to ±2π (±360°)" in imported.warnings
    assert any("joint 'j1': axis [0.3, -0.5, 0.8] normalised" in w for w in imported.warnings)
    # an axis along +x, +y or +z is one motion; the others are three (constant, joint, constant) + 2
    n_motions = {"mount": 6, "j1": 11, "j2": 11, "j3": 11, "elbow_fixed": 6, "j4": 7, "j5": 11, "j6": 7}
    assert robot.chain.n_motions == 12 + sum(n_motions.values())


@pytest.mark.parametrize("case", ["iiwa", "panda", "synthetic", "mdh"])
def test_jacobians_match_central_differences(case: str) -> None:
    """Analytic d(pose)/d(parameters) and d(pose)/dq of URDF robots vs central differences,
    with random base and tool frames and origins moved off their round nominal values."""
    source = {"iiwa": IIWA.read_bytes(), "panda": PANDA.read_bytes(), "synthetic": SYNTHETIC,
              "mdh": IIWA.read_bytes()}[case]
    robot = robot_from_urdf(source, tcp_link="panda_grasptarget" if case == "panda" else None,
                            as_mdh=case == "mdh").robot
    rng = np.random.default_rng(7)
    robot = perturb(robot, (2.0, 0.02), rng).with_frames(
        base=dict(zip(("x", "y", "z", "rx", "ry", "rz"), np.r_[rng.uniform(-900, 900, 3), rng.uniform(-3, 3, 3)],
                      strict=True)),
        tool=dict(zip(("x", "y", "z", "rx", "ry", "rz"), np.r_[rng.uniform(-150, 150, 3), rng.uniform(-3, 3, 3)],
                      strict=True)))
    for batch in [(7,), (2, 3)]:
        q = random_q(robot, int(np.prod(batch)), seed=len(batch)).reshape(batch + (robot.n_joints,))
        assert identification_mismatch(robot, q) < RTOL
        assert joint_mismatch(robot, q) < RTOL


def test_mdh_option_keeps_the_kinematics(iiwa: Robot) -> None:
    imported = read_urdf(IIWA, as_mdh=True)
    mdh = imported.robot
    assert mdh.convention is Convention.MDH and mdh.n_params == 6 + 7 * 4 + 6
    assert any("converted to MDH" in w for w in imported.warnings)
    q = random_q(iiwa, 200, seed=3)
    assert_same_pose(forward_kinematics(mdh, q), forward_kinematics(iiwa, q))


def test_rpy_helpers_invert_each_other() -> None:
    rng = np.random.default_rng(0)
    for roll, pitch, yaw in [*rng.uniform(-3, 3, (20, 3)), (0.3, np.pi / 2, 0.0), (-1.0, -np.pi / 2, 0.0)]:
        R = rpy_matrix(roll, pitch, yaw)
        np.testing.assert_allclose(rpy_matrix(*rpy_from_matrix(R)), R, rtol=0, atol=1e-15)


# ------------------------------------------------------------------------------ round trips

@pytest.mark.parametrize("source", [IIWA.read_bytes(), PANDA.read_bytes(), SYNTHETIC, SYNTHETIC.encode()],
                         ids=["iiwa", "panda", "synthetic-str", "synthetic-bytes"])
def test_round_trip_urdf_robot_urdf(source: str | bytes) -> None:
    robot = robot_from_urdf(source).robot
    out = calibrated_urdf(robot, source)
    assert type(out) is type(source)
    assert out == source                                   # byte for byte: comments, layout, namespaces
    assert differences(tree(source), tree(out)) == []      # and so element for element
    again = robot_from_urdf(out).robot
    assert again.param_names == robot.param_names and again.urdf_joints == robot.urdf_joints
    q = random_q(robot, 100, seed=1)
    assert_same_pose(forward_kinematics(again, q), forward_kinematics(robot, q))


def test_unknown_tags_attributes_and_comments_survive_a_calibrated_export() -> None:
    robot = robot_from_urdf(SYNTHETIC).robot
    changed = robot.with_params({"origin[j1].x": 1.25, "origin[j1].yaw": 0.01, "origin[j4].z": -3.0,
                                 "origin[j6].roll": 0.002, "origin[mount].pitch": -0.2})
    out = calibrated_urdf(changed, SYNTHETIC)
    assert isinstance(out, str)
    diffs = differences(tree(SYNTHETIC), tree(out))
    assert sorted(diffs) == sorted([
        ("/robot[oblique]/joint[j1]/origin", "@rpy"), ("/robot[oblique]/joint[j1]/origin", "@xyz"),
        ("/robot[oblique]/joint[j4]", "children"),              # j4 had no <origin>: it gets one
        ("/robot[oblique]/joint[j6]/origin", "@rpy"),
    ])                                                          # mount.pitch did not change: −0.2 already
    for kept in ("<!-- a test arm -->", "<!-- the slide -->", 'acme:serial="A-17"', 'acme:gear="100"',
                 "<acme:paint colour=\"blue\"/>", "<gazebo reference=\"l1\">", "<safety_controller"):
        assert kept in out
    assert '<origin xyz="0.00125 0 0.3" rpy="0 0 0.01"/>' in out          # the absent rpy: 0 0 0 + change
    assert '<origin xyz="0 0 -0.003" rpy="0 0 0"/>' in out.split('name="j4"')[1].split("</joint>")[0]
    again = robot_from_urdf(out).robot
    np.testing.assert_allclose(again.params, changed.params, rtol=0, atol=1e-12)
    q = random_q(robot, 100, seed=2)
    assert_same_pose(forward_kinematics(again, q), forward_kinematics(changed, q))
    assert_same_pose(forward_kinematics(changed, q), reference_fk(out, changed, q, "flange", "root"))


@pytest.mark.parametrize("units", [("mm", "rad"), ("mm", "deg"), ("m", "deg")])
@pytest.mark.parametrize("source", [IIWA.read_bytes(), SYNTHETIC], ids=["iiwa", "synthetic"])
def test_robot_file_round_trip(source: str | bytes, units: tuple[str, str], tmp_path: Path) -> None:
    robot = robot_from_urdf(source).robot.with_frames(base=dict(x=1000.0, rz=0.5), tool=dict(z=80.0))
    d = robot_to_dict(robot, length_unit=units[0], angle_unit=units[1])
    assert d["convention"] == "urdf"
    assert set(d["links"][0]) == {"joint", "type", "parent", "child", "x", "y", "z", "roll", "pitch", "yaw"} | (
        {"axis"} if robot.urdf_joints[0].type.is_movable else set())
    back = robot_from_dict(json.loads(json.dumps(d)))
    assert back.urdf_joints == robot.urdf_joints and back.param_names == robot.param_names
    np.testing.assert_allclose(back.joint_limits, robot.joint_limits, rtol=0, atol=1e-12)
    if units == ("mm", "rad"):
        np.testing.assert_array_equal(back.params, robot.params)           # bit for bit
    np.testing.assert_allclose(back.params, robot.params, rtol=0, atol=1e-12)
    q = random_q(robot, 100, seed=4)
    assert_same_pose(forward_kinematics(back, q), forward_kinematics(robot, q))
    # a robot read back from its robot file still writes its own URDF unchanged
    assert calibrated_urdf(back, source) == source
    write_robot_file(robot, tmp_path / "r.json")
    assert read_robot_file(tmp_path / "r.json").urdf_joints == robot.urdf_joints


# ------------------------------------------------------------------------------ calibration

def test_calibrated_iiwa_is_written_into_its_own_urdf(iiwa: Robot, tmp_path: Path) -> None:
    """Perturbed joint origins, a simulated pose campaign, identification of the origin
    parameters (identifiability fixes the redundant ones), export into the source URDF."""
    source = IIWA.read_bytes()
    true = perturb(iiwa, (0.5, 0.5e-3), rng=1, names=origin_names(iiwa))
    data = measure(true, sample_joints(iiwa, 60, rng=2), Instrument("pose", "gaussian", 0.01, 1e-5), rng=3)
    result = identify(iiwa, data, parameters="full")
    assert result.converged
    # 4 per revolute joint + 6 (frame placement): the minimal set for pose measurements
    assert len(result.fitted) == 4 * 7 + 6
    q = sample_joints(iiwa, 500, rng=4)                    # validation poses, not identification ones
    before = np.linalg.norm(forward_kinematics(iiwa, q)[:, :3, 3] - forward_kinematics(true, q)[:, :3, 3], axis=1)
    after = np.linalg.norm(forward_kinematics(result.robot, q)[:, :3, 3] - forward_kinematics(true, q)[:, :3, 3],
                           axis=1)
    assert before.max() > 1.0 and after.max() < 0.05

    write_urdf(result.robot, tmp_path / "calibrated.urdf", source=source)
    exported = (tmp_path / "calibrated.urdf").read_bytes()
    assert exported == calibrated_urdf(result.robot, source)
    # yourdfpy's FK of the written file = the calibrated model from its root link to its TCP link
    # (the base frame — registration — and the tool frame are not URDF joints)
    frames = link_frames(result.robot, q)
    names = result.robot.frame_names
    T_base_flange = np.linalg.inv(frames[:, names.index("base")]) @ frames[:, names.index("flange")]
    assert_same_pose(reference_fk(exported, iiwa, q, "lbr_iiwa_link_7", "lbr_iiwa_link_0"), T_base_flange)
    # every element but the joint origins is unchanged; the fitted joints' origins did change
    diffs = differences(tree(source), tree(exported))
    assert diffs and all(path.startswith("/robot[lbr_iiwa]/joint[") and path.endswith("]/origin")
                         and what in ("@xyz", "@rpy") for path, what in diffs)
    fitted_joints = {nm.split("[")[1].split("]")[0] for nm in result.fitted if nm.startswith("origin[")}
    assert {path.split("joint[")[1].split("]")[0] for path, _ in diffs} == fitted_joints
    back = robot_from_urdf(exported).robot
    keep = result.robot.indices(origin_names(iiwa))
    np.testing.assert_allclose(back.params[keep], result.robot.params[keep], rtol=0, atol=1e-9)


def test_calibration_through_the_mdh_option_exports_a_fresh_urdf(iiwa: Robot) -> None:
    mdh = read_urdf(IIWA, as_mdh=True).robot
    true = perturb(iiwa, (0.5, 0.5e-3), rng=1, names=origin_names(iiwa))
    data = measure(true, sample_joints(iiwa, 60, rng=2), Instrument("pose", "gaussian", 0.01, 1e-5), rng=3)
    result = identify(mdh, data, parameters="full")
    q = sample_joints(iiwa, 500, rng=4)
    after = np.linalg.norm(forward_kinematics(result.robot, q)[:, :3, 3] - forward_kinematics(true, q)[:, :3, 3],
                           axis=1)
    assert result.converged and after.max() < 0.05
    text = urdf_from_robot(result.robot)
    assert_same_pose(reference_fk(text, result.robot, q, "tcp", "world", fresh=True),
                     forward_kinematics(result.robot, q),
                     pos_tol=1e-6, rot_tol=1e-9)
    with pytest.raises(ValueError, match="calibrated_urdf needs a urdf robot, got mdh"):
        calibrated_urdf(result.robot, IIWA.read_bytes())


# ------------------------------------------------------------------------------ fresh export

@pytest.mark.parametrize("name", ["ur5", "rs010n", "puma560_mcpc", "iiwa", "synthetic", "prismatic"])
def test_fresh_urdf_of_any_robot_has_its_kinematics(name: str) -> None:
    if name == "iiwa":
        robot = read_urdf(IIWA).robot
    elif name == "synthetic":
        robot = robot_from_urdf(SYNTHETIC).robot
    elif name == "prismatic":
        robot = Robot.from_table("slide", "mdh", [Joint(), Joint("prismatic", -200.0, 300.0), Joint()],
                                 [dict(d=300.0, alpha=1.2), dict(theta=0.3, a=50.0, beta=0.01), dict(a=20.0)],
                                 beta_joints=[2], compensable=())
    else:
        robot = load_robot(name)
    rng = np.random.default_rng(5)
    robot = perturb(robot, (1.0, 0.01), rng).with_frames(base=dict(x=500.0, y=-20.0, rx=0.2, rz=-1.0),
                                                         tool=dict(z=120.0, ry=0.3))
    text = urdf_from_robot(robot)
    q = random_q(robot, 300, seed=6)
    assert_same_pose(reference_fk(text, robot, q, "tcp", "world", fresh=True), forward_kinematics(robot, q))
    again = robot_from_urdf(text)
    assert again.root_link == "world" and again.tcp_link == "tcp" and again.left_out == ()
    assert_same_pose(forward_kinematics(again.robot, q), forward_kinematics(robot, q))
    np.testing.assert_allclose(again.robot.joint_limits, robot.joint_limits, rtol=0, atol=1e-12)


# ------------------------------------------------------------------------------ bad URDFs

def _arm(joints: str, links: str = '<link name="a"/><link name="b"/><link name="c"/>') -> str:
    return f'<robot name="bad">{links}{joints}</robot>'


def _j(name: str, parent: str, child: str, jtype: str = "revolute", inner: str = "") -> str:
    limit = '<limit lower="-1" upper="1"/>' if jtype in ("revolute", "prismatic") and "<limit" not in inner else ""
    return (f'<joint name="{name}" type="{jtype}"><parent link="{parent}"/><child link="{child}"/>'
            f'{inner}{limit}</joint>')


GOOD = _j("j1", "a", "b") + _j("j2", "b", "c")


# every class of bad URDF, with the import options, and what the message must say (the CLI and the
# API tests send the same files)
BAD_URDFS = [
    ("<robot name='x'><link name='a'/>", {}, r"not a URDF: the text is not well-formed XML"),
    ("just text", {}, r"not well-formed XML"),
    ("<model name='x'/>", {}, r"expected a <robot> root element, got <model>"),
    ("<robot name='x'/>", {}, r"expected at least one <link>"),
    (_arm(GOOD, '<link name="a"/><link/>'), {}, r"link #2: expected a name attribute"),
    (_arm(GOOD, '<link name="a"/><link name="b"/><link name="a"/>'), {}, r"link 'a': defined twice"),
    (_arm(_j("j1", "a", "b") + _j("j1", "b", "c")), {}, r"joint 'j1': defined twice"),
    (_arm('<joint type="fixed"><parent link="a"/><child link="b"/></joint>'), {}, r"joint #1: expected a name"),
    (_arm(_j("j1", "ghost", "b") + _j("j2", "b", "c")), {}, r"joint 'j1': parent link 'ghost' is not a <link>"),
    (_arm(_j("j1", "a", "b") + _j("j2", "b", "nowhere")), {}, r"joint 'j2': child link 'nowhere' is not a <link>"),
    (_arm('<joint name="j1" type="fixed"><child link="b"/></joint>'), {},
     r"joint 'j1': expected a <parent link=\"…\"/> element"),
    (_arm(_j("j1", "a", "b") + _j("j2", "a", "b")), {}, r"link 'b': has two parents \(joints 'j1' and 'j2'\)"),
    (_arm(_j("j1", "b", "c") + _j("j2", "c", "b")), {}, r"the joints \[.*\] form a cycle through links"),
    (_arm(_j("j1", "b", "b")), {}, r"link 'b': the joints \['j1'\] form a cycle"),
    (_arm(_j("j1", "a", "b")), {}, r"links \['a', 'c'\]: several root links, expected one"),
    (_arm(_j("j1", "a", "b", "banana") + _j("j2", "b", "c")), {}, r"joint 'j1': unsupported type 'banana'"),
    (_arm(_j("j1", "a", "b", "floating") + _j("j2", "b", "c")), {}, r"joint 'j1': floating joints cannot be"),
    (_arm(_j("j1", "a", "b") + _j("j2", "b", "c", "planar")), {}, r"joint 'j2': planar joints cannot be"),
    (_arm(_j("j1", "a", "b") + _j("j2", "b", "c", inner='<mimic joint="j1"/>')), {},
     r"joint 'j2': mimics joint 'j1'; mimic joints are not supported"),
    (_arm(_j("j1", "a", "b", inner='<axis xyz="0 0 0"/>') + _j("j2", "b", "c")), {},
     r"joint 'j1': <axis xyz> is zero, expected a unit vector"),
    (_arm(_j("j1", "a", "b", inner='<axis xyz="0 z 1"/>') + _j("j2", "b", "c")), {},
     r"joint 'j1': <axis xyz>: expected 3 finite numbers, got '0 z 1'"),
    (_arm(_j("j1", "a", "b", inner='<origin xyz="0 0 a"/>') + _j("j2", "b", "c")), {},
     r"joint 'j1': <origin xyz>: expected 3 finite numbers, got '0 0 a'"),
    (_arm(_j("j1", "a", "b") + _j("j2", "b", "c", inner='<origin rpy="0 1"/>')), {},
     r"joint 'j2': <origin rpy>: expected 3 finite numbers, got '0 1'"),
    (_arm(_j("j1", "a", "b", inner='<origin xyz="0 0 nan"/>') + _j("j2", "b", "c")), {},
     r"joint 'j1': <origin xyz>: expected 3 finite numbers"),
    (_arm(_j("j1", "a", "b", inner="<limit lower='2' upper='1'/>") + _j("j2", "b", "c")), {},
     r"joint 'j1': expected <limit> with lower < upper, got lower=2.0 upper=1.0"),
    (_arm(_j("j1", "a", "b", inner="<limit lower='x' upper='1'/>") + _j("j2", "b", "c")), {},
     r"joint 'j1': <limit lower>: expected a finite number, got 'x'"),
    (_arm('<joint name="j1" type="revolute"><parent link="a"/><child link="b"/></joint>' + _j("j2", "b", "c")), {},
     r"joint 'j1': expected a <limit lower=\"…\" upper=\"…\"/> element \(required for a revolute joint\)"),
    (_arm(_j("j1", "a", "b", "fixed") + _j("j2", "b", "c", "fixed")), {},
     r"tcp_link 'c': no movable joint on the chain from root link 'a'"),
    (_arm(GOOD), {"tcp_link": "nowhere"}, r"tcp_link 'nowhere': not a link of the robot"),
    (_arm(_j("j1", "a", "b", "prismatic") + _j("j2", "b", "c")), {"as_mdh": True},
     r"geometric conversion supports revolute joints; joint 1 is prismatic"),
]


@pytest.mark.parametrize("text, kwargs, match", BAD_URDFS)
def test_bad_urdf_names_the_element(text: str, kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        robot_from_urdf(text, **kwargs)


def test_a_limit_with_only_an_upper_bound_is_refused() -> None:
    # URDF's default lower bound is 0: with upper = −1 the range is empty
    text = _arm(_j("j1", "a", "b", inner="<limit upper='-1'/>") + _j("j2", "b", "c"))
    with pytest.raises(ValueError, match=r"joint 'j1': expected <limit> with lower < upper, got lower=0.0"):
        robot_from_urdf(text)
    upper_only = _arm(_j("j1", "a", "b", inner="<limit upper='1'/>") + _j("j2", "b", "c"))
    np.testing.assert_array_equal(robot_from_urdf(upper_only).robot.joint_limits[0], [0.0, 1.0])


def test_off_chain_mimic_and_floating_joints_are_left_out() -> None:
    links = '<link name="a"/><link name="b"/><link name="c"/><link name="d"/><link name="e"/>'
    joints = (_j("j1", "a", "b") + _j("j2", "b", "c") + _j("f", "b", "d", "floating")
              + _j("m", "b", "e", inner='<mimic joint="j1"/>'))
    imported = robot_from_urdf(_arm(joints, links), tcp_link="c")
    assert imported.left_out == ("d", "e") and imported.robot.n_joints == 2
    with pytest.raises(ValueError, match=r"joint 'f': floating joints cannot be calibrated"):
        robot_from_urdf(_arm(joints, links), tcp_link="d")


def test_read_errors_name_the_file(tmp_path: Path) -> None:
    path = tmp_path / "broken.urdf"
    path.write_text("<robot>")
    with pytest.raises(ValueError, match=r"broken\.urdf: not a URDF"):
        read_urdf(path)


def test_calibrated_export_refuses_another_robots_urdf(iiwa: Robot) -> None:
    with pytest.raises(ValueError, match=r"tcp_link 'lbr_iiwa_link_7': not a link"):
        calibrated_urdf(iiwa, PANDA.read_bytes())
    renamed = IIWA.read_text().replace('<axis xyz="0 0 1"/>', '<axis xyz="0 1 0"/>', 1)
    with pytest.raises(ValueError, match=r"joint 'lbr_iiwa_joint_1': the source URDF has"):
        calibrated_urdf(iiwa, renamed)
    shorter = robot_from_urdf(IIWA.read_bytes(), tcp_link="lbr_iiwa_link_3").robot
    assert calibrated_urdf(shorter, IIWA.read_bytes()) == IIWA.read_bytes()
    with pytest.raises(ValueError, match="ASCII-compatible encoding"):
        calibrated_urdf(iiwa, IIWA.read_text().encode("utf-16"))


@pytest.mark.parametrize("path, value, match", [
    (("links", 0, "type"), "hinge", r"links\[0\]\.type: expected one of \['revolute', 'continuous', 'prismatic'"),
    (("links", 0, "axis"), [0, 1], r"links\[0\]\.axis: expected \[x, y, z\]"),
    (("links", 0, "axis"), [0, 0, 0], r"links\[0\]: URDF joint 'lbr_iiwa_joint_1': the axis of a revolute joint"),
    (("links", 0, "joint"), 3, r"links\[0\]\.joint: expected a string"),
    (("links", 1, "parent"), "elsewhere", r"links: URDF joint 'lbr_iiwa_joint_2': parent link 'elsewhere' is not"),
    (("links", 1, "joint"), "lbr_iiwa_joint_1", r"links: URDF joint names must be unique"),
    (("links", 2, "roll"), "x", r"links\[2\]\.roll: expected a number, got 'x'"),
    (("links", 2, "gamma"), 1.0, r"links\[2\]: unknown key\(s\) \['gamma'\]"),
    (("links", 3, "type"), "fixed", r"links\[3\]\.axis: a fixed joint has no axis"),
    (("links", 3, "type"), "prismatic", r"links: the movable URDF joints have types"),
])
def test_bad_urdf_robot_files_name_the_field(iiwa: Robot, path: tuple, value, match: str) -> None:
    d = robot_to_dict(iiwa)
    target = d
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value
    with pytest.raises(ValueError, match=match):
        robot_from_dict(d)


def test_robot_needs_urdf_joints_exactly_for_the_urdf_convention(iiwa: Robot) -> None:
    with pytest.raises(ValueError, match="urdf_joints are required for a urdf robot and only valid for one"):
        Robot(name="x", convention="urdf", joints=iiwa.joints, params=iiwa.params)
    with pytest.raises(ValueError, match="only valid for one, got 1 for dh"):
        Robot.from_table("x", "dh", [Joint()], [{}], urdf_joints=[UrdfJoint("j", "revolute", "a", "b", (0, 0, 1))])
    assert iiwa.with_params(iiwa.params).urdf_joints == iiwa.urdf_joints
    assert iiwa.replace(name="y").urdf_joints == iiwa.urdf_joints
