"""Can the valve make the sweep's rigs follow the paper's moves at all? The bound of arcgen.sim.feasibility
over the 256 draws of

    arcgen sweep examples/swing_arm.yaml --experiment paper --draws 256 --vary "m=uniform(1500,5000)" \\
        --vary "valve_hz=uniform(8,25)" --vary "kq_scale=uniform(0.95,1.05)"

(default seed 1), no simulation of any controller:

    .venv/bin/python examples/feasibility.py

Prints, per experiment, how many draws need more than the full valve opening somewhere and the largest
bound on their RMS and peak error; the share of draws whose bound already exceeds the survival limit (no
controller that follows the reference without leading it saves them), with and without the first-order
valve's own lag; the least mass at which the fast move outruns the valve (over the draws, and on the
nominal rig at the flow gains' ±5 %); the compressibility slack; and the CPU time.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from arcgen.hydraulics.model import load_model
from arcgen.hydraulics.plant import PlantConfig
from arcgen.sim import feasibility
from arcgen.sweep.feasibility import sweep_bound
from arcgen.sweep.robustness import SURVIVAL_LIMIT_MM
from arcgen.sim.experiments import fast_move

MODEL = Path(__file__).resolve().parent / "swing_arm.yaml"


def main() -> None:
    started = time.process_time()
    spec = load_model(MODEL)
    limit = SURVIVAL_LIMIT_MM
    for valve_lag in (False, True):
        sb = sweep_bound(spec, valve_lag=valve_lag)
        print(f"valve lag {'kept (first order)' if valve_lag else 'left out'}:")
        for j, name in enumerate(sb.experiments):
            print(f"  {name:12s} {int(sb.infeasible[:, j].sum()):3d} of {len(sb.draws)} draws outrun the valve; "
                  f"bound RMS max {sb.rms_mm[:, j].max():.3f} mm, peak max {sb.max_mm[:, j].max():.2f} mm")
        print(f"  draws no controller saves (bound RMS > {limit:g} mm): {100 * sb.doomed(limit).mean():.1f} %")
    fast = sb.rms_mm[:, sb.experiments.index("fast")]
    for lo, hi in ((2900, 3500), (3500, 4000), (4000, 4500), (4500, 5000)):
        band = (sb.masses >= lo) & (sb.masses < hi)
        print(f"  fast (valve lag kept), {lo}-{hi} kg: {int(band.sum())} draws, bound RMS p50 {np.median(fast[band]):.3f}, "
              f"max {fast[band].max():.3f} mm")
    print(f"fast move outruns the valve from {sb.lightest_infeasible('fast'):.0f} kg (lightest such draw; "
          f"heaviest draw that keeps up {sb.heaviest_feasible('fast'):.0f} kg)")
    nominal = PlantConfig.realistic(spec, spec.plant.m)
    masses = [feasibility.threshold_mass(spec, nominal.replace(kq1=nominal.kq1 * k, kq2=nominal.kq2 * k), fast_move(spec))
              for k in (0.95, 1.0, 1.05)]
    print("threshold mass on the nominal rig, kq x 0.95 / 1 / 1.05: " + " / ".join(f"{m:.0f}" for m in masses) + " kg")
    head, rod = feasibility.compressibility_slack(spec.plant, nominal)
    lead, travel = feasibility.open_loop_check(spec, nominal.replace(mass=5000.0), fast_move(spec))
    print(f"compressibility slack (worst case): {head * 1e3:.1f} mm head end, {rod * 1e3:.1f} mm rod end; "
          f"the plant pushed open at 5000 kg leads the steady follower by {lead * 1e3:.2f} mm over "
          f"{travel * 1e3:.0f} mm")
    print(f"CPU {time.process_time() - started:.1f} s")


if __name__ == "__main__":
    main()
