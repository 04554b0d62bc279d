"""Real robots are the final test: the UR5 laser-tracker grid shipped with robocal."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from robocal.identify import identify
from robocal.io.datasets import bundled_dataset_path, load_dataset
from robocal.library import load_robot
from robocal.report import validation_stats


@pytest.fixture(scope="module")
def ur5_split():
    data = load_dataset(bundled_dataset_path("ur5_grid_1000"))
    return data.split(0.8, seed=0)


def test_ur5_mdh_calibration_reaches_a_tenth_of_a_millimetre(ur5_split):
    ident, valid = ur5_split
    nominal = load_robot("ur5").with_frames(tool={"z": 31.0})  # the SMR 31 mm out on the flange
    before = validation_stats(nominal, valid).as_dict()
    res = identify(nominal, ident)
    after = validation_stats(res.robot, valid).as_dict()
    # the dataset's own README: 2.57 mm uncalibrated; a plain MDH + base + tool gets ~0.1 mm
    assert 2.0 < before["mean"] < 3.2
    assert after["mean"] < 0.13
    assert after["max"] < 0.5
    # repeatability of a UR5 is ±0.1 mm: the fit cannot be far below what the robot repeats
    assert after["mean"] > 0.03
    # identified corrections are small and well determined
    fitted = np.array([res.sigma[nominal.index(n)] for n in res.fitted])
    assert (fitted > 0).all()
    assert abs(res.robot.value("tool.z") - 31.0) < 5.0


def test_cli_identify_json(tmp_path):
    path = bundled_dataset_path("ur5_grid_1000")
    out = subprocess.run([sys.executable, "-m", "robocal.cli", "identify", "ur5", str(path), "--split", "0.8",
                          "--seed", "0", "--tool", "0,0,31", "--scheme", "t10", "--json"],
                         capture_output=True, text=True, check=True)
    rep = json.loads(out.stdout)
    assert rep["scheme"] == "t10" and "ur5" in rep["robot"].lower()
    assert {"name", "nominal", "identified", "sigma", "unit"} <= set(rep["parameters"][0])
    v = rep["validation"]
    assert v["after"]["mean"] < v["registered"]["mean"] < v["before"]["mean"]
    assert rep["identifiability"]["rank"] <= rep["identifiability"]["n_parameters"]
    # the wire form: angles in deg, the calibrated robot file, no histograms
    assert {p["unit"] for p in rep["parameters"]} == {"mm", "deg"}
    assert rep["calibrated_robot_file"]["units"] == {"length": "mm", "angle": "deg"}
    assert "histograms" not in v and v["registered"]["n"] == v["n_poses"] == 200


def test_cli_reports_bad_input_without_a_traceback(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("id,q1,q2,q3,q4,q5,q6,x,y,z\n1,0,0,0,0,0,0,1,2,nan\n")
    out = subprocess.run([sys.executable, "-m", "robocal.cli", "identify", "ur5", str(bad)],
                         capture_output=True, text=True)
    assert out.returncode == 2
    assert "line 2" in out.stderr and "Traceback" not in out.stderr
    wrong = tmp_path / "wam.csv"
    wrong.write_bytes(bundled_dataset_path("wam_grid_215").read_bytes())
    out = subprocess.run([sys.executable, "-m", "robocal.cli", "identify", "ur5", str(wrong)],
                         capture_output=True, text=True)
    assert out.returncode == 2 and "expected 6 joint columns" in out.stderr and "got 7" in out.stderr
    out = subprocess.run([sys.executable, "-m", "robocal.cli", "identify", "no_such_robot", str(wrong)],
                         capture_output=True, text=True)
    assert out.returncode == 2 and "no_such_robot" in out.stderr
