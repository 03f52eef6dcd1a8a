"""arcgen: generates the adaptive robust controller of single-rod hydraulic actuators
(Yao, Bu, Reedy, Chiu) from a model file, as Python and C99 step functions."""

from arcgen.runtime import StepFunction, StepResult, load

__all__ = ["StepFunction", "StepResult", "load"]
