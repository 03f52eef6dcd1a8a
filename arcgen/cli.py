"""The `arcgen` command: build, eval, sim, plant, identify."""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

import numpy as np

from arcgen.identify.cli import add_parser as add_identify_parser
from arcgen.model import ModelError, load_model
from arcgen.plantgen import add_parser as add_plant_parser
from arcgen.sim.cli import add_parser as add_sim_parser
from arcgen.sweep.cli import add_parser as add_sweep_parser
from arcgen.sweep.cli import add_tune_parser

REF_COLUMNS = ("x1d", "dx1d", "ddx1d", "dddx1d")
Y_COLUMNS = ("x1", "x2", "P1", "P2")
THETA_COLUMNS = tuple(f"theta{i}" for i in range(1, 7))
OUTPUT_COLUMNS = ("xv", "xv_raw", "e1", "z2", "z3", "alpha2", "alpha3",
                  *(f"theta{i}_next" for i in range(1, 7)), "status")


class UsageError(Exception):
    """A problem with the command line or its files; one line for the user."""


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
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


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="arcgen", description=__doc__)
    parser.add_argument("--version", action="version", version=f"arcgen {_version()}")
    sub = parser.add_subparsers(required=True, metavar="COMMAND")

    build = sub.add_parser("build", help="generate the Python and C step functions of a model file")
    build.add_argument("model", type=Path, help="the model file (YAML)")
    build.add_argument("--out", type=Path, default=Path("generated"), help="output folder (default: generated)")
    build.add_argument("--precision", choices=("double", "float"), default="double",
                       help="real type of the generated C (default: double)")
    build.add_argument("--fmu", type=int, choices=(2, 3),
                       help="also write <name>.fmu, a Co-Simulation FMU of this FMI version (needs FMPy's headers)")
    build.set_defaults(func=_build)

    ev = sub.add_parser("eval", help="evaluate a build on every row of a CSV file")
    ev.add_argument("build_dir", type=Path)
    ev.add_argument("--backend", choices=("python", "c"), default="python")
    ev.add_argument("--input", type=Path, required=True, help="CSV with columns " + ",".join(
        REF_COLUMNS + Y_COLUMNS + THETA_COLUMNS))
    ev.add_argument("--output", type=Path, required=True)
    ev.add_argument("--carry-theta", action="store_true",
                    help="start theta_hat at theta0 and carry it from row to row (replay a logged run)")
    ev.set_defaults(func=_eval)

    add_sim_parser(sub)
    add_sweep_parser(sub)
    add_tune_parser(sub)
    add_plant_parser(sub)
    add_identify_parser(sub)
    return parser


def _version() -> str:
    """The installed package's version (pyproject.toml)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("arcgen")
    except PackageNotFoundError:
        return "unknown (not installed)"


def _build(args: argparse.Namespace) -> int:
    from arcgen.build import build

    spec = load_model(args.model)
    result = build(spec, args.out, precision=args.precision, fmu=args.fmu)
    total = sum(result.seconds.values())
    print(f"{result.path}: {result.ir.ops_after_cse} ops ({result.ir.ops_before_cse} before CSE), "
          f"{args.precision}{f', FMI {args.fmu}.0 FMU' if args.fmu else ''}, {total:.2f} s")
    return 0


def _eval(args: argparse.Namespace) -> int:
    from arcgen.runtime import load

    step = load(args.build_dir, backend=args.backend)
    header, rows, lines = _read_csv(args.input, carry_theta=args.carry_theta)
    values = np.array([[_cell(row, header, c, line, args.input) for c in REF_COLUMNS + Y_COLUMNS]
                       for line, row in zip(lines, rows)], dtype=float).reshape(len(rows), 8)
    ref, y = values[:, :4], values[:, 4:]
    if args.carry_theta:
        results = []
        theta = step.theta0
        for i in range(len(rows)):
            result = step.step(ref[i], y[i], theta)
            results.append(result)
            theta = result.theta_next
        table = [[*r[:7], *r.theta_next, r.status] for r in results]
    else:
        theta = np.array([[_cell(row, header, c, line, args.input) for c in THETA_COLUMNS]
                          for line, row in zip(lines, rows)], dtype=float).reshape(len(rows), 6)
        batch = step.step_batch(ref, y, theta)
        table = [[*(float(v[i]) for v in batch[:7]), *batch.theta_next[i], int(batch.status[i])]
                 for i in range(len(rows))]
    _write_csv(args.output, header, rows, table)
    return 0


def _read_csv(path: Path, carry_theta: bool) -> tuple[list[str], list[list[str]], list[int]]:
    """Header, the non-blank rows and the line of the file each row ends on."""
    rows: list[list[str]] = []
    lines: list[int] = []
    try:
        with path.open(newline="", encoding="utf-8-sig") as handle:
            reader = csv.reader(handle)
            header = next(reader, None)
            for row in reader:
                if row:
                    rows.append(row)
                    lines.append(reader.line_num)
    except OSError as exc:
        raise UsageError(f"{path}: cannot read ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise UsageError(f"{path}: not UTF-8 text") from None
    except csv.Error as exc:
        raise UsageError(f"{path}:{reader.line_num}: {exc}") from None
    if header is None:
        raise UsageError(f"{path}: empty file, expected a header row")
    header = [h.strip() for h in header]
    needed = REF_COLUMNS + Y_COLUMNS + (() if carry_theta else THETA_COLUMNS)
    missing = [c for c in needed if c not in header]
    if missing:
        raise UsageError(f"{path}: missing column(s) {', '.join(missing)}")
    for line, row in zip(lines, rows):
        if len(row) != len(header):
            raise UsageError(f"{path}:{line}: {len(row)} fields, the header has {len(header)}")
    return header, rows, lines


def _cell(row: list[str], header: list[str], column: str, line: int, path: Path) -> float:
    text = row[header.index(column)].strip()
    try:
        return float(text)
    except ValueError:
        raise UsageError(f"{path}:{line}: column {column}: {text!r} is not a number") from None


def _write_csv(path: Path, header: list[str], rows: list[list[str]], table: list[list[float]]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with tmp.open("w", newline="") as handle:
            writer = csv.writer(handle, lineterminator="\n")
            writer.writerow(header + list(OUTPUT_COLUMNS))
            for row, values in zip(rows, table):
                *reals, status = values
                writer.writerow(row + [_number(v) for v in reals] + [str(int(status))])
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)


def _number(value: float) -> str:
    return repr(float(value)) if math.isfinite(value) else str(value)


if __name__ == "__main__":
    sys.exit(main())
