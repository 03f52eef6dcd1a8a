"""How often the ±2σ intervals `arcgen identify` writes hold the truth, over seeded rigs.

    .venv/bin/python examples/identify/coverage.py [FIRST_SEED] [COUNT] [--second-order]

Draws COUNT rigs of the tests' `identify_rig` (seeds FIRST_SEED...; each its own mass, bulk
modulus, entrained air, flow gains, LuGre friction, leakage, valve, noise and sample rate),
records the five short programs on each, identifies them (refinement included) and prints, per
parameter, the error and whether the truth is inside the interval; then the coverage, and how
often the valve's order was found. `--second-order` makes every valve second order (the draw's
bandwidth, damping 0.5). Not part of `make test` (about 6 s of CPU time per rig).
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests"))

from identify_rig import random_rig, record, short_programs, truth  # noqa: E402

from arcgen.identify.logs import Log  # noqa: E402
from arcgen.identify.pipeline import identify  # noqa: E402
from arcgen.hydraulics.model import load_model  # noqa: E402

MODEL = ROOT / "examples" / "identify" / "arm.yaml"
NAMES = ("kq1", "kq2", "beta_e", "m", "b", "Fc")


def main(first: int, count: int, second_order: bool = False) -> None:
    spec = load_model(MODEL, allow_identify=True)
    inside = {n: 0 for n in NAMES}
    orders = []
    done = 0
    for seed in range(first, first + count):
        rig = random_rig(seed)
        if second_order:
            rig = dataclasses.replace(rig, plant=dataclasses.replace(rig.plant, valve_order=2, valve_damping=0.5))
        programs = short_programs()
        logs = [Log(name=f"{p.name}.csv", t=c["t"], u=c["u"], x1=c["x1"], P1=c["P1"], P2=c["P2"])
                for p, c in zip(programs, record(rig, spec.plant, programs))]
        mark = time.process_time()
        try:
            result = identify(spec, logs, lambda message: None, accept_poor_fit=True)
        except Exception as exc:  # a refusal counts as no interval
            print(f"seed {seed}: refused: {exc}")
            continue
        done += 1
        true = truth(rig)
        cells = []
        for n in NAMES:
            e = result.final[n]
            hit = abs(e.value - true[n]) <= 2.0 * e.sigma
            inside[n] += hit
            cells.append(f"{n} {100 * (e.value / true[n] - 1):+5.1f}±{200 * e.sigma / true[n]:4.1f}%{'' if hit else '!'}")
        orders.append(result.valve_order == true["valve_order"])
        poor = " POOR FIT" if result.verdict is not None and result.verdict.problems else ""
        print(f"seed {seed}: " + "  ".join(cells) + f"  valve {result.valve_hz:.1f}/{true['valve_hz']:.1f} Hz "
              f"order {result.valve_order}  ({time.process_time() - mark:.1f} s CPU){poor}", flush=True)
    if done:
        print("coverage of ±2σ: " + ", ".join(f"{n} {100 * inside[n] / done:.0f} %" for n in NAMES)
              + f"; valve order right in {sum(orders)}/{len(orders)}")


if __name__ == "__main__":
    args = [int(a) for a in sys.argv[1:] if a != "--second-order"]
    main(args[0] if args else 11, args[1] if len(args) > 1 else 10, "--second-order" in sys.argv)
