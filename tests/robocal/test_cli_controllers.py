"""`robocal convert` and `robocal identify --save-robot / --export`: the files the command line
writes are checked the way a user's next tool would read them.

* URDFs by yourdfpy's own parser and FK (not robocal's), at random joint vectors;
* the UR kinematics YAML by the independent ur_description composition of test_controllers.py,
  on the real UR5 tracker data: the exported file validates on the held-out poses exactly as
  the report of the same command says;
* robot files by reading them back; every refusal exits 2 with one line on stderr and writes
  nothing.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from robocal.cli import main
from robocal.io.datasets import bundled_dataset_path, load_dataset
from robocal.io.measurements import write_measurements_csv
from robocal.io.robot_file import read_robot_file
from robocal.io.urdf import read_urdf
from robocal.kinematics import forward_kinematics, link_frames
from robocal.library import load_robot
from robocal.measure.virtual import Instrument, measure, perturb, sample_joints
from tests.robocal.test_controllers import fk_gap, yaml_fk
from tests.robocal.test_urdf import BAD_URDFS, IIWA, assert_same_pose, origin_names, random_q, reference_fk

UR5_GRID = bundled_dataset_path("ur5_grid_1000")


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


# ------------------------------------------------------------------------------ convert

def test_convert_to_urdf_has_the_robots_kinematics(tmp_path: Path, capsys) -> None:
    robot = load_robot("ur5").with_frames(tool={"z": 31.0})
    ur5_file = tmp_path / "ur5.json"
    code, _, _ = run(["convert", "ur5", "--to", "robot-file", "-o", str(ur5_file)], capsys)
    assert code == 0
    with_tool = json.loads(ur5_file.read_text())
    with_tool["tool"] = {"x": 0.0, "y": 0.0, "z": 31.0, "rx": 0.0, "ry": 0.0, "rz": 0.0}
    ur5_file.write_text(json.dumps(with_tool))
    out = tmp_path / "ur5.urdf"
    code, stdout, err = run(["convert", str(ur5_file), "--to", "urdf", "-o", str(out)], capsys)
    assert code == 0 and stdout == "" and str(out) in err
    q = random_q(robot, 200, 1)
    assert_same_pose(reference_fk(out.read_bytes(), robot, q, "tcp", "world", fresh=True), forward_kinematics(robot, q))


def test_convert_urdf_to_mdh_robot_file_keeps_the_kinematics(tmp_path: Path, capsys) -> None:
    out = tmp_path / "iiwa_mdh.json"
    code, _, err = run(["convert", str(IIWA), "--to", "mdh", "-o", str(out)], capsys)
    assert code == 0, err
    mdh = read_robot_file(out)
    iiwa = read_urdf(IIWA).robot
    assert mdh.convention.value == "mdh" and mdh.n_joints == 7
    q = random_q(iiwa, 200, 2)
    # the truth is yourdfpy's FK of the source file, root link to the chain's last link
    assert_same_pose(forward_kinematics(mdh, q), reference_fk(IIWA, iiwa, q, "lbr_iiwa_link_7", "lbr_iiwa_link_0"),
                     pos_tol=1e-8, rot_tol=1e-11)


def test_convert_to_stdout_and_to_a_controller_file(capsys) -> None:
    code, out, _ = run(["convert", "ur5", "--to", "ur-yaml"], capsys)
    assert code == 0 and out.startswith("# Universal Robots UR5")
    q = sample_joints(load_robot("ur5"), 100, 3)
    dp, dr = fk_gap(yaml_fk(out, q), forward_kinematics(load_robot("ur5"), q))
    assert dp < 1e-6 and dr < 1e-9
    code, out, _ = run(["convert", "rs010n", "--to", "seed002-csv"], capsys)
    assert code == 0
    names = [line.split(",")[0] for line in out.splitlines()[1:]]
    # the ten in the controller's own names, then the frames
    assert names[:10] == ["theta1", "theta2", "theta3", "theta4", "theta5", "theta6", "d4", "a1", "a2", "a3"]
    assert all(n.startswith(("base.", "tool.")) for n in names[10:])


# ------------------------------------------------------------------------------ identify --export

@pytest.fixture(scope="module")
def ur5_yaml(tmp_path_factory) -> tuple[Path, Path, dict]:
    """One real-data identification writing the YAML, the robot file and the JSON report."""
    d = tmp_path_factory.mktemp("ur5")
    yaml_path, robot_path = d / "ur5.yaml", d / "ur5_calibrated.json"
    import contextlib
    import io
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(io.StringIO()):
        code = main(["identify", "ur5", str(UR5_GRID), "--split", "0.8", "--seed", "0", "--tool", "0,0,31",
                     "--json", "--save-robot", str(robot_path), "--export", "ur-yaml", "-o", str(yaml_path)])
    assert code == 0
    return yaml_path, robot_path, json.loads(buf.getvalue())


def test_exported_ur_yaml_validates_as_the_report_says(ur5_yaml) -> None:
    yaml_path, robot_path, report = ur5_yaml
    text = yaml_path.read_text()
    _, valid = load_dataset(UR5_GRID).split(0.8, seed=0)
    err = np.linalg.norm(valid.position - yaml_fk(text, valid.q)[:, :3, 3], axis=1)
    after = report["validation"]["after"]
    assert err.mean() == pytest.approx(after["mean"], abs=1e-6)
    assert err.max() == pytest.approx(after["max"], abs=1e-6)
    assert 0.03 < err.mean() < 0.13        # the real UR5 calibrates to ≈ 0.10 mm
    calibrated = read_robot_file(robot_path)
    q = sample_joints(calibrated, 300, 4)
    dp, _ = fk_gap(yaml_fk(text, q), forward_kinematics(calibrated, q))
    assert dp < 1e-6


def test_identify_a_urdf_robot_and_write_it_back_into_its_file(tmp_path: Path, capsys) -> None:
    iiwa = read_urdf(IIWA).robot
    true = perturb(iiwa, (0.5, 0.5e-3), rng=1, names=origin_names(iiwa))
    data = measure(true, sample_joints(iiwa, 60, rng=2), Instrument("pose", "gaussian", 0.01, 1e-5), rng=3)
    csv_path = tmp_path / "iiwa.csv"
    write_measurements_csv(data, csv_path)
    out, saved = tmp_path / "iiwa_calibrated.urdf", tmp_path / "iiwa_calibrated.json"
    code, _, err = run(["identify", str(IIWA), str(csv_path), "--format", "csv", "--scheme", "full",
                        "--export", "urdf", "-o", str(out), "--save-robot", str(saved)], capsys)
    assert code == 0, err
    exported = out.read_bytes()
    assert exported != IIWA.read_bytes()
    calibrated = read_robot_file(saved)
    q = sample_joints(iiwa, 200, rng=4)
    # the calibrated model is the true arm to the identification's accuracy ...
    gap = np.linalg.norm(forward_kinematics(calibrated, q)[:, :3, 3] - forward_kinematics(true, q)[:, :3, 3], axis=1)
    nominal = np.linalg.norm(forward_kinematics(iiwa, q)[:, :3, 3] - forward_kinematics(true, q)[:, :3, 3], axis=1)
    assert nominal.max() > 1.0 and gap.max() < 0.05
    # ... and the written file, read by yourdfpy, is that model from its root link to its flange
    # (the base frame, the tracker registration, and the tool frame are not URDF joints)
    frames = link_frames(calibrated, q)
    names = calibrated.frame_names
    T_base_flange = np.linalg.inv(frames[:, names.index("base")]) @ frames[:, names.index("flange")]
    assert_same_pose(reference_fk(exported, iiwa, q, "lbr_iiwa_link_7", "lbr_iiwa_link_0"), T_base_flange)


def test_a_robot_without_a_source_urdf_exports_a_fresh_one(tmp_path: Path, capsys) -> None:
    ur5 = load_robot("ur5")
    true = perturb(ur5, (0.3, 0.5e-3), rng=5)
    data = measure(true, sample_joints(ur5, 80, rng=6), Instrument("tracker", "gaussian", 0.005, 0.0), rng=7)
    csv_path = tmp_path / "ur5.csv"
    write_measurements_csv(data, csv_path)
    out = tmp_path / "ur5.urdf"
    code, _, err = run(["identify", "ur5", str(csv_path), "--format", "csv", "--export", "urdf", "-o", str(out),
                        "--save-robot", str(tmp_path / "cal.json")], capsys)
    assert code == 0, err
    calibrated = read_robot_file(tmp_path / "cal.json")
    q = sample_joints(ur5, 100, rng=8)
    assert_same_pose(reference_fk(out.read_bytes(), calibrated, q, "tcp", "world", fresh=True),
                     forward_kinematics(calibrated, q), pos_tol=1e-8, rot_tol=1e-11)


# ------------------------------------------------------------------------------ refusals

BAD_URDF = '<robot name="x"><link name="a"/><joint name="j" type="revolute"><parent link="a"/>' \
           '<child link="missing"/><axis xyz="0 0 1"/><limit lower="-1" upper="1"/></joint></robot>'


@pytest.mark.parametrize("argv, message", [
    (["convert", "{bad}", "--to", "dh"], "missing"),
    (["convert", "{dir}/nope.urdf", "--to", "dh"], "no such URDF file"),
    (["convert", "ur5", "--to", "urdf", "--tcp-link", "tool0"], "--tcp-link: only a URDF robot"),
    (["identify", "ur5", str(UR5_GRID), "--export", "ur-yaml"], "expected -o FILE"),
    (["identify", "ur5", str(UR5_GRID), "-o", "{dir}/x.yaml"], "-o: only with --export"),
    (["identify", "ur5", str(UR5_GRID), "--export", "ur-yaml", "-o", "{dir}/x", "--urdf", str(IIWA)],
     "--urdf: only with --export urdf"),
    (["identify", "ur5", str(UR5_GRID), "--export", "abb-cfg", "-o", "{dir}/x"], "expected urdf or one of"),
    (["identify", "ur5", str(UR5_GRID), "--export", "urdf", "-o", "{dir}/x", "--urdf", str(IIWA)],
     "is a mdh robot, not one imported from a URDF"),
])
def test_refusals_exit_2_with_one_line_and_write_nothing(argv, message, tmp_path: Path, capsys) -> None:
    bad = tmp_path / "bad.urdf"
    bad.write_text(BAD_URDF)
    argv = [a.replace("{bad}", str(bad)).replace("{dir}", str(tmp_path)) for a in argv]
    before = sorted(p.name for p in tmp_path.iterdir())
    code, out, err = run(argv, capsys)
    assert code == 2 and out == ""
    assert err.startswith("robocal: error: ") and err.count("\n") == 1 and message in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == before


@pytest.mark.parametrize("text, kwargs, match", [case for case in BAD_URDFS if "as_mdh" not in case[1]])
def test_every_class_of_bad_urdf_is_named_on_the_command_line(text: str, kwargs: dict, match: str,
                                                              tmp_path: Path, capsys) -> None:
    path = tmp_path / "arm.urdf"
    path.write_text(text)
    tcp = ["--tcp-link", kwargs["tcp_link"]] if "tcp_link" in kwargs else []
    code, out, err = run(["convert", str(path), "--to", "mdh", "-o", str(tmp_path / "arm.json"), *tcp], capsys)
    assert code == 2 and out == "" and err.count("\n") == 1
    assert re.search(match, err), err
    assert err.startswith(f"robocal: error: {path}: ")
    assert not (tmp_path / "arm.json").exists()
