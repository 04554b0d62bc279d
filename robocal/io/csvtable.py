"""Generic CSV-table layer: read a delimited text file into a `CsvTable` of raw string cells.

Holds `read_csv_table` (delimiter sniffing among `DELIMITERS`, decimal-mark handling, header
checks) and `CsvTable`, whose accessors (`numbers`, `integers`, `text`, `unique_ids`) convert
one column at a time. It knows nothing about measurements; `robocal.io.measurements` and the
dataset importers in `robocal.io.datasets` build on it.

Files are read in blocks of lines (`READ_CHARS` at a time) rather than loaded with a bulk
parser so that every row keeps its 1-based file line: each error is a `ValueError` naming the
source, that line and the column, and no partial table is ever returned. A block without
quotes whose lines all hold the header's field count is split in one pass, straight into
columns (the usual case, and most of a large file's reading time); any other block line by
line, with the `csv` module where a line has quotes.

Lines and cells are bounded (`MAX_LINE_CHARS`, `MAX_CELL_CHARS`): a line's length is checked
as it is read, before the `csv` module sees it, so an 8 MB line is refused by its number
without being held whole. `\\r\\n`, `\\n` and a bare `\\r` each end a line, whatever newline mode
a given text handle was opened with, and a row never spans lines: a quoted cell left open at
the end of its line is an error naming that line (so the `csv` module's own, process-wide
field limit is never what stops a cell). `read_csv_rows`, `read_header` and `read_header_fields`
give the same bounded reading to callers that need rows or the header only; `named_text` makes
a text view of an uploaded binary file that messages name by its display name.
"""

from __future__ import annotations

import csv
import io
import os
import re
from collections.abc import Iterator
from dataclasses import dataclass
from typing import IO, NamedTuple, TypeAlias

import numpy as np

from robocal.typing import FloatArray, IntArray, StrArray

Source: TypeAlias = str | os.PathLike[str] | bytes | IO[str]
DELIMITERS = (",", ";", "\t")
#: longest accepted line, in characters: the widest shipped layout (ipa-6d, 26 columns) needs
#: ~400; 64 Ki leaves room for hundreds of columns yet bounds what one row can cost
MAX_LINE_CHARS = 65_536
#: longest accepted cell: numbers and ids need tens of characters (pose ids are stored up to 100)
MAX_CELL_CHARS = 4_096
#: characters a table reads at once (then split into lines): more than a line at the limit
READ_CHARS = 1 << 18
_LINE_BREAK = re.compile(r"\r\n|\r|\n")


def csv_error(source: str, line: int, column: str | None, message: str) -> ValueError:
    """The ValueError of a CSV problem: "<source>: line L[, column 'C']: <message>"."""
    where = f"line {line}" + ("" if column is None else f", column {column!r}")
    return ValueError(f"{source}: {where}: {message}")


@dataclass(frozen=True, eq=False)
class CsvTable:
    """A parsed CSV: stripped header names, the raw string cells of each column (one list per
    header name, a cell per data row) and each data row's 1-based file line."""

    source: str
    header: tuple[str, ...]
    columns: tuple[list[str], ...]
    lines: list[int]
    header_line: int
    decimal: str

    @property
    def n_rows(self) -> int:
        """Data rows (blank lines are not rows)."""
        return len(self.lines)

    @property
    def rows(self) -> list[list[str]]:
        """The cells row by row (made from the columns on each call)."""
        return [list(row) for row in zip(*self.columns, strict=True)]

    def index(self, name: str) -> int:
        """Position of column `name`; missing -> ValueError listing the header."""
        try:
            return self.header.index(name)
        except ValueError:
            raise csv_error(self.source, self.header_line, name,
                         f"missing column; the header has {list(self.header)}") from None

    def text(self, name: str) -> StrArray:
        """(N,) stripped strings of column `name`; empty cells -> ValueError."""
        i = self.index(name)
        out = np.array([c.strip() for c in self.columns[i]], dtype=str)
        empty = np.nonzero(out == "")[0]
        if empty.size:
            raise csv_error(self.source, self.lines[empty[0]], name, "empty cell: expected a value")
        return out

    def numbers(self, name: str) -> FloatArray:
        """(N,) finite floats of column `name`, honouring the declared decimal mark."""
        i = self.index(name)
        cells = self.columns[i]
        if self.decimal != ".":
            cells = [c.replace(self.decimal, ".") for c in cells]
        try:
            values = np.array(cells, dtype=float)
        except ValueError:
            raise self._bad_number(name, i, cells) from None
        bad = np.nonzero(~np.isfinite(values))[0]
        if bad.size:
            raw = self.columns[i][bad[0]].strip()
            raise csv_error(self.source, self.lines[bad[0]], name, f"expected a finite number, got {raw!r}")
        return values

    def integers(self, name: str) -> IntArray:
        """(N,) ints of column `name` (cells like '3' or '3.0')."""
        values = self.numbers(name)
        bad = np.nonzero(values != np.round(values))[0]
        if bad.size:
            raw = self.columns[self.index(name)][bad[0]].strip()
            raise csv_error(self.source, self.lines[bad[0]], name, f"expected an integer, got {raw!r}")
        return values.astype(int)

    def unique_ids(self, name: str) -> StrArray:
        """(N,) stripped id strings; duplicates -> ValueError naming them and their lines."""
        ids = self.text(name)
        values, inverse, counts = np.unique(ids, return_inverse=True, return_counts=True)
        dup = np.nonzero(counts > 1)[0]
        if dup.size:
            lines = np.asarray(self.lines)
            parts = [f"{str(values[d])!r} on lines {', '.join(map(str, lines[inverse == d][:5]))}"
                     for d in dup[:5]]
            raise csv_error(self.source, int(lines[inverse == dup[0]][1]), name,
                         f"duplicate pose ids: {'; '.join(parts)}" + (" ..." if dup.size > 5 else ""))
        return ids

    def _bad_number(self, name: str, i: int, cells: list[str]) -> ValueError:
        for k, cell in enumerate(cells):
            try:
                float(cell)
            except ValueError:
                raw = self.columns[i][k].strip()
                break
        else:  # pragma: no cover - numpy and float() disagree
            return csv_error(self.source, self.header_line, name, "could not convert column to numbers")
        line = self.lines[k]
        if raw == "":
            return csv_error(self.source, line, name, "empty cell: expected a number")
        if self.decimal == "." and "," in raw and _is_float(raw.replace(",", ".")):
            return csv_error(self.source, line, name,
                          f"{raw!r} uses a decimal comma but decimal='.' was declared; pass decimal=','")
        return csv_error(self.source, line, name, f"expected a number, got {raw!r}")


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _open_text(source: Source) -> tuple[str, IO[str], bool]:
    """(display name, text handle, whether we must close it). A str with a newline is text."""
    if isinstance(source, (bytes, bytearray)):
        return "<bytes>", io.StringIO(bytes(source).decode("utf-8-sig"), newline=""), True
    if isinstance(source, str) and (source == "" or "\n" in source or "\r" in source):
        return "<text>", io.StringIO(source.lstrip("\ufeff"), newline=""), True
    if isinstance(source, (str, os.PathLike)):
        return str(source), open(source, newline="", encoding="utf-8-sig"), True
    if hasattr(source, "read"):
        return str(getattr(source, "name", "<stream>")), source, False
    raise TypeError(f"expected a path, CSV text, bytes or a text file object, got {type(source).__name__}")


def _sniff(line: str, decimal: str) -> str:
    """The candidate delimiter occurring most often in the header line (',' if none does)."""
    candidates = [d for d in DELIMITERS if d != decimal]
    best = max(candidates, key=line.count)
    return best if line.count(best) else candidates[0]


def read_csv_table(source: Source, *, delimiter: str | None = None, decimal: str = ".") -> CsvTable:
    """Stream a delimited file row by row with the `csv` module (blank lines are skipped).

    Args:
        source: path, CSV text (a str containing a newline), bytes, or a text file object.
        delimiter: one of ',', ';', tab, or None to sniff it from the header line.
        decimal: '.' or ','. Must differ from the delimiter.

    Raises:
        ValueError: empty file, header only, a single column, an empty or repeated header
            name, or a row whose field count differs from the header's.
    """
    if decimal not in (".", ","):
        raise ValueError(f"decimal must be '.' or ',', got {decimal!r}")
    if delimiter is not None and delimiter == decimal:
        raise ValueError(f"delimiter and decimal mark are both {decimal!r}")
    name, handle, close = _open_text(source)
    try:
        return _parse(name, handle, delimiter, decimal)
    finally:
        if close:
            handle.close()


def _parse(name: str, handle: IO[str], delimiter: str | None, decimal: str) -> CsvTable:
    header: tuple[str, ...] = ()
    header_line, delim = 0, delimiter or ","
    columns: tuple[list[str], ...] = ()
    line_nos: list[int] = []
    for start, block in _line_blocks(name, handle):
        texts, numbers = block, list(range(start, start + len(block)))
        kept = [k for k, text in enumerate(block) if text.strip()]   # blank lines are skipped
        if len(kept) < len(block):
            texts, numbers = [block[k] for k in kept], [start + k for k in kept]
        if not header and texts:
            header_line, raw = numbers[0], texts[0]
            delim = delimiter or _sniff(raw, decimal)
            header = tuple(h.strip() for h in _split(name, header_line, raw, delim))
            _check_header(name, header_line, header, delim, raw)
            columns = tuple([] for _ in header)
            texts, numbers = texts[1:], numbers[1:]
        if texts:
            _add_rows(name, texts, numbers, delim, header, columns, line_nos)
    if not header:
        raise csv_error(name, 1, None, "empty file: expected a header line and data rows")
    if not line_nos:
        raise csv_error(name, header_line, None, "header only: expected data rows after the header")
    return CsvTable(name, header, columns, line_nos, header_line, decimal)


def _add_rows(name: str, texts: list[str], numbers: list[int], delim: str, header: tuple[str, ...],
              columns: tuple[list[str], ...], line_nos: list[int]) -> None:
    """Append the cells of the non-blank lines `texts` (file lines `numbers`) to `columns`.

    Lines without quotes that all hold the header's field count (and cannot hold a cell
    over the limit) are split in one pass; otherwise line by line, in file order, so the
    first problem of the file is the one named."""
    width = len(header)
    body = delim.join(texts)
    if ('"' not in body and "\0" not in body and max(map(len, texts)) <= MAX_CELL_CHARS
            and all(text.count(delim) == width - 1 for text in texts)):
        cells = body.split(delim)
        for i, column in enumerate(columns):
            column.extend(cells[i::width])
        line_nos.extend(numbers)
        return
    for n, text in zip(numbers, texts, strict=True):
        row = _split(name, n, text, delim, header)
        if len(row) != width:
            if not any(c.strip() for c in row):
                continue
            raise csv_error(name, n, None, f"expected {width} fields as in the header, got {len(row)}")
        for column, cell in zip(columns, row, strict=True):
            column.append(cell)
        line_nos.append(n)


def read_csv_rows(source: Source, *, delimiter: str = ",", name: str | None = None) -> Iterator[tuple[int, list[str]]]:
    """(1-based line, cells) of every non-blank line of `source`, read lazily and bounded.

    Args:
        source: as for `read_csv_table`; a text handle is read from where it stands.
        delimiter: the cell separator. name: the source's name in messages (default: its own).

    Raises:
        ValueError: a line over `MAX_LINE_CHARS`, a cell over `MAX_CELL_CHARS`, a quoted
            cell not closed on its line, or other malformed quoting (naming the line).
    """
    shown, handle, close = _open_text(source)
    shown = shown if name is None else name
    try:
        for n, text in _lines(shown, handle):
            if text.strip():
                yield n, _split(shown, n, text, delimiter)
    finally:
        if close:
            handle.close()


def read_header_fields(source: Source, *, delimiter: str | None = None,
                       name: str | None = None) -> tuple[int, list[str]]:
    """(1-based line, stripped fields) of the first non-blank line, the delimiter sniffed as
    `read_csv_table` does when not given; bounded like it. A handle is left after that line.

    Raises:
        ValueError: an empty file, or the line is over the limits (naming the line).
    """
    header = read_header(source, delimiter=delimiter, name=name)
    return header.line, list(header.fields)


class CsvHeader(NamedTuple):
    """The header line of a CSV: its 1-based line, the delimiter splitting it, its stripped fields."""

    line: int
    delimiter: str
    fields: tuple[str, ...]


def read_header(source: Source, *, delimiter: str | None = None, decimal: str = ".",
                name: str | None = None) -> CsvHeader:
    """The first non-blank line of `source` and the delimiter `read_csv_table` would split it
    with (given, or sniffed among `DELIMITERS` other than `decimal`); bounded like it. A
    handle is left after that line.

    Raises:
        ValueError: an empty file, or the line is over the limits (naming the line).
    """
    shown, handle, close = _open_text(source)
    shown = shown if name is None else name
    try:
        for n, text in _lines(shown, handle):
            if text.strip():
                delim = delimiter or _sniff(text, decimal)
                return CsvHeader(n, delim, tuple(h.strip() for h in _split(shown, n, text, delim)))
    finally:
        if close:
            handle.close()
    raise csv_error(shown, 1, None, "empty file: expected a header line and data rows")


class _NamedText(io.TextIOWrapper):
    """A text view of a binary file whose `name` (used in every message) is a display name."""

    def __init__(self, binary: IO[bytes], display_name: str) -> None:
        super().__init__(binary, encoding="utf-8-sig", newline="")
        self._display_name = display_name

    @property
    def name(self) -> str:
        return self._display_name


def named_text(binary: IO[bytes], display_name: str) -> io.TextIOWrapper:
    """A UTF-8 text view (a BOM skipped, newlines untranslated) of the binary file `binary`,
    whose `name` — the source every message names — is `display_name` (e.g. the client's
    file name of an upload, never a path). `detach()` it to leave `binary` open."""
    return _NamedText(binary, display_name)


def _lines(name: str, handle: IO[str]) -> Iterator[tuple[int, str]]:
    """(1-based number, text without its line break) of each line; '\\r\\n', '\\n' and a bare
    '\\r' each end one, in any newline mode of `handle`. Never holds more than one line."""
    size = MAX_LINE_CHARS + 2          # a line at the limit and its '\r\n' come in one read
    number, tail, after_cr = 0, "", False
    while True:
        raw = handle.readline(size)
        if not raw:
            break
        chunk = raw[1:] if after_cr and raw[0] == "\n" else raw   # '\r' | '\n' split between reads
        after_cr = raw.endswith("\r")
        pieces = _LINE_BREAK.split(tail + chunk)
        tail = pieces.pop()
        for text in pieces:
            number += 1
            if len(text) > MAX_LINE_CHARS:
                raise _too_long_line(name, number)
            yield number, text
        if len(tail) > MAX_LINE_CHARS:
            raise _too_long_line(name, number + 1)
    if tail:
        yield number + 1, tail


def _line_blocks(name: str, handle: IO[str]) -> Iterator[tuple[int, list[str]]]:
    """The lines of `handle` as `_lines` splits and bounds them, a block per `READ_CHARS`
    read: (1-based number of its first line, the lines' texts). A line over the limit is
    refused after the block of the lines before it."""
    number, tail, after_cr = 0, "", False
    while True:
        raw = handle.read(READ_CHARS)
        if not raw:
            break
        chunk = raw[1:] if after_cr and raw[0] == "\n" else raw   # '\r' | '\n' split between reads
        after_cr = raw.endswith("\r")
        texts = _LINE_BREAK.split(tail + chunk)
        tail = texts.pop()
        if texts and max(map(len, texts)) > MAX_LINE_CHARS:
            k = next(k for k, text in enumerate(texts) if len(text) > MAX_LINE_CHARS)
            if k:
                yield number + 1, texts[:k]
            raise _too_long_line(name, number + k + 1)
        if texts:
            yield number + 1, texts
        number += len(texts)
        if len(tail) > MAX_LINE_CHARS:
            raise _too_long_line(name, number + 1)
    if tail:
        yield number + 1, [tail]


def _too_long_line(name: str, line: int) -> ValueError:
    return csv_error(name, line, None, f"the line is longer than {MAX_LINE_CHARS} characters; "
                                    f"expected CSV rows of at most that length")


def _split(name: str, line: int, text: str, delimiter: str, header: tuple[str, ...] = ()) -> list[str]:
    """The cells of one line (no line break inside); malformed quoting or a long cell -> ValueError."""
    try:
        if '"' in text or "\0" in text:
            cells = next(csv.reader((text,), delimiter=delimiter, strict=True), [])
        else:                     # what the csv module makes of a line without quotes, faster
            cells = text.split(delimiter) if text else []
    except csv.Error as exc:
        if "unexpected end of data" in str(exc):
            raise csv_error(name, line, None, "a quoted cell is not closed on its line (a cell cannot span "
                                           "lines)") from None
        raise csv_error(name, line, None, f"malformed CSV quoting: {exc}") from None
    if len(text) <= MAX_CELL_CHARS:   # no cell of it can be longer
        return cells
    for k, cell in enumerate(cells):
        if len(cell) > MAX_CELL_CHARS:
            column = header[k] if k < len(header) else None
            raise csv_error(name, line, column, f"cell {k + 1} is longer than {MAX_CELL_CHARS} characters")
    return cells


def _check_header(name: str, line: int, header: tuple[str, ...], delim: str, raw: str) -> None:
    if len(header) == 1:
        others = [d for d in DELIMITERS if d != delim and d in raw]
        hint = f"is the delimiter {max(others, key=raw.count)!r}?" if others else "expected several columns"
        raise csv_error(name, line, header[0], f"found 1 column (delimiter {delim!r}); {hint}")
    for k, h in enumerate(header):
        if not h:
            raise csv_error(name, line, None, f"empty column name at position {k + 1}")
        if header.index(h) != k:
            raise csv_error(name, line, h, "column name appears more than once in the header")
