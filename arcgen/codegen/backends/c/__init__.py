"""The C99 backend: `<name>.h`, `<name>.c` and the loader shim `<name>_batch.c`."""

from arcgen.codegen.backends.c.printer import c_literal

__all__ = ["c_literal"]
