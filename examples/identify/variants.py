"""The issue's held-out rig and its one-property variants, identified and compared with the truth.

    .venv/bin/python examples/identify/variants.py [all|base|valve|noise|leakage|clock|plant|a+b ...]

Each argument names a rig of `identify_rig.variant_rig` (the roundtrip test's rig, seed 9173, with
the named properties changed: a 30 Hz second-order valve, twice the sensor noise, an internal
leakage the model file lacks, 35 % timestamp jitter with 1 % of the samples lost, another mass,
flow gains and friction; `all` is the held-out rig with every change). The five short programs are
recorded on it and identified; printed: each parameter's error at both stages and the written ±2σ
(`!` where the truth is outside it), the valve found, the leakage found, the noise estimated over
the true noise, the check's verdict and every problem it names. Not part of `make test` (about
6 s of CPU time per rig).
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests"))

from identify_rig import VARIANTS, lose_samples, record, short_programs, truth, variant_rig, write_log  # noqa: E402

from arcgen.identify.logs import read_logs  # noqa: E402
from arcgen.identify.pipeline import identify  # noqa: E402
from arcgen.hydraulics.model import load_model  # noqa: E402

MODEL = ROOT / "examples" / "identify" / "arm.yaml"
NAMES = ("kq1", "kq2", "beta_e", "m", "b", "Fc")


def run(changes: list[str]) -> None:
    spec = load_model(MODEL, allow_identify=True)
    rig, lost = variant_rig(changes)
    programs = short_programs()
    with tempfile.TemporaryDirectory() as tmp:
        paths = [write_log(Path(tmp) / f"{p.name}.csv", lose_samples(c, lost, rig.seed + i))
                 for i, (p, c) in enumerate(zip(programs, record(rig, spec.plant, programs)))]
        logs = read_logs(paths)
    mark = time.process_time()
    result = identify(spec, logs, lambda message: None, accept_poor_fit=True)
    cpu = time.process_time() - mark
    true = truth(rig)
    first = {n: e for fit in result.equation_error for n, e in fit.estimates.items()}
    print(f"[{'+'.join(changes) or 'base'}] ({cpu:.1f} s CPU)")
    for n in NAMES:
        e = result.final[n]
        hit = abs(e.value - true[n]) <= 2.0 * e.sigma
        print(f"  {n:7s} equation error {100 * (first[n].value / true[n] - 1):+6.1f} %, written "
              f"{100 * (e.value / true[n] - 1):+6.1f} ± {200 * e.sigma / true[n]:.1f} %{'' if hit else '  !'}")
    zeta = f", damping {result.zeta.value:.2f}" if result.zeta is not None else ""
    print(f"  valve: order {result.valve_order}, {result.valve_hz:.1f} Hz{zeta} (true: order {true['valve_order']}, "
          f"{true['valve_hz']:.1f} Hz" + (f", damping {true['valve_damping']:.2f})" if true["valve_order"] == 2 else ")"))
    oe = result.output_error
    if oe is not None and "Ctm" in oe.estimates:
        e = oe.estimates["Ctm"]
        print(f"  leakage beyond the model file's: {e.value:.3g} ± {2 * e.sigma:.2g} m³/(s·Pa) (true {rig.plant.Ctm:.3g})")
    sx = float(np.median([f.sigma_x for f in result.features]))
    sp = float(np.median([f.sigma_p for f in result.features]))
    print(f"  noise estimated / true: x1 {sx / rig.sigma_x:.2f}, pressures {sp / rig.sigma_p:.2f}")
    if result.verdict is not None:
        print(f"  check: {result.verdict.summary}")
        for problem in result.verdict.problems:
            print(f"  REFUSED without --accept-poor-fit: {problem}")


if __name__ == "__main__":
    for arg in sys.argv[1:] or ["all", *VARIANTS]:
        run(list(VARIANTS) if arg == "all" else [] if arg == "base" else arg.split("+"))
