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
from arcgen.build import build
from arcgen.model import ModelSpec


class Controller(Protocol):
    """What the closed loop needs; `theta` is θ̂ of the last command, or None (not adaptive)."""

    theta: np.ndarray | None

    def reset(self, n: int) -> None: ...

    def command(self, ref: np.ndarray, y: np.ndarray) -> np.ndarray: ...


class AdaptiveController:
    """ARC or DRC: `step_function` is a loaded generated controller (it has `step_batch`)."""

    def __init__(self, step_function: Any) -> None:
        self.step_function = step_function
        self.theta: np.ndarray | None = None
        self.next_theta = np.zeros((0, step_function.sizes["theta_hat"]))
        self.status = np.zeros(0, dtype=int)
        self.last: Any = None

    def reset(self, n: int) -> None:
        self.next_theta = np.tile(np.asarray(self.step_function.theta0, dtype=float), (n, 1))
        self.theta = self.next_theta.copy()
        self.status = np.zeros(n, dtype=int)

    def command(self, ref: np.ndarray, y: np.ndarray) -> np.ndarray:
        self.theta = self.next_theta
        result = self.step_function.step_batch(ref, y, self.theta)
        self.next_theta = np.asarray(result.theta_next, dtype=float)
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
    return arcgen.load(build(spec, out_dir).path, backend=backend)
