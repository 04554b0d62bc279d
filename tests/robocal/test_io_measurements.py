"""Measurement CSV/JSON import and export: units, column maps, sniffing, errors, round trips."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from robocal.io.bounded_json import MAX_JSON_DEPTH, MAX_JSON_INT_DIGITS, parse_json
from robocal.io.csvtable import MAX_CELL_CHARS, MAX_LINE_CHARS, read_csv_rows, read_header_fields
from robocal.io.datasets import bundled_dataset_path, load_dataset
from robocal.io.measurements import (
    ColumnMap,
    default_columns,
    measurements_from_json,
    measurements_to_json,
    read_csv_table,
    read_measurements_csv,
    write_measurements_csv,
)
from robocal.measure.sets import MeasurementSet
from robocal.robot import Joint, JointType, Robot

DEFAULT = (
    "id,q1,q2,q3,x,y,z\n"
    "a,0,90,-45,1.5,2,3\n"
    "b,10,20,30,-4,5.25,6\n"
)


def _sample_set(n: int = 5, rotation: bool = True, extras: bool = True, seed: int = 0) -> MeasurementSet:
    rng = np.random.default_rng(seed)
    return MeasurementSet(
        q=rng.uniform(-3, 3, (n, 6)), position=rng.uniform(-900, 900, (n, 3)),
        rotation=Rotation.random(n, random_state=seed).as_matrix() if rotation else None,
        ids=np.array([f"p{i}" for i in range(n)]),
        weights=rng.uniform(0.1, 2, n) if extras else None,
        cycle=np.arange(n) % 3 if extras else None, target=np.arange(n) // 2 if extras else None,
    )


# ---------------------------------------------------------------- units and layout

def test_default_layout_deg_mm():
    m = read_measurements_csv(DEFAULT)
    assert m.n_poses == 2 and m.n_joints == 3 and m.rotation is None
    assert m.ids.tolist() == ["a", "b"]
    np.testing.assert_allclose(m.q[0], [0.0, np.pi / 2, -np.pi / 4], atol=1e-15)
    np.testing.assert_allclose(m.position[1], [-4.0, 5.25, 6.0], atol=1e-15)
    assert m.meta["units"] == {"length": "mm", "angle": "deg", "joint": "deg"}


def test_length_unit_m_is_1000x_mm():
    mm = read_measurements_csv(DEFAULT, length_unit="mm")
    m = read_measurements_csv(DEFAULT, length_unit="m")
    np.testing.assert_allclose(m.position, 1000.0 * mm.position, rtol=1e-15, atol=0)


def test_joint_unit_rad_vs_deg():
    deg = read_measurements_csv(DEFAULT, angle_unit="deg")
    rad = read_measurements_csv(DEFAULT, angle_unit="deg", joint_unit="rad")
    np.testing.assert_allclose(rad.q * np.pi / 180, deg.q, rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(rad.q[1], [10.0, 20.0, 30.0], atol=1e-15)


def test_orientation_angle_unit_and_euler():
    text = "id,q1,x,y,z,rx,ry,rz\np,0,0,0,0,10,20,30\n"
    m = read_measurements_csv(text, angle_unit="deg")
    expected = Rotation.from_euler("XYZ", [10, 20, 30], degrees=True).as_matrix()
    np.testing.assert_allclose(m.rotation[0], expected, atol=1e-14)
    m_rad = read_measurements_csv(text.replace("10,20,30", "0.1,0.2,0.3"), angle_unit="rad",
                                  columns={"q": ["q1"], "x": "x", "y": "y", "z": "z", "rx": "rx",
                                           "ry": "ry", "rz": "rz", "euler": "zyx"})
    np.testing.assert_allclose(m_rad.rotation[0], Rotation.from_euler("zyx", [0.1, 0.2, 0.3]).as_matrix(),
                               atol=1e-14)


def test_joint_prefix_layout_and_optional_columns():
    text = "joint_1,joint_2,x,y,z,weight,cycle,target\n1,2,3,4,5,0.5,1,7\n1,2,3,4,5,2,2,7\n"
    m = read_measurements_csv(text, angle_unit="rad")
    np.testing.assert_allclose(m.q, [[1, 2], [1, 2]], atol=0)
    np.testing.assert_allclose(m.weights, [0.5, 2.0], atol=0)
    assert m.cycle.tolist() == [1, 2] and m.target.tolist() == [7, 7]
    assert m.ids.tolist() == ["0", "1"]


def test_column_mapping():
    text = "pose,X,Y,Z,j2,j1,w\nA,1,2,3,0.2,0.1,3\nB,4,5,6,0.4,0.3,1\n"
    cmap = {"q": ["j1", "j2"], "x": "X", "y": "Y", "z": "Z", "id": "pose", "weight": "w"}
    m = read_measurements_csv(text, columns=cmap, angle_unit="rad", length_unit="cm")
    np.testing.assert_allclose(m.q, [[0.1, 0.2], [0.3, 0.4]], atol=0)
    np.testing.assert_allclose(m.position, [[10, 20, 30], [40, 50, 60]], atol=1e-12)
    assert m.ids.tolist() == ["A", "B"]
    same = read_measurements_csv(text, columns=ColumnMap.from_mapping(cmap), angle_unit="rad", length_unit="cm")
    np.testing.assert_allclose(same.position, m.position, atol=0)


def test_semicolon_sniffed_with_decimal_comma(tmp_path):
    path = tmp_path / "m.csv"
    path.write_text("id;q1;q2;x;y;z\r\np1;1,5;-2,25;100,5;0;1e3\r\n\r\np2;0;0;1;2;3\r\n", encoding="utf-8")
    m = read_measurements_csv(path, decimal=",", angle_unit="rad")
    np.testing.assert_allclose(m.q[0], [1.5, -2.25], atol=0)
    np.testing.assert_allclose(m.position[0], [100.5, 0.0, 1000.0], atol=0)
    assert m.n_poses == 2


def test_tab_delimiter_bytes_and_file_object():
    text = "id\tq1\tx\ty\tz\np\t1\t2\t3\t4\n"
    for source in (text.encode("utf-8-sig"), io.StringIO(text)):
        m = read_measurements_csv(source, angle_unit="rad")
        np.testing.assert_allclose(m.position[0], [2, 3, 4], atol=0)
        np.testing.assert_allclose(m.q[0], [1.0], atol=0)


def test_large_file_streams(tmp_path):
    n = 100_000
    rng = np.random.default_rng(1)
    data = rng.normal(size=(n, 9))
    path = tmp_path / "big.csv"
    body = "\n".join(f"{i}," + ",".join(repr(v) for v in row) for i, row in enumerate(data.tolist()))
    path.write_text("id,q1,q2,q3,q4,q5,q6,x,y,z\n" + body + "\n")
    m = read_measurements_csv(path, angle_unit="rad", n_joints=6)
    assert m.n_poses == n
    np.testing.assert_allclose(m.position, data[:, 6:], rtol=0, atol=0)


# ---------------------------------------------------------------- bad input

@pytest.mark.parametrize("text, pattern", [
    ("", r"line 1: empty file"),
    ("\n\n", r"line 1: empty file"),
    ("id,q1,x,y,z\n", r"line 1: header only"),
    ("id,q1,x,y\np,1,2,3\n", r"line 1: no column map .* header has \['id', 'q1', 'x', 'y'\]"),
    ("id,q1,x,y,z\np,1,2,abc,4\n", r"line 2, column 'y': expected a number, got 'abc'"),
    ("id,q1,x,y,z\np,1,2,3,4\nq,1,,3,4\n", r"line 3, column 'x': empty cell"),
    ("id,q1,x,y,z\np,1,2,nan,4\n", r"line 2, column 'y': expected a finite number, got 'nan'"),
    ("id,q1,x,y,z\np,1,2,3,inf\n", r"line 2, column 'z': expected a finite number, got 'inf'"),
    ("id,q1,x,y,z\np,1,2,3,4\nq,1,2,3\n", r"line 3: expected 5 fields as in the header, got 4"),
    ("id,q1,x,y,z\n\np,1,2,3,4,5\n", r"line 3: expected 5 fields as in the header, got 6"),
    ("id,q1,x,y,z\np,1,2,3,4\n ,1,2,3,4\n", r"line 3, column 'id': empty cell"),
    ("id,q1,x,y,z,weight\np,1,2,3,4,-1\n", r"line 2, column 'weight': expected a weight >= 0"),
    ("id,q1,x,y,z,cycle\np,1,2,3,4,1.5\n", r"line 2, column 'cycle': expected an integer, got '1.5'"),
    ("id,q1,x,x,z\np,1,2,3,4\n", r"line 1, column 'x': column name appears more than once"),
    ("id,,x,y,z\np,1,2,3,4\n", r"line 1: empty column name at position 2"),
])
def test_bad_input_names_line_and_column(text, pattern):
    with pytest.raises(ValueError, match=pattern):
        read_measurements_csv(text)


def test_missing_mapped_column_lists_header():
    cmap = {"q": ["j1"], "x": "X", "y": "Y", "z": "Zed"}
    with pytest.raises(ValueError,
                       match=r"line 1, column 'Zed': missing column; the header has \['j1', 'X', 'Y', 'Z'\]"):
        read_measurements_csv("j1,X,Y,Z\n1,2,3,4\n", columns=cmap)


def test_wrong_delimiter_suggests_semicolon():
    with pytest.raises(ValueError, match=r"line 1, column 'id;q1;x;y;z': found 1 column .*is the delimiter ';'\?"):
        read_measurements_csv("id;q1;x;y;z\np;1;2;3;4\n", delimiter=",")


def test_decimal_comma_without_declaring_it():
    with pytest.raises(ValueError, match=r"line 2, column 'q1': '1,5' uses a decimal comma .*pass decimal=','"):
        read_measurements_csv("id;q1;x;y;z\np;1,5;2;3;4\n")


def test_duplicate_ids_named_with_lines():
    text = "id,q1,x,y,z\na,1,2,3,4\nb,1,2,3,4\na,1,2,3,4\nb,0,0,0,0\n"
    with pytest.raises(ValueError,
                       match=r"line 4, column 'id': duplicate pose ids: 'a' on lines 2, 4; 'b' on lines 3, 5"):
        read_measurements_csv(text)


def test_wrong_joint_count():
    text = "id,q1,q2,q3,q4,q5,q6,q7,x,y,z\n" + "p," + ",".join(["0"] * 10) + "\n"
    with pytest.raises(ValueError, match=r"line 1: expected 6 joint columns, got 7"):
        read_measurements_csv(text, n_joints=6)


@pytest.mark.parametrize("kwargs, pattern", [
    ({"length_unit": "furlong"}, r"unknown length unit 'furlong'"),
    ({"angle_unit": "grad"}, r"unknown angle unit 'grad'"),
    ({"joint_unit": "turns"}, r"unknown angle unit 'turns'"),
])
def test_unknown_units(kwargs, pattern):
    with pytest.raises(ValueError, match=pattern):
        read_measurements_csv(DEFAULT, **kwargs)


def test_bad_decimal_and_delimiter_options():
    with pytest.raises(ValueError, match=r"decimal must be '\.' or ','"):
        read_csv_table(DEFAULT, decimal=";")
    with pytest.raises(ValueError, match=r"delimiter and decimal mark are both ','"):
        read_csv_table(DEFAULT, delimiter=",", decimal=",")


@pytest.mark.parametrize("mapping, pattern", [
    ({"q": ["a"], "x": "x", "y": "y", "z": "z", "joints": ["a"]}, r"unknown column-map key 'joints'"),
    ({"q": ["a"], "x": "x", "y": "y"}, r"missing required key\(s\) \['z'\]"),
    ({"q": [], "x": "x", "y": "y", "z": "z"}, r"'q' must be a non-empty list"),
    ({"q": ["a"], "x": "x", "y": "y", "z": "z", "rx": "r"}, r"all of rx, ry, rz or none"),
    ({"q": ["a"], "x": "x", "y": "y", "z": "z", "rx": "1", "ry": "2", "rz": "3", "euler": "XXY"},
     r"'euler' 'XXY' is not a scipy Euler sequence"),
    ({"q": ["a"], "x": "a", "y": "y", "z": "z"}, r"column\(s\) \['a'\] for more than one field"),
])
def test_column_map_validation(mapping, pattern):
    with pytest.raises(ValueError, match=pattern):
        ColumnMap.from_mapping(mapping)


def test_default_columns_rejects_gaps():
    assert default_columns(["id", "q1", "q3", "x", "y", "z"]) is None
    assert default_columns(["q1", "x", "y"]) is None
    cmap = default_columns(["ID", "Q1", "Q2", "X", "Y", "Z", "RX", "RY", "RZ"])
    assert cmap is not None and cmap.q == ("Q1", "Q2") and cmap.rx == "RX" and cmap.id == "ID"


# ---------------------------------------------------------------- round trips

def _assert_same(a: MeasurementSet, b: MeasurementSet, atol_rot: float = 1e-12) -> None:
    assert a.ids.tolist() == b.ids.tolist()
    np.testing.assert_allclose(b.q, a.q, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(b.position, a.position, rtol=1e-14, atol=1e-12)
    if a.rotation is None:
        assert b.rotation is None
    else:
        np.testing.assert_allclose(b.rotation, a.rotation, atol=atol_rot)
    for name in ("weights", "cycle", "target"):
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None)
        if x is not None:
            np.testing.assert_allclose(y, x, rtol=1e-15, atol=0)


@pytest.mark.parametrize("length_unit, angle_unit", [("mm", "deg"), ("m", "rad"), ("in", "mrad")])
def test_csv_round_trip(tmp_path, length_unit, angle_unit):
    mset = _sample_set()
    path = tmp_path / "out.csv"
    write_measurements_csv(mset, path, length_unit=length_unit, angle_unit=angle_unit)
    header = path.read_text().splitlines()[0]
    assert header == "id,q1,q2,q3,q4,q5,q6,x,y,z,rx,ry,rz,weight,cycle,target"
    back = read_measurements_csv(path, length_unit=length_unit, angle_unit=angle_unit)
    _assert_same(mset, back)


def test_csv_round_trip_minimal_to_stream():
    mset = _sample_set(rotation=False, extras=False)
    buffer = io.StringIO()
    write_measurements_csv(mset, buffer)
    assert buffer.getvalue().splitlines()[0] == "id,q1,q2,q3,q4,q5,q6,x,y,z"
    _assert_same(mset, read_measurements_csv(buffer.getvalue()))


def test_json_round_trip_through_text():
    mset = _sample_set()
    payload = json.loads(json.dumps(measurements_to_json(mset, length_unit="m", angle_unit="deg")))
    assert payload["units"] == {"length": "m", "angle": "deg"}
    assert set(payload["poses"][0]) == {"id", "q", "position", "rotation_rxyz", "weight", "cycle", "target"}
    _assert_same(mset, measurements_from_json(payload))


@settings(max_examples=25, deadline=None)
@given(st.integers(min_value=1, max_value=8), st.integers(min_value=1, max_value=7),
       st.integers(min_value=0, max_value=10_000))
def test_json_and_csv_round_trip_property(n, n_joints, seed):
    rng = np.random.default_rng(seed)
    mset = MeasurementSet(q=rng.uniform(-6, 6, (n, n_joints)), position=rng.normal(0, 1e3, (n, 3)),
                          rotation=Rotation.random(n, random_state=seed).as_matrix())
    _assert_same(mset, measurements_from_json(measurements_to_json(mset)), atol_rot=1e-9)
    buffer = io.StringIO()
    write_measurements_csv(mset, buffer, angle_unit="rad")
    _assert_same(mset, read_measurements_csv(buffer.getvalue(), angle_unit="rad"), atol_rot=1e-9)


# ---------------------------------------------------------------- prismatic joints

#: an arm whose third joint is prismatic: that joint's value is a length (mm), not an angle
RRP = Robot.from_table("RRP", "dh", [Joint(), Joint(), Joint(JointType.PRISMATIC, 0.0, 300.0)],
                       [dict(d=300.0, alpha=np.pi / 2), dict(a=400.0), dict()])
PRISMATIC = (
    "id,q1,q2,q3,x,y,z\n"
    "a,90,-45,150,1.5,2,3\n"
    "b,10,20,250.5,-4,5.25,6\n"
)


def test_a_prismatic_joint_column_is_a_length_in_the_length_unit():
    assert RRP.joint_units == ("rad", "rad", "mm")
    m = read_measurements_csv(PRISMATIC, joint_types=RRP.joint_types)
    np.testing.assert_array_equal(m.q[:, 2], [150.0, 250.5])          # mm as written: no angle factor
    np.testing.assert_allclose(m.q[:, :2], np.radians([[90, -45], [10, 20]]), rtol=0, atol=1e-15)
    assert m.meta["joint_types"] == ["revolute", "revolute", "prismatic"]
    assert m.meta["units"] == {"length": "mm", "angle": "deg", "joint": "deg"}
    # in metres and radians: the prismatic column follows the length unit, the others the joint unit
    metres = read_measurements_csv(PRISMATIC.replace(",150,", ",0.15,").replace(",250.5,", ",0.2505,"),
                                   length_unit="m", joint_unit="rad", joint_types=RRP.joint_types)
    np.testing.assert_allclose(metres.q[:, 2], [150.0, 250.5], rtol=1e-15, atol=0)
    np.testing.assert_array_equal(metres.q[:, :2], [[90, -45], [10, 20]])
    np.testing.assert_allclose(metres.position, 1000.0 * m.position, rtol=1e-15, atol=0)


def test_without_joint_types_every_joint_is_revolute_as_before():
    before = read_measurements_csv(PRISMATIC)
    np.testing.assert_allclose(before.q[0], np.radians([90, -45, 150]), rtol=0, atol=1e-15)
    assert "joint_types" not in before.meta
    revolute = read_measurements_csv(PRISMATIC, joint_types=["revolute"] * 3)
    np.testing.assert_array_equal(revolute.q, before.q)               # bit for bit


def test_joint_types_must_be_one_per_joint_column():
    with pytest.raises(ValueError, match=r"line 1: expected 2 joint columns, one per joint type, got 3 "
                                         r"\(\['q1', 'q2', 'q3'\]\)"):
        read_measurements_csv(PRISMATIC, joint_types=RRP.joint_types[:2])
    with pytest.raises(ValueError, match=r"'spherical' is not a valid JointType"):
        read_measurements_csv(PRISMATIC, joint_types=["revolute", "revolute", "spherical"])


def test_prismatic_joints_round_trip_in_the_length_unit(tmp_path):
    mset = read_measurements_csv(PRISMATIC, joint_types=RRP.joint_types)
    path = tmp_path / "rrp.csv"
    write_measurements_csv(mset, path, length_unit="m", angle_unit="deg", joint_types=RRP.joint_types)
    row = path.read_text().splitlines()[1].split(",")
    assert float(row[3]) == pytest.approx(0.15, rel=1e-15) and float(row[1]) == pytest.approx(90.0, rel=1e-15)
    _assert_same(mset, read_measurements_csv(path, length_unit="m", joint_types=RRP.joint_types))
    payload = json.loads(json.dumps(measurements_to_json(mset, length_unit="m", joint_types=RRP.joint_types)))
    assert payload["poses"][0]["q"][2] == pytest.approx(0.15, rel=1e-15)
    _assert_same(mset, measurements_from_json(payload, joint_types=RRP.joint_types))


def test_json_prismatic_joint_values_are_lengths():
    payload = {"units": {"length": "mm", "angle": "deg"},
               "poses": [{"id": "p0", "q": [90, -45, 150], "position": [1, 2, 3]}]}
    m = measurements_from_json(payload, joint_types=RRP.joint_types)
    np.testing.assert_array_equal(m.q[0, 2], 150.0)
    np.testing.assert_allclose(m.q[0, :2], [np.pi / 2, -np.pi / 4], rtol=0, atol=1e-15)
    assert m.meta["joint_types"] == ["revolute", "revolute", "prismatic"]
    np.testing.assert_array_equal(measurements_from_json(payload).q[0], np.radians([90, -45, 150]))
    with pytest.raises(ValueError, match=r"pose 0 \(id 'p0'\): field 'q': expected 2 joints, one per joint type, "
                                         r"got 3"):
        measurements_from_json(payload, joint_types=RRP.joint_types[:2])


def test_load_dataset_takes_joint_types(tmp_path):
    path = tmp_path / "rrp.csv"
    path.write_text(PRISMATIC)
    np.testing.assert_array_equal(load_dataset(path, joint_types=RRP.joint_types).q[:, 2], [150.0, 250.5])
    six = [JointType.REVOLUTE] * 2 + [JointType.PRISMATIC] + [JointType.REVOLUTE] * 3
    with pytest.raises(ValueError, match=r"the tracker-grid layout holds revolute joints only \(angles\), but "
                                         r"joint\(s\) \[3\] are prismatic"):
        load_dataset(bundled_dataset_path("ur5_grid_1000"), joint_types=six)


def _payload(**pose_changes):
    pose = {"id": "p0", "q": [0.0, 1.0], "position": [1.0, 2.0, 3.0]}
    pose.update(pose_changes)
    return {"units": {"length": "mm", "angle": "rad"},
            "poses": [pose, {"id": "p1", "q": [0.5, 0.5], "position": [0.0, 0.0, 0.0]}]}


def test_json_units_convert():
    m = measurements_from_json({**_payload(), "units": {"length": "m", "angle": "deg"}})
    np.testing.assert_allclose(m.position[0], [1000, 2000, 3000], atol=1e-12)
    np.testing.assert_allclose(m.q[0], [0.0, np.pi / 180], atol=1e-15)


@pytest.mark.parametrize("payload, pattern", [
    ([], r"expected a mapping with 'units' and 'poses', got list"),
    ({"poses": []}, r"expected a mapping with 'units' and 'poses'"),
    ({"units": {"length": "mm"}, "poses": []}, r"expected 'units' like"),
    ({"units": {"length": "yd", "angle": "rad"}, "poses": [1]}, r"unknown length unit 'yd'"),
    ({"units": {"length": "mm", "angle": "rad"}, "poses": []}, r"'poses' to be a non-empty list"),
    (_payload(position=[1.0, 2.0]), r"pose 0 \(id 'p0'\): field 'position': expected 3 numbers, got 2"),
    (_payload(position=None), r"pose 0 \(id 'p0'\): field 'position': missing"),
    (_payload(q=[0.0, "a"]), r"pose 0 \(id 'p0'\): field 'q': expected a list of numbers"),
    (_payload(q=[0.0, True]), r"pose 0 \(id 'p0'\): field 'q': expected a list of numbers"),
    (_payload(q=[0.0, float("nan")]), r"pose 0 \(id 'p0'\): field 'q': expected finite numbers"),
    (_payload(q=[0.0]), r"pose 1 \(id 'p1'\): field 'q': expected 1 joints, got 2"),
    (_payload(weight=1.0), r"pose 1 \(id 'p1'\): has fields .* but pose 0 has"),
    (_payload(cycle=1.5), r"pose 0 \(id 'p0'\): field 'cycle': expected an integer"),
    (_payload(colour="red"), r"pose 0 \(id 'p0'\): unknown field\(s\) \['colour'\]"),
    (_payload(id="p1"), r"pose 1: field 'id': duplicate id 'p1' \(also pose 0\)"),
])
def test_json_validation(payload, pattern):
    with pytest.raises(ValueError, match=pattern):
        measurements_from_json(payload)


# ---------------------------------------------------------------- bounded lines and cells

def _line_of(length: int, n_cells: int = 17) -> str:
    """One CSV line of exactly `length` characters in `n_cells` cells (each under the cell limit)."""
    body = length - (n_cells - 1)
    sizes = [body // n_cells + (k < body % n_cells) for k in range(n_cells)]
    assert max(sizes) <= MAX_CELL_CHARS
    return ",".join("7" * s for s in sizes)


def test_line_limit_is_exact_and_names_the_line():
    header = ",".join(f"c{k}" for k in range(17))
    ok = read_csv_table(header + "\n" + _line_of(MAX_LINE_CHARS) + "\n")
    assert len(ok.rows) == 1 and sum(map(len, ok.rows[0])) + 16 == MAX_LINE_CHARS
    text = header + "\n" + _line_of(10) + "\n" + _line_of(MAX_LINE_CHARS + 1) + "\n"
    with pytest.raises(ValueError, match=rf"<text>: line 3: the line is longer than {MAX_LINE_CHARS} characters"):
        read_csv_table(text)
    # the limit holds however the text arrives, and for the last line without a line break
    for source in (text.encode(), io.StringIO(text), io.StringIO(text, newline=None)):
        with pytest.raises(ValueError, match="line 3: the line is longer than"):
            read_csv_table(source)
    with pytest.raises(ValueError, match="line 2: the line is longer than"):
        read_csv_table(header + "\n" + "x" * 8_000_000)


def test_cell_limit_names_line_and_column():
    ok = read_csv_table("id,x\n" + "a" * MAX_CELL_CHARS + ",1\n")
    assert len(ok.text("id")[0]) == MAX_CELL_CHARS
    with pytest.raises(ValueError, match=rf"line 3, column 'x': cell 2 is longer than {MAX_CELL_CHARS} characters"):
        read_csv_table("id,x\na,1\nb," + "1" * (MAX_CELL_CHARS + 1) + "\n")


@pytest.mark.parametrize("text, line", [
    ('id,x\n"a,1\nb,2\n', 2),                    # never closed
    ('id,x\n"a\nb",1\n', 2),                     # closed on the next line: a cell cannot span lines
    ('id,x\nc,3\n"a\rb",1\n', 3),               # a bare CR inside quotes ends the line too
])
def test_quoted_cell_must_close_on_its_line(text, line):
    with pytest.raises(ValueError, match=rf"line {line}: a quoted cell is not closed on its line"):
        read_csv_table(text)


def test_malformed_quoting_names_the_line():
    with pytest.raises(ValueError, match=r"line 2: malformed CSV quoting"):
        read_csv_table('id,x\n"a"b,1\n')
    table = read_csv_table('id,x\n"a,""b""",1\n')            # quoting as the csv module writes it
    assert table.text("id").tolist() == ['a,"b"']


@pytest.mark.parametrize("break_", ["\n", "\r\n", "\r"])
def test_every_line_break_counts_the_same(break_):
    text = break_.join(["id,x", "a,1", "", "b,2", ""])
    for source in (text, text.encode(), io.StringIO(text), io.StringIO(text, newline="")):
        table = read_csv_table(source)
        assert table.text("id").tolist() == ["a", "b"] and table.lines == [2, 4]


def test_bare_cr_in_an_unquoted_field_ends_the_line():
    with pytest.raises(ValueError, match=r"line 2: expected 3 fields as in the header, got 2"):
        read_csv_table("id,x,y\na,1\r2\n")


def test_crlf_split_between_reads_is_one_line_break():
    # a line of exactly the limit, then '\r\n': the reader's read size keeps them together,
    # and a '\r' at a read boundary followed by '\n' is still one break (not a blank line)
    line = _line_of(MAX_LINE_CHARS)
    text = ",".join(f"c{k}" for k in range(17)) + "\r\n" + line + "\r\n" + line + "\r\nEND"
    rows = list(read_csv_rows(io.StringIO(text)))
    assert [n for n, _ in rows] == [1, 2, 3, 4] and rows[3][1] == ["END"]


def test_read_header_fields_and_rows_are_bounded():
    assert read_header_fields("\n\n a ; b ;c\n1;2;3\n") == (3, ["a", "b", "c"])
    with pytest.raises(ValueError, match="<text>: line 1: empty file"):
        read_header_fields("\n \n")
    with pytest.raises(ValueError, match=r"t\.csv: line 2: the line is longer than"):
        read_header_fields(io.StringIO("\n" + "h" * (MAX_LINE_CHARS + 1)), name="t.csv")
    rows = read_csv_rows(io.StringIO("a,b\n\n1,2\n" + "z" * (MAX_LINE_CHARS + 5) + "\n"), name="f")
    assert next(rows) == (1, ["a", "b"]) and next(rows) == (3, ["1", "2"])
    with pytest.raises(ValueError, match="f: line 4: the line is longer than"):
        next(rows)


# ---------------------------------------------------------------- JSON: ids, depth, integers

@pytest.mark.parametrize("pid, shown", [
    (["a"], r"list \['a'\]"), (None, "null"), (True, "bool True"), (1.5, "float 1.5"),
    ({"id": "a"}, r"dict \{'id': 'a'\}"), ("", "str ''"),
])
def test_json_pose_id_must_be_a_string_or_an_integer(pid, shown):
    with pytest.raises(ValueError,
                       match=rf"pose 0: field 'id': expected a non-empty string or an integer, got {shown}"):
        measurements_from_json(_payload(id=pid))


def test_json_integer_ids_are_their_digits():
    m = measurements_from_json(_payload(id=7))
    assert m.ids.tolist() == ["7", "p1"]


def test_json_messages_quote_hostile_values_briefly():
    with pytest.raises(ValueError, match=r"field 'q': expected a list of numbers, got \[0.0, '.{1,60}'\]") as info:
        measurements_from_json(_payload(q=[0.0, "x" * 1_000_000]))
    assert len(str(info.value)) < 300


def test_json_int_beyond_any_float_is_a_value_error():
    with pytest.raises(ValueError, match=r"pose 0 \(id 'p0'\): field 'q': expected finite numbers"):
        measurements_from_json(_payload(q=[0.0, 10**400]))


def test_parse_json_depth_limit_is_exact():
    assert parse_json("[" * MAX_JSON_DEPTH + "]" * MAX_JSON_DEPTH) is not None
    with pytest.raises(ValueError, match=rf"line 1, column {MAX_JSON_DEPTH + 1}: arrays/objects nested deeper "
                                         rf"than {MAX_JSON_DEPTH} levels"):
        parse_json("[" * (MAX_JSON_DEPTH + 1) + "]" * (MAX_JSON_DEPTH + 1))
    with pytest.raises(ValueError, match="line 3, column 324: arrays/objects nested deeper"):
        parse_json(b'{"a": 1,\n "b": 2,\n   "c": ' + b'{"d":' * 200_000)


def test_parse_json_depth_ignores_brackets_in_strings():
    text = json.dumps({"s": "[" * 500 + '\\"{{{' + "\\" * 3, "t": ["]" * 10, "\"[[["]})
    assert parse_json(text) == json.loads(text)


def test_parse_json_depth_carries_across_chunks():
    from robocal.io.bounded_json import first_too_deep

    raw = b'["ab\\"c[[[", ' + b"[" * 40 + b'"x[[[[' + b"]" * 40 + b'"]'
    for chunk in (1, 2, 3, 7, 64):
        assert first_too_deep(raw, 41, chunk=chunk) is None and first_too_deep(raw, 40, chunk=chunk) == 52


def test_parse_json_integer_limit():
    assert parse_json("[" + "9" * MAX_JSON_INT_DIGITS + ", 1." + "0" * 5000 + "]")[0] == int("9" * MAX_JSON_INT_DIGITS)
    with pytest.raises(ValueError, match=rf"line 2, column 8: an integer of 5000 digits \(-77777777777…\): "
                                         rf"at most {MAX_JSON_INT_DIGITS} digits are accepted"):
        parse_json('{"n": "' + "7" * 200 + '",\n "q": [-' + "7" * 5000 + "]}")


@pytest.mark.parametrize("data, pattern", [
    (b"\xff[]", r"line 1, column 1: not UTF-8 text"),
    ("[1,\n 2", r"line 2, column 3: Expecting ',' delimiter"),
    (b"\xef\xbb\xbf[1]", None),                          # a UTF-8 BOM is fine
])
def test_parse_json_errors_name_the_position(data, pattern):
    if pattern is None:
        assert parse_json(data) == [1]
    else:
        with pytest.raises(ValueError, match=pattern):
            parse_json(data)
