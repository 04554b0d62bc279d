"""`read_csv_table` reads blocks of lines and splits a clean block in one pass: the table (and
the first error, with its line) must be what reading line by line gives — the rows that
`read_csv_rows` splits, with the header's field count — wherever the blocks end (between a
'\\r' and its '\\n', inside a quoted cell, inside a line over the limit)."""

from __future__ import annotations

import io

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robocal.io import csvtable
from robocal.io.csvtable import MAX_CELL_CHARS, MAX_LINE_CHARS, read_csv_rows, read_csv_table

HEADER = ("a", "b", "c")


def outcome(read) -> tuple:
    try:
        table = read()
    except ValueError as exc:
        return ("refused", str(exc))
    return ("read", table.header, table.rows, table.lines)


def line_by_line(text: str, delimiter: str) -> tuple:
    """The table as the row-by-row reader built it: every non-blank line split (bounded and
    quoted as `read_csv_rows` does), a row of only blank cells with another field count skipped."""
    def read() -> csvtable.CsvTable:
        rows, lines = [], []
        cells = read_csv_rows(io.StringIO(text, newline=""), delimiter=delimiter)
        header_line, _ = next(cells)
        for n, row in cells:
            if len(row) != len(HEADER):
                if not any(c.strip() for c in row):
                    continue
                raise ValueError(f"<stream>: line {n}: expected {len(HEADER)} fields as in the header, got {len(row)}")
            rows.append(row)
            lines.append(n)
        if not rows:
            raise ValueError(f"<stream>: line {header_line}: header only: expected data rows after the header")
        columns = tuple(list(c) for c in zip(*rows, strict=True))
        return csvtable.CsvTable("<stream>", HEADER, columns, lines, header_line, ".")

    return outcome(read)


cell = st.sampled_from(["1", "2.5", "", " ", "x", '"q"', '"a,b"', '"open', "\t", "-3e2"])
breaks = st.sampled_from(["\n", "\r\n", "\r"])


@st.composite
def csv_texts(draw: st.DrawFn) -> tuple[str, str]:
    delimiter = draw(st.sampled_from([",", ";", "\t"]))
    lines = [delimiter.join(HEADER)]
    for _ in range(draw(st.integers(0, 12))):
        kind = draw(st.sampled_from(["row", "row", "row", "short", "blank", "spaces"]))
        if kind == "blank":
            lines.append("")
        elif kind == "spaces":
            lines.append(draw(st.sampled_from([" ", "  ", "\t\t", " \t "])))
        else:
            width = len(HEADER) if kind == "row" else draw(st.integers(1, 5))
            lines.append(delimiter.join(draw(st.lists(cell, min_size=width, max_size=width))))
    text = "".join(line + draw(breaks) for line in lines)
    if draw(st.booleans()):
        text = text.rstrip("\r\n")   # the last line without its break
    return text, delimiter


@settings(max_examples=400, deadline=None)
@given(case=csv_texts(), block=st.sampled_from([1, 2, 3, 7, 64, csvtable.READ_CHARS]))
def test_blocks_read_what_line_by_line_reads(case: tuple[str, str], block: int) -> None:
    text, delimiter = case
    expected = line_by_line(text, delimiter)
    with pytest.MonkeyPatch.context() as m:
        m.setattr(csvtable, "READ_CHARS", block)
        given = outcome(lambda: read_csv_table(io.StringIO(text, newline=""), delimiter=delimiter))
        assert given == expected
        sniffed = outcome(lambda: read_csv_table(io.StringIO(text, newline="")))   # delimiter from the header
        assert sniffed == expected


@pytest.mark.parametrize("block", [5, 1000, csvtable.READ_CHARS])
def test_the_first_problem_is_named_across_blocks(block: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """A bad row before a line over the limit is what is named, and the line over the limit
    when it comes first, wherever the blocks end."""
    monkeypatch.setattr(csvtable, "READ_CHARS", block)
    long_line = "1," * (MAX_LINE_CHARS // 2) + "1"
    bad_then_long = "a,b,c\n1,2,3\n1,2\n" + long_line + "\n4,5,6\n"
    with pytest.raises(ValueError, match="line 3: expected 3 fields as in the header, got 2"):
        read_csv_table(bad_then_long)
    long_then_bad = "a,b,c\n1,2,3\n" + long_line + "\n1,2\n"
    with pytest.raises(ValueError, match=f"line 3: the line is longer than {MAX_LINE_CHARS} characters"):
        read_csv_table(long_then_bad)
    long_cell = "a,b,c\n1,2,3\n1," + "2" * (MAX_CELL_CHARS + 1) + ",3\n"
    with pytest.raises(ValueError, match=f"line 3, column 'b': cell 2 is longer than {MAX_CELL_CHARS}"):
        read_csv_table(long_cell)


def test_a_large_clean_file_keeps_every_row_and_line() -> None:
    rows = [[str(k), f"{k * 0.5}", f"-{k}e-3"] for k in range(30_000)]
    text = "a;b;c\r\n" + "".join(";".join(r) + ("\r\n" if k % 7 else "\n\n") for k, r in enumerate(rows))
    table = read_csv_table(text)
    assert table.header == HEADER and table.n_rows == len(rows)
    assert table.rows == rows
    expected_lines, n = [], 1
    for k in range(len(rows)):
        n += 1
        expected_lines.append(n)
        n += 0 if k % 7 else 1    # the blank line after it
    assert table.lines == expected_lines
    assert table.numbers("b").tolist() == [k * 0.5 for k in range(len(rows))]
