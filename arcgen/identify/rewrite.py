"""The identified model file: the input text with each `identify` replaced where it stands.

The file is never regenerated from its values: the YAML nodes' positions say where each
`identify` scalar is, only those characters change, and a comment with the ±2σ interval and the
data the estimate came from is added at the end of its line (after any comment already there).
Every other line, comment and key stays as it was. The valve identified goes into
`plant.valve: {order, bandwidth[, damping]}` as a new line after the plant section's last key,
unless the file gives a valve already (`plant.valve` or the older `plant.valve_bandwidth`).
"""

from __future__ import annotations

from collections.abc import Mapping

import yaml

from arcgen.hydraulics import model_text
from arcgen.hydraulics.model import IDENTIFY, RANGES, ModelError, parse_model
from arcgen.identify.logs import IdentifyError

VALVE_KEY = "valve_bandwidth"


def number(value: float) -> str:
    """A plain SI number that a model file reads as a float."""
    return f"{value:.6g}"


def rewrite(text: str, values: Mapping[str, float], notes: Mapping[str, str], source: str,
            valve_hz: float | None = None, valve_note: str = "", valve_order: int = 1,
            valve_damping: float | None = None) -> str:
    """`text` with plant.<key>: identify replaced by values[key] and notes[key] as a comment, and the
    valve (bandwidth `valve_hz`, order, damping of a second-order one) as `plant.valve`."""
    plant = model_text.child(model_text.compose(text), "plant")
    if plant is None:
        raise IdentifyError(f"{source}: no plant section")
    placeholders = {key_node.value for key_node, value_node in plant.value
                    if isinstance(value_node, yaml.ScalarNode) and value_node.value == IDENTIFY}
    missing = set(values) - placeholders
    if missing:
        raise IdentifyError(f"{source}: plant.{sorted(missing)[0]} is not the word 'identify' in the file")
    result = model_text.replace(text, {("plant", key): (number(value), notes.get(key, ""))
                                       for key, value in values.items()}, source=source, comments="append")
    low, high = RANGES.get("plant.valve.bandwidth", (0.0, float("inf")))
    plausible = valve_hz is not None and low <= valve_hz <= high  # a slow ramp gives no bandwidth
    if valve_order == 2:
        d_low, d_high = RANGES.get("plant.valve.damping", (0.0, float("inf")))
        plausible = plausible and valve_damping is not None and d_low <= valve_damping <= d_high
    if plausible and model_text.child(plant, VALVE_KEY) is None and model_text.child(plant, "valve") is None:
        entry = f"valve: {{order: {valve_order}, bandwidth: {number(valve_hz)}"
        entry += f", damping: {valve_damping:.3g}}}" if valve_order == 2 else "}"
        result = model_text.insert_entry(result, "plant", entry, f"bandwidth in Hz, {valve_note}")
    try:
        parse_model(result, source=source)
    except ModelError as exc:
        raise IdentifyError(f"the identified model would not build: {exc}") from None
    return result
