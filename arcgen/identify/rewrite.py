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

from arcgen.identify.logs import IdentifyError
from arcgen.hydraulics.model import IDENTIFY, RANGES, ModelError, parse_model

VALVE_KEY = "valve_bandwidth"


def number(value: float) -> str:
    """A plain SI number that a model file reads as a float."""
    return f"{value:.6g}"


def rewrite(text: str, values: Mapping[str, float], notes: Mapping[str, str], source: str,
            valve_hz: float | None = None, valve_note: str = "", valve_order: int = 1,
            valve_damping: float | None = None) -> str:
    """`text` with plant.<key>: identify replaced by values[key] and notes[key] as a comment, and the
    valve (bandwidth `valve_hz`, order, damping of a second-order one) as `plant.valve`."""
    root = yaml.compose(text, Loader=yaml.SafeLoader)
    plant = _child(root, "plant")
    if plant is None:
        raise IdentifyError(f"{source}: no plant section")
    edits: list[tuple[int, int, str, int, str]] = []  # start, end, replacement, line, note
    for key_node, value_node in plant.value:
        key = key_node.value
        if key in values and isinstance(value_node, yaml.ScalarNode) and value_node.value == IDENTIFY:
            edits.append((value_node.start_mark.index, value_node.end_mark.index, number(values[key]),
                          value_node.start_mark.line, notes.get(key, "")))
    missing = set(values) - {_key_at(plant, e[0]) for e in edits}
    if missing:
        raise IdentifyError(f"{source}: plant.{sorted(missing)[0]} is not the word 'identify' in the file")
    lines = text.splitlines(keepends=True)
    offsets = [0]
    for line in lines:
        offsets.append(offsets[-1] + len(line))
    ends = _content_ends(text)
    by_line: dict[int, list[tuple[int, int, str, str]]] = {}
    for start, end, new, line, note in edits:
        by_line.setdefault(line, []).append((start, end, new, note))
    out = list(lines)
    for line, items in by_line.items():
        begin = offsets[line]
        body = lines[line]
        newline = body[len(body.rstrip("\r\n")):]
        body = body[: len(body) - len(newline)]
        content_end = ends.get(line, len(body) + begin) - begin
        head, tail = body[:content_end], body[content_end:]
        comment = tail.strip()
        for start, end, new, _ in sorted(items, reverse=True):
            head = head[: start - begin] + new + head[end - begin:]
        note = "; ".join(n for *_, n in sorted(items) if n)
        gap = len(tail) - len(tail.lstrip())
        pad = " " * (max(2, content_end + gap - len(head.rstrip())) if comment else 2)
        if note:
            joined = f"{comment} | {note}" if comment else f"# {note}"
        else:
            joined = comment
        out[line] = head.rstrip() + (pad + joined if joined else "") + newline
    result = "".join(out)
    low, high = RANGES.get("plant.valve.bandwidth", (0.0, float("inf")))
    plausible = valve_hz is not None and low <= valve_hz <= high  # a slow ramp gives no bandwidth
    if valve_order == 2:
        d_low, d_high = RANGES.get("plant.valve.damping", (0.0, float("inf")))
        plausible = plausible and valve_damping is not None and d_low <= valve_damping <= d_high
    if plausible and _child(plant, VALVE_KEY) is None and _child(plant, "valve") is None:
        entry = f"valve: {{order: {valve_order}, bandwidth: {number(valve_hz)}"
        entry += f", damping: {valve_damping:.3g}}}" if valve_order == 2 else "}"
        result = _insert_after(result, plant, entry, f"bandwidth in Hz, {valve_note}")
    try:
        parse_model(result, source=source)
    except ModelError as exc:
        raise IdentifyError(f"the identified model would not build: {exc}") from None
    return result


def _child(node: yaml.Node | None, key: str) -> yaml.Node | None:
    if not isinstance(node, yaml.MappingNode):
        return None
    for key_node, value_node in node.value:
        if key_node.value == key:
            return value_node
    return None


def _key_at(mapping: yaml.MappingNode, index: int) -> str:
    for key_node, value_node in mapping.value:
        if value_node.start_mark.index == index:
            return str(key_node.value)
    return ""


def _content_ends(text: str) -> dict[int, int]:
    """For each line, the index just past its last YAML token (what follows is blank or a comment)."""
    ends: dict[int, int] = {}
    for token in yaml.scan(text, Loader=yaml.SafeLoader):
        if isinstance(token, (yaml.StreamEndToken, yaml.BlockEndToken, yaml.StreamStartToken)):
            continue
        end = token.end_mark
        if end.index > token.start_mark.index:
            line = end.line if end.column > 0 else end.line - 1
            ends[line] = max(ends.get(line, 0), end.index)
    return ends


def _insert_after(text: str, mapping: yaml.Node, entry: str, note: str) -> str:
    """A new `key: value  # note` line after the last entry of a block mapping."""
    root = yaml.compose(text, Loader=yaml.SafeLoader)
    plant = _child(root, "plant")
    if not isinstance(plant, yaml.MappingNode) or plant.flow_style or not plant.value:
        return text
    first_key, last_value = plant.value[0][0], plant.value[-1][1]
    indent = " " * first_key.start_mark.column
    lines = text.splitlines(keepends=True)
    end = last_value.end_mark
    line = end.line if end.column > 0 else end.line - 1
    newline = "\n" if not lines[line].endswith("\r\n") else "\r\n"
    if not lines[line].endswith(("\n", "\r")):
        lines[line] += newline
    lines.insert(line + 1, f"{indent}{entry}  # {note}{newline}")
    return "".join(lines)
