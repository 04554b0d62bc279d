"""Constructor contracts of the frozen value types whose stored fields are narrower than
their arguments (`MeasurementSet`, the boards, `Robot`'s derived attributes): defaults,
normalisation, immutability, equality and repr."""

from __future__ import annotations

from dataclasses import FrozenInstanceError, fields
from typing import Any

import numpy as np
import pytest

from robocal.measure.camera import Chessboard, CircleGrid
from robocal.measure.sets import MeasurementSet
from robocal.robot import Joint, Robot


def _set(**extra: Any) -> MeasurementSet:
    q = [[0.0, 0.1], [0.2, 0.3], [0.4, 0.5]]
    position = [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 9.0]]
    return MeasurementSet(q, position, **extra)


def test_measurement_set_defaults_and_stored_types() -> None:
    data = _set()
    assert data.rotation is None and data.weights is None and data.cycle is None and data.target is None
    assert data.ids.tolist() == ["0", "1", "2"] and data.ids.dtype.kind == "U"
    assert data.q.dtype == np.float64 and data.position.dtype == np.float64
    assert data.meta == {} and isinstance(data.meta, dict)
    for arr in (data.q, data.position, data.ids):
        assert not arr.flags.writeable
    with pytest.raises(FrozenInstanceError):
        data.q = np.zeros((3, 2))  # type: ignore[misc]
    assert [f.name for f in fields(MeasurementSet)] == [
        "q", "position", "rotation", "ids", "weights", "cycle", "target", "meta"]
    assert repr(data).startswith("MeasurementSet(q=array(")


def test_measurement_set_converts_and_copies_its_arguments() -> None:
    meta = {"source": "test"}
    rotation = np.broadcast_to(np.eye(3), (3, 3, 3))
    data = _set(rotation=rotation, ids=["a", "b", "c"], weights=[1, 2, 3], cycle=[0.0, 1.0, 2.0],
                target=(5, 5, 6), meta=meta)
    meta["source"] = "changed"
    assert data.meta == {"source": "test"}
    np.testing.assert_array_equal(data.rotation, rotation)
    assert data.weights is not None and data.weights.dtype == np.float64
    assert data.cycle is not None and data.cycle.dtype.kind == "i" and data.cycle.tolist() == [0, 1, 2]
    assert data.target is not None and data.target.tolist() == [5, 5, 6]
    sub = data.subset([2, 0])
    assert sub.ids.tolist() == ["c", "a"] and sub.target is not None and sub.target.tolist() == [6, 5]
    both = data.concatenate(_set(ids=["d", "e", "f"]))
    assert both.n_poses == 6 and both.rotation is None and both.weights is None
    with pytest.raises(TypeError):
        _set(meta=None)  # as before: meta is a mapping, not optional


def test_board_margin_defaults_and_equality() -> None:
    board = Chessboard(9, 6, 40.0)
    assert board.margin == 40.0 and isinstance(board.margin, float)
    assert Chessboard(cols=9, rows=6, square=40.0, margin=5) == Chessboard(9, 6, 40.0, 5.0)
    assert hash(board) == hash(Chessboard(9, 6, 40.0, 40.0))
    assert repr(board) == "Chessboard(cols=9, rows=6, square=40.0, margin=40.0)"
    grid = CircleGrid(4, 5, 20.0, 12.0)
    assert grid.margin == 30.0
    assert CircleGrid(4, 5, 20.0, 12.0, margin=None) == grid
    with pytest.raises(ValueError, match=r"margin >= 0 mm, got -1\.0"):
        Chessboard(9, 6, 40.0, margin=-1.0)
    with pytest.raises(ValueError, match=r"margin >= dot radius 6\.0 mm, got 5\.0"):
        CircleGrid(4, 5, 20.0, 12.0, margin=5.0)
    with pytest.raises(FrozenInstanceError):
        board.margin = 1.0  # type: ignore[misc]


def test_robot_derived_attributes_stay_out_of_init_and_repr() -> None:
    robot = Robot.from_table("two", "dh", [Joint(), Joint()], [{"a": 100.0}, {"a": 50.0}])
    init_fields = [f.name for f in fields(Robot) if f.init]
    assert init_fields == ["name", "convention", "joints", "params", "compensable", "beta_joints", "meta",
                           "urdf_joints", "controller"]
    assert "chain=" not in repr(robot) and "frame_names=" not in repr(robot)
    assert robot.frame_names[0] == "base" and robot.frame_names[-1] == "tcp"
    assert robot.chain.n_params == robot.n_params
    copy = robot.replace(name="copy")
    # the compiled chain depends on the structure only and is immutable: shared, not rebuilt
    assert copy.name == "copy" and copy.chain is robot.chain
    other = Robot.from_table("three", "dh", [Joint(), Joint(), Joint()], [{"a": 100.0}, {"a": 50.0}, {}])
    assert other.chain is not robot.chain and other.chain.n_joints == 3
    np.testing.assert_array_equal(copy.params, robot.params)
