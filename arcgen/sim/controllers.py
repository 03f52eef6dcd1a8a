"""Controllers as the closed loop drives them: `reset(n)`, then `command(ref, y)` once a sample.

`AdaptiveController` runs a generated step function (`arcgen.load`) on a batch of rows and keeps
θ̂ between samples: the command of sample k uses θ̂_k, and θ̂_{k+1} = theta_next (ARC_SPEC §2).
The same class runs the DRC: the step function built with Γ = 0 (`drc_variant`).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Protocol

import numpy as np

import arcgen
from arcgen.hydraulics.model import ModelSpec


class Controller(Protocol):
    """What the closed loop needs; `theta` is θ̂ of the last command, or None (not adaptive)."""

    theta: np.ndarray | None

    def reset(self, n: int) -> None: ...

    def command(self, ref: np.ndarray, y: np.ndarray) -> np.ndarray: ...


class AdaptiveController:
    """ARC or DRC: `step_function` is a loaded generated controller (it has `step_batch`). It carries
    every state of the law (θ̂, and the valve step's spool estimate) from sample to sample, and takes
    as many reference columns as the law does (x1d⁽⁴⁾ for the valve step)."""

    def __init__(self, step_function: Any) -> None:
        self.step_function = step_function
        self.theta: np.ndarray | None = None
        self.states: dict[str, np.ndarray] = {}
        self.ref_size = step_function.sizes["ref"]
        self.status = np.zeros(0, dtype=int)
        self.last: Any = None

    def reset(self, n: int) -> None:
        self.states = {k: np.asarray(v, dtype=float) for k, v in self.step_function.initial_states(n).items()}
        self.theta = self.states["theta_hat"].copy()
        self.status = np.zeros(n, dtype=int)

    def command(self, ref: np.ndarray, y: np.ndarray) -> np.ndarray:
        if ref.shape[1] < self.ref_size or np.isnan(ref[:, self.ref_size - 1]).any():
            raise ValueError(f"the controller takes {self.ref_size} reference columns (x1d and its derivatives up "
                             f"to order {self.ref_size - 1}); this reference has fewer: use a snap-limited "
                             "one (arcgen.sim.snap)")
        self.theta = self.states["theta_hat"]
        result = self.step_function.step_batch(ref=ref[:, :self.ref_size], y=y, **self.states)
        self.states = {k: np.asarray(v, dtype=float).reshape(len(y), -1)
                       for k, v in self.step_function.next_states(result).items()}
        self.status = self.status | np.asarray(result.status, dtype=int)
        self.last = result
        return np.asarray(result.xv, dtype=float)


def drc_variant(spec: ModelSpec) -> ModelSpec:
    """The paper's DRC: the same model with every adaptation rate set to 0, named <name>_drc."""
    controller = spec.controller
    theta = tuple(dataclasses.replace(t, gamma=0.0) for t in controller.theta)
    return dataclasses.replace(spec, name=spec.name + "_drc",
                               controller=dataclasses.replace(controller, theta=theta))


def generated_step(spec: ModelSpec, out_dir: Path, backend: str) -> arcgen.StepFunction:
    """Build the model's generated code into `out_dir` and load it with the given backend."""
    from arcgen.hydraulics.pipeline import build  # sympy: only where a law is derived

    return arcgen.load(build(spec, out_dir).path, backend=backend)
