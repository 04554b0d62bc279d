"""JSON text from an untrusted source (a request body), with its nesting depth and integer
length bounded before the standard parser could recurse or convert without limit."""

from __future__ import annotations

import json
import re
from typing import Any

import numpy as np

#: deepest accepted nesting of JSON arrays/objects: the measurement layout needs 3
MAX_JSON_DEPTH = 64
#: longest accepted JSON integer, in digits: beyond ~308 no float holds it, and converting
#: long digit strings costs quadratic time; ids and counts need far fewer
MAX_JSON_INT_DIGITS = 100


class _LongInt(Exception):
    """An integer literal over the digit limit (raised out of `json.loads`)."""


def parse_json(data: bytes | str, *, max_depth: int = MAX_JSON_DEPTH,
               max_int_digits: int = MAX_JSON_INT_DIGITS) -> Any:
    """`json.loads` for text from an untrusted source, e.g. a request body.

    The nesting depth is measured on the bytes before parsing (so deep input never reaches
    the recursive parser), and integer literals longer than `max_int_digits` are refused as
    they are met (never converted).

    Args:
        data: UTF-8 bytes (a BOM is allowed) or text.

    Raises:
        ValueError: not UTF-8, not JSON, nested deeper than `max_depth`, or an integer of
            more than `max_int_digits` digits; the message names line and column.
    """
    raw = data.encode("utf-8", "surrogatepass") if isinstance(data, str) else bytes(data)
    deep = first_too_deep(raw, max_depth)
    if deep is not None:
        raise ValueError(f"{_line_column(raw, deep)}: arrays/objects nested deeper than {max_depth} levels")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{_line_column(raw, exc.start)}: not UTF-8 text") from None

    def bounded_int(literal: str) -> int:
        if len(literal.lstrip("-")) > max_int_digits:
            raise _LongInt(literal)
        return int(literal)

    try:
        return json.loads(text, parse_int=bounded_int)
    except json.JSONDecodeError as exc:
        raise ValueError(f"line {exc.lineno}, column {exc.colno}: {exc.msg}") from None
    except _LongInt as exc:
        literal = str(exc)
        digits = len(literal.lstrip("-"))
        at = _first_long_int(raw, max_int_digits)
        where = "" if at is None else f"{_line_column(raw, at)}: "
        raise ValueError(f"{where}an integer of {digits} digits ({literal[:12]}…): at most {max_int_digits} "
                         f"digits are accepted") from None
    except RecursionError:                 # not expected after the depth scan; never a 500
        raise ValueError(f"arrays/objects nested deeper than {max_depth} levels") from None


_ESCAPE = re.compile(rb"\\.", re.DOTALL)


def first_too_deep(raw: bytes, max_depth: int, chunk: int = 1 << 20) -> int | None:
    """Byte offset of the first '[' or '{' outside strings that opens level `max_depth + 1`.

    Vectorised, in chunks: string parity is the running XOR of the quotes once escape pairs
    are blanked (same length, so offsets hold), and the depth is the running sum of openers
    minus closers outside strings.
    """
    if b"\\" in raw:
        raw = _ESCAPE.sub(b"__", raw)
    a = np.frombuffer(raw, dtype=np.uint8)
    in_string, depth = False, 0
    for start in range(0, a.size, chunk):
        c = a[start:start + chunk]
        inside = np.logical_xor.accumulate(c == ord('"'))
        if in_string:
            inside = ~inside
        step = ((c == ord("[")) | (c == ord("{"))).view(np.int8) - ((c == ord("]")) | (c == ord("}"))).view(np.int8)
        step[inside] = 0
        level = np.cumsum(step, dtype=np.int64) + depth
        over = np.flatnonzero(level > max_depth)
        if over.size:
            return start + int(over[0])
        in_string, depth = bool(inside[-1]), int(level[-1])
    return None


def _first_long_int(raw: bytes, max_digits: int) -> int | None:
    """Byte offset of the first integer literal of more than `max_digits` digits outside strings."""
    pattern = re.compile(rb'"(?:[^"\\]|\\.)*"|-?[0-9]{%d,}(?![0-9.eE])' % (max_digits + 1), re.DOTALL)
    return next((m.start() for m in pattern.finditer(raw) if m.group()[:1] != b'"'), None)


def _line_column(raw: bytes, offset: int) -> str:
    """'line L, column C' of a byte offset (C counts characters, as `json`'s messages do)."""
    start = raw.rfind(b"\n", 0, offset) + 1
    line = raw.count(b"\n", 0, offset) + 1
    return f"line {line}, column {len(raw[start:offset].decode('utf-8', 'replace')) + 1}"
