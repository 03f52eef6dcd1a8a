"""Results shipped with the package or cached on disk, by key: the PID tunings and the velocity study.

Each is a JSON object `{key: result}` in a file of `arcgen.sim` (the results of the default rig,
committed so that `arcgen sim` need not recompute them), and `<cache>/<prefix>_<key>.json` for a
result computed here for another rig.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path
from typing import Any

from arcgen.codegen.files import read_regular, write_file

MAX_CACHED = 16 << 20  # bytes: a cached result is a few kB


def shipped(filename: str) -> dict[str, Any]:
    """The results shipped in `arcgen/sim/<filename>`, by key ({} when the file is absent)."""
    path = resources.files("arcgen.sim").joinpath(filename)
    if not path.is_file():
        return {}
    return json.loads(path.read_text(encoding="utf-8"))


def lookup(key: str, filename: str, cache_file: Path) -> tuple[Any, str] | None:
    """The result of `key` as JSON data and where it came from ("committed", "cache"), or None."""
    committed = shipped(filename)
    if key in committed:
        return committed[key], "committed"
    raw = read_regular(cache_file, MAX_CACHED)  # a link, FIFO or folder at the name is no cache entry
    if raw is not None:
        try:
            return json.loads(raw.decode("utf-8")), "cache"
        except ValueError:  # not UTF-8 JSON (cut short, edited): computed again
            return None
    return None


def store(data: Any, cache_file: Path) -> Path:
    """Write a freshly computed result's JSON data to its cache file (arcgen.codegen.files: atomically, so a
    reader finds the whole result or none, and never through a link planted at its name)."""
    return write_file(cache_file, json.dumps(data, indent=2, sort_keys=True) + "\n")
