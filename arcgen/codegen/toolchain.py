"""The one lookup of the host's C compiler: `$CC` (split as a shell would, so `CC="ccache gcc"` works),
else `cc`. The runtime (loading a build's C), the FMU backend (its binary) and the compiled closed
loop all compile with it."""

from __future__ import annotations

import os
import shlex
import shutil


class NoCompiler(RuntimeError):
    """No C compiler on this machine; the message is one line for the user."""


def compiler() -> list[str]:
    """The compiler command as an argument list, or NoCompiler naming what was looked for."""
    command = shlex.split(os.environ.get("CC", "cc"))
    if not command or shutil.which(command[0]) is None:
        raise NoCompiler(f"no C compiler found (looked for {command[0] if command else 'cc'!r}); "
                         "install gcc or clang, or set CC")
    return command
