"""The jinja2 environment over the templates of every backend folder: `<backend>/<template>`."""

from __future__ import annotations

from functools import lru_cache
from importlib import resources
from typing import Any

import jinja2

PACKAGE = "arcgen.backends"


@lru_cache(maxsize=1)
def environment() -> jinja2.Environment:
    """Templates by `<backend>/<file>`, e.g. `c/step.c.j2` is arcgen/backends/c/templates/step.c.j2."""
    root = resources.files(PACKAGE)
    folders = sorted((p.name, p / "templates") for p in root.iterdir() if (p / "templates").is_dir())
    return jinja2.Environment(
        loader=jinja2.PrefixLoader({name: jinja2.FileSystemLoader(str(path)) for name, path in folders}),
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
        trim_blocks=True,
        lstrip_blocks=True,
        autoescape=False,
    )


def template_path(template: str) -> str:
    """Where a template lives in the source tree, for the generated files' headers."""
    backend, _, file = template.partition("/")
    return f"arcgen/backends/{backend}/templates/{file}"


def render(template: str, context: dict[str, Any]) -> str:
    return environment().get_template(template).render(**context)
