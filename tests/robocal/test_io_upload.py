"""The library's entry point for an uploaded measurement file (`robocal.io.upload`): layout
detection, the units each layout carries, the sentence about the layout, generated ids, and
refusals naming the line and column (with the header when it could be read)."""

from __future__ import annotations

import csv
import io

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from robocal.io.csvtable import named_text, read_header
from robocal.io.datasets import IPA_COLUMNS, bundled_dataset_path, load_dataset
from robocal.io.upload import (
    LAYOUT_UNITS,
    MeasurementFileError,
    detect_layout,
    read_upload_csv,
    read_upload_json,
)
from robocal.robot import Joint, JointType, Robot

UR5 = bundled_dataset_path("ur5_grid_1000")
WAM = bundled_dataset_path("wam_grid_215")
UR10 = bundled_dataset_path("ur10_ipa_6d")
SUM_SENTENCE = "position = x_t + x_dif (the nominal target plus the tracker's measured deviation)"
DEFAULT_CSV = "id,q1,q2,q3,x,y,z\np0,10,20,30,1.5,2.5,3.5\np1,-10,0,45,4,5,6\n"
#: an arm whose third joint is prismatic: that joint's value is a length (mm), not an angle
RRP = Robot.from_table("RRP", "dh", [Joint(), Joint(), Joint(JointType.PRISMATIC, 0.0, 300.0)],
                       [dict(d=300.0, alpha=np.pi / 2), dict(a=400.0), dict()])


def upload(content: bytes | str, name: str = "upload.csv", **options):
    """`read_upload_csv` over a binary upload, as the service hands it over."""
    raw = io.BytesIO(content.encode() if isinstance(content, str) else content)
    text = named_text(raw, name)
    try:
        return read_upload_csv(text, **options)
    finally:
        text.detach()


def grid_lines(path=UR5) -> list[str]:
    return path.read_text().splitlines()


# --- layouts recognised from the header --------------------------------------------------------

def test_tracker_grid_is_recognised_and_its_position_is_target_plus_deviation():
    got = upload(UR5.read_bytes(), "ur5.csv")
    assert (got.layout, got.delimiter, got.decimal, got.ids_generated) == ("tracker-grid", ",", ".", False)
    assert got.units == {"length": "mm", "angle": "deg", "joint": "deg"} == LAYOUT_UNITS["tracker-grid"]
    assert got.header[:7] == ("step_order", "x_t", "y_t", "z_t", "x_dif", "y_dif", "z_dif")
    assert got.header[7:] == tuple(f"joint_{k}" for k in range(1, 7))
    assert got.description.startswith("tracker-grid layout (recognised from the header): " + SUM_SENTENCE)
    assert "joints joint_1…joint_6 in deg" in got.description and "pose ids from step_order" in got.description
    # independently of the reader: the file's own columns, summed here
    rows = list(csv.DictReader(io.StringIO(UR5.read_text())))
    expected = np.array([[float(r[f"{a}_t"]) + float(r[f"{a}_dif"]) for a in "xyz"] for r in rows])
    assert_allclose(got.measurements.position, expected, rtol=0, atol=1e-9)
    assert_allclose(np.degrees(got.measurements.q), [[float(r[f"joint_{k}"]) for k in range(1, 7)] for r in rows],
                    rtol=0, atol=1e-9)
    assert got.measurements.ids.tolist() == [r["step_order"] for r in rows]
    # nominal and measured differ by the deviation: the point table is not the file's x_t
    assert np.abs(got.measurements.position[:, 0] - [float(r["x_t"]) for r in rows]).max() > 0.1


def test_wam_grid_has_seven_joints():
    got = upload(WAM.read_bytes(), "wam.csv")
    assert (got.layout, got.measurements.n_joints, got.measurements.n_poses) == ("tracker-grid", 7, 216)
    assert "joints joint_1…joint_7 in deg" in got.description
    assert_array_equal(got.measurements.position, load_dataset(WAM).position)


def test_ipa_6d_is_recognised_with_its_own_separators_and_generated_ids():
    got = upload(UR10.read_bytes(), "ur10.csv")
    assert (got.layout, got.delimiter, got.decimal, got.ids_generated) == ("ipa-6d", ";", ",", True)
    assert got.units == {"length": "mm", "angle": "deg", "joint": "rad"}
    assert set(IPA_COLUMNS) <= set(got.header) and len(got.header) == len(IPA_COLUMNS)
    assert got.description.startswith("ipa-6d layout (recognised from the header): position and orientation = ")
    assert "joints in rad" in got.description and "generated" in got.description
    reference = load_dataset(UR10)
    assert_array_equal(got.measurements.q, reference.q)
    assert_array_equal(got.measurements.rotation, reference.rotation)


def test_a_declared_layout_is_not_said_to_be_recognised():
    got = upload(UR5.read_bytes(), format="tracker-grid")
    assert got.layout == "tracker-grid" and got.description.startswith("tracker-grid layout: " + SUM_SENTENCE)
    with pytest.raises(MeasurementFileError, match=r"upload\.csv: line 1: expected the 'tracker-grid' header layout"):
        upload(DEFAULT_CSV, format="tracker-grid")


def test_detect_layout():
    header = grid_lines()[0].split(",")
    assert detect_layout(header) == "tracker-grid"
    assert detect_layout(header, column_map=True) == "default"
    assert detect_layout(list(IPA_COLUMNS)) == "ipa-6d"
    assert detect_layout(["id", "q1", "x", "y", "z"]) == "default"


# --- the default layout and column maps ----------------------------------------------------------

def test_default_layout_with_ids():
    got = upload(DEFAULT_CSV, "d.csv")
    assert (got.layout, got.delimiter, got.ids_generated, got.header) == (
        "default", ",", False, ("id", "q1", "q2", "q3", "x", "y", "z"))
    assert got.units == {"length": "mm", "angle": "deg", "joint": "deg"}
    assert got.description == ("default layout (recognised from the header): joints q1, q2, q3 in deg; "
                               "position = (x, y, z) in mm; pose ids from 'id'")
    assert got.measurements.ids.tolist() == ["p0", "p1"]
    assert_allclose(got.measurements.q[0], np.radians([10, 20, 30]), rtol=0, atol=1e-15)
    assert_allclose(got.measurements.position[1], [4, 5, 6], rtol=0, atol=0)


def test_ids_are_generated_without_an_id_column():
    text = "q1;q2;q3;q4;x;y;z\n1,5;2;3;4;0,5;0,25;1\n"
    got = upload(text, decimal=",")
    assert (got.layout, got.delimiter, got.decimal, got.ids_generated) == ("default", ";", ",", True)
    assert got.description.endswith("joints q1…q4 in deg; position = (x, y, z) in mm; "
                                    "no id column: pose ids are generated")
    assert_allclose(got.measurements.position[0], [0.5, 0.25, 1.0], rtol=0, atol=0)


def test_column_map_with_declared_units():
    text = "pose,A,B,X,Y,Z,w\nk1,0.1,0.2,1.5,-2,0.25,2\n"
    cmap = {"q": ["A", "B"], "x": "X", "y": "Y", "z": "Z", "id": "pose", "weight": "w"}
    got = upload(text, columns=cmap, length_unit="m", angle_unit="rad")
    assert (got.layout, got.ids_generated) == ("default", False)
    assert got.units == {"length": "m", "angle": "rad", "joint": "rad"}
    assert got.description == ("column map: joints A, B in rad; position = (X, Y, Z) in m; weight from 'w'; "
                               "pose ids from 'pose'")
    assert_allclose(got.measurements.position[0], [1500.0, -2000.0, 250.0], rtol=0, atol=1e-12)
    assert_allclose(got.measurements.q[0], [0.1, 0.2], rtol=0, atol=0)
    # a column map reads even a recognised layout's header in the default layout
    grid = upload(UR5.read_bytes(), columns={"q": [f"joint_{k}" for k in range(1, 7)], "x": "x_t", "y": "y_t",
                                             "z": "z_t", "id": "step_order"})
    assert grid.layout == "default" and grid.description.startswith("column map: ")


def test_orientation_is_described():
    text = "id,q1,x,y,z,rx,ry,rz\na,1,2,3,4,5,6,7\n"
    got = upload(text, angle_unit="deg")
    assert "orientation = (rx, ry, rz) in deg, Euler XYZ" in got.description
    assert got.measurements.has_orientation


# --- prismatic joints ----------------------------------------------------------------------------

def test_an_upload_for_a_prismatic_joint_reads_its_column_as_a_length():
    got = upload(DEFAULT_CSV, "rrp.csv", joint_types=RRP.joint_types)
    assert_array_equal(got.measurements.q[:, 2], [30.0, 45.0])                  # mm, as in the file
    assert_allclose(got.measurements.q[:, :2], np.radians([[10, 20], [-10, 0]]), rtol=0, atol=1e-15)
    assert got.description == ("default layout (recognised from the header): joints q1, q2, q3 in deg "
                               "(prismatic q3 in mm); position = (x, y, z) in mm; pose ids from 'id'")
    text = "pose,A,B,C,X,Y,Z\nk1,0.1,0.2,0.25,1.5,-2,0.25\n"
    cmap = {"q": ["A", "B", "C"], "x": "X", "y": "Y", "z": "Z", "id": "pose"}
    mapped = upload(text, columns=cmap, length_unit="m", angle_unit="rad", joint_types=RRP.joint_types)
    assert_allclose(mapped.measurements.q[0], [0.1, 0.2, 250.0], rtol=1e-15, atol=0)
    assert mapped.description.startswith("column map: joints A, B, C in rad (prismatic C in m); ")
    # without joint types (a revolute robot) nothing changes
    assert_array_equal(upload(DEFAULT_CSV).measurements.q,
                       upload(DEFAULT_CSV, joint_types=["revolute"] * 3).measurements.q)
    assert_allclose(upload(DEFAULT_CSV).measurements.q[:, 2], np.radians([30, 45]), rtol=0, atol=1e-15)


def test_an_upload_needs_one_joint_type_per_joint_column():
    with pytest.raises(MeasurementFileError, match=r"^d\.csv: line 1: expected 2 joint columns, one per joint "
                                                   r"type, got 3") as info:
        upload(DEFAULT_CSV, "d.csv", joint_types=RRP.joint_types[:2])
    assert info.value.header == ("id", "q1", "q2", "q3", "x", "y", "z")
    with pytest.raises(MeasurementFileError, match=r"expected 7 joint columns, one per joint type, got 6 "
                                                   r"\(tracker-grid layout\)"):
        upload(UR5.read_bytes(), joint_types=["revolute"] * 7)


def test_a_shipped_layout_refuses_a_prismatic_joint():
    six = [JointType.REVOLUTE] * 5 + [JointType.PRISMATIC]
    with pytest.raises(MeasurementFileError, match=r"the tracker-grid layout holds revolute joints only "
                                                   r"\(angles\), but joint\(s\) \[6\] are prismatic") as info:
        upload(UR5.read_bytes(), joint_types=six)
    assert info.value.header[:2] == ("step_order", "x_t")
    with pytest.raises(MeasurementFileError, match=r"the ipa-6d layout holds revolute joints only"):
        upload(UR10.read_bytes(), joint_types=six)
    assert upload(UR5.read_bytes(), joint_types=[JointType.REVOLUTE] * 6).layout == "tracker-grid"


def test_a_json_upload_for_a_prismatic_joint_reads_its_value_as_a_length():
    payload = {"units": {"length": "m", "angle": "deg"},
               "poses": [{"id": "a", "q": [10, 20, 0.03], "position": [1, 2, 3]}]}
    got = read_upload_json(payload, joint_types=RRP.joint_types)
    assert_allclose(got.measurements.q[0], [np.radians(10), np.radians(20), 30.0], rtol=1e-15, atol=0)
    assert got.description.startswith("robocal JSON: positions in m, joints and rotation_rxyz in deg "
                                       "(prismatic joints q3 in m); ")
    with pytest.raises(MeasurementFileError, match=r"pose 0 \(id 'a'\): field 'q': expected 6 joints, one per "
                                                   r"joint type, got 3"):
        read_upload_json(payload, joint_types=["revolute"] * 6)


# --- refusals ------------------------------------------------------------------------------------

@pytest.mark.parametrize("declared, message", [
    ({"length_unit": "m"}, "length_unit: this file has the tracker-grid layout, whose length unit is 'mm', "
                           "but 'm' was declared; drop the declaration, or give format=default"),
    ({"angle_unit": "rad"}, "angle_unit: this file has the tracker-grid layout, whose angle unit is 'deg'"),
    ({"joint_unit": "rad"}, "joint_unit: this file has the tracker-grid layout, whose joint unit is 'deg'"),
])
def test_a_layout_refuses_units_that_contradict_its_own(declared, message):
    with pytest.raises(MeasurementFileError, match=message.replace("(", r"\(").replace(")", r"\)")) as info:
        upload(UR5.read_bytes(), **declared)
    assert info.value.header[:2] == ("step_order", "x_t")
    got = upload(UR5.read_bytes(), length_unit="mm", angle_unit="deg", joint_unit="deg")   # the same units: read
    assert got.layout == "tracker-grid"


def test_ipa_6d_refuses_joints_declared_in_degrees():
    with pytest.raises(MeasurementFileError, match="joint_unit: this file has the ipa-6d layout, whose joint unit is "
                                                   "'rad', but 'deg' was declared"):
        upload(UR10.read_bytes(), joint_unit="deg")


@pytest.mark.parametrize("options, message", [
    ({"length_unit": "furlong"}, r"length_unit: unknown length unit 'furlong': expected one of \["),
    ({"joint_unit": "grad"}, r"joint_unit: unknown angle unit 'grad'"),
    ({"columns": {"q": ["q1"], "x": "x"}}, r"columns: expected a JSON column map like .*missing required key"),
    ({"format": "xlsx"}, r"format: expected one of \['auto', 'tracker-grid', 'ipa-6d', 'default'\], got 'xlsx'"),
])
def test_bad_options_are_refused_naming_the_field(options, message):
    with pytest.raises(MeasurementFileError, match=message):
        upload(DEFAULT_CSV, **options)


def test_a_bad_cell_names_its_line_and_column_and_the_header_is_kept():
    lines = grid_lines()[:6]
    cells = lines[3].split(",")
    cells[9] = "12.5.1"                      # joint_3 of data row 3, file line 4
    lines[3] = ",".join(cells)
    with pytest.raises(MeasurementFileError, match=r"^bad\.csv: line 4, column 'joint_3': expected a number, "
                                                   r"got '12\.5\.1'$") as info:
        upload("\n".join(lines) + "\n", "bad.csv")
    assert info.value.header == tuple(grid_lines()[0].split(","))


def test_an_unknown_header_is_refused_with_the_header():
    with pytest.raises(MeasurementFileError, match=r"u\.csv: line 1: no column map given and the header is not "
                                                   r"the default layout") as info:
        upload("a;b;c\n1;2;3\n", "u.csv")
    assert info.value.header == ("a", "b", "c")


def test_text_that_is_not_utf8_is_refused_by_name():
    with pytest.raises(MeasurementFileError, match=r"^latin\.csv: not UTF-8 text \(invalid continuation byte\): "
                                                   r"expected a UTF-8 CSV$") as info:
        upload("id,q1,x,y,z\nä,1,2,3,4\n".encode("latin-1"), "latin.csv")
    assert info.value.header is None


def test_named_text_names_the_source_and_leaves_the_file_open():
    raw = io.BytesIO("\ufeffa,b\n1,2\n".encode())
    text = named_text(raw, "shown.csv")
    assert text.name == "shown.csv"
    assert read_header(text) == (1, ",", ("a", "b"))
    text.detach()
    assert not raw.closed


# --- JSON ----------------------------------------------------------------------------------------

def test_json_payload_ids_and_units():
    payload = {"units": {"length": "m", "angle": "rad"}, "poses": [{"q": [0.1], "position": [1, 2, 3]}]}
    got = read_upload_json(payload)
    assert (got.layout, got.ids_generated, got.delimiter, got.header) == ("json", True, None, ())
    assert got.units == {"length": "m", "angle": "rad"} and "generated" in got.description
    assert_allclose(got.measurements.position[0], [1000, 2000, 3000], rtol=0, atol=0)
    payload["poses"][0]["id"] = "a"
    assert read_upload_json(payload).ids_generated is False
    with pytest.raises(MeasurementFileError, match=r"pose 0 \(id 'a'\): field 'q': expected a list of numbers"):
        read_upload_json({"units": {"length": "mm", "angle": "deg"}, "poses": [{"id": "a", "q": "x",
                                                                                "position": [1, 2, 3]}]})
