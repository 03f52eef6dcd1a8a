"""The one reading of a number in a file arcgen reads (a log's cell, a trajectory's cell, an eval input).

A number is ASCII decimal, `[+-]digits[.digits][e[+-]digits]`, with spaces or tabs around it, or
(where the reader allows non-finite values) one of the words a logger writes for a failed sensor:
`nan`, `inf`, `infinity` with a sign, in any case. Python's `float()` takes much more, and each is
refused here: `1_000` (digit grouping: 1000), `١٢٣` and other Unicode digits, `0x1p3`, Unicode
spaces around the number. A decimal beyond the range of a double (`1e999`, which `float()` reads as
inf) is refused too: it is a finite-looking cell whose value is not finite.

`number` reads one cell; `table` reads rows of cells at once (one match per row while every cell is
good) and names the first bad cell's row and column. The model file's plain YAML numbers
(arcgen.hydraulics.model) follow the same ASCII rule. `CsvRecords` streams a CSV file's records as
every file reader of arcgen takes them (identify's logs, a trajectory, `arcgen eval`'s input):
UTF-8 with or without a BOM, each record with its lines, a problem one line naming the file and
the line; `csv_rows` reads them all at once.
"""

from __future__ import annotations

import csv
import math
import re
from pathlib import Path
from collections.abc import Iterator, Sequence

import numpy as np

_DECIMAL = r"[ \t]*[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?[ \t]*"
_NON_FINITE = r"[ \t]*[+-]?(?:nan|inf|infinity)[ \t]*"
DECIMAL_PATTERN = re.compile(rf"{_DECIMAL}\Z")
CELL_PATTERN = re.compile(rf"(?:{_DECIMAL}|{_NON_FINITE})\Z", re.IGNORECASE)
_SEP = "\x1f"  # joins the cells of a row: no valid cell holds it, so one match checks a whole row
_DECIMAL_ROW = re.compile(rf"{_DECIMAL}(?:{_SEP}{_DECIMAL})*\Z")
_CELL_ROW = re.compile(rf"(?:{_DECIMAL}|{_NON_FINITE})(?:{_SEP}(?:{_DECIMAL}|{_NON_FINITE}))*\Z", re.IGNORECASE)
SHOWN = 40  # characters of a bad cell a message shows


class NumberError(ValueError):
    """A cell that is not a number; the message says why, quoting the cell."""


class CellError(NumberError):
    """A bad cell of `table`: `row` and `column` index it, the message says why."""

    def __init__(self, message: str, row: int, column: int) -> None:
        super().__init__(message)
        self.row = row
        self.column = column


def shown(text: str, limit: int = SHOWN) -> str:
    """A cell as one line of a message: unprintable characters escaped, at most `limit` characters."""
    text = text.strip(" \t")
    out = "".join(c if c.isprintable() else repr(c)[1:-1] for c in text[: limit + 1])
    return out if len(out) <= limit else out[: limit - 1] + "…"


def number_or_quantity(text: str) -> float | str:
    """A command-line value: a bare decimal as a number (SI), anything else as the text of a quantity
    with units for `arcgen.hydraulics.units.to_si`."""
    return float(text) if DECIMAL_PATTERN.match(text) else text.strip()


def quantity(text: str, kind: str) -> float:
    """A command-line value of a kind of quantity (arcgen.hydraulics.units): a decimal (SI) or a quantity with
    units (`150bar`, `1.5 t`), as an SI float; `NumberError` naming the text and the problem."""
    from arcgen.hydraulics.units import UnitError, to_si

    if CELL_PATTERN.match(text) and not DECIMAL_PATTERN.match(text):
        raise NumberError(f"'{shown(text)}' is not a finite number")
    try:
        return to_si(number_or_quantity(text), kind)
    except UnitError as exc:
        raise NumberError(f"'{shown(text)}': {exc}") from None


def number(text: str, finite: bool = True) -> float:
    """The value of one cell; `NumberError` if it is not a number (or, with `finite`, not finite)."""
    if not (DECIMAL_PATTERN if finite else CELL_PATTERN).match(text):
        if finite and CELL_PATTERN.match(text):
            raise NumberError(f"'{shown(text)}' is not a finite number")
        raise NumberError(f"'{shown(text)}' is not a number")
    value = float(text)
    if math.isinf(value) and DECIMAL_PATTERN.match(text):
        hint = "" if finite else " (write inf if the logger meant an infinite value)"
        raise NumberError(f"'{shown(text)}' is beyond the range of a double{hint}")
    return value


def table(rows: Sequence[Sequence[str]], finite: bool = True) -> np.ndarray:
    """Rows of cells (all of one length) as an (n, k) float array; `CellError` names the first bad cell."""
    row_pattern = _DECIMAL_ROW if finite else _CELL_ROW
    width = len(rows[0]) if rows else 0
    for r, row in enumerate(rows):
        if len(row) != width:
            raise ValueError(f"row {r} has {len(row)} cells, the first has {width}")
        joined = _SEP.join(row)
        if joined.count(_SEP) != width - 1 or not row_pattern.match(joined):
            _first_bad(row, r, finite)
    values = np.array(rows, dtype=float).reshape(len(rows), width)
    overflow = np.isinf(values)
    if overflow.any():  # inf from a decimal: beyond the range of a double
        for r, c in zip(*np.nonzero(overflow)):
            if DECIMAL_PATTERN.match(rows[r][c]):
                _first_bad([rows[r][c]], int(r), finite, offset=int(c))
    return values


def _first_bad(row: Sequence[str], r: int, finite: bool, offset: int = 0) -> None:
    for c, cell in enumerate(row):
        try:
            number(cell, finite)
        except NumberError as exc:
            raise CellError(str(exc), r, c + offset) from None


class CsvFileError(ValueError):
    """A CSV file that cannot be read as text rows; one line naming the file (and the line)."""


class CsvRecords:
    """The records of a CSV file, streamed: `with CsvRecords(path, "log") as records: for start, end,
    row in records: ...`, each record with the lines it starts and ends on (1 is the first; a quoted
    field may span lines), the header included. UTF-8 text, a BOM allowed; a problem is one
    CsvFileError naming the file, the line and `what` the file is ("log", "trajectory", "input")."""

    def __init__(self, path: str | Path, what: str = "file") -> None:
        self.path = Path(path)
        self.what = what

    def __enter__(self) -> CsvRecords:
        try:
            self._handle = self.path.open(newline="", encoding="utf-8-sig")
        except OSError as exc:
            raise CsvFileError(f"{self.path}: cannot read the {self.what} ({exc.strerror or exc})") from None
        self._reader = csv.reader(self._handle, strict=True)
        return self

    def __exit__(self, *exc: object) -> None:
        self._handle.close()

    def __iter__(self) -> Iterator[tuple[int, int, list[str]]]:
        reader = self._reader
        while True:
            start = reader.line_num + 1
            try:
                row = next(reader, None)
            except UnicodeDecodeError:
                raise CsvFileError(f"{self.path}: the {self.what} is not UTF-8 text") from None
            except csv.Error as exc:
                problem = "a quoted field is not closed" if "unexpected end of data" in str(exc) else str(exc)
                raise CsvFileError(f"{self.path}:{start}: {problem}") from None
            if row is None:
                return
            yield start, reader.line_num, row


def csv_rows(path: str | Path, what: str = "file") -> list[tuple[int, list[str]]]:
    """Every row of the CSV file at `path` with the line it ends on (`CsvRecords`), all at once."""
    with CsvRecords(path, what) as records:
        return [(end, row) for _, end, row in records]
