"""The host side of `make mcu` (examples/mcu/Makefile).

    python -m arcgen.targets.mcu rows MODEL BUILD_DIR --out DIR   mcu_rows.h and expected.txt
    python -m arcgen.targets.mcu check DIR --name NAME CORE...     compare the runs, print the figures
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from arcgen.targets.mcu.backend import (CORES, EXPECTED, McuError, check, format_report, host_results, render_rows,
                                         row_columns)
from arcgen.targets.mcu.rows import input_rows
from arcgen.codegen.ir import StepIR
from arcgen.hydraulics.model import ModelError, load_model


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m arcgen.targets.mcu", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    rows = sub.add_parser("rows", help="write the harness's input rows and the host float build's results")
    rows.add_argument("model", type=Path)
    rows.add_argument("build_dir", type=Path, help="the float build of the model (arcgen build --precision float)")
    rows.add_argument("--out", type=Path, required=True)
    chk = sub.add_parser("check", help="compare the cores' runs with the host and print the figures")
    chk.add_argument("dir", type=Path)
    chk.add_argument("--name", required=True, help="the model's name (the step's prefix)")
    chk.add_argument("cores", nargs="+", choices=sorted(CORES))
    args = parser.parse_args(argv)
    try:
        if args.command == "rows":
            spec = load_model(args.model)
            ir = StepIR.from_json((args.build_dir / f"{spec.name}.ir.json").read_text())
            table = input_rows(spec, columns=row_columns(ir))
            files = render_rows(ir, table)
            expected = "\n".join(host_results(args.build_dir, table)) + "\n"
            args.out.mkdir(parents=True, exist_ok=True)
            # expected.txt first: the header, newer, is then up to date for make (its rule has no recipe)
            (args.out / EXPECTED).write_text(expected)
            for file, data in files.items():
                (args.out / file).write_bytes(data)
            print(f"{args.out}: {len(table)} rows for the harness and the host float build's results")
        else:
            print(format_report(check(args.dir, args.cores, args.name)))
    except (ModelError, McuError, OSError, ValueError) as exc:
        print(f"arcgen: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
