"""Model files: YAML with units in, a validated `ModelSpec` of SI floats out.

Every error is a `ModelError` whose message is one line naming the file, the line (where YAML
knows it), the key and the problem. Nothing from the file is evaluated as code.
"""

from __future__ import annotations

import difflib
import math
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from arcgen.codegen.cnames import NAME_PATTERN, reserved_reason
from arcgen.hydraulics.interface import THETA, THETA_NAMES
from arcgen.hydraulics.units import SI_UNITS, UnitError, clip, to_si

# the longest name: every generated symbol and file name is built from it (`NAME_fault_outputs`, ...)
MAX_NAME = 48
# the folders (and C prefixes) the commands write beside a model's own <name>/: a model named with one of
# these endings would take another model's (its files overwritten, its symbols defined twice when linked)
COMPANION_SUFFIXES = {"_velocity": "`arcgen build` writes the velocity estimate of a model <m> as <m>_velocity",
                      "_plant": "`arcgen plant` writes the simulated cylinder of a model <m> as <m>_plant"}
# A model file has about a hundred values; YAML aliases could make millions of them out of a few lines.
MAX_VALUES = 10_000
# `1e-8` is a number in YAML 1.2 but a string to PyYAML (YAML 1.1 wants `1.0e-8`); read it as a number.
PLAIN_FLOAT = re.compile(r"[-+]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)[eE][-+]?[0-9]+")
# YAML 1.1 (PyYAML) also reads `36:40` (sexagesimal: 2200), `0x898`, `017` (octal: 15), `0b11` and
# `1_000` as numbers; YAML 1.2 reads none of them so. A plain number must be one of these plain forms.
PLAIN_INT = re.compile(r"[-+]?(?:0|[1-9][0-9]*)")
PLAIN_DECIMAL = re.compile(r"[-+]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][-+]?[0-9]+)?|[-+]?\.(?:inf|Inf|INF)"
                           r"|\.(?:nan|NaN|NAN)")
GAIN_FORMS = ("constant", "theorem")
THETA_KEYS = THETA_NAMES
# The kind of each θ entry, from its SI unit: θ1, θ2 accelerations, θ3..θ6 rates.
THETA_KINDS = tuple(next(k for k, u in SI_UNITS.items() if u == unit) for _, unit in THETA)

PLANT_KINDS = {
    "A1": "area", "A2": "area", "Vh1": "volume", "Vh2": "volume",
    "beta_e": "pressure", "Ps": "pressure", "Pr": "pressure",
    "m": "mass", "b": "damping", "Fc": "force", "Ctm": "leakage", "Cem1": "leakage", "Cem2": "leakage",
    "stroke": "length",
}
# The valve's flow gains: either kq1, kq2 of (3), or the datasheet's rated flow (RATED_KEYS).
FLOW_GAIN_KEYS = ("kq1", "kq2")
# Rated flow at a rated pressure drop across the valve (both metering lands, P->A plus B->T: the
# datasheet's Δp_N, e.g. 70 bar = 35 bar per land) at the rated signal; flow_ratio = kq2/kq1.
RATED_KINDS = {"rated_flow": "flow", "rated_drop": "pressure", "rated_signal": "voltage", "flow_ratio": "number"}
RATED_REQUIRED = ("rated_flow", "rated_drop", "rated_signal")
VALVE_ORDERS = (1, 2)
SCALING_KINDS = {"Sc3": "pressure", "Sc4": "voltage"}
CONTROLLER_REQUIRED = {
    "Ts": "time", "kp": "rate", "k2": "rate", "k3": "rate", "w2": "number", "w3": "number",
}
CONTROLLER_OPTIONAL = {
    "eps2": "number", "eps3": "number", "delta_d": "acceleration", "c_theta3": "number",
    "v_c": "velocity", "dp_min": "pressure", "xv_max": "voltage", "pressure_margin": "pressure",
    "velocity_cutoff": "frequency", "velocity_observer": "frequency",
}
PLANT_OPTIONAL = {"valve_bandwidth": "frequency"}  # order 1 (the older form of plant.valve)
VALVE_KINDS = {"order": "number", "bandwidth": "frequency", "damping": "number"}
# Boolean options of the controller section (beyond the paper), all false by default.
CONTROLLER_FLAGS = ("freeze_adaptation_on_saturation",)
# controller.valve_step (beyond the paper, docs/valve_step.md): false, or {k4, w4, k5, w5, spool}
# (k5, w5: step 4, a second-order valve's only)
VALVE_STEP_KEYS = ("k4", "w4", "k5", "w5", "spool")
SPOOL_SOURCES = ("estimated", "measured")  # the first is the default
# Plausible SI values, [low, high] inclusive, generous by orders of magnitude on either side of any
# hydraulic axis (docs/model-file.md's key table): a value outside is a typo or a unit slip, and far outside it
# overflows the law's arithmetic (Pr = -1e300 psi, gamma = 1e308, xv_max = 1e-300 V).
RANGES: dict[str, tuple[float, float]] = {
    "plant.A1": (1e-9, 100.0), "plant.A2": (1e-9, 100.0), "plant.Vh1": (1e-12, 1e3), "plant.Vh2": (1e-12, 1e3),
    "plant.kq1": (1e-16, 1.0), "plant.kq2": (1e-16, 1.0), "plant.beta_e": (1e5, 1e12),
    "plant.Ps": (-1e5, 1e9), "plant.Pr": (-1e5, 1e9), "plant.m": (1e-6, 1e9), "plant.b": (0.0, 1e12),
    "plant.Fc": (0.0, 1e10), "plant.Ctm": (0.0, 1e-3), "plant.Cem1": (0.0, 1e-3), "plant.Cem2": (0.0, 1e-3),
    "plant.stroke": (-1e3, 1e3), "plant.valve_bandwidth": (1e-3, 1e6),
    "plant.valve.bandwidth": (1e-3, 1e6), "plant.valve.damping": (1e-3, 100.0),
    "plant.rated_flow": (1e-9, 10.0), "plant.rated_drop": (1e2, 1e9), "plant.rated_signal": (1e-6, 1e4),
    "plant.flow_ratio": (1e-3, 1e3),
    "scaling.Sc3": (1.0, 1e10), "scaling.Sc4": (1e-9, 1e6),
    "controller.Ts": (1e-9, 10.0), "controller.kp": (1e-6, 1e9), "controller.k2": (1e-6, 1e9),
    "controller.k3": (1e-6, 1e9), "controller.w2": (1e-9, 1e9), "controller.w3": (1e-9, 1e9),
    "controller.eps2": (1e-12, 1e12), "controller.eps3": (1e-12, 1e12), "controller.delta_d": (0.0, 1e9),
    "controller.c_theta3": (1e-6, 1e6), "controller.v_c": (1e-9, 1e3), "controller.dp_min": (1e-6, 1e9),
    "controller.pressure_margin": (1e-6, 1e9),
    "controller.valve_step.k4": (1e-6, 1e9), "controller.valve_step.w4": (1e-9, 1e9),
    "controller.valve_step.k5": (1e-6, 1e9), "controller.valve_step.w5": (1e-9, 1e9),
    "controller.xv_max": (1e-6, 1e4), "controller.theta.min": (-1e12, 1e12),
    "controller.theta.max": (-1e12, 1e12), "controller.theta.init": (-1e12, 1e12),
    "controller.theta.gamma": (0.0, 1e12),
    "controller.uncertainty.m": (1e-6, 1e9), "controller.uncertainty.beta_e": (1e5, 1e12),
    "controller.uncertainty.dn": (-1e9, 1e9), "controller.uncertainty.Ctm": (0.0, 1e-3),
    "controller.uncertainty.Cem1": (0.0, 1e-3), "controller.uncertainty.Cem2": (0.0, 1e-3),
    **{f"controller.uncertainty.adapt.{k}": (0.0, 1e12) for k in ("m", "dn", "beta_e", "Ctm", "Cem1", "Cem2")},
    **{f"controller.uncertainty.{k}": (-1e12, 1e12) for k in ("min", "max", "init")},
    "controller.uncertainty.gamma": (0.0, 1e12),
}
# What a real hydraulic axis can have, {key: ((low, high), (usual low, usual high), display unit)}
# in SI, inclusive. Outside the first range is a typo or a unit slip (`Ps: 200` is read as 200 Pa):
# an error. Outside the second is merely unusual: a warning. These replace RANGES for their keys.
AXIS: dict[str, tuple[tuple[float, float], tuple[float, float], str]] = {
    **{f"plant.{k}": ((1e-6, 2.0), (2e-5, 0.3), "cm^2") for k in ("A1", "A2")},
    **{f"plant.{k}": ((1e-8, 10.0), (1e-6, 0.5), "L") for k in ("Vh1", "Vh2")},
    **{f"plant.{k}": ((1e-13, 1e-4), (1e-11, 1e-6), "") for k in ("kq1", "kq2")},
    **{f"{s}.beta_e": ((1e7, 5e9), (1e8, 2.5e9), "MPa") for s in ("plant", "controller.uncertainty")},
    "plant.Ps": ((1e5, 7e7), (2e6, 4.2e7), "bar"),
    "plant.Pr": ((-1e5, 1e7), (-1e5, 2e6), "bar"),
    **{f"{s}.m": ((1e-3, 1e7), (0.5, 1e5), "kg") for s in ("plant", "controller.uncertainty")},
    "plant.b": ((0.0, 1e9), (0.0, 1e7), ""),
    "plant.Fc": ((0.0, 1e8), (0.0, 1e6), "kN"),
    **{f"{s}.{k}": ((0.0, 1e-9), (0.0, 1e-11), "") for s in ("plant", "controller.uncertainty")
       for k in ("Ctm", "Cem1", "Cem2")},
    "plant.stroke": ((-20.0, 20.0), (-20.0, 20.0), "mm"),
    **{k: ((0.1, 2000.0), (2.0, 400.0), "Hz") for k in ("plant.valve_bandwidth", "plant.valve.bandwidth")},
    "plant.valve.damping": ((0.05, 10.0), (0.3, 2.0), ""),
    "plant.rated_flow": ((1e-7 / 6, 20000 / 6e4), (0.5 / 6e4, 3000 / 6e4), "l/min"),
    "plant.rated_drop": ((1e5, 7e7), (5e5, 2.1e7), "bar"),
    "plant.rated_signal": ((1e-4, 1e3), (5e-3, 100.0), "V"),
    "controller.Ts": ((1e-6, 0.1), (2e-5, 0.01), "ms"),
    "controller.velocity_cutoff": ((0.1, 1e5), (5.0, 200.0), "Hz"),
    "controller.velocity_observer": ((0.1, 1e5), (2.0, 150.0), "Hz"),
}
# From SI to the unit a message shows a value in.
DISPLAY = {"cm^2": 1e-4, "L": 1e-3, "MPa": 1e6, "bar": 1e5, "kg": 1.0, "kN": 1e3, "mm": 1e-3, "Hz": 1.0,
           "l/min": 1 / 6e4, "V": 1.0, "ms": 1e-3}
DEFAULT_V_C = 0.01  # m/s, ARC_SPEC §4
DEAD_VOLUME_FRACTION = 0.01  # of Vh1 (Vh2): the least chamber volume at the stroke's ends
DEFAULT_XV_MAX = 10.0  # V, ARC_SPEC §4
DEFAULT_DP_MIN_FRACTION = 0.01  # of Ps - Pr, ARC_SPEC §4
# of Ps - Pr: a measured pressure below Pr - margin or above Ps + margin is implausible (the
# PRESSURE_RANGE status bit, arcgen.hydraulics.arc.status_bits gives the reasons)
DEFAULT_PRESSURE_MARGIN_FRACTION = 0.05
# Plant values `arcgen identify` can estimate from rig logs; in a model file they may be the word
# IDENTIFY, which only `load_model(..., allow_identify=True)` accepts (each becomes NaN).
IDENTIFIABLE = ("kq1", "kq2", "beta_e", "m", "b", "Fc")
# controller.uncertainty: the physical range of each quantity a θ of (6) stands for, {key: (kind,
# default range of the plant, the θ it sets)}; θ1 = Sc3·A1/m, θ2 = dn, θ3 = βe·Sc4·kq1/(Vh·√Sc3),
# θ4..θ6 = leakage·βe/Vh (at the βe range's top).
UNCERTAINTY = {
    "m": ("mass", lambda p: (p.m, p.m), "theta1"),
    "dn": ("acceleration", lambda p: (-5.0, 5.0), "theta2"),  # ARC_SPEC §4's θ2 bounds
    "beta_e": ("pressure", lambda p: (p.beta_e, p.beta_e), "theta3"),
    "Ctm": ("leakage", lambda p: (0.0, p.Ctm), "theta4"),
    "Cem1": ("leakage", lambda p: (0.0, p.Cem1), "theta5"),
    "Cem2": ("leakage", lambda p: (0.0, p.Cem2), "theta6"),
}
# the adaptation rates when controller.uncertainty gives none: the paper's experiment, θ1 and θ2 adapted
DEFAULT_ADAPT = {"m": 0.01, "dn": 0.08}
IDENTIFY = "identify"


class ModelError(ValueError):
    """A model file that cannot be built; the message is one line for the user."""


@dataclass(frozen=True)
class ValveSpec:
    """The servovalve from command to spool, `plant.valve`: order 1, τ·ẋv = −xv + u with
    τ = 1/(2π·bandwidth); order 2, ẍv = ωn²·(u − xv) − 2·ζ·ωn·ẋv with ωn = 2π·bandwidth and
    ζ = damping. Bandwidth in Hz."""

    order: int
    bandwidth: float
    damping: float | None = None  # order 2 only

    def describe(self) -> str:
        if self.order == 1:
            return f"first-order {self.bandwidth:g} Hz"
        return f"second-order {self.bandwidth:g} Hz, ζ {self.damping:g}"


@dataclass(frozen=True)
class ValveStepSpec:
    """`controller.valve_step` (beyond the paper; docs/valve_step.md pins it): the servovalve as a
    third backstepping step, the paper's command its virtual control, and with a second-order valve
    (plant.valve order 2) a fourth, the desired spool velocity α4 its virtual control.

    k4 [1/s] > 0 is the gain of step 3 (required: the page pins no default), w4 > 0 its weight in
    V4 = V3 + (w4/2)·z4² (default w3), spool where the spool position comes from: `estimated` (a
    controller state xv_hat, the default) or `measured` (an input xv_meas; first order only).
    order is plant.valve's. First order: tau_v [s] = 1/(2π·bandwidth) is the valve's lag. Second
    order: omega_v = 2π·bandwidth [rad/s] and zeta = damping of ẍs = ωv²·(xc − xs) − 2ζ·ωv·ẋs, k5
    [1/s] > 0 the gain of step 4 (required) and w5 > 0 its weight in V5 = V4 + (w5/2)·z5² (default
    w4)."""

    k4: float
    w4: float
    spool: str
    tau_v: float | None  # order 1 only
    order: int = 1
    omega_v: float | None = None  # order 2 only
    zeta: float | None = None  # order 2 only
    k5: float | None = None  # order 2 only
    w5: float | None = None  # order 2 only

    def describe(self) -> str:
        if self.order == 1:
            return f"k4 {self.k4!r}, w4 {self.w4!r}, spool {self.spool}, tau_v {self.tau_v!r}"
        return (f"k4 {self.k4!r}, w4 {self.w4!r}, k5 {self.k5!r}, w5 {self.w5!r}, spool {self.spool}, "
                f"omega_v {self.omega_v!r}, zeta {self.zeta!r}")


@dataclass(frozen=True)
class PlantParams:
    """Cylinder and valve, SI: areas m², volumes m³, kq m³/(s·V·√Pa), pressures Pa, m kg."""

    A1: float
    A2: float
    Vh1: float
    Vh2: float
    kq1: float
    kq2: float
    beta_e: float
    Ps: float
    Pr: float
    m: float
    b: float
    Fc: float
    Ctm: float
    Cem1: float
    Cem2: float
    stroke: tuple[float, float]
    # the servovalve's dynamics; None: not given. Used by the simulator's valve, the build-time loop
    # check and `arcgen design`, not by the law (the paper's law neglects the valve).
    valve: ValveSpec | None = None

    @property
    def valve_bandwidth(self) -> float | None:
        """The valve's bandwidth in Hz (a first-order valve's −3 dB point, a second-order one's
        natural frequency), None when the model file gives no valve."""
        return None if self.valve is None else self.valve.bandwidth

    @property
    def Vh(self) -> float:
        """Reference volume: both chambers hold it at the same position (ARC_SPEC §1)."""
        return (self.Vh1 * self.A2 + self.Vh2 * self.A1) / (self.A1 + self.A2)


@dataclass(frozen=True)
class Scaling:
    """Scales of (4): x3 = P1/Sc3 [Sc3 in Pa], u = xv/Sc4 [Sc4 in V]."""

    Sc3: float
    Sc4: float


@dataclass(frozen=True)
class ThetaSpec:
    """One parameter of (6): initial estimate, projection bounds (7), adaptation rate γ."""

    init: float
    min: float
    max: float
    gamma: float


@dataclass(frozen=True)
class ControllerSpec:
    """Controller settings of ARC_SPEC §2; eps2/eps3 are None when the ε term is absent."""

    Ts: float
    kp: float
    k2: float
    k3: float
    w2: float
    w3: float
    gain_form: str
    eps2: float | None
    eps3: float | None
    delta_d: float
    c_theta3: tuple[float, ...]
    v_c: float
    dp_min: float
    xv_max: float
    pressure_margin: float  # a measured pressure outside [Pr - margin, Ps + margin] raises PRESSURE_RANGE
    freeze_adaptation_on_saturation: bool  # beyond the paper: θ̂next = θ̂ while |xv_raw| > xv_max
    theta: tuple[ThetaSpec, ...]
    valve_step: ValveStepSpec | None = None  # beyond the paper: None is off (the paper's law)
    # Hz: the cut-off of the velocity estimate x2 the step is fed (the DAQ's filtered difference of
    # the position); not part of the law: the loop check, design, sim and sweep assume it. None: the
    # simulated rig's own (arcgen.hydraulics.velocity.RIG_CUTOFF_HZ); the build writes the estimate too
    velocity_cutoff: float | None = None
    # Hz: instead, the bandwidth of the DAQ's pressure-aided velocity observer (arcgen.sim.sensors,
    # velocity "observer": all three poles at this frequency); not part of the law either. None: none
    velocity_observer: float | None = None


@dataclass(frozen=True)
class ModelSpec:
    """A validated model file."""

    name: str
    plant: PlantParams
    scaling: Scaling
    controller: ControllerSpec
    source: str
    # "file:line: warning: key: ..." for each value a hydraulic axis seldom has (AXIS)
    warnings: tuple[str, ...] = field(default=(), compare=False)

    @property
    def theta0(self) -> tuple[float, ...]:
        return tuple(t.init for t in self.controller.theta)


def nominal_theta(plant: PlantParams, scaling: Scaling) -> tuple[float, ...]:
    """θ of (6) at the plant's nominal values; θ2 = dn is nominally 0."""
    vh = plant.Vh
    return (
        scaling.Sc3 * plant.A1 / plant.m,
        0.0,
        plant.beta_e * scaling.Sc4 * plant.kq1 / (vh * math.sqrt(scaling.Sc3)),
        plant.Ctm * plant.beta_e / vh,
        plant.Cem1 * plant.beta_e / vh,
        plant.Cem2 * plant.beta_e / vh,
    )


def safe_source(source: str) -> str:
    """The file name as the generated files quote it: characters that could end a comment or a
    docstring there (quotes, `*/`, newlines, ...) become `_`."""
    return re.sub(r"[^A-Za-z0-9_.+-]", "_", source) or "_"


def printable(text: str, limit: int = 120) -> str:
    """`text` as one line of a message: control and other unprintable characters escaped (a key holding
    a newline must not split the message), at most `limit` characters (then an ellipsis)."""
    shown = "".join(c if c.isprintable() else repr(c)[1:-1] for c in text[: limit + 1])
    return shown if len(shown) <= limit else shown[: limit - 1] + "…"


def load_model(path: str | Path, allow_identify: bool = False) -> ModelSpec:
    """Read and validate a model file.

    With `allow_identify`, the plant values of IDENTIFIABLE may be the word `identify`; they are NaN
    in the result, as are the θ initial values that depend on them (for `arcgen identify` only).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ModelError(f"{path}: cannot read the model file ({exc.strerror or exc})") from None
    except UnicodeDecodeError:
        raise ModelError(f"{path}: the model file is not UTF-8 text") from None
    return parse_model(text, source=path.name, allow_identify=allow_identify)


def parse_model(text: str, source: str = "<model>", allow_identify: bool = False) -> ModelSpec:
    """Validate model-file text; `source` names it in messages and in generated files."""
    doc = _Document(text, source)
    doc.allow_identify = allow_identify
    return doc.model()


class _Document:
    """A composed YAML document that remembers the line of every key."""

    def __init__(self, text: str, source: str) -> None:
        self.source = source
        self.allow_identify = False
        self.lines: dict[str, int] = {}
        self.warnings: list[str] = []  # values a hydraulic axis seldom has (AXIS)
        self._bare: set[str] = set()  # numbers given without a unit
        self._open: set[int] = set()  # the nodes being converted: an alias to one of them is a loop
        self._count = 0
        self._numbers: list[tuple[str, float, str]] = []  # (path, SI value, kind) not yet range-checked
        try:
            node = yaml.compose(text, Loader=yaml.SafeLoader)
        except yaml.MarkedYAMLError as exc:
            mark = exc.problem_mark or exc.context_mark
            where = f"{source}:{mark.line + 1}" if mark else source
            raise ModelError(f"{where}: YAML syntax error: {exc.problem or exc.context}") from None
        except yaml.YAMLError as exc:  # e.g. a control character; the message's first line says which
            raise ModelError(f"{source}: YAML error: {str(exc).splitlines()[0]}") from None
        except RecursionError:
            raise ModelError(f"{source}: YAML error: values nested too deeply") from None
        if node is None:
            raise ModelError(f"{source}: the model file is empty")
        try:
            self.data = self._value(node, "")
        except RecursionError:
            raise ModelError(f"{source}: YAML error: values nested too deeply") from None

    # -- YAML nodes to plain values, recording lines -------------------------------------------
    def _value(self, node: yaml.Node, path: str) -> Any:
        self.lines.setdefault(path, node.start_mark.line + 1)
        self._count += 1
        if self._count > MAX_VALUES:
            self._fail(path, f"the model file holds more than {MAX_VALUES} values (YAML aliases?)")
        if id(node) in self._open:
            self._fail(path, "a YAML alias refers to a value that contains it")
        if isinstance(node, (yaml.MappingNode, yaml.SequenceNode)):
            self._open.add(id(node))
            try:
                return self._collection(node, path)
            finally:
                self._open.discard(id(node))
        if node.tag == "tag:yaml.org,2002:str" and node.style is None and PLAIN_FLOAT.fullmatch(node.value):
            return float(node.value)
        if node.tag == "tag:yaml.org,2002:bool" and node.value.lower() not in ("true", "false"):
            self._fail(path, f"{clip(node.value)!r} is a YAML 1.1 boolean form; write true or false")
        if node.tag in ("tag:yaml.org,2002:int", "tag:yaml.org,2002:float") and node.style is None:
            plain = PLAIN_INT if node.tag.endswith("int") else PLAIN_DECIMAL
            if not plain.fullmatch(node.value):
                self._fail(path, f"{clip(node.value)!r} is a YAML 1.1 number form (sexagesimal, hexadecimal, octal, "
                                 f"binary or with '_'); write the number in plain decimal")
        try:
            return yaml.SafeLoader("").construct_object(node)
        except yaml.MarkedYAMLError as exc:
            self._fail(path, f"cannot read the value ({exc.problem or exc.context})")
        except (yaml.YAMLError, ValueError, OverflowError) as exc:  # e.g. an integer of 5000 digits
            first = (str(exc).splitlines() or [type(exc).__name__])[0]
            self._fail(path, f"cannot read the value ({first})")

    def _collection(self, node: yaml.MappingNode | yaml.SequenceNode, path: str) -> Any:
        if isinstance(node, yaml.MappingNode):
            out: dict[str, Any] = {}
            for key_node, value_node in node.value:
                if not isinstance(key_node, yaml.ScalarNode):
                    self._fail(path, "keys must be plain names", key_node.start_mark.line + 1)
                key = str(key_node.value)
                sub = f"{path}.{key}" if path else key
                if key in out:
                    self._fail(sub, "duplicate key", key_node.start_mark.line + 1)
                self.lines[sub] = key_node.start_mark.line + 1
                out[key] = self._value(value_node, sub)
            return out
        return [self._value(item, f"{path}[{i}]") for i, item in enumerate(node.value)]

    def _fail(self, path: str, problem: str, line: int | None = None) -> None:
        line = line or self.lines.get(path)
        where = f"{self.source}:{line}" if line else self.source
        raise ModelError(f"{where}: {printable(path) or 'document'}: {problem}")

    # -- structure ----------------------------------------------------------------------------
    def _mapping(self, value: Any, path: str, required: tuple[str, ...], optional: tuple[str, ...] = ()) -> dict:
        if not isinstance(value, dict):
            self._fail(path, f"must be a mapping with keys {', '.join(required + optional)}")
        allowed = required + optional
        for key in value:
            if key not in allowed:
                close = ([a for a in allowed if a.lower() == str(key).lower()]
                         or difflib.get_close_matches(key[:100], allowed, n=1))
                hint = f" (did you mean {close[0]!r}?)" if close else f" (allowed: {', '.join(allowed)})"
                self._fail(f"{path}.{key}" if path else key, f"unknown key{hint}")
        for key in required:
            if key not in value:
                self._fail(f"{path}.{key}" if path else key, "missing key", self.lines.get(path))
        return value

    def _number(self, value: Any, path: str, kind: str) -> float:
        try:
            number = to_si(value, kind)
        except UnitError as exc:
            self._fail(path, str(exc))
        self._numbers.append((path, number, kind))
        if isinstance(value, (int, float)):
            self._bare.add(path)
        return number

    def _check_ranges(self) -> None:
        """Every number read since the last call against RANGES, in the order of the file."""
        for path, number, kind in sorted(self._numbers, key=lambda item: self.lines.get(item[0], 0)):
            key = re.sub(r"\[\d+\]", "", re.sub(r"\.theta\d\.", ".", path))
            unit = f" {SI_UNITS[kind]}" if SI_UNITS[kind] else ""
            if key in AXIS:
                self._check_axis(path, number, unit, *AXIS[key])
                continue
            lo, hi = RANGES[key]
            self._check(lo <= number <= hi, path, f"{number:g}{unit} is outside the plausible range "
                                                  f"[{lo:g}, {hi:g}]{unit}")
        self._numbers.clear()

    def _check_axis(self, path: str, number: float, unit: str, hard: tuple[float, float],
                    usual: tuple[float, float], shown: str) -> None:
        """An error outside what a hydraulic axis can have, a warning outside what it usually has."""
        def text(value: float) -> str:
            return f"{value / DISPLAY[shown]:.4g} {shown}" if shown else f"{value:.4g}{unit}"

        value = f"{number:g}{unit}" + (f" ({text(number)})" if shown and shown != unit.strip() else "")
        lo, hi = hard
        if not lo <= number <= hi:
            bare = f" (a number without a unit is read in{unit})" if unit and path in self._bare else ""
            self._fail(path, f"{value} is outside what a hydraulic axis can have, {text(lo)} to {text(hi)}{bare}")
        lo, hi = usual
        if not lo <= number <= hi:
            line = self.lines.get(path)
            where = f"{self.source}:{line}" if line else self.source
            self.warnings.append(f"{where}: warning: {printable(path)}: {value} is unusual for a hydraulic axis "
                                 f"(usually {text(lo)} to {text(hi)}); check the value and its unit")

    def _check(self, ok: bool, path: str, problem: str) -> None:
        if not ok:
            self._fail(path, problem)

    # -- sections -----------------------------------------------------------------------------
    def model(self) -> ModelSpec:
        top = self._mapping(self.data, "", ("name", "plant", "scaling", "controller"))
        name = top["name"]
        self._check(isinstance(name, str) and bool(NAME_PATTERN.match(name)), "name",
                    f"must be a C identifier in lower case ([a-z_][a-z0-9_]*), got {clip(repr(name))}")
        self._check(len(name) <= MAX_NAME, "name", f"must be at most {MAX_NAME} characters, got {len(name)}")
        reason = reserved_reason(name)
        self._check(reason is None, "name", f"{name!r} is reserved: {reason}")
        ending = next((e for e in COMPANION_SUFFIXES if name.endswith(e)), None)
        self._check(ending is None, "name", f"must not end in {ending!r}: {COMPANION_SUFFIXES.get(ending, '')}")
        plant = self._plant(top["plant"])
        scaling = self._scaling(top["scaling"])
        controller = self._controller(top["controller"], plant, scaling)
        return ModelSpec(name=name, plant=plant, scaling=scaling, controller=controller,
                         source=safe_source(self.source), warnings=tuple(self.warnings))

    def _plant(self, raw: Any) -> PlantParams:
        section = self._mapping(raw, "plant", tuple(PLANT_KINDS),
                                (*FLOW_GAIN_KEYS, *RATED_KINDS, "valve", *PLANT_OPTIONAL))
        values: dict[str, Any] = {}
        identified = set()
        gains = self._flow_gain_kinds(section)  # in the file's usual order: after the volumes
        kinds = {**{k: v for k, v in PLANT_KINDS.items() if k in ("A1", "A2", "Vh1", "Vh2")}, **gains,
                 **{k: v for k, v in PLANT_KINDS.items() if k not in ("A1", "A2", "Vh1", "Vh2")}}
        for key, kind in kinds.items():
            if key in IDENTIFIABLE and section[key] == IDENTIFY:
                self._check(self.allow_identify, f"plant.{key}", "is 'identify': run `arcgen identify "
                            "MODEL.yaml LOG.csv ... --out IDENTIFIED.yaml` and build the file it writes")
                values[key] = math.nan
                identified.add(key)
            elif key != "stroke":
                values[key] = self._number(section[key], f"plant.{key}", kind)
        for key in ("A1", "A2", "Vh1", "Vh2", "kq1", "kq2", "beta_e", "m", *RATED_KINDS):
            if key in values and key not in identified:
                self._check_positive(values[key], f"plant.{key}")
        if "rated_flow" in values:
            values.update(self._rated_flow_gains(values))
        for key in ("b", "Fc", "Ctm", "Cem1", "Cem2"):
            if key not in identified:
                self._check(values[key] >= 0, f"plant.{key}", f"must not be negative, got {values[key]:g}")
        self._check(values["Ps"] > values["Pr"], "plant.Ps", f"supply pressure Ps must exceed return pressure Pr, "
                    f"got Ps {values['Ps']:g} Pa, Pr {values['Pr']:g} Pa")
        stroke = section["stroke"]
        self._check(isinstance(stroke, list) and len(stroke) == 2, "plant.stroke", "must be a list [min, max]")
        lo = self._number(stroke[0], "plant.stroke[0]", "length")
        hi = self._number(stroke[1], "plant.stroke[1]", "length")
        self._check(lo < hi, "plant.stroke", f"min must be less than max, got [{lo:g}, {hi:g}] m")
        v1 = values["Vh1"] + values["A1"] * lo
        v2 = values["Vh2"] - values["A2"] * hi
        # a chamber keeps the volume of its ports and hoses at the stroke's end; one that (nearly)
        # vanishes there makes h1 or h2 = Vh/V a ratio of rounding errors
        for i, (v, vh, x, form) in enumerate(((v1, values["Vh1"], lo, "Vh1 + A1*x1"),
                                              (v2, values["Vh2"], hi, "Vh2 - A2*x1")), 1):
            self._check(v >= DEAD_VOLUME_FRACTION * vh, "plant.stroke",
                        f"chamber {i} volume {form} is {v * 1e3:.3g} L at x1 = {x:g} m: it must keep at least "
                        f"{100 * DEAD_VOLUME_FRACTION:g} % of Vh{i} ({DEAD_VOLUME_FRACTION * vh * 1e3:.3g} L), "
                        "the volume of its ports and hoses")
        values["stroke"] = (lo, hi)
        values["valve"] = self._valve(section)
        self._check_ranges()
        return PlantParams(**values)

    def _flow_gain_kinds(self, section: dict) -> dict[str, str]:
        """The kinds of the flow-gain keys the file uses: kq1, kq2 or the rated values, not both."""
        gains = [k for k in FLOW_GAIN_KEYS if k in section]
        rated = [k for k in RATED_KINDS if k in section]
        if gains and rated:
            self._fail(f"plant.{rated[0]}", f"give the flow gains either as kq1, kq2 or as "
                                            f"{', '.join(RATED_REQUIRED)}, not both (plant.{gains[0]} is given)")
        if rated:
            for key in RATED_REQUIRED:
                if key not in section:
                    self._fail(f"plant.{key}", f"missing key (the rated form of the flow gains needs "
                                               f"{', '.join(RATED_REQUIRED)})", self.lines.get("plant"))
            return {k: RATED_KINDS[k] for k in rated}
        for key in FLOW_GAIN_KEYS:
            if key not in section:
                self._fail(f"plant.{key}", f"missing key (or give the valve's {', '.join(RATED_REQUIRED)} "
                                           f"instead of kq1, kq2)", self.lines.get("plant"))
        return {"kq1": "flow_gain", "kq2": "flow_gain"}

    @staticmethod
    def _rated_flow_gains(values: dict[str, Any]) -> dict[str, float]:
        """kq1, kq2 of (3) from the datasheet: Q_N = kq·u_N·√(Δp_N/2), the rated drop Δp_N across
        the valve split equally between its two metering lands; kq2 = flow_ratio·kq1."""
        flow, drop, signal = (values.pop(k) for k in RATED_REQUIRED)
        ratio = values.pop("flow_ratio", 1.0)
        kq1 = flow / (signal * math.sqrt(drop / 2.0))
        return {"kq1": kq1, "kq2": ratio * kq1}

    def _valve(self, section: dict) -> ValveSpec | None:
        """`plant.valve` ({order, bandwidth, damping}) or the older `plant.valve_bandwidth` (order 1)."""
        if "valve_bandwidth" in section and "valve" in section:
            self._fail("plant.valve_bandwidth", "give plant.valve or plant.valve_bandwidth, not both")
        if "valve_bandwidth" in section:
            if section["valve_bandwidth"] is None:
                return None
            return ValveSpec(1, self._positive(section["valve_bandwidth"], "plant.valve_bandwidth", "frequency"))
        if "valve" not in section or section["valve"] is None:
            return None
        entry = self._mapping(section["valve"], "plant.valve", ("order", "bandwidth"), ("damping",))
        order = entry["order"]
        self._check(type(order) is int and order in VALVE_ORDERS, "plant.valve.order",
                    f"must be 1 (a first-order lag) or 2 (a second-order spool), got {clip(repr(order))}")
        bandwidth = self._positive(entry["bandwidth"], "plant.valve.bandwidth", "frequency")
        if order == 1:
            self._check("damping" not in entry, "plant.valve.damping",
                        "a first-order valve has no damping; give order: 2 or remove the key")
            return ValveSpec(1, bandwidth)
        if "damping" not in entry:
            self._fail("plant.valve.damping", "missing key (a second-order valve needs its damping ratio, "
                                              "e.g. 0.7)", self.lines.get("plant.valve"))
        return ValveSpec(2, bandwidth, self._positive(entry["damping"], "plant.valve.damping", "number"))

    def _scaling(self, raw: Any) -> Scaling:
        section = self._mapping(raw, "scaling", tuple(SCALING_KINDS))
        values = {key: self._number(section[key], f"scaling.{key}", kind) for key, kind in SCALING_KINDS.items()}
        for key, value in values.items():
            self._check_positive(value, f"scaling.{key}")
        self._check_ranges()
        return Scaling(**values)

    def _controller(self, raw: Any, plant: PlantParams, scaling: Scaling) -> ControllerSpec:
        has_ranges = isinstance(raw, dict) and "uncertainty" in raw  # then θ follows from it, theta overrides
        section = self._mapping(raw, "controller", (*CONTROLLER_REQUIRED, "gain_form",
                                                    *(() if has_ranges else ("theta",))),
                                (*CONTROLLER_OPTIONAL, *CONTROLLER_FLAGS, "valve_step", "uncertainty",
                                 *(("theta",) if has_ranges else ())))
        values: dict[str, Any] = {}
        for key, kind in CONTROLLER_REQUIRED.items():
            values[key] = self._number(section[key], f"controller.{key}", kind)
            self._check_positive(values[key], f"controller.{key}")
        form = section["gain_form"]
        self._check(isinstance(form, str) and form in GAIN_FORMS, "controller.gain_form",
                    f"must be one of {', '.join(GAIN_FORMS)}, got {clip(repr(form))}")
        values["gain_form"] = form
        for key in ("eps2", "eps3"):
            values[key] = None
            if key in section and section[key] is not None:
                values[key] = self._positive(section[key], f"controller.{key}", "number")
        values["delta_d"] = 0.0
        if "delta_d" in section:
            values["delta_d"] = self._number(section["delta_d"], "controller.delta_d", "acceleration")
            self._check(values["delta_d"] >= 0, "controller.delta_d", f"must not be negative, got {values['delta_d']:g}")
        values["c_theta3"] = (1.0,) * len(THETA_KEYS)
        if "c_theta3" in section:
            items = section["c_theta3"]
            self._check(isinstance(items, list) and len(items) == len(THETA_KEYS), "controller.c_theta3",
                        f"must be a list of {len(THETA_KEYS)} positive numbers")
            values["c_theta3"] = tuple(self._positive(v, f"controller.c_theta3[{i}]", "number")
                                       for i, v in enumerate(items))
        values["v_c"] = self._optional_positive(section, "v_c", "velocity", DEFAULT_V_C)
        values["xv_max"] = self._optional_positive(section, "xv_max", "voltage", DEFAULT_XV_MAX)
        values["dp_min"] = self._optional_positive(section, "dp_min", "pressure",
                                                   DEFAULT_DP_MIN_FRACTION * (plant.Ps - plant.Pr))
        self._check(values["dp_min"] < plant.Ps - plant.Pr, "controller.dp_min",
                    f"must be less than Ps - Pr = {plant.Ps - plant.Pr:g} Pa, got {values['dp_min']:g} Pa")
        for key in CONTROLLER_FLAGS:
            flag = section.get(key, False)
            self._check(isinstance(flag, bool), f"controller.{key}", f"must be true or false, got {clip(repr(flag))}")
            values[key] = flag
        values["pressure_margin"] = self._optional_positive(
            section, "pressure_margin", "pressure", DEFAULT_PRESSURE_MARGIN_FRACTION * (plant.Ps - plant.Pr))
        if section.get("valve_step", False) is not False:
            values["valve_step"] = self._valve_step(section["valve_step"], plant, values["w3"])
        if "velocity_cutoff" in section:
            cutoff = self._positive(section["velocity_cutoff"], "controller.velocity_cutoff", "frequency")
            self._check(cutoff < 0.5 / values["Ts"], "controller.velocity_cutoff",
                        f"must be below the sampling's Nyquist frequency 1/(2 Ts) = {0.5 / values['Ts']:g} Hz, "
                        f"got {cutoff:g} Hz")
            values["velocity_cutoff"] = cutoff
        if "velocity_observer" in section:
            self._check("velocity_cutoff" not in section, "controller.velocity_observer",
                        "give velocity_cutoff (a filtered difference) or velocity_observer (a pressure-aided "
                        "observer), not both: the DAQ feeds the step one velocity estimate")
            observer = self._positive(section["velocity_observer"], "controller.velocity_observer", "frequency")
            limit = 1.0 / (2.0 * math.pi * values["Ts"])
            self._check(observer < limit, "controller.velocity_observer",
                        f"must be below 1/(2π Ts) = {limit:.4g} Hz, where the observer's one Euler step a sample "
                        f"stays well damped, got {observer:g} Hz")
            values["velocity_observer"] = observer
        nominal = nominal_theta(plant, scaling)
        for i, value in enumerate(nominal):
            self._check(math.isfinite(value) or (self.allow_identify and math.isnan(value)), "controller.theta", f"the nominal theta{i + 1} of these plant and "
                                                                  f"scaling values is not a finite number")
        self._check_ranges()
        derived = self._uncertainty(section["uncertainty"], plant, scaling, nominal) if has_ranges else None
        values["theta"] = self._theta(section.get("theta", {}), nominal, derived)
        self._check_ranges()
        return ControllerSpec(**values)

    def _valve_step(self, raw: Any, plant: PlantParams, w3: float) -> ValveStepSpec:
        """`controller.valve_step`: true or {k4, w4, k5, w5, spool} (false is off and never reaches
        here); k5 required with a second-order plant.valve and refused with a first-order one."""
        path = "controller.valve_step"
        self._check(raw is True or isinstance(raw, dict), path,
                    f"must be false, true or a mapping {{k4, w4, k5, w5, spool}}, got {clip(repr(raw))}")
        entry = {} if raw is True else self._mapping(raw, path, (), VALVE_STEP_KEYS)
        if "k4" not in entry:
            self._fail(f"{path}.k4", "missing key (the valve step's gain [1/s] has no default; write "
                                     "valve_step: {k4: ...})", self.lines.get(path))
        k4 = self._positive(entry["k4"], f"{path}.k4", "rate")
        w4 = self._positive(entry["w4"], f"{path}.w4", "number") if "w4" in entry else w3
        self._check_ranges()
        spool = entry.get("spool", SPOOL_SOURCES[0])
        self._check(isinstance(spool, str) and spool in SPOOL_SOURCES, f"{path}.spool",
                    f"must be one of {', '.join(SPOOL_SOURCES)}, got {clip(repr(spool))}")
        self._check(plant.valve is not None, path, "needs plant.valve (its order and bandwidth give the "
                                                   "step's lag tau_v), e.g. valve: {order: 1, bandwidth: \"10 Hz\"}")
        valve = plant.valve
        omega_v = 2.0 * math.pi * valve.bandwidth
        if valve.order == 1:
            for key in ("k5", "w5"):
                self._check(key not in entry, f"{path}.{key}",
                            "a first-order valve has no step 4; remove the key or give plant.valve order: 2")
            return ValveStepSpec(k4=k4, w4=w4, spool=spool, tau_v=1.0 / omega_v)
        self._check(spool != "measured", f"{path}.spool",
                    "measured cannot be used with a second-order valve (plant.valve order 2): step 4 needs "
                    "the spool's rate, which a position feedback does not give; use spool: estimated")
        if "k5" not in entry:
            self._fail(f"{path}.k5", "missing key (a second-order valve's step 4 needs its gain [1/s], "
                                     "which has no default; write valve_step: {k4: ..., k5: ...})",
                       self.lines.get(path))
        k5 = self._positive(entry["k5"], f"{path}.k5", "rate")
        w5 = self._positive(entry["w5"], f"{path}.w5", "number") if "w5" in entry else w4
        self._check_ranges()
        return ValveStepSpec(k4=k4, w4=w4, spool=spool, tau_v=None, order=2, omega_v=omega_v,
                             zeta=valve.damping, k5=k5, w5=w5)

    def _uncertainty(self, raw: Any, plant: PlantParams, scaling: Scaling,
                     nominal: tuple[float, ...]) -> dict[str, dict[str, float]]:
        """θ entries {min, max, gamma} from `controller.uncertainty`: physical ranges (UNCERTAINTY)."""
        section = self._mapping(raw, "controller.uncertainty", ("m", "beta_e"),
                                (*(k for k in UNCERTAINTY if k not in ("m", "beta_e")), "adapt"))
        ranges: dict[str, tuple[float, float]] = {}
        for key, (kind, default, _) in UNCERTAINTY.items():
            path = f"controller.uncertainty.{key}"
            if key not in section:
                ranges[key] = default(plant)
                continue
            pair = section[key]
            self._check(isinstance(pair, list) and len(pair) == 2, path, "must be a list [min, max]")
            lo, hi = (self._number(v, f"{path}[{i}]", kind) for i, v in enumerate(pair))
            self._check(lo < hi, path, f"min must be less than max, got [{lo:g}, {hi:g}]")
            if key in ("m", "beta_e"):
                self._check(lo > 0, path, f"must be positive, got {lo:g}")
            else:
                self._check(key == "dn" or lo >= 0, path, f"must not be negative, got {lo:g}")
            ranges[key] = (lo, hi)
        adapt = self._mapping(section.get("adapt", {}), "controller.uncertainty.adapt", (), tuple(UNCERTAINTY))
        rates = {key: self._number(adapt[key], f"controller.uncertainty.adapt.{key}", "number") for key in adapt}
        if "adapt" not in section:
            rates = dict(DEFAULT_ADAPT)
        for key, rate in rates.items():
            self._check(rate >= 0, f"controller.uncertainty.adapt.{key}", f"must not be negative, got {rate:g}")
        sc3, vh = scaling.Sc3, plant.Vh
        theta3_per_beta = scaling.Sc4 * plant.kq1 / (vh * math.sqrt(sc3))
        (m_lo, m_hi), (b_lo, b_hi) = ranges["m"], ranges["beta_e"]
        bounds = [(sc3 * plant.A1 / m_hi, sc3 * plant.A1 / m_lo), ranges["dn"],
                  (b_lo * theta3_per_beta, b_hi * theta3_per_beta),
                  *((lo * b_hi / vh, max(hi * b_hi / vh, 1.0)) for lo, hi in (ranges[k] for k in ("Ctm", "Cem1", "Cem2")))]
        names = ("m", "dn", "beta_e", "Ctm", "Cem1", "Cem2")
        return {key: {"min": lo, "max": hi, "gamma": rates.get(name, 0.0)}
                for key, name, (lo, hi) in zip(THETA_KEYS, names, bounds)}

    def _positive(self, value: Any, path: str, kind: str) -> float:
        number = self._number(value, path, kind)
        self._check_positive(number, path)
        return number

    def _check_positive(self, number: float, path: str) -> None:
        self._check(number > 0, path, f"must be positive, got {number:g}")
        # the law divides by it: below the smallest normal float, 1/number is not finite
        self._check(number >= sys.float_info.min, path, f"is too small to divide by, got {number:g}")

    def _optional_positive(self, section: dict, key: str, kind: str, default: float) -> float:
        if key not in section:
            return default
        return self._positive(section[key], f"controller.{key}", kind)

    def _theta(self, raw: Any, nominal: tuple[float, ...],
               derived: dict[str, dict[str, float]] | None = None) -> tuple[ThetaSpec, ...]:
        """controller.theta (every entry), or the entries `derived` from controller.uncertainty with
        those controller.theta gives in their place."""
        section = self._mapping(raw, "controller.theta", () if derived else THETA_KEYS,
                                THETA_KEYS if derived else ())
        out = []
        for i, (key, kind) in enumerate(zip(THETA_KEYS, THETA_KINDS)):
            path = f"controller.theta.{key}" if key in section else "controller.uncertainty"
            entry = section[key] if key in section else derived[key]
            entry = self._mapping(entry, path, ("min", "max"), ("init", "gamma"))
            lo = self._number(entry["min"], f"{path}.min", kind)
            hi = self._number(entry["max"], f"{path}.max", kind)
            self._check(lo < hi, f"{path}.min", f"must be less than max, got min {lo:g} >= max {hi:g}")
            self._check(math.isfinite(hi - lo), f"{path}.max", f"max - min is too large, got [{lo:g}, {hi:g}]")
            if i in (0, 2):
                self._check(lo > 0, f"{path}.min", f"must be positive (θ{i + 1} > 0 physically), got {lo:g}")
            if "init" in entry:
                init = self._number(entry["init"], f"{path}.init", kind)
                self._check(lo <= init <= hi, f"{path}.init", f"initial value {init:g} is outside [{lo:g}, {hi:g}]")
            else:
                init = nominal[i]
                self._check(lo <= init <= hi or (self.allow_identify and math.isnan(init)), path, f"no init given, and the nominal value {init:g} "
                                                    f"is outside [{lo:g}, {hi:g}]")
            gamma = self._number(entry.get("gamma", 0.0), f"{path}.gamma", "number")
            self._check(gamma >= 0, f"{path}.gamma", f"must not be negative, got {gamma:g}")
            out.append(ThetaSpec(init=init, min=lo, max=hi, gamma=gamma))
        self._check(math.isfinite(sum((t.max - t.min) * (t.max - t.min) for t in out)), "controller.theta",
                    "the bounds are too far apart: |theta_max - theta_min|^2 is not a finite number")
        return tuple(out)
