"""The feasibility bound of arcgen.sim.feasibility over a sweep's draws: for every draw and experiment of
`arcgen sweep MODEL --experiment paper --draws N --vary ...` (its true rigs), the least lag any cylinder
that follows the reference without leading it must have, and whether the reference outruns the valve.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from arcgen.hydraulics.model import ModelSpec
from arcgen.sim.experiments import paper_experiments
from arcgen.sim.feasibility import Rigs, bound
from arcgen.sim.rig import true_rig
from arcgen.sweep.draws import draws, parse_varies
from arcgen.sweep.plan import base_plant
from arcgen.sweep.robustness import SURVIVAL_LIMIT_MM

CHUNK = 64  # rigs bounded together (the memory of a batch: some 10 arrays of samples × rigs)
SWEEP_VARIES = ("m=uniform(1500,5000)", "valve_hz=uniform(8,25)", "kq_scale=uniform(0.95,1.05)")


@dataclass(frozen=True)
class SweepBound:
    """The bound of every draw × experiment of a sweep (`arcgen sweep`'s draws and true rigs)."""

    draws: tuple[int, ...]
    masses: np.ndarray  # (D,) kg: the drawn mass
    experiments: tuple[str, ...]
    rms_mm: np.ndarray  # (D, E): the bound on each run's RMS error
    max_mm: np.ndarray  # (D, E)
    infeasible: np.ndarray  # (D, E) bool: the reference needs more than the full opening somewhere

    def doomed(self, limit_mm: float = SURVIVAL_LIMIT_MM) -> np.ndarray:
        """(D,): draws whose worst experiment's RMS bound is over the survival limit: no (causal,
        non-leading) controller makes them survive."""
        return self.rms_mm.max(axis=1) > limit_mm

    def lightest_infeasible(self, experiment: str) -> float:
        """The least drawn mass [kg] at which `experiment` needs more than the full opening (inf: none)."""
        col = self.infeasible[:, self.experiments.index(experiment)]
        return float(self.masses[col].min()) if col.any() else float("inf")

    def heaviest_feasible(self, experiment: str) -> float:
        col = ~self.infeasible[:, self.experiments.index(experiment)]
        return float(self.masses[col].max()) if col.any() else float("nan")


def sweep_bound(spec: ModelSpec, n_draws: int = 256, seed: int = 1, varies: Sequence[str] = SWEEP_VARIES,
                valve: str | None = None, valve_lag: bool = False) -> SweepBound:
    """The bound over the draws of `arcgen sweep MODEL --experiment paper --draws N --vary ...` (its
    rigs: `arcgen.sweep.plan.base_plant` and `arcgen.sim.rig.true_rig` of each draw)."""
    base = base_plant(spec, valve)
    sweep_draws = draws(seed, n_draws, parse_varies(varies))
    experiments = paper_experiments(spec, 0)
    dt = spec.controller.Ts
    shape = (len(sweep_draws), len(experiments))
    rms, peak, infeasible = np.zeros(shape), np.zeros(shape), np.zeros(shape, dtype=bool)
    for j, e in enumerate(experiments):
        configs = [true_rig(base, spec.plant, d.as_dict(), e.mass) for d in sweep_draws]
        for order in sorted({c.valve_order for c in configs}):  # one plant structure at a time
            same = [i for i, c in enumerate(configs) if c.valve_order == order]
            for at in range(0, len(same), CHUNK):
                rows = same[at:at + CHUNK]
                rigs = Rigs.of(spec.plant, [configs[i] for i in rows], spec.controller.xv_max)
                b = bound(rigs, e.trajectory, dt, valve_lag=valve_lag)
                rms[rows, j], peak[rows, j], infeasible[rows, j] = b.rms_mm, b.max_mm, b.infeasible.any(axis=0)
    masses = np.array([d.as_dict().get("m", spec.plant.m) for d in sweep_draws])
    return SweepBound(tuple(d.index for d in sweep_draws), masses, tuple(e.name for e in experiments), rms, peak,
                      infeasible)
