"""The `arcgen` command: new, build, design, eval, sim, sweep, tune, plant, identify."""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import re
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from arcgen.hydraulics.interface import REF_NAMES, THETA_NAMES, Y_NAMES
from arcgen.hydraulics.model import ModelError, load_model, printable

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


class UsageError(Exception):
    """A problem with the command line or its files; one line for the user."""


# Every command: the module that adds its parser, the function there, and its one-line help. Only the
# command given is imported (its modules load sympy, numpy, matplotlib, dask...): `arcgen --version`
# and `arcgen --help` import none of them.
COMMANDS: dict[str, tuple[str, str, str]] = {
    "new": ("arcgen.cli.new", "add_parser", "write a model file from a cylinder's and a valve's datasheet numbers"),
    "build": ("arcgen.cli", "_add_build", "generate the Python and C step functions of a model file"),
    "design": ("arcgen.sim.design", "add_parser", "choose kp, k2, k3 from the loop's margins at every corner (seconds)"),
    "eval": ("arcgen.cli", "_add_eval", "evaluate a build on every row of a CSV file"),
    "sim": ("arcgen.cli.sim", "add_parser", "simulate ARC, DRC and PID in closed loop with a nonlinear cylinder"),
    "sweep": ("arcgen.cli.sweep", "add_parser",
              "Monte-Carlo robustness sweep of ARC, DRC and PID over the true rig's parameters"),
    "tune": ("arcgen.cli.sweep", "add_tune_parser",
             "choose ARC gains that minimise the p95 RMS error over a robustness sweep"),
    "plant": ("arcgen.cli", "_add_plant", "generate the C simulation plant (1)-(3) of a model file"),
    "identify": ("arcgen.cli.identify", "add_parser", "estimate kq1, kq2, beta_e, m, b, Fc of a model file from rig logs"),
}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    command = next((a for a in argv if not a.startswith("-")), None)
    parser = _parser(command)
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (ModelError, UsageError) as exc:
        print(f"arcgen: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:  # the runtime's errors: no compiler, not a build, ...
        print(f"arcgen: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:  # e.g. an output folder that is a file or not writable
        print(f"arcgen: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


def _parser(command: str | None = None) -> argparse.ArgumentParser:
    """The command line; only `command`'s own parser is built in full (COMMANDS)."""
    import importlib

    parser = argparse.ArgumentParser(prog="arcgen", description=__doc__)
    parser.add_argument("--version", action="version", version=f"arcgen {_version()}")
    sub = parser.add_subparsers(required=True, metavar="COMMAND")
    for name, (module, function, help_text) in COMMANDS.items():
        if name == command:
            getattr(importlib.import_module(module), function)(sub)
        else:
            sub.add_parser(name, help=help_text)
    return parser


def _add_build(sub: argparse._SubParsersAction) -> None:
    build = sub.add_parser("build", help=COMMANDS["build"][2])
    build.add_argument("model", type=Path, help="the model file (YAML)")
    build.add_argument("--out", type=Path, default=Path("generated"), help="output folder (default: generated)")
    build.add_argument("--precision", choices=("double", "float"), default="double",
                       help="real type of the generated C (default: double)")
    build.add_argument("--fmu", type=int, choices=(2, 3),
                       help="also write <name>.fmu, a Co-Simulation FMU of this FMI version (needs FMPy's headers)")
    build.add_argument("--margins", action="store_true",
                       help="print the loop's margins at every corner (θ1, θ3 bounds × speed × valve), not only "
                            "the worst")
    build.set_defaults(func=_build)


def _add_eval(sub: argparse._SubParsersAction) -> None:
    ev = sub.add_parser("eval", help=COMMANDS["eval"][2])
    ev.add_argument("build_dir", type=Path)
    ev.add_argument("--backend", choices=("python", "c"), default="python")
    ev.add_argument("--input", type=Path, required=True, help="CSV with a column per input entry of the build "
                    "(the paper's law: " + ",".join(REF_NAMES + Y_NAMES + THETA_NAMES) + ")")
    ev.add_argument("--output", type=Path, required=True)
    ev.add_argument("--carry-theta", action="store_true",
                    help="start theta_hat (and every other state of the law, such as the valve step's spool "
                         "estimate) at its initial value and carry it from row to row (replay a logged run)")
    ev.set_defaults(func=_eval)


def _add_plant(sub: argparse._SubParsersAction) -> None:
    plant = sub.add_parser(
        "plant", help="generate the C simulation plant (1)-(3) of a model file",
        description="Generate <name>_plant.h/.c: the nonlinear cylinder (1)-(3) with the friction and "
                    "servovalve of the simulator's realistic rig (arcgen.hydraulics.plant.PlantConfig), whose true "
                    "parameters differ from the model file's.")
    plant.add_argument("model", type=Path, help="the model file (YAML)")
    plant.add_argument("--out", type=Path, default=Path("generated"), help="output folder (default: generated)")
    plant.add_argument("--nominal", action="store_true",
                       help="true parameters = the model file's, with a 10 Hz valve (default: the realistic rig)")
    plant.add_argument("--set", dest="settings", metavar="NAME=VALUE", action="append", default=[],
                       help="change one numeric true parameter, SI units (the names are listed in the header "
                            "of the generated <name>_plant.h; Fc alone keeps the ratio Fs/Fc)")
    plant.add_argument("--fmu", type=int, choices=(2, 3),
                       help="also write <name>_plant.fmu, a Co-Simulation FMU of this FMI version")
    plant.set_defaults(func=_plant)



def _version() -> str:
    """The installed package's version (pyproject.toml)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("arcgen")
    except PackageNotFoundError:
        return "unknown (not installed)"


def _build(args: argparse.Namespace) -> int:
    spec = load_model(args.model)  # first: a wrong file is one line without the generator's imports
    for warning in spec.warnings:
        print(f"arcgen: {warning}", file=sys.stderr)
    from arcgen.hydraulics.pipeline import build
    from arcgen.sim.loopcheck import check_build

    result = build(spec, args.out, precision=args.precision, fmu=args.fmu, loop_check=check_build)
    total = sum(result.seconds.values())
    print(f"{result.path}: {result.ir.ops_after_cse} ops ({result.ir.ops_before_cse} before CSE), "
          f"{args.precision}{f', FMI {args.fmu}.0 FMU' if args.fmu else ''}, {total:.2f} s")
    print(f"{result.path}: {result.loop.summary()}")
    if args.margins:
        print(result.loop.table())
    message = result.loop.warning()
    if message is not None:
        print(f"arcgen: {args.model.name}: {message}", file=sys.stderr)
    return 0


def _eval(args: argparse.Namespace) -> int:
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


def _plant(args: argparse.Namespace) -> int:
    """`arcgen plant`: the plant of the model file with its true parameters, into `args.out`."""
    from arcgen.hydraulics.plantgen import build_plant
    from arcgen.hydraulics.plant_symbolic import default_config, nominal_config

    spec = load_model(args.model)
    config = nominal_config(spec) if args.nominal else default_config(spec)
    # the numeric parameters of the rig (arcgen.hydraulics.plant.PlantConfig); the structure stays the default's
    known = sorted(f.name for f in dataclasses.fields(config) if f.type in ("float", "float | None"))
    changes: dict[str, float] = {}
    for text in args.settings:
        name, sep, value = (part.strip() for part in text.partition("="))
        if not sep or name not in known:
            raise UsageError(f"--set {printable(text, 40)}: expected NAME=VALUE with NAME one of {', '.join(known)}")
        if not DECIMAL_PATTERN.match(value) or not math.isfinite(float(value)):
            raise UsageError(f"--set {name}: '{printable(value, 40)}' is not a finite number")
        changes[name] = float(value)
    if "Fc" in changes and "Fs" not in changes:  # the breakaway force keeps its ratio, as arcgen sim --rig Fc=
        changes["Fs"] = config.Fs * changes["Fc"] / config.Fc if config.Fc > 0 else changes["Fc"]
    try:
        config = config.replace(**changes)
        config.check()
    except ValueError as exc:
        raise UsageError(f"--set: {exc}") from None
    path = build_plant(spec, args.out, config, fmu=args.fmu)
    n_state = len(json.loads((path / "manifest.json").read_text())["state"])
    print(f"{path}: plant of {spec.source}, RK4 over the {n_state} states")
    return 0


# Rows read, computed and written at a time: memory stays bounded whatever the length of the file.
CHUNK_ROWS = 16384
# A number in an input cell: ASCII decimal (Python's float() would also take "1_000", "١٢٣" and
# "0x1p3"'s relatives), or one of the non-finite words a logger writes for a failed sensor
# ("nan", "inf", "-inf", "infinity"), which the step answers with status 1 (ARC_SPEC §3).
_DECIMAL = r"[ \t]*[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?[ \t]*"
_NON_FINITE = r"[ \t]*[+-]?(?:nan|inf|infinity)[ \t]*"
CELL_PATTERN = re.compile(rf"(?:{_DECIMAL}|{_NON_FINITE})\Z", re.IGNORECASE)
DECIMAL_PATTERN = re.compile(rf"{_DECIMAL}\Z")
# Cells joined by a character no valid cell holds: one match checks a whole row.
_SEP = "\x1f"
ROW_PATTERN = re.compile(rf"(?:{_DECIMAL}|{_NON_FINITE})(?:{_SEP}(?:{_DECIMAL}|{_NON_FINITE}))*\Z", re.IGNORECASE)


class _CsvInput:
    """The input CSV: header checked on entry, then the non-blank rows in chunks, each row checked."""

    def __init__(self, path: Path, columns: EvalColumns, carry_theta: bool) -> None:
        self.path = path
        self.columns = columns
        self.carry_theta = carry_theta

    def __enter__(self) -> _CsvInput:
        try:
            self._handle = self.path.open(newline="", encoding="utf-8-sig")
        except OSError as exc:
            raise UsageError(f"{self.path}: cannot read ({exc.strerror})") from None
        try:
            self._reader = csv.reader(self._handle, strict=True)
            first = self._next_row()
            if first is None:
                raise UsageError(f"{self.path}: empty file, expected a header row")
            self.header, _ = first
            self._check_header()
            self._pending = self._next_data_row()
            if self._pending is None:
                raise UsageError(f"{self.path}: no data rows, only a header")
        except BaseException:
            self._handle.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self._handle.close()

    def _next_row(self) -> tuple[list[str], int] | None:
        """The next record and the line it starts on, or None at the end of the file."""
        start = self._reader.line_num + 1
        try:
            row = next(self._reader, None)
        except UnicodeDecodeError:
            raise UsageError(f"{self.path}: not UTF-8 text") from None
        except csv.Error as exc:
            problem = "a quoted field is not closed" if "unexpected end of data" in str(exc) else str(exc)
            raise UsageError(f"{self.path}:{start}: {problem}") from None
        return None if row is None else (row, start)

    def _next_data_row(self) -> tuple[list[str], int] | None:
        while (item := self._next_row()) is not None:
            row, start = item
            if row:
                if len(row) != len(self.header):
                    raise UsageError(f"{self.path}:{start}: {len(row)} fields, the header has {len(self.header)}")
                return row, self._reader.line_num
        return None

    def _check_header(self) -> None:
        self.header = [h.strip() for h in self.header]
        seen: dict[str, int] = {}
        for i, name in enumerate(self.header, 1):
            if name in seen:
                raise UsageError(f"{self.path}:1: column '{_shown(name)}' appears twice (columns {seen[name]} "
                                 f"and {i})")
            if name in self.columns.written:
                raise UsageError(f"{self.path}:1: column '{_shown(name)}' is an output column of eval; "
                                 "rename or drop it")
            seen[name] = i
        c = self.columns
        needed = c.plain + (() if self.carry_theta else c.state_columns)
        # --carry-theta: state columns that are present are not used, but copied to the output as they
        # are, so their cells must be numbers like every other input cell
        self.unused = tuple(name for name in c.state_columns if self.carry_theta and name in seen)
        missing = [c for c in needed if c not in seen]
        if missing:
            raise UsageError(f"{self.path}:{self._reader.line_num}: missing column(s) {', '.join(missing)}")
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
        cells = [[row[i] for i in index] for row in rows]
        for line, row in zip(lines, cells):
            joined = _SEP.join(row)
            # a cell holding the separator itself would pass the row's one match as two cells
            if joined.count(_SEP) != len(row) - 1 or not ROW_PATTERN.match(joined):
                for column, cell in zip(columns, row):
                    _cell(cell, column, line, self.path)
        values = np.array(cells, dtype=float).reshape(len(rows), len(columns))
        overflow = np.isinf(values)
        if overflow.any():  # "1e999" reads as inf: a finite-looking cell whose value is not finite
            for r, c in zip(*np.nonzero(overflow)):
                _cell(cells[r][c], columns[c], lines[r], self.path)
        return values


def _cell(text: str, column: str, line: int, path: Path) -> float:
    """One input cell as a float, or a UsageError naming the file, line, column and the problem."""
    if not CELL_PATTERN.match(text):
        raise UsageError(f"{path}:{line}: column {column}: '{_shown(text.strip())}' is not a number")
    value = float(text)
    if math.isinf(value) and DECIMAL_PATTERN.match(text):
        raise UsageError(f"{path}:{line}: column {column}: '{_shown(text.strip())}' is beyond the range of a "
                         "double (write inf if the logger meant an infinite value)")
    return value


def _shown(text: str) -> str:
    return printable(text, 40)


def _number(value: float) -> str:
    """A result as text: the shortest repr that reads back to the same double."""
    return repr(float(value)) if math.isfinite(value) else str(value)

