"""A designed law on the simulated rig: what the margins cannot say.

`arcgen design` holds a phase margin at every corner of the loop linearised about θ̂ = θ0. That
says nothing of the adaptation at large errors, nor of the offset a law leaves at rest; a law can
hold 43° at every corner and still end its slow move millimetres off, an estimate run to its
bound (the valve step with a second-order valve: docs/beyond-the-paper.md). So the design ends with
ARC alone on the paper's three moves against the rig `arcgen sim` simulates (its valve the model
file's), on the compiled loop (about a second), and says what a user should know before the rig:
each move's RMS error, the largest offset at rest, a θ̂ that ends at a bound, a run that diverges.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from arcgen.hydraulics.model import ModelSpec
from arcgen.hydraulics.plant import PlantConfig
from arcgen.sim.controllers import AdaptiveController
from arcgen.sim.experiments import paper_experiments, run_experiments, run_metrics
from arcgen.sim.sensors import SensorConfig

SEED = 1  # the noise of `arcgen sim`'s default run, so that its report shows the same numbers
OFFSET_RESOLUTIONS = 10.0  # an offset at rest beyond this many steps of the position sensor is worth a warning
AT_BOUND = 1e-9  # relative to the bounds' span: an estimate this close to a bound is at it


@dataclass(frozen=True)
class MoveResult:
    """One move: RMS and final error [mm], the adapted θ̂ entries at a bound at its end (1-based)."""

    name: str
    rms_mm: float
    final_mm: float
    diverged: bool
    at_bound: tuple[int, ...]


@dataclass(frozen=True)
class RigCheck:
    """The moves' results and the offset worth a warning [mm] (OFFSET_RESOLUTIONS steps of the sensor)."""

    moves: tuple[MoveResult, ...]
    offset_limit_mm: float

    def summary(self) -> str:
        """One line: each move's RMS error and the largest offset at rest."""
        worst = max(self.moves, key=lambda m: m.final_mm)
        return ("on the simulated rig (arcgen sim, ARC, seed 1): RMS "
                + ", ".join(f"{m.name} {m.rms_mm:.3g}" for m in self.moves)
                + f" mm; at rest {worst.final_mm:.3g} mm off at most ({worst.name})")

    def problem(self) -> str | None:
        """What went wrong on the rig, as a phrase ("ends the slow move 7.04 mm off with θ̂2 at its
        bound"), or None when every move settles inside the bounds."""
        diverged = [m.name for m in self.moves if m.diverged]
        if diverged:
            return f"diverges on the {', '.join(diverged)} move(s)"
        off = [m for m in self.moves if m.final_mm > self.offset_limit_mm]
        bound = sorted({j for m in self.moves for j in m.at_bound})
        worst = max(off, key=lambda m: m.final_mm) if off else None
        parts = [f"ends the {worst.name} move {worst.final_mm:.3g} mm off"] if worst else []
        if bound:
            parts.append(f"{', '.join(f'θ̂{j}' for j in bound)} at {'its bound' if len(bound) == 1 else 'their bounds'}")
        return " with ".join(parts) or None

    def warning(self) -> str | None:
        """What the margins did not show, in one line, or None."""
        problem = self.problem()
        if problem is None:
            return None
        if any(m.diverged for m in self.moves):
            why = "the margins hold about θ0 but not along the moves; check it with arcgen sim before the rig"
        elif any(m.at_bound for m in self.moves):
            why = ("the margins hold about θ0, the adaptation drifts (docs/beyond-the-paper.md); check it with "
                   "arcgen sim (theta.png) before the rig, or lower that θ's γ (with the valve step, or raise k4)")
        else:
            problem += " at rest"
            why = "the margins hold, the tracking does not settle; check it with arcgen sim before the rig"
        return f"on the simulated rig the designed law {problem}: {why}"


def check_on_rig(spec: ModelSpec, step: Any) -> RigCheck:
    """ARC (`step`, a loaded build of `spec` with its C backend) on the paper's moves against the
    simulated rig, on the compiled loop."""
    plant = PlantConfig.realistic(spec, spec.plant.m)
    sensors = SensorConfig.rig(spec)
    experiments = paper_experiments(spec, SEED)
    logs = run_experiments(spec, experiments, {"ARC": lambda n: AdaptiveController(step)}, plant, sensors,
                           loop="compiled")
    adapted = [(j, t) for j, t in enumerate(spec.controller.theta) if t.gamma > 0.0]
    moves = []
    for log in logs:
        metrics = run_metrics(log, spec.controller.xv_max)
        final = log.theta[-1]
        at_bound = tuple(j + 1 for j, t in adapted
                         if min(final[j] - t.min, t.max - final[j]) <= AT_BOUND * (t.max - t.min))
        moves.append(MoveResult(log.run.experiment, metrics["rms_error_mm"], metrics["final_error_mm"],
                                bool(log.diverged), at_bound))
    return RigCheck(tuple(moves), OFFSET_RESOLUTIONS * sensors.position_resolution * 1e3)

