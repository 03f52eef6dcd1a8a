"""The backends' common step (`StepFunction`) and the Python backend."""

from __future__ import annotations

import hashlib
import types
from pathlib import Path

import numpy as np

from arcgen.codegen.files import MANIFEST

from arcgen.runtime.checks import check_table, check_vector
from arcgen.runtime.interface import RuntimeBackendError, StepResult, result_type
from arcgen.runtime.manifest import Manifest


class StepFunction:
    """A generated step; `step` for one sample, `step_batch` for many rows at once.

    Both take the step's input arrays (`input_names`, the IR's order), positionally or by name: for
    the ARC `(ref, y, theta_hat)`, ref = (x1d, dx1d, ddx1d, dddx1d), y = (x1, x2, P1, P2),
    theta_hat = θ̂ of this sample; step_batch takes one row of each per evaluation. Both return a
    `StepResult` of this build's fields (`result_fields`): the command and the diagnostics, each
    state's next value `<base>_next` (`theta_next` for theta_hat) and `status`. Every size, name and
    bound is the build's verified IR's: `inputs`, `sizes`, `entries`, `units`, `outputs` (the
    command, then the diagnostics), `roles`, `states` (each with `init`, `min`, `max`, `next`),
    `constants`, `status_bits`. For the ARC's callers: `theta0`, `theta_min`, `theta_max` are the
    first state's, and `Ts`, `xv_max`, `stroke` the constants of those names (None where the step
    has none).
    """

    backend = ""

    def __init__(self, build_dir: Path, manifest: Manifest) -> None:
        interface = manifest.interface
        self.build_dir = build_dir
        self.manifest = manifest.data
        self.name: str = manifest.name
        self.precision = manifest.precision
        self.interface = interface
        self.inputs = interface.inputs
        self.input_names: tuple[str, ...] = tuple(g.name for g in interface.inputs)
        self.sizes = manifest.sizes  # every input array's size, by name
        self.entries = manifest.entries  # every input array's entry names, by name
        self.units = {g.name: g.units for g in interface.inputs}
        self.outputs = manifest.outputs  # the command, then the diagnostics
        self.roles = dict(interface.outputs)
        self.command: str = interface.command
        self.states = interface.states
        self.next_names = tuple(n for s in interface.states for n in s.next)  # the next states' entries
        self.result_fields = interface.fields
        self.result_type = result_type(interface.fields, interface.aliases)
        self._make = self.result_type._make
        self._checks = tuple((g.name, g.size) for g in interface.inputs)
        first = interface.states[0]  # θ̂ of the ARC: its initial value and bounds
        self.theta0 = first.init
        self.theta_min = first.min
        self.theta_max = first.max
        self.constants = manifest.constants
        self.Ts: float | None = self.constants.get("Ts")
        self.xv_max: float | None = self.constants.get("xv_max")
        ends = (self.constants.get("stroke_min"), self.constants.get("stroke_max"))
        self.stroke = None if None in ends else ends
        self.status_bits: dict[str, int] = manifest.status_bits

    def initial_states(self, rows: int | None = None) -> dict[str, np.ndarray]:
        """Each state's initial value by the state's name (`rows` rows of it, for step_batch): with
        the plain arrays, the arguments of a first call, `step(ref, y, **step.initial_states())`."""
        if rows is None:
            return {s.name: s.init.copy() for s in self.states}
        return {s.name: np.tile(s.init, (rows, 1)) for s in self.states}

    def next_states(self, result: StepResult) -> dict[str, np.ndarray]:
        """Each state's next value in a result, by the state's name: the states of the next call."""
        return {s.name: getattr(result, s.field) for s in self.states}

    def _arrays(self, method: str, args: tuple, named: dict) -> tuple:
        """The arrays of a call in the IR's order, from positional and keyword arguments."""
        names = self.input_names
        if not named and len(args) == len(names):
            return args
        if not args and len(named) == len(names) and all(n in named for n in names):
            return tuple([named[n] for n in names])
        if len(args) > len(names):
            raise TypeError(f"{method}() takes the {len(names)} arrays {', '.join(names)}, got {len(args)}")
        values = dict(zip(names, args))
        for key, value in named.items():
            if key not in names:
                raise TypeError(f"{method}() got an unexpected array {key!r} (the step takes {', '.join(names)})")
            if key in values:
                raise TypeError(f"{method}() got the array {key!r} twice")
            values[key] = value
        missing = [n for n in names if n not in values]
        if missing:
            raise TypeError(f"{method}() missing the array{'s' if len(missing) > 1 else ''} {', '.join(missing)}")
        return tuple(values[n] for n in names)

    def _vectors(self, arrays: tuple) -> list[tuple[float, ...]]:
        return [check_vector(a, name, size) for a, (name, size) in zip(arrays, self._checks)]

    def _tables(self, arrays: tuple) -> tuple[np.ndarray, ...]:
        tables = tuple(check_table(a, g.name, g.size) for a, g in zip(arrays, self.inputs))
        rows = [t.shape[0] for t in tables]
        if len(set(rows)) != 1:
            names = self.input_names
            listed = f"{', '.join(names[:-1])} and {names[-1]}" if len(names) > 1 else names[0]
            counts = f"{', '.join(map(str, rows[:-1]))} and {rows[-1]}" if len(rows) > 1 else str(rows[0])
            raise ValueError(f"step_batch: {listed} must have the same number of rows, got {counts}")
        return tables

    def step(self, *arrays, **named) -> StepResult:
        raise NotImplementedError

    def step_batch(self, *arrays, **named) -> StepResult:
        raise NotImplementedError


class PythonStep(StepFunction):
    """The Python backend: the build's verified module, executed.

    A float build's module computes in float (numpy.float32, see arcgen.codegen.backends.python.backend)
    with the literals, inward-rounded bounds and exact constant comparisons of the C float step, so
    the two backends of one build agree on the status bits and on non-finite and overflowing values:
    an input no float holds (x2 = 1e39, P1 = 1e300) is NONFINITE_INPUT in both, a value that
    overflows the float range inside the law (x2 = 1e19) NUMERIC_FAULT in both. Rounding the inputs
    to float here and computing in double would only cover the first. The module's PRECISION must
    be the manifest's (one without it, of an older arcgen, computes in double).
    """

    backend = "python"

    def __init__(self, build_dir: Path, manifest: Manifest) -> None:
        super().__init__(build_dir, manifest)
        file = f"{self.name}.py"
        manifest.files_of("python", (file,))
        source = manifest.verified(build_dir, file)
        digest = hashlib.sha256(source).hexdigest()[:16]
        module = types.ModuleType(f"arcgen_generated_{self.name}_{digest}")
        module.__file__ = str(build_dir / file)
        try:
            exec(compile(source, module.__file__, "exec"), module.__dict__)  # the verified bytes
        except Exception as exc:  # noqa: BLE001 - any failure of a generated module is one line
            raise RuntimeBackendError(f"{build_dir / file}: cannot be loaded ({type(exc).__name__}: {exc})") from None
        # The module must have been written for the IR's interface: its outputs, each state's
        # initial value, its arguments and the entries it unpacks them into.
        entries = ", ".join(e for g in self.inputs for e in g.entries)
        code = getattr(module.step, "__code__", None)
        if (getattr(module, "OUTPUTS", None) != tuple(self.outputs)
                or any(len(getattr(module, f"{s.base.upper()}0", ())) != len(s.entries) for s in self.states)
                or code is None or code.co_varnames[:code.co_argcount] != self.input_names
                or f"\n    {entries} = ".encode() not in source):
            raise RuntimeBackendError(f"{build_dir / file}: its OUTPUTS, state and arguments are not those of "
                                      f"{self.name}.ir.json")
        # The module computes in its PRECISION (a module without one, of an older arcgen, in double):
        # a float build's Python step must compute in float, as its C step does.
        precision = getattr(module, "PRECISION", "double")
        if precision != manifest.precision:
            raise RuntimeBackendError(f"{build_dir / MANIFEST}: precision: {manifest.precision!r} but {file} computes "
                                      f"in {str(precision)[:20]!r} (rebuild it with this arcgen)")
        self.module = module
        self._n_values = len(self.outputs)

    def step(self, *arrays, **named) -> StepResult:
        r = self.module.step(*self._vectors(self._arrays("step", arrays, named)))
        n = self._n_values
        return self._make((*r[:n], *[np.array(s, dtype=float) for s in r[n:-1]], r[-1]))

    def step_batch(self, *arrays, **named) -> StepResult:
        r = self.module.step_batch(*self._tables(self._arrays("step_batch", arrays, named)))
        return self.result_type._make((*(np.asarray(v, dtype=np.float64) for v in r[:-1]), r[-1]))


