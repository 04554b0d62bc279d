"""The board types as one union, and boards written as one word on a command line.

    chessboard:COLSxROWS:SQUARE_MM                    inner corners, e.g. chessboard:9x6:25
    circles:COLSxROWS:SPACING_MM[:DIAMETER_MM]        OpenCV's asymmetric grid (diameter
                                                      default: half the spacing)
    charuco:COLSxROWS:SQUARE_MM:MARKER_MM[:DICT]      squares (not corners), e.g.
                                                      charuco:8x11:15:11:DICT_5X5_100
"""

from __future__ import annotations

import re

from .board import Chessboard, CircleGrid
from .charuco import DEFAULT_DICTIONARY, Charuco

Board = Chessboard | CircleGrid | Charuco

BOARD_SPECS = ("chessboard:COLSxROWS:SQUARE_MM", "circles:COLSxROWS:SPACING_MM[:DIAMETER_MM]",
               "charuco:COLSxROWS:SQUARE_MM:MARKER_MM[:DICT]")
_SIZE = re.compile(r"^(\d+)[xX](\d+)$")


def _number(spec: str, what: str, text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"board {spec!r}: expected {what} as a number of mm, got {text!r}") from None
    return value


def parse_board(spec: str) -> Board:
    """A board from its spec (see the module docstring).

    Raises:
        ValueError: an unknown kind, a malformed size or number, or a board its class refuses
            (the message quotes the spec and says what was expected).
    """
    parts = spec.strip().split(":")
    kind = parts[0].lower()
    lengths = {"chessboard": (3, 3), "circles": (3, 4), "charuco": (4, 5)}
    if kind not in lengths:
        raise ValueError(f"board {spec!r}: expected one of {', '.join(BOARD_SPECS)}")
    low, high = lengths[kind]
    if not low <= len(parts) <= high:
        form = next(f for f in BOARD_SPECS if f.startswith(kind))
        raise ValueError(f"board {spec!r}: expected {form}")
    size = _SIZE.match(parts[1])
    if size is None:
        raise ValueError(f"board {spec!r}: expected COLSxROWS such as 9x6, got {parts[1]!r}")
    cols, rows = int(size.group(1)), int(size.group(2))
    try:
        if kind == "chessboard":
            return Chessboard(cols, rows, _number(spec, "SQUARE_MM", parts[2]))
        if kind == "circles":
            spacing = _number(spec, "SPACING_MM", parts[2])
            diameter = _number(spec, "DIAMETER_MM", parts[3]) if len(parts) > 3 else spacing / 2
            return CircleGrid(cols, rows, spacing, diameter)
        square, marker = _number(spec, "SQUARE_MM", parts[2]), _number(spec, "MARKER_MM", parts[3])
        return Charuco(cols, rows, square, marker, parts[4] if len(parts) > 4 else DEFAULT_DICTIONARY)
    except ValueError as exc:
        if str(exc).startswith("board "):
            raise
        raise ValueError(f"board {spec!r}: {exc}") from None
