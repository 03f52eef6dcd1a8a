"""Code generators: each renders a StepIR into the files of one language."""

from arcgen.backends.c import render_c
from arcgen.backends.python import render_python

__all__ = ["render_c", "render_python"]
