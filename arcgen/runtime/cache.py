"""The compile cache: a build's C compiled once per content hash into a private folder, verified before dlopen.

It keeps the KEEP_LIBRARIES most recently used libraries: each compile prunes the least recently
used beyond them, with their sha256 files (`arcgen.codegen.files.prune`; a load marks its library used)."""

from __future__ import annotations

import ctypes
import errno
import hashlib
import json
import os
import re
import stat
import subprocess
import sys
import tempfile
from pathlib import Path


from arcgen.codegen import toolchain
from arcgen.codegen.files import prune, touch

from arcgen.runtime.interface import RuntimeBackendError
from arcgen.runtime.manifest import READ_FLAGS, read_fd


C_FLAGS = ("-std=c99", "-O2", "-fPIC", "-shared")
KEEP_LIBRARIES = 256  # compiled libraries kept, the most recently used (a few tens of kB each)
LIBRARY = re.compile(r"lib[A-Za-z0-9_]+-[0-9a-f]{20}\.so")  # the names load_library writes


def cache_dir() -> Path:
    """The compile cache: arcgen.codegen.files.cache_root."""
    from arcgen.codegen.files import cache_root

    return cache_root()


def compiler() -> list[str]:
    """arcgen.codegen.toolchain's compiler; its absence is a RuntimeBackendError of the same line."""
    try:
        return toolchain.compiler()
    except toolchain.NoCompiler as exc:
        raise RuntimeBackendError(str(exc)) from None


def _check_owned(st: os.stat_result, path: Path, what: str) -> None:
    if hasattr(os, "geteuid") and st.st_uid != os.geteuid():
        raise RuntimeBackendError(f"{path}: {what} owned by another user (uid {st.st_uid}); refusing to use it")
    if st.st_mode & 0o022:
        raise RuntimeBackendError(f"{path}: {what} is group- or world-writable; refusing to use it")


def private_cache_dir() -> Path:
    """The cache folder: created 0700, refused when it is a link, another user's or writable by others."""
    from arcgen.codegen.files import private_folder_problem

    path = cache_dir()
    problem = private_folder_problem(path)
    if problem is not None:
        raise RuntimeBackendError(f"{path}: not used as the compile cache: {problem}")
    if stat.S_IMODE(os.lstat(path).st_mode) != 0o700:
        os.chmod(path, 0o700)
    return path


def _read_entry(path: Path) -> tuple[int, bytes] | None:
    """(an open descriptor, its bytes) of a cache entry, None if absent; links and foreign files refused."""
    try:
        fd = os.open(path, READ_FLAGS | getattr(os, "O_NOFOLLOW", 0))  # O_NONBLOCK: a FIFO does not block
    except FileNotFoundError:
        return None
    except OSError as exc:
        if exc.errno == errno.ELOOP or os.path.islink(path):
            raise RuntimeBackendError(f"{path}: a cache entry is a symbolic link; refusing to use it") from None
        raise RuntimeBackendError(f"{path}: cannot read the cache entry ({exc.strerror})") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise RuntimeBackendError(f"{path}: a cache entry is not a regular file; refusing to use it")
        _check_owned(st, path, "a cache entry")
        return fd, read_fd(fd, path)
    except BaseException:
        os.close(fd)
        raise


def load_library(name: str, sources: dict[str, str], flags: tuple[str, ...] = ()) -> tuple[ctypes.CDLL, Path]:
    """The shared library of a C build's sources, compiled once per content hash and verified;
    `flags`: compiler flags after C_FLAGS (the compiled loop's optimisation)."""
    cc = compiler()
    key = hashlib.sha256(json.dumps([cc, [*C_FLAGS, *flags], sorted(sources.items())]).encode()).hexdigest()[:20]
    cache = private_cache_dir()
    library, digest_file = cache / f"lib{name}-{key}.so", cache / f"lib{name}-{key}.sha256"
    for attempt in range(2):
        entry = _read_entry(library)
        if entry is not None:
            fd, data = entry
            try:
                stored = _read_entry(digest_file)
                if stored is not None:
                    os.close(stored[0])
                if stored is not None and data and stored[1].decode("ascii", "replace").strip() == hashlib.sha256(data).hexdigest():
                    handle = _dlopen(fd, library)
                    touch(library)
                    return handle, library
            finally:
                os.close(fd)
        if attempt == 0:
            _compile(cc, name, sources, cache, library, digest_file, flags)
            prune(cache, LIBRARY, KEEP_LIBRARIES, (".sha256",))
    raise RuntimeBackendError(f"{library}: the compiled library does not match its sha256 after compiling")


# Libraries dlopen'ed through /proc/self/fd/N, by (device, inode): their descriptors stay open, as
# glibc knows a loaded library by that name and a reused number would alias a different file.
_LOADED: dict[tuple[int, int], tuple[int, ctypes.CDLL]] = {}


def _dlopen(fd: int, library: Path) -> ctypes.CDLL:
    """dlopen the verified descriptor itself (Linux), so the bytes checked are the bytes loaded."""
    st = os.fstat(fd)
    if (st.st_dev, st.st_ino) in _LOADED:
        return _LOADED[st.st_dev, st.st_ino][1]
    linux = sys.platform.startswith("linux") and os.path.isdir("/proc/self/fd")
    keep = os.dup(fd) if linux else -1
    try:
        handle = ctypes.CDLL(f"/proc/self/fd/{keep}" if linux else str(library))
    except OSError as exc:
        if keep >= 0:
            os.close(keep)
        raise RuntimeBackendError(f"{library}: cannot be loaded ({str(exc).splitlines()[0]})") from None
    _LOADED[st.st_dev, st.st_ino] = keep, handle
    return handle


def _compile(cc: list[str], name: str, sources: dict[str, str], cache: Path, library: Path, digest_file: Path,
             flags: tuple[str, ...] = ()) -> None:
    with tempfile.TemporaryDirectory(prefix=".arcgen-cc-", dir=cache) as tmp:
        for file, text in sources.items():
            Path(tmp, file).write_text(text)
        output = Path(tmp, library.name)
        command = [*cc, *C_FLAGS, *flags, "-o", library.name, *sorted(f for f in sources if f.endswith(".c")), "-lm"]
        result = subprocess.run(command, capture_output=True, text=True, cwd=tmp)
        if result.returncode != 0:
            first = (result.stderr.strip().splitlines() or ["(no message)"])[0]
            raise RuntimeBackendError(f"compiling {name}.c failed: {first}")
        os.chmod(output, 0o700)
        digest = Path(tmp, digest_file.name)
        digest.write_text(hashlib.sha256(output.read_bytes()).hexdigest() + "\n")
        os.chmod(digest, 0o600)
        os.replace(output, library)  # atomic: a concurrent loader sees the whole library or none
        os.replace(digest, digest_file)


