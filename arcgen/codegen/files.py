"""The one way arcgen writes its output files: atomic, never through a link, checked before anything.

Every file is written into a fresh temp file in its target's folder (created with O_CREAT | O_EXCL |
O_NOFOLLOW relative to a descriptor of that folder, so a link planted at any name, the temp names
included, is never followed), flushed to disk, then moved over the target with os.replace, which
replaces the name and never what a link there points to. A target that is a symbolic link, a folder
or any other file that is not a regular file (a FIFO, a socket, a device) is refused, as is a target
whose folder is not a folder.

Output folders (a folder the user names and arcgen derives the file names in: `identify --report
DIR`, `identify --plan --out DIR`, `sweep --out DIR`) are held to the rule `arcgen build` keeps for
its build folder: a file already at one of arcgen's names is replaced only if arcgen wrote it there
and it is unchanged since; anything else is refused ("move it away or choose another folder"). What
arcgen wrote is recorded, with each file's sha256, in the folder's `.arcgen-files.json`. An output
folder must be a real folder (not a link to one); writers of one output folder take turns (an flock
on the folder).

`write` checks every target of a command before it writes any, so a refused command writes nothing;
`check` runs the same checks alone, for a command to refuse before its long work.

A build folder (`arcgen build`'s and `arcgen plant`'s `OUT/<name>/`) is written whole by
`write_folder`: staged beside it, then swapped in (one renameat2 exchange on Linux), replacing only an
earlier arcgen build (`is_arcgen_build`: its manifest carries BUILD_MARKER).
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import hashlib
import json
import os
import re
import secrets
import shutil
import stat
import sys
import tempfile
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path

try:
    import fcntl
except ImportError:  # not POSIX: no flock, writers of one folder are not serialised
    fcntl = None  # type: ignore[assignment]

RECORD = ".arcgen-files.json"
BUILD_MARKER = "arcgen_build"  # the manifest key that makes a folder an arcgen build (a later build may replace it)
BUILD_FORMAT = 1
RECORD_FORMAT = 1
MAX_RECORD_BYTES = 1 << 20
_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
_DIRECTORY = getattr(os, "O_DIRECTORY", 0)
_CLOEXEC = getattr(os, "O_CLOEXEC", 0)
_NONBLOCK = getattr(os, "O_NONBLOCK", 0)

Data = str | bytes


class OutputError(RuntimeError):
    """An output path arcgen will not write; one line naming it and why."""


def write_file(path: str | Path, data: Data) -> Path:
    """Write one file the user named (replacing a regular file there); returns its path."""
    return write({Path(path): data})[0]


def write_into(folder: str | Path, files: Mapping[str, Data]) -> list[Path]:
    """Write `files` (name: contents) into the output folder `folder`; returns their paths."""
    return write(folders={Path(folder): files})


def check(files: Iterable[str | Path] = (), folders: Mapping[str | Path, Iterable[str]] | None = None) -> None:
    """Refuse (OutputError), writing nothing, what `write` would refuse: the files the user named and
    the names in each output folder."""
    plan = _Plan.of({Path(p): None for p in files},
                    {Path(f): dict.fromkeys(names) for f, names in (folders or {}).items()})
    plan.check()


def write(files: Mapping[Path, Data] | None = None,
          folders: Mapping[Path, Mapping[str, Data]] | None = None) -> list[Path]:
    """Write files the user named and files into output folders, all checked before any is written
    (and checked again just before they replace their targets); returns the paths written, in order."""
    plan = _Plan.of({Path(p): d for p, d in (files or {}).items()},
                    {Path(f): dict(named) for f, named in (folders or {}).items()})
    plan.check()
    return plan.write()


CACHE_ENV = "ARCGEN_CACHE_DIR"


def cache_root() -> Path:
    """The user's arcgen cache folder, under which every cache of arcgen lives (the compiled libraries,
    the derived code, the tunings, the unit conversions): $ARCGEN_CACHE_DIR, else
    $XDG_CACHE_HOME/arcgen, else ~/.cache/arcgen (an empty variable counts as unset)."""
    given = os.environ.get(CACHE_ENV)
    if given:
        return Path(given)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "arcgen"


def touch(path: str | Path) -> None:
    """Mark a cache entry as just used (its modification time, which `prune` orders by); a link is
    not followed and a failure is ignored (a read-only cache is still a cache)."""
    with contextlib.suppress(OSError, NotImplementedError):
        os.utime(path, follow_symlinks=False)


def prune(folder: str | Path, pattern: re.Pattern[str], keep: int, companions: tuple[str, ...] = ()) -> int:
    """Remove all but the `keep` most recently used entries of a cache folder: the regular files
    (not links, not folders) whose names match `pattern` whole, the least recently modified first
    (`touch` refreshes an entry on use). Each removed entry's companions (its name with the suffix
    replaced by each of `companions`, e.g. a library's ".sha256") go with it. Files of other names are
    never touched. Another process may prune or write at the same time: a file gone already is
    skipped, and an entry removed under a reader is derived again by it. Returns how many entries
    were removed."""
    folder = Path(folder)
    entries: list[tuple[float, str]] = []
    try:
        with os.scandir(folder) as listing:
            for item in listing:
                if pattern.fullmatch(item.name) and item.is_file(follow_symlinks=False):
                    with contextlib.suppress(OSError):
                        entries.append((item.stat(follow_symlinks=False).st_mtime, item.name))
    except OSError:
        return 0
    entries.sort(reverse=True)
    removed = 0
    for _, name in entries[keep:]:
        stem = os.path.splitext(name)[0]
        for victim in (name, *(stem + suffix for suffix in companions)):
            with contextlib.suppress(OSError):  # gone already, or not ours to remove: unlink follows no link
                os.unlink(folder / victim)
        removed += 1
    return removed


def private_folder_problem(path: str | Path) -> str | None:
    """Make `path` a private folder (0700, its parents as needed) and say what makes it unfit to hold a
    cache (None: fit): a symbolic link, not a folder, another user's, or writable by group or others."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        try:
            os.mkdir(path, 0o700)
        except FileExistsError:
            pass
        info = os.lstat(path)
    except OSError as exc:
        return f"it cannot be created ({exc.strerror or exc})"
    if stat.S_ISLNK(info.st_mode):
        return "it is a symbolic link"
    if not stat.S_ISDIR(info.st_mode):
        return "it is not a folder"
    if hasattr(os, "geteuid") and info.st_uid != os.geteuid():
        return f"it is owned by another user (uid {info.st_uid})"
    if info.st_mode & 0o022:
        return "it is group- or world-writable"
    return None


def read_regular(path: str | Path, limit: int | None = None) -> bytes | None:
    """The bytes of the regular file at `path`, read without following a link at its name and without
    blocking on a FIFO; None when there is none (absent, a link, a FIFO, a folder) or it is larger than
    `limit` bytes. For files arcgen wrote and reads back (caches): what is not one is not read."""
    path = Path(path)
    try:
        fd = os.open(path.parent, os.O_RDONLY | _DIRECTORY | _CLOEXEC)
    except OSError:
        return None
    try:
        return _read_regular(fd, path.name, limit)
    finally:
        os.close(fd)


# --- the plan of one write --------------------------------------------------------------------------


MANIFEST = "manifest.json"  # the file of a build folder that names and hashes the others

@dataclass
class _Folder:
    path: Path
    owned: bool  # an output folder: replace only what arcgen wrote, keep the record
    names: dict[str, bytes | None] = field(default_factory=dict)


@dataclass
class _Plan:
    folders: list[_Folder]

    @classmethod
    def of(cls, files: Mapping[Path, Data | None], folders: Mapping[Path, Mapping[str, Data | None]]) -> _Plan:
        plan: dict[tuple[str, bool], _Folder] = {}
        order: list[tuple[Path, str]] = []
        for path, data in files.items():  # the files the user named first: checked first
            if path.name in ("", ".", ".."):
                raise OutputError(f"{path}: not a file name")
            folder = path.parent
            entry = plan.setdefault((os.path.abspath(folder), False), _Folder(folder, False))
            entry.names[path.name] = _bytes(data)
            order.append((folder, path.name))
        for folder, named in folders.items():
            entry = plan.setdefault((os.path.abspath(folder), True), _Folder(folder, True))
            for name, data in named.items():
                _check_name(folder, name)
                entry.names[name] = _bytes(data)
                order.append((folder, name))
        targets = [os.path.abspath(f / n) for f, n in order]
        for i, target in enumerate(targets):
            if target in targets[:i]:
                raise OutputError(f"{order[i][0] / order[i][1]}: named twice as an output")
        return cls(list(plan.values()))

    def check(self) -> None:
        for folder in self.folders:
            reason = _folder_problem(folder.path, folder.owned)
            if reason is not None:
                raise OutputError(f"{folder.path}: not written, {reason}")
            if not os.path.isdir(folder.path):
                continue  # made by write: nothing in it yet
            with _opened(folder) as fd:
                _check_targets(folder, fd)

    def write(self) -> list[Path]:
        made: list[Path] = []
        staged: list[tuple[int, str, str]] = []  # (folder descriptor, temp name, target name)
        fresh_records: list[int] = []  # descriptors of output folders that had no record before
        replaced = False
        with contextlib.ExitStack() as stack:
            try:
                fds = []
                for folder in self.folders:
                    made += _make_folder(folder.path)
                    fd = stack.enter_context(_opened(folder))
                    if folder.owned:
                        _lock(fd)
                    fds.append(fd)
                for folder, fd in zip(self.folders, fds):
                    _check_targets(folder, fd)
                    for name, data in folder.names.items():
                        staged.append((fd, _stage(fd, name, data or b""), name))
                records = [_check_targets(folder, fd) for folder, fd in zip(self.folders, fds)]  # again, last
                for folder, fd, record in zip(self.folders, fds, records):
                    if folder.owned:  # the old and the new contents both count as arcgen's meanwhile
                        if not _exists(fd, RECORD):
                            fresh_records.append(fd)
                        merged = {n: list(h) for n, h in record.items()}
                        for name, data in folder.names.items():
                            merged.setdefault(name, []).append(_sha256(data or b""))
                        _write_record(fd, folder.path, merged)
                for fd, temp, name in staged:
                    os.replace(temp, name, src_dir_fd=fd, dst_dir_fd=fd)
                    replaced = True
                staged.clear()
                for folder, fd, record in zip(self.folders, fds, records):
                    if folder.owned:
                        final = {n: h for n, h in record.items() if _exists(fd, n)}
                        final.update({name: [_sha256(data or b"")] for name, data in folder.names.items()})
                        _write_record(fd, folder.path, final)
                    os.fsync(fd)
            finally:
                for fd, temp, _ in staged:
                    with contextlib.suppress(OSError):
                        os.unlink(temp, dir_fd=fd)
                if not replaced:  # nothing of this write is left behind
                    for fd in fresh_records:
                        with contextlib.suppress(OSError):
                            os.unlink(RECORD, dir_fd=fd)
                    _remove_made(made)
        return [folder.path / name for folder in self.folders for name in folder.names]


# --- checks -----------------------------------------------------------------------------------------


def _check_name(folder: Path, name: str) -> None:
    if name in ("", ".", "..", RECORD) or "/" in name or "\0" in name or (os.altsep and os.altsep in name):
        raise OutputError(f"{folder / name}: not a name arcgen writes in an output folder")


def _folder_problem(path: Path, owned: bool) -> str | None:
    """Why `path` cannot hold the outputs, or None (it may be missing: it will be made)."""
    if os.path.lexists(path):
        if owned and os.path.islink(path):
            return "it is a symbolic link (arcgen writes its files into a real folder only)"
        if not os.path.isdir(path):
            return "it is not a folder"
        return None
    for parent in Path(os.path.abspath(path)).parents:
        if os.path.lexists(parent):
            return None if os.path.isdir(parent) else f"{parent} is not a folder"
    return None


def _kind(mode: int) -> str | None:
    """Why a file of this mode is not replaced, or None for a regular file."""
    if stat.S_ISLNK(mode):
        return "it is a symbolic link"
    if stat.S_ISDIR(mode):
        return "it is a folder"
    if not stat.S_ISREG(mode):
        return "it is not a regular file (a FIFO, socket or device)"
    return None


def _check_targets(folder: _Folder, fd: int) -> dict[str, list[str]]:
    """Refuse a target that is not a regular file or (in an output folder) not arcgen's; returns the
    folder's record ({} for a folder the user named the files in)."""
    record = _read_record(fd, folder.path) if folder.owned else {}
    for name in folder.names:
        try:
            mode = os.stat(name, dir_fd=fd, follow_symlinks=False).st_mode
        except FileNotFoundError:
            continue
        reason = _kind(mode)
        if reason is None and folder.owned:
            digest = _file_sha256(fd, name)
            if name not in record:
                reason = "arcgen did not write it there"
            elif digest not in record[name]:
                reason = "it changed since arcgen wrote it"
        if reason is not None:
            raise OutputError(f"{folder.path / name}: not replaced, {reason}; move it away or choose another "
                              f"{'folder' if folder.owned else 'output path'}")
    return record


def _exists(fd: int, name: str) -> bool:
    try:
        return stat.S_ISREG(os.stat(name, dir_fd=fd, follow_symlinks=False).st_mode)
    except FileNotFoundError:
        return False


# --- the record of an output folder -----------------------------------------------------------------


def _read_record(fd: int, folder: Path) -> dict[str, list[str]]:
    """{name: [sha256, ...]} of the files arcgen wrote into the folder; {} when it has no record."""
    try:
        mode = os.stat(RECORD, dir_fd=fd, follow_symlinks=False).st_mode
    except FileNotFoundError:
        return {}
    problem = _kind(mode)
    data = None
    if problem is None:
        raw = _read_regular(fd, RECORD, MAX_RECORD_BYTES)
        try:
            data = json.loads(raw) if raw is not None else None
        except ValueError:
            data = None
        files = data.get("files") if isinstance(data, dict) and data.get("format") == RECORD_FORMAT else None
        if isinstance(files, dict) and all(isinstance(n, str) and isinstance(h, list)
                                           and all(isinstance(x, str) for x in h) for n, h in files.items()):
            return files
        problem = "it is not arcgen's record"
    raise OutputError(f"{folder / RECORD}: not replaced, {problem}; move it away or choose another folder")


def _write_record(fd: int, folder: Path, files: dict[str, list[str]]) -> None:
    try:
        mode = os.stat(RECORD, dir_fd=fd, follow_symlinks=False).st_mode
    except FileNotFoundError:
        mode = stat.S_IFREG
    reason = _kind(mode)
    if reason is not None:
        raise OutputError(f"{folder / RECORD}: not replaced, {reason}; move it away or choose another folder")
    text = json.dumps({"format": RECORD_FORMAT, "written_by": "arcgen",
                       "files": {n: files[n] for n in sorted(files)}}, indent=1) + "\n"
    temp = _stage(fd, RECORD, text.encode("utf-8"))
    try:
        os.replace(temp, RECORD, src_dir_fd=fd, dst_dir_fd=fd)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(temp, dir_fd=fd)
        raise


# --- low level --------------------------------------------------------------------------------------


def _bytes(data: Data | None) -> bytes | None:
    if data is None or isinstance(data, bytes):
        return data
    if isinstance(data, str):
        return data.encode("utf-8")
    return bytes(data)


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _read_regular(fd: int, name: str, limit: int | None = None) -> bytes | None:
    """The bytes of a regular file `name` in the folder (never through a link, never blocking on a
    FIFO), or None when it is not one or is larger than `limit`."""
    try:
        handle = os.open(name, os.O_RDONLY | _NOFOLLOW | _NONBLOCK | _CLOEXEC, dir_fd=fd)
    except OSError:
        return None
    try:
        info = os.fstat(handle)
        if not stat.S_ISREG(info.st_mode) or (limit is not None and info.st_size > limit):
            return None
        chunks = []
        while chunk := os.read(handle, 1 << 20):
            chunks.append(chunk)
        return b"".join(chunks)
    finally:
        os.close(handle)


def _file_sha256(fd: int, name: str) -> str | None:
    data = _read_regular(fd, name)
    return None if data is None else _sha256(data)


def _make_folder(path: Path) -> list[Path]:
    """Make `path` and its missing parents; returns the folders made, innermost first."""
    missing = [p for p in (path, *path.parents) if not os.path.lexists(p)]
    path.mkdir(parents=True, exist_ok=True)
    return missing


def _remove_made(made: list[Path]) -> None:
    for folder in made:  # innermost first; stops at the first that is not empty
        try:
            folder.rmdir()
        except OSError:
            break


@contextlib.contextmanager
def _opened(folder: _Folder) -> Iterator[int]:
    """A descriptor of the folder; an output folder is opened without following a link."""
    flags = os.O_RDONLY | _DIRECTORY | _CLOEXEC | (_NOFOLLOW if folder.owned else 0)
    try:
        fd = os.open(folder.path, flags)
    except OSError as exc:
        reason = "it is a symbolic link" if os.path.islink(folder.path) else (exc.strerror or str(exc))
        raise OutputError(f"{folder.path}: not written, {reason}") from None
    try:
        yield fd
    finally:
        os.close(fd)


def _lock(fd: int) -> None:
    if fcntl is not None:
        fcntl.flock(fd, fcntl.LOCK_EX)  # released when the descriptor is closed


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _stage(fd: int, name: str, data: bytes) -> str:
    """A fresh temp file in the folder holding `data`, flushed to disk; returns its name."""
    stem = name.encode("utf-8", "surrogateescape")[:40].decode("utf-8", "ignore")
    for _ in range(100):
        temp = f".{stem}.{secrets.token_hex(6)}.tmp"
        try:
            handle = os.open(temp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | _NOFOLLOW | _CLOEXEC, 0o600, dir_fd=fd)
            break
        except FileExistsError:
            continue
    else:
        raise OutputError(f"no free temp name for {name}")
    try:
        os.fchmod(handle, 0o666 & ~_umask())
        view = memoryview(data)
        while view:
            view = view[os.write(handle, view):]
        os.fsync(handle)
    except BaseException:
        os.close(handle)
        with contextlib.suppress(OSError):
            os.unlink(temp, dir_fd=fd)
        raise
    os.close(handle)
    return temp


class AtomicOutput:
    """A text file written as a stream (`arcgen eval`'s output CSV, row by row): a private temp file beside `path` (mkstemp: a fresh name opened with O_EXCL, so a link planted at
    any name is never followed), moved over `path` with os.replace on success, removed on failure; a
    folder made for it is removed again on failure."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._made: list[Path] = []

    def __enter__(self) -> AtomicOutput:
        missing = [p for p in (self.path.parent, *self.path.parent.parents) if not p.exists()]
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._made = list(missing)
        try:
            fd, name = tempfile.mkstemp(prefix=f".{self.path.name[:100]}.", suffix=".tmp", dir=self.path.parent)
        except BaseException:
            self._remove_made()
            raise
        self._tmp = Path(name)
        umask = os.umask(0)
        os.umask(umask)
        os.fchmod(fd, 0o666 & ~umask)
        self.handle = os.fdopen(fd, "w", newline="", encoding="utf-8")
        return self

    def __exit__(self, kind: type[BaseException] | None, *exc: object) -> None:
        try:
            if kind is None:
                self.handle.flush()
                os.fsync(self.handle.fileno())
                self.handle.close()
                os.replace(self._tmp, self.path)
                return
        finally:
            if not self.handle.closed:
                self.handle.close()
            if self._tmp.exists() or self._tmp.is_symlink():
                self._tmp.unlink()
                self._remove_made()

    def _remove_made(self) -> None:
        for folder in self._made:  # innermost first
            try:
                folder.rmdir()
            except OSError:
                break


# -- build folders, written whole ------------------------------------------------------------------


def write_folder(target: Path, files: dict[str, str | bytes]) -> Path:
    """Write `files` as the folder `target`, atomically: staged next to it, then swapped in.

    `target` is replaced only when it is an earlier arcgen build (`is_arcgen_build`); anything else
    there is refused with a `BuildFolderError` and left untouched. Writers of the same parent folder
    are serialised by an flock on it, and on Linux the swap is one renameat2(RENAME_EXCHANGE), so a
    reader of `target` always finds the old or the new build, never none.
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    with _locked(target.parent):
        _check_replaceable(target)  # before staging: a refused build writes nothing at all
    staging = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    try:
        for name, text in files.items():
            (staging / name).write_bytes(text if isinstance(text, bytes) else text.encode("utf-8"))
        os.chmod(staging, 0o755)
        with _locked(target.parent):
            _check_replaceable(target)
            _replace_dir(staging, target)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return target


class BuildFolderError(RuntimeError):
    """An output folder that is not an earlier arcgen build; one line for the user."""


def is_arcgen_build(folder: Path) -> str | None:
    """None when `folder` is an arcgen build folder (so a new build may replace it), else the reason.

    An arcgen build: a real folder whose manifest carries BUILD_MARKER (or, written before the
    marker existed, names the folder and matches every file's sha256), holding nothing but regular
    files its manifest lists.
    """
    try:
        manifest_path = folder / MANIFEST
        if not manifest_path.is_file() or manifest_path.is_symlink():
            return f"it has no {MANIFEST}"
        data = json.loads(manifest_path.read_bytes())
    except (OSError, ValueError):
        return f"its {MANIFEST} is not an arcgen manifest"
    files = data.get("files") if isinstance(data, dict) else None
    if not isinstance(files, dict):
        return f"its {MANIFEST} is not an arcgen manifest"
    for entry in sorted(os.listdir(folder)):
        path = folder / entry
        if entry != MANIFEST and (entry not in files or path.is_symlink() or not path.is_file()):
            return f"{entry} is not a file arcgen wrote there"
    if data.get(BUILD_MARKER) != BUILD_FORMAT:
        legacy = data.get("name") == folder.name and all(
            (folder / f).is_file() and hashlib.sha256((folder / f).read_bytes()).hexdigest() == h
            for f, h in files.items())
        if not legacy:
            return f"its {MANIFEST} was not written by arcgen"
    return None


def _check_replaceable(target: Path) -> None:
    if not os.path.lexists(target):
        return
    if target.is_symlink():
        reason = "it is a symbolic link"
    elif not target.is_dir():
        reason = "it is not a folder"
    else:
        reason = is_arcgen_build(target)
    if reason is not None:
        raise BuildFolderError(f"{target}: not replaced, it is not an earlier arcgen build ({reason}); "
                               "move it away or choose another output folder")


@contextlib.contextmanager
def _locked(folder: Path) -> Iterator[None]:
    """An exclusive flock on `folder` itself (no lock file), held by one writer at a time."""
    fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    try:
        if fcntl is not None:
            fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


_RENAME_NOREPLACE = 1
_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _renameat2(source: Path, dest: Path, flags: int) -> bool:
    """renameat2(2) through libc; False where it is unavailable (not Linux, old libc, a filesystem
    without the flag), so the caller falls back to plain renames."""
    if not sys.platform.startswith("linux"):
        return False
    function = getattr(ctypes.CDLL(None, use_errno=True), "renameat2", None)
    if function is None:
        return False
    function.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    function.restype = ctypes.c_int
    if function(_AT_FDCWD, os.fsencode(source), _AT_FDCWD, os.fsencode(dest), flags) == 0:
        return True
    code = ctypes.get_errno()
    if code in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP):
        return False
    raise OSError(code, os.strerror(code), str(dest))


def _replace_dir(new: Path, target: Path) -> None:
    """Swap `new` into place of `target`; afterwards `new` holds the old build (if any).

    Linux: one atomic exchange, a reader sees the old or the new build. Elsewhere two renames, with
    a moment without `target`. The caller holds the parent's lock.
    """
    if not os.path.lexists(target):
        if not _renameat2(new, target, _RENAME_NOREPLACE):
            os.rename(new, target)
        return
    if _renameat2(new, target, _RENAME_EXCHANGE):
        return
    retired = Path(tempfile.mkdtemp(prefix=f".{target.name}.old.", dir=target.parent))
    os.rename(target, retired / target.name)
    try:
        os.rename(new, target)
    except OSError:
        os.rename(retired / target.name, target)
        raise
    finally:
        shutil.rmtree(retired, ignore_errors=True)
