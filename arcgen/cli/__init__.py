"""The `arcgen` command: new, build, design, eval, sim, sweep, tune, plant, identify."""

from __future__ import annotations

import argparse
import sys

from arcgen.hydraulics.model import ModelError

# One module a command (arcgen.cli.build, .eval, .plant, .design, .new, .sim, .sweep, .identify), each
# with its parser and its run; this module is the entry: `main`, the errors every command reports in
# one line, and the table of commands.


class UsageError(Exception):
    """A problem with the command line or its files; one line for the user."""


# Every command: the module that adds its parser, the function there, and its one-line help. Only the
# command given is imported (its modules load sympy, numpy, matplotlib, dask...): `arcgen --version`
# and `arcgen --help` import none of them.
COMMANDS: dict[str, tuple[str, str, str]] = {
    "new": ("arcgen.cli.new", "add_parser", "write a model file from a cylinder's and a valve's datasheet numbers"),
    "build": ("arcgen.cli.build", "add_parser", "generate the Python and C step functions of a model file"),
    "design": ("arcgen.cli.design", "add_parser", "choose kp, k2, k3 from the loop's margins at every corner (seconds)"),
    "eval": ("arcgen.cli.eval", "add_parser", "evaluate a build on every row of a CSV file"),
    "sim": ("arcgen.cli.sim", "add_parser", "simulate ARC, DRC and PID in closed loop with a nonlinear cylinder"),
    "sweep": ("arcgen.cli.sweep", "add_parser",
              "Monte-Carlo robustness sweep of ARC, DRC and PID over the true rig's parameters"),
    "tune": ("arcgen.cli.sweep", "add_tune_parser",
             "choose ARC gains that minimise the p95 RMS error over a robustness sweep"),
    "plant": ("arcgen.cli.plant", "add_parser", "generate the C simulation plant (1)-(3) of a model file"),
    "identify": ("arcgen.cli.identify", "add_parser", "estimate kq1, kq2, beta_e, m, b, Fc of a model file from rig logs"),
}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    command = next((a for a in argv if not a.startswith("-")), None)
    parser = _parser(command)
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (ModelError, UsageError) as exc:
        print(f"arcgen: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:  # the runtime's errors: no compiler, not a build, ...
        print(f"arcgen: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:  # e.g. an output folder that is a file or not writable
        print(f"arcgen: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


def _parser(command: str | None = None) -> argparse.ArgumentParser:
    """The command line; only `command`'s own parser is built in full (COMMANDS)."""
    import importlib

    parser = argparse.ArgumentParser(prog="arcgen", description=__doc__)
    parser.add_argument("--version", action="version", version=f"arcgen {_version()}")
    sub = parser.add_subparsers(required=True, metavar="COMMAND")
    for name, (module, function, help_text) in COMMANDS.items():
        if name == command:
            getattr(importlib.import_module(module), function)(sub)
        else:
            sub.add_parser(name, help=help_text)
    return parser


def _version() -> str:
    """The installed package's version (pyproject.toml)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("arcgen")
    except PackageNotFoundError:
        return "unknown (not installed)"


