"""New values written into a model file's own text: only the value of each changed key is
replaced (located by the YAML parser's marks), every other character, comment and line kept."""

from __future__ import annotations

from collections.abc import Mapping

import yaml


class EditError(ValueError):
    """A key that cannot be edited in place; one line."""


def _value_node(root: yaml.Node, path: tuple[str, ...], source: str) -> yaml.ScalarNode:
    node = root
    for depth, key in enumerate(path):
        if not isinstance(node, yaml.MappingNode):
            raise EditError(f"{source}: {'.'.join(path[:depth])} is not a mapping")
        for k, v in node.value:
            if isinstance(k, yaml.ScalarNode) and k.value == key:
                node = v
                break
        else:
            raise EditError(f"{source}: no key {'.'.join(path[: depth + 1])} to edit")
    if not isinstance(node, yaml.ScalarNode):
        raise EditError(f"{source}: {'.'.join(path)} is not a single value")
    return node


def replace_values(text: str, values: Mapping[tuple[str, ...], float], header: str, source: str) -> str:
    """`text` with each key path's value replaced by the float (shortest repr, SI) and the
    `header` lines (each prefixed "# ") put first."""
    return replace_scalars(text, {path: (repr(float(v)), "") for path, v in values.items()}, header, source)


def replace_scalars(text: str, values: Mapping[tuple[str, ...], tuple[str, str]], header: str, source: str) -> str:
    """`text` with each key path's value replaced by the given YAML text and, when the comment is not
    empty, that comment put at the end of its line (replacing one already there); the `header`
    lines (each prefixed "# ") first."""
    root = yaml.compose(text)
    spans = []
    for path, (new, comment) in values.items():
        node = _value_node(root, path, source)
        line_end = text.find("\n", node.end_mark.index)
        line_end = len(text) if line_end < 0 else line_end
        rest = text[node.end_mark.index:line_end]
        if not comment:
            spans.append((node.start_mark.index, node.end_mark.index, new))
            continue
        keep = rest if "#" not in rest else rest[: rest.index("#")].rstrip()  # a flow mapping's "}" stays
        spans.append((node.start_mark.index, line_end, f"{new}{keep}  # {comment}"))
    out = text
    for start, end, new in sorted(spans, reverse=True):
        out = out[:start] + new + out[end:]
    comment = "".join(f"# {line}".rstrip() + "\n" for line in header.splitlines())
    return comment + out
