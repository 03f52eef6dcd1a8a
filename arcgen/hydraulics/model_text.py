"""A model file's own text, edited in place: the one way arcgen writes values into a user's file.

`arcgen design`, `arcgen tune` and `arcgen identify` all write a few values into the file the user
wrote. The file is never regenerated from its values: the YAML parser's marks say where each value
is, only those characters change, and every other character, comment and line stays. A value may
carry a note, written as a comment at the end of its line: it replaces the comment there
(`comments="replace"`, what design and tune write: the line says where its value came from) or
follows it (`comments="append"`, `# the user's words | the note`, identify's: the user's comment
stays first, aligned as it was). A new key goes after the last key of its section (`insert_entry`).
"""

from __future__ import annotations

from collections.abc import Mapping

import yaml

Path = tuple[str, ...]


class EditError(ValueError):
    """A key that cannot be edited in place; one line."""


def child(node: yaml.Node | None, key: str) -> yaml.Node | None:
    """The value of `key` in a mapping node (None when `node` is not a mapping or has no such key)."""
    if not isinstance(node, yaml.MappingNode):
        return None
    for key_node, value_node in node.value:
        if isinstance(key_node, yaml.ScalarNode) and key_node.value == key:
            return value_node
    return None


def scalar_node(root: yaml.Node, path: Path, source: str) -> yaml.ScalarNode:
    """The single value at `path`, or an EditError naming the key."""
    node = root
    for depth, key in enumerate(path):
        if not isinstance(node, yaml.MappingNode):
            raise EditError(f"{source}: {'.'.join(path[:depth])} is not a mapping")
        node = child(node, key)
        if node is None:
            raise EditError(f"{source}: no key {'.'.join(path[: depth + 1])} to edit")
    if not isinstance(node, yaml.ScalarNode):
        raise EditError(f"{source}: {'.'.join(path)} is not a single value")
    return node


def compose(text: str) -> yaml.Node:
    return yaml.compose(text, Loader=yaml.SafeLoader)


def replace(text: str, values: Mapping[Path, tuple[str, str]], header: str = "", source: str = "",
            comments: str = "replace") -> str:
    """`text` with the value at each key path replaced by the given YAML text and its note (when not
    empty) written as the line's comment, replacing the comment there or following it (`comments`);
    the `header` lines, each prefixed "# ", first."""
    if comments not in ("replace", "append"):
        raise ValueError(f"comments={comments!r}: 'replace' or 'append'")
    root = compose(text)
    edits: dict[int, list[tuple[int, int, str, str]]] = {}  # line -> (start, end, new text, note)
    for path, (new, note) in values.items():
        node = scalar_node(root, path, source)
        edits.setdefault(node.start_mark.line, []).append((node.start_mark.index, node.end_mark.index, new, note))
    lines = text.splitlines(keepends=True)
    offsets = [0]
    for line in lines:
        offsets.append(offsets[-1] + len(line))
    ends = _content_ends(text)
    out = list(lines)
    for line, items in edits.items():
        begin, body = offsets[line], lines[line]
        newline = body[len(body.rstrip("\r\n")):]
        body = body[: len(body) - len(newline)]
        content_end = ends.get(line, len(body) + begin) - begin
        head, tail = body[:content_end], body[content_end:]
        for start, end, new, _ in sorted(items, reverse=True):
            head = head[: start - begin] + new + head[end - begin:]
        note = "; ".join(dict.fromkeys(n for *_, n in sorted(items) if n))  # a note said once a line
        comment = tail.strip()
        if comments == "append" and comment:  # the user's comment first, in its column; the note after it
            gap = len(tail) - len(tail.lstrip())
            pad = " " * max(2, content_end + gap - len(head.rstrip()))
            out[line] = head.rstrip() + pad + comment + (f" | {note}" if note else "") + newline
        elif note:
            out[line] = head.rstrip() + f"  # {note}" + newline
        else:
            out[line] = head.rstrip() + tail + newline
    prefix = "".join(f"# {line}".rstrip() + "\n" for line in header.splitlines())
    return prefix + "".join(out)


def insert_entry(text: str, section: str, entry: str, note: str) -> str:
    """A new `entry  # note` line after the last key of the block mapping `section` (the text
    unchanged when the section is missing, empty or a flow mapping)."""
    mapping = child(compose(text), section)
    if not isinstance(mapping, yaml.MappingNode) or mapping.flow_style or not mapping.value:
        return text
    first_key, last_value = mapping.value[0][0], mapping.value[-1][1]
    indent = " " * first_key.start_mark.column
    lines = text.splitlines(keepends=True)
    end = last_value.end_mark
    line = end.line if end.column > 0 else end.line - 1
    newline = "\n" if not lines[line].endswith("\r\n") else "\r\n"
    if not lines[line].endswith(("\n", "\r")):
        lines[line] += newline
    lines.insert(line + 1, f"{indent}{entry}  # {note}{newline}")
    return "".join(lines)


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
