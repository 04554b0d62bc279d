"""Dataset importers and the bundled real laser-tracker datasets (only the packaged copies)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from robocal.geometry import kabsch, transform_points
from robocal.io.datasets import (
    BUNDLED,
    IPA_COLUMNS,
    bundled_dataset_path,
    detect_format,
    load_dataset,
    read_ipa_6d,
    read_tracker_grid,
)

GRID_HEADER = "step_order,x_t,y_t,z_t,x_dif,y_dif,z_dif,joint_1,joint_2"
IPA_HEADER = ("Timestamp;Goal x;Goal y;Goal z;Goal roll;Goal pitch;Goal yaw;shoulder_pan_joint;"
              "shoulder_lift_joint;elbow_joint;wrist_1_joint;wrist_2_joint;wrist_3_joint;"
              "measurement_temperature;measurement_x;measurement_std_x;measurement_y;measurement_std_y;"
              "measurement_z;measurement_std_z;measurement_rx;measurement_std_rx;measurement_ry;"
              "measurement_std_ry;measurement_rz;measurement_std_rz")
IPA_ROW = ("2,02011E+13;0,4;-0,4;0,8;2,96706;1,5708;1,5708;-0,908775;-0,052173;-1,92746;-1,16213;"
           "-2,05921;-0,000837151;21,86750031;-0,50720828;0,011904;-3343,1516;0,0080769;-426,95048;"
           "0,0088318;-90,14477;0,0014463;-30,089752;0,001215;-90,358505;0,0021268")


@pytest.fixture(scope="module")
def ur5():
    return load_dataset(bundled_dataset_path("ur5_grid_1000"))


@pytest.fixture(scope="module")
def wam():
    return load_dataset(bundled_dataset_path("wam_grid_215"))


@pytest.fixture(scope="module")
def ur10():
    return load_dataset(bundled_dataset_path("ur10_ipa_6d"))


# ---------------------------------------------------------------- format detection

def test_detect_format():
    assert detect_format(GRID_HEADER.split(",")) == "tracker-grid"
    assert detect_format((GRID_HEADER + ",joint_3,joint_4,joint_5,joint_6,joint_7").split(",")) == "tracker-grid"
    assert detect_format(list(IPA_COLUMNS)) == "ipa-6d"
    assert detect_format([" step_order", *GRID_HEADER.split(",")[1:]]) == "tracker-grid"
    assert detect_format(GRID_HEADER.replace("joint_2", "joint_3").split(",")) is None
    assert detect_format(GRID_HEADER.split(",")[:7]) is None
    assert detect_format(["id", "q1", "x", "y", "z"]) is None


def test_tracker_grid_from_text_measured_is_target_plus_dif():
    text = f"{GRID_HEADER}\n7,100,200,300,1,-2,0.5,90,-45\n8,0,0,0,0,0,0,0,0\n"
    m = read_tracker_grid(text)
    assert m.ids.tolist() == ["7", "8"] and m.n_joints == 2
    np.testing.assert_allclose(m.position[0], [101.0, 198.0, 300.5], atol=1e-12)
    np.testing.assert_allclose(m.meta["nominal_position"][0], [100.0, 200.0, 300.0], atol=0)
    np.testing.assert_allclose(m.q[0], [np.pi / 2, -np.pi / 4], atol=1e-15)
    assert m.meta["format"] == "tracker-grid" and m.meta["source"] == "<text>"


def test_tracker_grid_errors():
    with pytest.raises(ValueError, match=r"line 1: expected the 'tracker-grid' header layout, got \['id'"):
        read_tracker_grid("id,q1,x,y,z\np,1,2,3,4\n")
    with pytest.raises(ValueError, match=r"line 3, column 'step_order': duplicate pose ids: '1' on lines 2, 3"):
        read_tracker_grid(f"{GRID_HEADER}\n1,0,0,0,0,0,0,0,0\n1,0,0,0,0,0,0,0,0\n")
    with pytest.raises(ValueError, match=r"line 2, column 'y_dif': expected a number, got 'x'"):
        read_tracker_grid(f"{GRID_HEADER}\n1,0,0,0,0,x,0,0,0\n")


def test_ipa_from_text_decimal_comma_and_units():
    assert set(IPA_HEADER.split(";")) == set(IPA_COLUMNS)
    m = read_ipa_6d(f"{IPA_HEADER}\r\n{IPA_ROW}\r\n{IPA_ROW}\r\n")
    assert m.ids.tolist() == ["0", "1"]
    np.testing.assert_allclose(m.position[0], [-0.50720828, -3343.1516, -426.95048], atol=1e-9)
    np.testing.assert_allclose(m.q[0, :2], [-0.908775, -0.052173], atol=1e-15)
    expected = Rotation.from_euler("XYZ", [-90.14477, -30.089752, -90.358505], degrees=True).as_matrix()
    np.testing.assert_allclose(m.rotation[0], expected, atol=1e-12)
    goal = m.meta["goal_T"][0]
    np.testing.assert_allclose(goal[:3, 3], [400.0, -400.0, 800.0], atol=1e-9)
    np.testing.assert_allclose(goal[:3, :3], Rotation.from_euler("xyz", [2.96706, 1.5708, 1.5708]).as_matrix(),
                               atol=1e-12)
    np.testing.assert_allclose(m.meta["timestamp"], [2.02011e13, 2.02011e13], rtol=1e-15)
    np.testing.assert_allclose(m.meta["temperature_c"], [21.86750031] * 2, atol=1e-12)
    np.testing.assert_allclose(m.meta["position_std_mm"][0], [0.011904, 0.0080769, 0.0088318], atol=1e-15)
    np.testing.assert_allclose(m.meta["rotation_std_deg"][0], [0.0014463, 0.001215, 0.0021268], atol=1e-15)
    assert m.meta["repeated_measurement_rows"] == [1]


def test_ipa_errors():
    with pytest.raises(ValueError, match=r"line 1: expected the 'ipa-6d' header layout"):
        read_ipa_6d(f"{GRID_HEADER.replace(',', ';')}\n" + ";".join(["0"] * 9) + "\n")
    bad = IPA_ROW.replace("21,86750031", "warm")
    with pytest.raises(ValueError, match=r"line 3, column 'measurement_temperature': expected a number, got 'warm'"):
        read_ipa_6d(f"{IPA_HEADER}\n{IPA_ROW}\n{bad}\n")


# ---------------------------------------------------------------- load_dataset dispatch

def test_load_dataset_falls_back_to_default_layout(tmp_path):
    path = tmp_path / "plain.csv"
    path.write_text("id,q1,q2,x,y,z\na,90,0,1,2,3\n")
    m = load_dataset(path)
    np.testing.assert_allclose(m.q[0], [np.pi / 2, 0.0], atol=1e-15)
    m_m = load_dataset(path, length_unit="m", angle_unit="rad")
    np.testing.assert_allclose(m_m.position[0], [1000.0, 2000.0, 3000.0], atol=1e-12)
    np.testing.assert_allclose(m_m.q[0], [90.0, 0.0], atol=0)


def test_load_dataset_dispatches_semicolon_file(tmp_path):
    path = tmp_path / "ipa.csv"
    path.write_text(IPA_HEADER + "\n" + IPA_ROW + "\n")
    m = load_dataset(path)
    assert m.meta["format"] == "ipa-6d" and m.has_orientation


def test_load_dataset_unknown_layout(tmp_path):
    path = tmp_path / "odd.csv"
    path.write_text("time,a,b\n1,2,3\n")
    with pytest.raises(ValueError, match=r"line 1: unknown layout .*known layouts: tracker-grid; ipa-6d; default"):
        load_dataset(path)
    empty = tmp_path / "empty.csv"
    empty.write_text("\n")
    with pytest.raises(ValueError, match=r"line 1: empty file"):
        load_dataset(empty)


def test_bundled_paths_and_licences():
    for name in BUNDLED:
        path = bundled_dataset_path(name)
        assert path.is_file(), path
        assert "robocal" in path.parts and "shared" not in path.parts
        assert (path.parent / "SOURCE.md").is_file()
        assert any((path.parent / lic).is_file() for lic in ("LICENSE", "LICENSE.md"))
    with pytest.raises(ValueError,
                       match=r"unknown bundled dataset 'ur3'.*\['ur10_ipa_6d', 'ur5_grid_1000', 'wam_grid_215'\]"):
        bundled_dataset_path("ur3")


# ---------------------------------------------------------------- the real data

def _ur5_dh_smr(q: np.ndarray, smr: np.ndarray) -> np.ndarray:
    """Standard UR5 DH forward kinematics of a flange-frame point `smr` mm; q (N, 6) rad."""
    d = [89.159, 0, 0, 109.15, 94.65, 82.3]
    a = [0, -425.0, -392.25, 0, 0, 0]
    alpha = [np.pi / 2, 0, 0, np.pi / 2, -np.pi / 2, 0]
    T = np.broadcast_to(np.eye(4), (len(q), 4, 4))
    for j in range(6):
        ct, st, ca, sa = np.cos(q[:, j]), np.sin(q[:, j]), np.cos(alpha[j]), np.sin(alpha[j])
        A = np.zeros((len(q), 4, 4))
        A[:, 0] = np.stack([ct, -st * ca, st * sa, a[j] * ct], 1)
        A[:, 1] = np.stack([st, ct * ca, -ct * sa, a[j] * st], 1)
        A[:, 2, 1:] = [sa, ca, d[j]]
        A[:, 3, 3] = 1.0
        T = T @ A
    return transform_points(T, smr)


def test_ur5_counts_and_magnitudes(ur5):
    assert (ur5.n_poses, ur5.n_joints) == (1000, 6) and not ur5.has_orientation
    assert ur5.ids[0] == "0" and ur5.ids[-1] == "999"
    dif = np.linalg.norm(ur5.position - ur5.meta["nominal_position"], axis=1)
    assert dif.mean() == pytest.approx(2.63, abs=0.01)
    assert dif.max() < 4.5
    assert np.abs(ur5.q).max() < np.pi  # degrees were converted
    assert 400 < np.linalg.norm(ur5.position, axis=1).mean() < 900


def test_ur5_nominal_is_dh_forward_kinematics(ur5):
    nominal = ur5.meta["nominal_position"]
    err = np.linalg.norm(_ur5_dh_smr(ur5.q, np.array([0.0, 0.0, 31.0])) - nominal, axis=1)
    assert err.max() < 0.1  # README parameters: ~0.091 mm, nearly constant
    err_fit = np.linalg.norm(_ur5_dh_smr(ur5.q, np.array([0.0, 0.09, 31.0])) - nominal, axis=1)
    assert err_fit.mean() < 0.015


def test_wam_counts_and_magnitudes(wam):
    assert (wam.n_poses, wam.n_joints) == (216, 7)  # the file named "215" holds step_order 0..215
    dif = np.linalg.norm(wam.position - wam.meta["nominal_position"], axis=1)
    assert dif.mean() == pytest.approx(17.11, abs=0.05)
    assert dif.max() < 25.0


def test_ur10_counts_rotations_and_meta(ur10):
    assert (ur10.n_poses, ur10.n_joints) == (1495, 6) and ur10.has_orientation
    R = ur10.rotation
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    goal = ur10.meta["goal_T"]
    assert goal.shape == (1495, 4, 4)
    np.testing.assert_allclose(np.linalg.det(goal[:, :3, :3]), 1.0, atol=1e-12)
    assert 350 < np.abs(goal[:, :3, 3]).max() < 1500  # m -> mm
    assert 21.5 < ur10.meta["temperature_c"].min() < ur10.meta["temperature_c"].max() < 22.5
    assert ur10.meta["position_std_mm"].max() < 0.1 and ur10.meta["rotation_std_deg"].max() < 0.02
    assert len(set(ur10.meta["timestamp"].tolist())) == 1  # precision lost in the file
    assert ur10.meta["repeated_measurement_rows"] == [532, 1063]


def test_ur10_same_goal_pairs_agree(ur10):
    goal = ur10.meta["goal_T"]
    same = np.all(goal[1:] == goal[:-1], axis=(1, 2))
    assert same.sum() == 738
    i = np.nonzero(same)[0]
    dist = np.linalg.norm(ur10.position[i + 1] - ur10.position[i], axis=1)
    assert 1.0 < dist.mean() < 3.0 and dist.max() < 3.5


def test_ur10_goal_registers_to_measurement(ur10):
    """Goal flange pose + a fitted flange->T-Mac offset, rigidly registered, gives ~1 mm.

    Checks the goal pose convention (m -> mm, roll/pitch/yaw extrinsic xyz).
    """
    goal = ur10.meta["goal_T"]
    offset = np.zeros(3)
    for _ in range(200):
        X = kabsch(transform_points(goal, offset), ur10.position)
        rhs = (ur10.position - X[:3, 3]) @ X[:3, :3] - goal[:, :3, 3]
        offset = np.linalg.lstsq(goal[:, :3, :3].reshape(-1, 3), rhs.reshape(-1), rcond=None)[0]
    res = np.linalg.norm(transform_points(X, transform_points(goal, offset)) - ur10.position, axis=1)
    assert res.mean() < 1.2 and res.max() < 2.5  # ~1.06 mm mean, 2.1 mm max
