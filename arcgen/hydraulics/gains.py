"""The controller's gains by name, as design and tune choose them: kp, k2, k3 (controller), k4, k5
(controller.valve_step, beyond the paper) and gamma<i>, the adaptation rate of θi
(controller.theta.theta<i>.gamma): a gain's value in a model, where the model file keeps it, and the
model with new values."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

from arcgen.hydraulics.model import ModelSpec

VALVE_GAINS = ("k4", "k5")  # the valve step's (controller.valve_step), k5 with a second-order valve


def _theta_index(name: str) -> int | None:
    return int(name[5:]) - 1 if name.startswith("gamma") else None


def value(spec: ModelSpec, name: str) -> float:
    """The model's value of gain `name`."""
    i = _theta_index(name)
    if i is not None:
        return spec.controller.theta[i].gamma
    return getattr(spec.controller.valve_step if name in VALVE_GAINS else spec.controller, name)


def path(name: str) -> tuple[str, ...]:
    """Where gain `name` is in the model file."""
    i = _theta_index(name)
    if i is not None:
        return ("controller", "theta", f"theta{i + 1}", "gamma")
    return ("controller", "valve_step", name) if name in VALVE_GAINS else ("controller", name)


def with_values(spec: ModelSpec, values: Mapping[str, float]) -> ModelSpec:
    """`spec` with these gains."""
    controller = spec.controller
    theta, valve, plain = list(controller.theta), {}, {}
    for name, v in values.items():
        i = _theta_index(name)
        if i is not None:
            theta[i] = dataclasses.replace(theta[i], gamma=v)
        elif name in VALVE_GAINS:
            valve[name] = v
        else:
            plain[name] = v
    if valve:
        plain["valve_step"] = dataclasses.replace(controller.valve_step, **valve)
    return dataclasses.replace(spec, controller=dataclasses.replace(controller, theta=tuple(theta), **plain))
