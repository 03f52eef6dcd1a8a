"""Controllers as the closed loop drives them: `reset(n)`, then `command(ref, y)` once a sample.

`AdaptiveController` runs a generated step function (`arcgen.load`) on a batch of rows and keeps
θ̂ between samples: the command of sample k uses θ̂_k, and θ̂_{k+1} = theta_next (ARC_SPEC §2).
The same class runs the DRC: the step function built with Γ = 0 (`drc_variant`).
"""

from __future__ import annotations

import base64
import dataclasses
from pathlib import Path
from typing import Any, Protocol

import numpy as np

import arcgen
from arcgen.codegen.files import MANIFEST, write_folder
from arcgen.hydraulics.model import ModelSpec
from arcgen.sim import user_cache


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


def build_files(spec: ModelSpec) -> tuple[str, dict[str, bytes]]:
    """The build `arcgen build` writes of `spec` (its default options): the folder's name and its files,
    derived once and then read from the user's cache (arcgen.sim.user_cache.derived: keyed by the model
    as parsed and by the generator's own sources, checked by its sha256)."""
    def derive() -> tuple[str, dict[str, bytes]]:
        from arcgen.hydraulics.pipeline import generate  # sympy: only where a law is derived

        ir, files, _ = generate(spec)
        return ir.name, files

    built, _ = user_cache.derived("build", repr(spec), derive, _encode_build, _decode_build)
    return built


def _encode_build(built: tuple[str, dict[str, bytes]]) -> dict[str, object]:
    name, files = built
    return {"name": name, "files": {k: base64.b64encode(v).decode("ascii") for k, v in sorted(files.items())}}


def _decode_build(data: dict[str, object]) -> tuple[str, dict[str, bytes]]:
    name, files = data["name"], data["files"]
    if not (isinstance(name, str) and name not in ("", ".", "..") and Path(name).name == name
            and isinstance(files, dict) and MANIFEST in files
            and all(isinstance(k, str) and Path(k).name == k for k in files)):
        raise ValueError("not a build")
    return name, {k: base64.b64decode(v, validate=True) for k, v in files.items()}


def generated_step(spec: ModelSpec, out_dir: Path, backend: str) -> arcgen.StepFunction:
    """The model's build (`build_files`) written into `out_dir` and loaded with the given backend."""
    name, files = build_files(spec)
    return arcgen.load(write_folder(Path(out_dir) / name, files), backend=backend)
