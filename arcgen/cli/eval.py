"""`arcgen eval`: a build evaluated on every row of a CSV file, streamed in chunks, the output written
atomically (arcgen.codegen.files.AtomicOutput)."""

from __future__ import annotations

import argparse
import contextlib
import csv
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from arcgen.cli import COMMANDS, UsageError
from arcgen.hydraulics.interface import REF_NAMES, THETA_NAMES, Y_NAMES
from arcgen.hydraulics import numbers

if TYPE_CHECKING:
    from arcgen.runtime import StepFunction


@dataclass(frozen=True)
class EvalColumns:
    """The CSV columns of `arcgen eval`, all read from the build's verified interface: the input
    columns of each array that is not a state (ref, y, …) and of each state (theta_hat, …), in
    argument order, and the written ones (the outputs, the next states, status)."""

    arrays: tuple[tuple[str, tuple[str, ...]], ...]  # (name, entries) of the arrays that are not states
    states: tuple[tuple[str, tuple[str, ...]], ...]  # (name, entries) of the states
    outputs: tuple[str, ...]  # the step's outputs in the manifest's order
    next_state: tuple[str, ...]

    @classmethod
    def of(cls, step: StepFunction) -> EvalColumns:
        states = {s.name for s in step.states}
        return cls(tuple((g, step.entries[g]) for g in step.input_names if g not in states),
                   tuple((s.name, step.entries[s.name]) for s in step.states), tuple(step.outputs), step.next_names)

    @property
    def plain(self) -> tuple[str, ...]:
        return tuple(e for _, entries in self.arrays for e in entries)

    @property
    def state_columns(self) -> tuple[str, ...]:
        return tuple(e for _, entries in self.states for e in entries)

    @property
    def written(self) -> tuple[str, ...]:
        return (*self.outputs, *self.next_state, "status")

    def split(self, values: np.ndarray, groups: tuple[tuple[str, tuple[str, ...]], ...]) -> dict[str, np.ndarray]:
        """The columns of `values` (rows, Σ entries) as one array per group, by name."""
        out, start = {}, 0
        for name, entries in groups:
            out[name] = values[:, start:start + len(entries)]
            start += len(entries)
        return out


def add_parser(sub: argparse._SubParsersAction) -> None:
    ev = sub.add_parser("eval", help=COMMANDS["eval"][2])
    ev.add_argument("build_dir", type=Path)
    ev.add_argument("--backend", choices=("python", "c"), default="python")
    ev.add_argument("--input", type=Path, required=True, help="CSV with a column per input entry of the build "
                    "(the paper's law: " + ",".join(REF_NAMES + Y_NAMES + THETA_NAMES) + ")")
    ev.add_argument("--output", type=Path, required=True)
    ev.add_argument("--carry-theta", action="store_true",
                    help="start theta_hat (and every other state of the law, such as the valve step's spool "
                         "estimate) at its initial value and carry it from row to row (replay a logged run)")
    ev.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Stream the input CSV in chunks of CHUNK_ROWS rows into a private temp file beside the output,
    which replaces the output only when every row has been computed and written."""
    from arcgen.codegen import files
    from arcgen.runtime import load

    step = load(args.build_dir, backend=args.backend)
    columns = EvalColumns.of(step)
    with _CsvInput(args.input, columns, carry_theta=args.carry_theta) as source, files.AtomicOutput(args.output) as out:
        writer = csv.writer(out.handle, lineterminator="\n")
        writer.writerow(source.header + list(columns.written))
        out.handle.flush()
        states = step.initial_states()
        for rows, lines in source.chunks():
            arrays = columns.split(source.values(rows, lines, columns.plain), columns.arrays)
            if args.carry_theta:
                if source.unused:
                    source.values(rows, lines, source.unused)  # checked like the others, then not used
                reals, status = [], []
                for i in range(len(rows)):
                    result = step.step(**{k: v[i] for k, v in arrays.items()}, **states)
                    states = step.next_states(result)
                    reals.append([*(getattr(result, o) for o in columns.outputs),
                                  *(v for name, _ in columns.states for v in np.ravel(states[name]))])
                    status.append(result.status)
            else:
                given = columns.split(source.values(rows, lines, columns.state_columns), columns.states)
                batch = step.step_batch(**arrays, **given)
                nexts = step.next_states(batch)
                reals = np.column_stack([*(np.asarray(getattr(batch, o), dtype=float) for o in columns.outputs),
                                         *(np.asarray(nexts[name], dtype=float).reshape(len(rows), -1)
                                           for name, _ in columns.states)]).tolist()
                status = np.asarray(batch.status).tolist()
            for row, values, bits in zip(rows, reals, status):
                writer.writerow([*row, *map(_number, values), str(int(bits))])
            out.handle.flush()
    return 0


# Rows read, computed and written at a time: memory stays bounded whatever the length of the file.
CHUNK_ROWS = 16384


class _CsvInput:
    """The input CSV (arcgen.hydraulics.numbers.CsvRecords: UTF-8, a BOM allowed): header checked on
    entry, then the non-blank rows in chunks, each cell a number by the one number policy, where the
    non-finite words a logger writes for a failed sensor ("nan", "inf", ...) are numbers too (the
    step answers them with status 1, ARC_SPEC §3)."""

    def __init__(self, path: Path, columns: EvalColumns, carry_theta: bool) -> None:
        self.path = path
        self.columns = columns
        self.carry_theta = carry_theta

    def __enter__(self) -> _CsvInput:
        with contextlib.ExitStack() as stack:
            try:
                self._records = iter(stack.enter_context(numbers.CsvRecords(self.path, "input")))
            except numbers.CsvFileError as exc:
                raise UsageError(str(exc)) from None
            first = self._next_record()
            if first is None:
                raise UsageError(f"{self.path}: empty file, expected a header row")
            self._header_line, self.header = first
            self._check_header()
            self._pending = self._next_data_row()
            if self._pending is None:
                raise UsageError(f"{self.path}: no data rows, only a header")
            self._file = stack.pop_all()  # open until __exit__
        return self

    def __exit__(self, *exc: object) -> None:
        self._file.close()

    def _next_record(self) -> tuple[int, list[str]] | None:
        """The next record and the line it ends on, or None at the end of the file."""
        try:
            item = next(self._records, None)
        except numbers.CsvFileError as exc:
            raise UsageError(str(exc)) from None
        return None if item is None else (item[1], item[2])

    def _next_data_row(self) -> tuple[list[str], int] | None:
        while (item := self._next_record()) is not None:
            end, row = item
            if row:
                if len(row) != len(self.header):
                    raise UsageError(f"{self.path}:{end}: {len(row)} fields, the header has {len(self.header)}")
                return row, end
        return None

    def _check_header(self) -> None:
        self.header = [h.strip() for h in self.header]
        seen: dict[str, int] = {}
        for i, name in enumerate(self.header, 1):
            if name in seen:
                raise UsageError(f"{self.path}:1: column '{numbers.shown(name)}' appears twice (columns {seen[name]} "
                                 f"and {i})")
            if name in self.columns.written:
                raise UsageError(f"{self.path}:1: column '{numbers.shown(name)}' is an output column of eval; "
                                 "rename or drop it")
            seen[name] = i
        c = self.columns
        needed = c.plain + (() if self.carry_theta else c.state_columns)
        # --carry-theta: state columns that are present are not used, but copied to the output as they
        # are, so their cells must be numbers like every other input cell
        self.unused = tuple(name for name in c.state_columns if self.carry_theta and name in seen)
        missing = [c for c in needed if c not in seen]
        if missing:
            raise UsageError(f"{self.path}:{self._header_line}: missing column(s) {', '.join(missing)}")
        self._index = {name: i - 1 for name, i in seen.items()}

    def chunks(self) -> Iterator[tuple[list[list[str]], list[int]]]:
        """The data rows, at most CHUNK_ROWS at a time, with the line each ends on."""
        while self._pending is not None:
            rows, lines = [], []
            while self._pending is not None and len(rows) < CHUNK_ROWS:
                rows.append(self._pending[0])
                lines.append(self._pending[1])
                self._pending = self._next_data_row()
            yield rows, lines

    def values(self, rows: list[list[str]], lines: list[int], columns: tuple[str, ...]) -> np.ndarray:
        """The cells of `columns` as an (n, len(columns)) array; a cell that is not a number is refused."""
        index = [self._index[c] for c in columns]
        try:
            return numbers.table([[row[i] for i in index] for row in rows], finite=False)
        except numbers.CellError as exc:
            raise UsageError(f"{self.path}:{lines[exc.row]}: column {columns[exc.column]}: {exc}") from None


def _number(value: float) -> str:
    """A result as text: the shortest repr that reads back to the same double."""
    return repr(float(value)) if math.isfinite(value) else str(value)
