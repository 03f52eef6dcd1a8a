"""The one jinja2 environment: every template of the project, by `<folder>/<file>` under the top-level
`templates/` (`c/step.c.j2` is templates/c/step.c.j2), shipped in the wheel as arcgen/templates/."""

from __future__ import annotations

from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

import jinja2


def template_root() -> Path:
    """The templates folder: the installed package's (a wheel), else the source tree's top level."""
    packaged = Path(str(resources.files("arcgen"))) / "templates"
    return packaged if packaged.is_dir() else Path(__file__).resolve().parents[2] / "templates"


def _attr(value: object) -> str:
    """An XML attribute value, escaped (the FMU's model descriptions)."""
    return (str(value).replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
            .replace('"', "&quot;"))


@lru_cache(maxsize=1)
def environment() -> jinja2.Environment:
    """Templates by `<folder>/<file>`; a template includes another by the same name."""
    root = template_root()
    folders = sorted(p for p in root.iterdir() if p.is_dir())
    env = jinja2.Environment(
        loader=jinja2.PrefixLoader({p.name: jinja2.FileSystemLoader(str(p)) for p in folders}),
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
        trim_blocks=True,
        lstrip_blocks=True,
        autoescape=False,
    )
    env.filters["attr"] = _attr
    return env


def template_path(template: str) -> str:
    """Where a template lives in the source tree, for the generated files' headers."""
    return f"templates/{template}"


def render(template: str, context: dict[str, Any]) -> str:
    return environment().get_template(template).render(**context)
