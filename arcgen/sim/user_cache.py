"""The user's cache of results computed for a rig (the PID tunings), shared by every output folder,
and of the controllers' C derived from a model file (`derived`: the sweep's ARC and DRC).

The folder is `$ARCGEN_CACHE_DIR/tunings` when ARCGEN_CACHE_DIR is set (the variable of the runtime's
compile cache too), else `$XDG_CACHE_HOME/arcgen/tunings` or `~/.cache/arcgen/tunings`. Entries are named by the hash of the rig they were computed for
(`pid_<key>.json`, `pid_vendor_<key>.json`), written and read with `arcgen.codegen.files` (atomically, never
through a link; a link, FIFO or folder at an entry's name is no entry). The folder is made private
(0700); one that is a symbolic link, another user's, or writable by others is not used: the result
is then computed and not kept, with a one-line note.

Derived code is kept beside, in `laws/` under the same root, as `<kind>-<key>.json`: the key a hash
of what it is derived from (the model as parsed) and of the generator (`generator_digest`: arcgen's
sources and templates, the versions of Python and sympy), so that an edit of either derives anew.
An entry holds the sha256 of its contents; one that does not match (cut short, edited) or does not
decode is derived again and replaced, never used. An unusable folder: derived, not kept, silently.
The folder keeps the KEEP_LAWS most recently used entries (a build is about 0.3 MB): each new
entry prunes the least recently used beyond them (`arcgen.codegen.files.prune`).
"""

from __future__ import annotations

import hashlib
import json
import re
import sys
from collections.abc import Callable, Sequence
from functools import lru_cache
from pathlib import Path
from typing import Any, TypeVar

from arcgen.codegen.files import CACHE_ENV, OutputError, cache_root, prune, read_regular, touch, write_file
from arcgen.sim.shipped import MAX_CACHED, lookup, shipped, store

ENV = CACHE_ENV  # the runtime's compile cache is under the same root
SUBFOLDER = "tunings"
LAWS = "laws"  # derived code (`derived`)
LAW_FORMAT = 1  # of an entry of LAWS
KEEP_LAWS = 128  # entries of LAWS kept, the most recently used
LAW_ENTRY = re.compile(r"[a-z0-9_-]+-[0-9a-f]{40}\.json")  # `<kind>-<key>.json`, the names `derived` writes

T = TypeVar("T")


def root() -> Path:
    """The user's arcgen cache folder (module docstring; arcgen.codegen.files.cache_root)."""
    return cache_root()


def folder(say: Callable[[str], None] | None = None) -> Path | None:
    """The tunings' folder, made if missing; None (after a note to `say`) when it cannot be used."""
    from arcgen.codegen.files import private_folder_problem

    path = root() / SUBFOLDER
    problem = private_folder_problem(path)
    if problem is not None:
        return _unusable(path, problem, say)
    return path


def _unusable(path: Path, reason: str, say: Callable[[str], None] | None) -> None:
    if say is not None:
        say(f"arcgen: note: the cache {path} is not used ({reason}); the result is computed and not kept")
    return None


def find(key: str, shipped_file: str, entry: str, cache_dir: Path | None, decode: Callable[[Any], T],
         say: Callable[[str], None] | None = None) -> tuple[T, str] | None:
    """The result of `key` shipped in `arcgen/sim/<shipped_file>` ("committed") or in the cache folder
    as `entry` ("cache"), or None. `cache_dir` None: the user's cache. An entry that does not decode
    is no result."""
    where = folder(say) if cache_dir is None else cache_dir
    if where is not None:
        found = lookup(key, shipped_file, where / entry)
    else:
        committed = shipped(shipped_file)
        found = (committed[key], "committed") if key in committed else None
    if found is None:
        return None
    try:
        return decode(found[0]), found[1]
    except (KeyError, TypeError, ValueError, AttributeError):  # an entry of another shape
        return None


def cached(key: str, shipped_file: str, entry: str, cache_dir: Path | None, retune: bool,
           decode: Callable[[Any], T], compute: Callable[[], T], encode: Callable[[T], Any],
           say: Callable[[str], None] | None = None) -> tuple[T, str]:
    """The result of `key` as `find` finds it, or computed now ("tuned") and stored in the cache
    folder as `entry`; `retune`: computed whatever is found."""
    if not retune:
        found = find(key, shipped_file, entry, cache_dir, decode, say)
        if found is not None:
            return found
    result = compute()
    where = folder(say if retune else None) if cache_dir is None else cache_dir  # find gave the note
    if where is not None:
        try:
            store(encode(result), where / entry)
        except (OSError, OutputError) as exc:
            if say is not None:
                say(f"arcgen: note: {where / entry}: not cached ({exc})")
    return result, "tuned"


def ship(shipped_file: str, keys: Sequence[str], prefix: str, cache_dir: Path | None = None) -> Path:
    """Replace `arcgen/sim/<shipped_file>` with the cached results of `keys` (entries `<prefix><key>.json`
    of the user's cache, or of `cache_dir`): how the shipped tunings of the default rig are renewed after
    the rig or a procedure changed (run `arcgen sim examples/swing_arm.yaml --retune` first)."""
    where = root() / SUBFOLDER if cache_dir is None else cache_dir
    results = {}
    for key in keys:
        raw = read_regular(where / f"{prefix}{key}.json", MAX_CACHED)
        if raw is None:
            raise FileNotFoundError(f"{where / f'{prefix}{key}.json'}: no cached result to ship")
        results[key] = json.loads(raw.decode("utf-8"))
    target = Path(__file__).resolve().parent / shipped_file
    return write_file(target, json.dumps(results, indent=2, sort_keys=True) + "\n")


@lru_cache(maxsize=1)
def generator_digest() -> str:
    """What derives code, as a hash: every Python file of the arcgen package and every template (their
    paths and bytes), the versions of Python and sympy and the entries' format."""
    from importlib.metadata import version  # sympy's version without importing sympy (a warm run needs none)

    from arcgen.codegen.render import template_root

    digest = hashlib.sha256(json.dumps([LAW_FORMAT, sys.version, version("sympy")]).encode())
    package = Path(__file__).resolve().parents[1]
    for top, pattern in ((package, "*.py"), (template_root(), "*")):
        for path in sorted(p for p in top.rglob(pattern) if p.is_file() and "__pycache__" not in p.parts):
            digest.update(f"{top.name}/{path.relative_to(top).as_posix()}\0".encode())
            digest.update(hashlib.sha256(path.read_bytes()).digest())
    return digest.hexdigest()


def law_key(kind: str, identity: object) -> str:
    """The key of derived code of `kind` from `identity` (JSON data: what it is derived from) by this generator."""
    text = json.dumps([kind, identity, generator_digest()], sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def _payload_digest(payload: Any) -> str:
    return hashlib.sha256(json.dumps(payload, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def derived(kind: str, identity: object, compute: Callable[[], T], encode: Callable[[T], Any],
            decode: Callable[[Any], T]) -> tuple[T, str]:
    """The code of `kind` derived from `identity` (module docstring) and where it came from: "cache"
    (an entry verified, then `decode`d: it raises ValueError, KeyError or TypeError for an entry of
    another shape) or "derived" (`compute()`, stored as `encode(result)`, JSON data, when the folder
    is usable)."""
    key = law_key(kind, identity)
    where = root() / LAWS
    from arcgen.codegen.files import private_folder_problem

    usable = private_folder_problem(where) is None
    entry = where / f"{kind}-{key[:40]}.json"
    if usable:
        raw = read_regular(entry, MAX_CACHED)
        if raw is not None:
            try:
                data = json.loads(raw.decode("utf-8"))
                if (data["format"] == LAW_FORMAT and data["key"] == key
                        and data["sha256"] == _payload_digest(data["payload"])):
                    result = decode(data["payload"])
                    touch(entry)
                    return result, "cache"
            except (ValueError, KeyError, TypeError, AttributeError):  # cut short, edited, another shape
                pass
    result = compute()
    if usable:
        payload = encode(result)
        record = {"format": LAW_FORMAT, "kind": kind, "key": key, "sha256": _payload_digest(payload),
                  "payload": payload}
        try:
            write_file(entry, json.dumps(record, sort_keys=True) + "\n")
        except (OSError, OutputError):  # not kept: derived again next time
            pass
        prune(where, LAW_ENTRY, KEEP_LAWS)
    return result, "derived"
