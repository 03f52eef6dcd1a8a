"""arcgen: generates the adaptive robust controller of single-rod hydraulic actuators
(Yao, Bu, Reedy, Chiu) from a model file, as Python and C99 step functions.

`arcgen.load`, `StepFunction` and `StepResult` are the runtime's (arcgen.runtime), imported on first
use (PEP 562): `import arcgen` itself loads nothing heavy.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

__all__ = ["StepFunction", "StepResult", "load"]

if TYPE_CHECKING:
    from arcgen.runtime import StepFunction, StepResult, load


def __getattr__(name: str) -> Any:
    if name in __all__:
        import arcgen.runtime

        return getattr(arcgen.runtime, name)
    raise AttributeError(f"module 'arcgen' has no attribute {name!r}")
