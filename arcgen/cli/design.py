"""`arcgen design`: kp, k2, k3 (and the valve step's k4, k5) from the loop's margins at every corner
(arcgen.sim.design), written into the model file's own text, and the designed file's build checked."""

from __future__ import annotations

import math

from arcgen.sim.design import (DEFAULT_PHASE_MARGIN, DesignError, Search, design, design_valves,
                               designed_model, parse_range)
from arcgen.hydraulics.gains import value as gain_value
from arcgen.sim import design as design_module


def add_parser(subparsers) -> None:
    """The `design` sub-command."""
    import argparse
    from pathlib import Path

    parser = subparsers.add_parser(
        "design", help="choose kp, k2, k3 from the loop's margins at every corner (seconds)",
        description=design_module.__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="The valves: every combination of the --valve-bandwidth range's ends, the --valve-order values and "
               "(order 2) the --valve-damping range's ends; by default the model file's plant.valve (or the "
               "paper's first-order 10 Hz one).")
    parser.add_argument("model", type=Path, help="the model file (YAML)")
    parser.add_argument("--out", type=Path, required=True, metavar="DESIGNED.yaml",
                        help="the model file with the designed gains (every other line kept)")
    parser.add_argument("--phase-margin", type=float, default=None, metavar="DEG",
                        help=f"least phase margin at every corner (default: {DEFAULT_PHASE_MARGIN:g})")
    parser.add_argument("--valve-bandwidth", metavar="LO..HI", help="valve bandwidths [Hz, or with units]")
    parser.add_argument("--valve-order", metavar="1,2", help="valve orders, comma-separated")
    parser.add_argument("--valve-damping", metavar="LO..HI", help="damping ratios of a second-order valve")
    parser.add_argument("--quiet", action="store_true", help="no progress messages")
    parser.set_defaults(func=run)


def run(args) -> int:
    """`arcgen design`; returns the exit code (2 with one line for bad input or no design)."""
    import sys
    import tempfile
    import time

    from arcgen.codegen.files import write_file
    from arcgen.hydraulics.model import load_model, parse_model

    def say(message: str) -> None:
        if not args.quiet:
            print(message, file=sys.stderr, flush=True)

    started = time.process_time()
    spec = load_model(args.model)
    try:
        target = DEFAULT_PHASE_MARGIN if args.phase_margin is None else args.phase_margin
        if not 0.0 < target < 90.0:
            raise ValueError(f"--phase-margin {target:g}: must be between 0 and 90 degrees")
        bandwidth = None if args.valve_bandwidth is None else parse_range(args.valve_bandwidth, "frequency",
                                                                           "--valve-bandwidth")
        damping = None if args.valve_damping is None else parse_range(args.valve_damping, "number", "--valve-damping")
        orders = None
        if args.valve_order is not None:
            words = [w.strip() for w in args.valve_order.split(",")]
            if not words or any(w not in ("1", "2") for w in words):
                raise ValueError(f"--valve-order {args.valve_order!r}: expected 1, 2 or 1,2")
            orders = [int(w) for w in words]
    except ValueError as exc:
        print(f"arcgen: {exc}", file=sys.stderr)
        return 2
    valves, _ = design_valves(spec, bandwidth, orders, damping)
    text = args.model.read_text(encoding="utf-8")
    search = Search(spec, valves)
    try:
        result = design(spec, valves, target, say, search)
    except DesignError as exc:
        # the default target out of reach: design for the most the loop holds at every corner, and say so
        # (an explicit --phase-margin is a requirement: refused)
        if args.phase_margin is not None or exc.reachable is None or exc.reachable < 1.0:
            raise
        target = float(math.floor(exc.reachable))
        more = ("" if spec.controller.valve_step is not None else
                "; the valve step (controller.valve_step, beyond the paper) holds more")
        print(f"arcgen: warning: {DEFAULT_PHASE_MARGIN:g}° is out of reach at {spec.name}'s corners (the most is "
              f"{exc.reachable:.1f}°): designed for {target:g}°; narrow the θ bounds{more}", file=sys.stderr)
        result = design(spec, valves, target, say, search)  # the same corners and law: no second derivation
    # the generated code of the designed file, checked at the same corners (the margins printed are its
    # own), then on the simulated rig; a valve step that does not settle there is designed again on
    # faster inner rays, and the first that holds the target and settles is taken
    from arcgen.hydraulics.pipeline import build
    from arcgen.runtime import load
    from arcgen.sim.loopcheck import check_build
    from arcgen.sim.rigcheck import check_on_rig

    def checked(result):
        out_text = designed_model(text, args.model.name, result, valves)
        designed = parse_model(out_text, source=args.out.name)
        with tempfile.TemporaryDirectory(prefix=".arcgen-design-") as folder:
            built = build(designed, folder)
            check = check_build(designed, built.path, valves)
            say("design: the designed law on the simulated rig (the paper's three moves, compiled loop)")
            return out_text, check, check_on_rig(designed, load(built.path, backend="c"))

    out_text, check, on_rig = checked(result)
    inner = result.gains.keys() - set(design_module.GAINS)
    if on_rig.problem() is not None and inner:
        for ray in design_module.SETTLING_RAYS[len(inner)]:
            try:
                faster = design(spec, valves, target, say, search, rays=(ray,))
            except DesignError:
                continue
            candidate = checked(faster)
            if candidate[1].passes(target) and candidate[2].problem() is None:
                rays = ", ".join(f"{n} = {r:g}·ω" for n, r in zip(sorted(inner), ray))
                print(f"arcgen: the design on the usual rays does not settle on the simulated rig "
                      f"({on_rig.problem()}); with faster inner steps ({rays}) it does and holds {target:g}°: "
                      "designed so", file=sys.stderr)
                result, (out_text, check, on_rig) = faster, candidate
                break
    write_file(args.out, out_text)
    worst = check.worst
    print(", ".join(f"{n} = {v:.3g} 1/s" for n, v in result.gains.items())
          + f" (were {', '.join(f'{gain_value(spec, n):.3g}' for n in result.gains)})")
    print(f"generated code of {args.out.name}: {check.summary()}")
    if not check.passes(target):
        print(f"arcgen: warning: the built step misses the target at {worst.corner.label()} "
              f"({worst.phase_margin:.1f}°)", file=sys.stderr)
    if result.bounds_limit:
        print(result.bounds_limit)
    print(f"generated code of {args.out.name}: {on_rig.summary()}")
    rig_warning = on_rig.warning()
    if rig_warning is not None:
        print(f"arcgen: warning: {rig_warning}", file=sys.stderr)
    say(f"wrote {args.out} ({result.evaluations} candidate evaluations, {time.process_time() - started:.1f} s CPU)")
    return 0
