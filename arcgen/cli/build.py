"""`arcgen build`: the model file's step functions, every backend, into OUT/<name>/, with the loop check,
and the velocity estimate the check assumes into OUT/<name>_velocity/ (arcgen.hydraulics.velocity)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from arcgen.cli import COMMANDS
from arcgen.hydraulics.model import load_model


def add_parser(sub: argparse._SubParsersAction) -> None:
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
    build.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    spec = load_model(args.model)  # first: a wrong file is one line without the generator's imports
    for warning in spec.warnings:
        print(f"arcgen: {warning}", file=sys.stderr)
    from arcgen.hydraulics.pipeline import build
    from arcgen.hydraulics.velocity import estimate_kind, velocity_law
    from arcgen.sim.loopcheck import check_build

    result = build(spec, args.out, precision=args.precision, fmu=args.fmu, loop_check=check_build)
    total = sum(result.seconds.values())
    print(f"{result.path}: {result.ir.ops_after_cse} ops ({result.ir.ops_before_cse} before CSE), "
          f"{args.precision}{f', FMI {args.fmu}.0 FMU' if args.fmu else ''}, {total:.2f} s")
    print(f"{result.path}: {result.loop.summary()}")
    estimate = build(spec, args.out, precision=args.precision, law=velocity_law)
    kind, hz, key = estimate_kind(spec)
    print(f"{estimate.path}: the velocity estimate y[1] the loop check assumes: "
          f"{'pressure-aided observer' if kind == 'observer' else 'filtered difference'} at {hz:g} Hz "
          f"({key if key != 'default' else 'the default'}), {estimate.ir.ops_after_cse} ops")
    if args.margins:
        print(result.loop.table())
    message = result.loop.warning()
    if message is not None:
        print(f"arcgen: {args.model.name}: {message}", file=sys.stderr)
    return 0
