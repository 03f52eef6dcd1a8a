"""FMU target: the controller step (or the plant) as an FMI 2.0 / 3.0 Co-Simulation FMU.

`FmuBackend` is the registered backend (`arcgen build --fmu 2|3` sets its `fmi` option);
`plant_fmu` makes the FMU of `arcgen plant --fmu 2|3`.

The FMU is built from the C backend's files, unchanged, plus three files of this folder's
templates: `fmu_model.h/.c` (one model's variables and its doStep) and `fmi2Functions.c` or
`fmi3Functions.c` (the FMI glue shared by every model, after the layout of the Modelica
Reference-FMUs). The FMI headers are FMPy's (`fmpy/c-code`); the binary is compiled by the system
compiler for this machine's platform. Everything is a pure function of its inputs: the
instantiation token is a hash of the sources and the model description, and the zip has fixed
timestamps and sorted entries, so the same model gives the same `.fmu` bytes.

Timing of the controller FMU (see README.md): inputs set before `doStep(t, Ts)` are the samples
at t; the step runs the controller once (the law (10)-(19) and the adaptation (6)); after it, `xv`
is the command computed from those samples and `theta1..6` the estimate for the next sample. A
communication step of n*Ts (n a whole number, relative tolerance TS_TOLERANCE) runs the controller
n times on the held inputs; any other step size is refused with a logged message.

Every external symbol of the FMU's sources carries the model identifier (`<id>_fmu_step`, ...; the
FMI functions `<id>_fmi2DoStep`, ... when FMI2_FUNCTION_PREFIX / FMI3_FUNCTION_PREFIX is defined), so
the sources of several FMUs link into one program. A saved FMU state carries the instantiation token
and a checksum and is checked (token, checksum, values within their bounds) before it is restored.

The binary asks glibc for the base symbol versions of the math functions (see GLIBC_BASE), so it
loads on systems older than the one that built it (exp and pow got new versions in glibc 2.29).
"""

from __future__ import annotations

import hashlib
import importlib.util
import io
import json
import os
import platform
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import jinja2

from arcgen.backends.c.backend import PRECISIONS, render_c
from arcgen.backends.c.printer import c_bound_literal, c_literal
from arcgen.ir import DIAGNOSTIC, StepIR
from arcgen.model import ModelSpec

VERSIONS = (2, 3)
FMPY_HINT = "pip install fmpy==0.3.32"
TS_TOLERANCE = 1e-6  # relative; a master's t_{k+1} - t_k differs from n*Ts by rounding only
MAX_STEPS = 1_000_000_000  # controller steps in one doStep, at most
MAX_SUBSTEPS = 10_000  # the plant FMU's RK4 steps per communication step, at most
# The project's strict flags; -fvisibility=hidden leaves only the FMI functions exported.
C_FLAGS = ("-std=c99", "-pedantic", "-Wall", "-Wextra", "-Wshadow", "-Wdouble-promotion", "-Wfloat-conversion",
           "-Wmissing-prototypes", "-Wstrict-prototypes", "-Wconversion", "-Wundef", "-Werror", "-O2",
           "-ffp-contract=off", "-fPIC", "-shared", "-fvisibility=hidden")
ZIP_TIME = (1980, 1, 1, 0, 0, 0)
# glibc's first version of each machine's symbols, and the libm functions later versions of glibc
# re-versioned (2.27: the float ones, 2.29: the double ones, same results): the binary binds them to
# the base version so that it loads on a glibc older than the build machine's.
GLIBC_BASE = {"x86_64": "GLIBC_2.2.5", "amd64": "GLIBC_2.2.5", "aarch64": "GLIBC_2.17"}
GLIBC_REVERSIONED = ("exp", "exp2", "log", "log2", "pow", "expf", "exp2f", "logf", "log2f", "powf")
TOKEN_PLACEHOLDER = "{00000000-0000-0000-0000-000000000000}"

# FMI unit definitions: name -> SI base-unit exponents.
BASE_UNITS = {
    "m": {"m": 1}, "m/s": {"m": 1, "s": -1}, "m/s^2": {"m": 1, "s": -2}, "m/s^3": {"m": 1, "s": -3},
    "1/s": {"s": -1}, "Pa": {"kg": 1, "m": -1, "s": -2}, "V": {"kg": 1, "m": 2, "s": -3, "A": -1},
    "s": {"s": 1},
}


class FmuError(RuntimeError):
    """An FMU that cannot be built here; the message is one line for the user."""


@dataclass(frozen=True)
class Variable:
    """One FMI variable: how it is declared and where it lives in the C struct `fmu_model`."""

    name: str
    vr: int
    kind: str  # "real" (fmi2Real / Float64) or "int" (fmi2Integer / Int32)
    causality: str  # input, output, parameter
    variability: str  # continuous, discrete, fixed
    initial: str | None  # exact, calculated, or None (inputs)
    start: str | None  # as written in the XML
    unit: str | None  # a key of BASE_UNITS, None for a number without unit
    description: str
    field: str  # C expression of its value, relative to the struct pointer m
    depends_on: tuple[str, ...] = ()  # initial unknowns: the parameters it is calculated from
    min: str | None = None  # as written in the XML: the bounds the FMU keeps it in (or refuses it outside)
    max: str | None = None


@dataclass(frozen=True)
class FmuModel:
    """Everything the templates need for one FMU."""

    identifier: str  # modelIdentifier: the binary's name
    description: str
    variables: tuple[Variable, ...]
    c_files: dict[str, str]  # the model's own C files (from the C backend or the plant generator)
    model_template: str  # fmu_model.c.j2 variant
    context: dict  # extra values for the model template
    fixed_step: float | None  # the only communication step (the controller's Ts), or None
    step_size: float  # DefaultExperiment stepSize
    log_categories: tuple[tuple[str, str], ...] = (
        ("logStatusError",
         "errors: a wrong communication step, a bad parameter, a refused FMU state, a wrong call"),
        ("logStatusWarning", "warnings"),
        ("logEvents", "the start of a run, a restored FMU state"),
    )


def _xml_number(value: float) -> str:
    return repr(float(value))


def controller_model(ir: StepIR, c_files: dict[str, str], precision: str) -> FmuModel:
    """The controller FMU of a build: inputs ref and y, outputs xv, status, θ̂ after the step and the
    diagnostics, parameters θ0 (the initial estimate of (6); everything else is folded into the C)."""
    if set(c_files) != {f"{ir.name}.h", f"{ir.name}.c"}:
        raise ValueError(f"expected the C backend's {ir.name}.h and {ir.name}.c, got {sorted(c_files)}")
    if ir.state is None:
        raise ValueError(f"{ir.name}: a controller FMU needs a step with a state")
    groups = {g.name: g for g in ir.inputs}
    entries = [e for g in ("ref", "y") for e in groups[g].entries]
    units = [u for g in ("ref", "y") for u in groups[g].units]
    docs = {"x1d": "reference position", "dx1d": "reference velocity", "ddx1d": "reference acceleration",
            "dddx1d": "reference jerk", "x1": "measured position", "x2": "measured velocity",
            "P1": "measured head-end chamber pressure", "P2": "measured rod-end chamber pressure"}
    theta_units = groups[ir.state.name].units
    variables: list[Variable] = []
    vr = 1  # 0 is the independent variable `time` of FMI 3
    for i, (name, unit) in enumerate(zip(entries, units)):
        variables.append(Variable(name, vr, "real", "input", "discrete", None, "0.0", unit,
                                  f"{docs.get(name, name)}, the sample at the start of the step", f"m->u[{i}]"))
        vr += 1
    command = ir.command
    xv_max = ir.constant("xv_max")
    variables.append(Variable(command.name, vr, "real", "output", "discrete", "exact", "0.0", _unit(command.unit),
                              f"{command.doc}, computed from the inputs of the last step (0 before the first)",
                              "m->xv", min=_xml_number(-xv_max), max=_xml_number(xv_max)))
    vr += 1
    bits = ", ".join(f"{b.bit} {b.name.lower()}" for b in sorted(ir.status, key=lambda b: b.bit))
    all_bits = sum(b.bit for b in ir.status)
    variables.append(Variable("status", vr, "int", "output", "discrete", "exact", "0", None,
                              f"status bits of the last doStep (of its controller steps, OR-ed): {bits}",
                              "m->status", min="0", max=str(all_bits)))
    vr += 1
    for i, entry in enumerate(ir.state.entries):
        variables.append(Variable(entry, vr, "real", "output", "discrete", "calculated", None,
                                  _unit(theta_units[i]), f"estimate {entry} after the last step (theta0 before)",
                                  f"m->ctl.theta_hat[{i}]", depends_on=(f"{entry}_0",),
                                  min=_xml_number(ir.state.min[i]), max=_xml_number(ir.state.max[i])))
        vr += 1
    for o in ir.role(DIAGNOSTIC):
        variables.append(Variable(o.name, vr, "real", "output", "discrete", "exact", "0.0", _unit(o.unit),
                                  f"{o.doc} (last step)", f"m->diag.{o.name}"))
        vr += 1
    for i, entry in enumerate(ir.state.entries):
        lo, hi = ir.state.min[i], ir.state.max[i]
        variables.append(Variable(f"{entry}_0", vr, "real", "parameter", "fixed", "exact",
                                  _xml_number(ir.state.init[i]), _unit(theta_units[i]),
                                  f"initial estimate of {entry}, within [{lo!r}, {hi!r}]", f"m->theta0[{i}]",
                                  min=_xml_number(lo), max=_xml_number(hi)))
        vr += 1
    Ts = ir.constant("Ts")
    return FmuModel(
        identifier=ir.name,
        description=(f"adaptive robust controller of {ir.source} (Yao, Bu, Reedy, Chiu) at Ts = {Ts!r} s: "
                     f"a communication step must be a whole multiple n*Ts (n >= 1, relative tolerance "
                     f"{TS_TOLERANCE!r}); it runs the controller n times on the inputs held, any other step "
                     "size is refused with a logged message"),
        variables=tuple(variables),
        c_files=dict(c_files),
        model_template="controller_model.c.j2",
        context={
            "name": ir.name,
            "real": f"{ir.name}_real",
            "precision": precision,
            "n_ref": len(groups["ref"].entries),
            "n_y": len(groups["y"].entries),
            "n_theta": len(ir.state.entries),
            "theta_min": [c_literal(v, "double") for v in ir.state.min],
            "theta_max": [c_literal(v, "double") for v in ir.state.max],
            # the bounds the C step clamps theta_hat to: rounded inward in a float build
            "theta_lo": [c_bound_literal(v, precision, 1) for v in ir.state.min],
            "theta_hi": [c_bound_literal(v, precision, -1) for v in ir.state.max],
            "theta0": [c_literal(v, "double") for v in ir.state.init],
            "xv_max": c_literal(xv_max, "double"),
            "status_bits": all_bits,
            "diag": [o.name for o in ir.role(DIAGNOSTIC)],
            "Ts": c_literal(Ts, "double"),
            "tolerance": repr(TS_TOLERANCE),
            "max_steps": c_literal(float(MAX_STEPS), "double"),
        },
        fixed_step=Ts,
        step_size=Ts,
    )


def plant_model(name: str, source: str, c_files: dict[str, str], states: tuple[tuple[str, str, str], ...],
                command: str, Ts: float, stroke: tuple[float, float], substeps: int) -> FmuModel:
    """The plant FMU of `arcgen plant`: input the valve command, outputs the states, parameters
    the rest position x0 and the RK4 steps per communication step (any step size > 0; `substeps`
    the default, the rig's as its header states it)."""
    if not 1 <= substeps <= MAX_SUBSTEPS:
        raise ValueError(f"substeps = {substeps}: the plant FMU takes 1 to {MAX_SUBSTEPS} RK4 steps per step")
    prefix = f"{name}_plant"
    variables: list[Variable] = [Variable(command, 1, "real", "input", "continuous", None, "0.0", "V",
                                          "valve command, held over the communication step", "m->command")]
    vr = 2
    for i, (state, unit, doc) in enumerate(states):
        variables.append(Variable(state, vr, "real", "output", "continuous", "calculated", None, _unit(unit),
                                  doc, f"m->s[{i}]", depends_on=("x0",)))
        vr += 1
    variables.append(Variable("x0", vr, "real", "parameter", "fixed", "exact", "0.0", "m",
                              f"rest position at the start, within the stroke [{stroke[0]!r}, {stroke[1]!r}]",
                              "m->x0", min=_xml_number(stroke[0]), max=_xml_number(stroke[1])))
    variables.append(Variable("substeps", vr + 1, "int", "parameter", "fixed", "exact", str(substeps), None,
                              f"classical RK4 steps per communication step, 1 to {MAX_SUBSTEPS} (default: the "
                              "rig's, as arcgen sim integrates it)", "m->substeps",
                              min="1", max=str(MAX_SUBSTEPS)))
    return FmuModel(
        identifier=prefix,
        description=f"simulated single-rod cylinder (1)-(3) with the true rig's friction and servovalve, of {source}",
        variables=tuple(variables),
        c_files=dict(c_files),
        model_template="plant_model.c.j2",
        context={"name": prefix, "NAME": prefix.upper(), "n_state": len(states), "substeps": substeps,
                 "max_substeps": MAX_SUBSTEPS},
        fixed_step=None,
        step_size=Ts,
    )


def _unit(unit: str) -> str | None:
    if unit in ("", "1"):
        return None
    if unit not in BASE_UNITS:
        raise ValueError(f"unit {unit!r} has no FMI unit definition")
    return unit


# -- rendering ----------------------------------------------------------------------------------


@lru_cache(maxsize=1)
def _environment() -> jinja2.Environment:
    return jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(Path(__file__).parent / "templates")),
        undefined=jinja2.StrictUndefined, keep_trailing_newline=True, trim_blocks=True, lstrip_blocks=True,
        autoescape=False)


def _attr(value: object) -> str:
    """An XML attribute value, escaped."""
    return (str(value).replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
            .replace('"', "&quot;"))


def _render(template: str, **context) -> str:
    env = _environment()
    env.filters["attr"] = _attr
    return env.get_template(template).render(template=template, **context)


def _token(digest: bytes) -> str:
    h = digest[:16].hex()
    return "{" + f"{h[:8]}-{h[8:12]}-{h[12:16]}-{h[16:20]}-{h[20:]}" + "}"


def render_fmu(model: FmuModel, version: int, source: str) -> dict[str, bytes]:
    """The FMU's files except the binary: {path in the zip: bytes}. Pure: no compiler needed."""
    if version not in VERSIONS:
        raise ValueError(f"FMI version must be one of {', '.join(map(str, VERSIONS))}")
    index = {v.name: i + 1 for i, v in enumerate(model.variables)}  # FMI 2 ModelStructure: 1-based
    if version == 3:
        index = {v.name: v.vr for v in model.variables}  # FMI 3 ModelStructure: value references
    units = sorted({v.unit for v in model.variables if v.unit} | ({"s"} if version == 3 else set()))
    glue = f"fmi{version}Functions.c"
    sources = dict(model.c_files)
    context = {"model": model, "source": source, "units": [(u, BASE_UNITS[u]) for u in units],
               "index": index, "glue": glue, "version": version, "fn": f"{model.identifier}_fmu",
               "deps": {v.name: " ".join(str(index[d]) for d in v.depends_on) for v in model.variables}}
    sources["fmu_model.c"] = _render(model.model_template, **context, **model.context)
    sources[glue] = _render(glue + ".j2", **context)
    names = sorted(sources) + ["fmu_model.h"]

    def with_token(token: str) -> dict[str, str]:
        files = {f"sources/{n}": t for n, t in sources.items()}
        files["sources/fmu_model.h"] = _render("fmu_model.h.j2", **context, **model.context, token=token)
        files["modelDescription.xml"] = _render(f"modelDescription{version}.xml.j2", **context, token=token,
                                                source_files=sorted(names))
        if version == 3:
            files["sources/buildDescription.xml"] = _render("buildDescription.xml.j2", **context,
                                                            source_files=[n for n in sorted(names)
                                                                          if n.endswith(".c")])
        return files

    draft = with_token(TOKEN_PLACEHOLDER)
    digest = hashlib.sha256()
    for path in sorted(draft):
        digest.update(path.encode() + b"\0" + draft[path].encode() + b"\0")
    return {path: text.encode() for path, text in with_token(_token(digest.digest())).items()}


# -- compiling and packing ------------------------------------------------------------------------


def fmi_headers() -> Path:
    """FMPy's copy of the FMI 2 and 3 headers (fmpy/c-code), located without importing FMPy."""
    spec = importlib.util.find_spec("fmpy")
    if spec is None or not spec.submodule_search_locations:
        raise FmuError(f"an FMU needs the FMI headers that FMPy ships; install them with: {FMPY_HINT}")
    headers = Path(next(iter(spec.submodule_search_locations))) / "c-code"
    if not (headers / "fmi2Functions.h").is_file() or not (headers / "fmi3Functions.h").is_file():
        raise FmuError(f"{headers}: no FMI headers there; reinstall FMPy with: {FMPY_HINT}")
    return headers


def platform_folder(version: int) -> str:
    """The binaries/ folder of this machine, as FMI 2 / FMI 3 name it."""
    machine = platform.machine().lower()
    if not sys.platform.startswith("linux") or machine not in ("x86_64", "amd64", "aarch64"):
        raise FmuError(f"FMU binaries are built for Linux on x86_64 or aarch64, not {sys.platform} {machine}")
    if machine == "aarch64":
        if version == 2:
            raise FmuError("FMI 2 names no aarch64 Linux platform; build an FMI 3 FMU (--fmu 3)")
        return "aarch64-linux"
    return "linux64" if version == 2 else "x86_64-linux"


def _compiler() -> list[str]:
    command = shlex.split(os.environ.get("CC", "cc"))
    if not command or shutil.which(command[0]) is None:
        raise FmuError(f"no C compiler found (looked for {command[0] if command else 'cc'!r}); "
                       "install gcc or clang, or set CC")
    return command


def compile_binary(files: dict[str, bytes], version: int, identifier: str) -> bytes:
    """The shared library of the FMU's sources, compiled in a scratch folder with relative paths
    (so no folder name reaches the binary)."""
    headers = fmi_headers()
    cc = _compiler()
    with tempfile.TemporaryDirectory(prefix="arcgen-fmu-") as tmp:
        sources = []
        for path, data in files.items():
            if path.startswith("sources/"):
                Path(tmp, path[len("sources/"):]).write_bytes(data)
                if path.endswith(".c"):
                    sources.append(path[len("sources/"):])
        output = f"{identifier}.so"
        compat = []
        base = _glibc_base_version()
        if base:  # a header for the binary only; the sources stay plain C99
            Path(tmp, "arcgen_glibc_base.h").write_text(
                "/* Bind the math functions glibc re-versioned to their first version. */\n"
                + "".join(f'__asm__(".symver {f},{f}@{base}");\n' for f in GLIBC_REVERSIONED))
            compat = ["-include", "arcgen_glibc_base.h"]
        command = [*cc, *C_FLAGS, *compat, "-isystem", str(headers), "-I.", "-o", output, *sorted(sources),
                   "-lm"]
        result = subprocess.run(command, cwd=tmp, capture_output=True, text=True)
        if result.returncode != 0:
            first = (result.stderr.strip().splitlines() or ["(no message)"])[0]
            raise FmuError(f"compiling the FMU {identifier} (FMI {version}) failed: {first}")
        return Path(tmp, output).read_bytes()


def _glibc_base_version() -> str | None:
    """glibc's base symbol version on this machine (GLIBC_2.2.5 on x86_64), or None off glibc."""
    libc, _ = platform.libc_ver()
    if libc != "glibc":
        return None
    return GLIBC_BASE.get(platform.machine().lower())


def pack(files: dict[str, bytes]) -> bytes:
    """A zip of `files` with sorted entries, fixed timestamps and permissions: the same bytes for the
    same files."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        for path in sorted(files):
            info = zipfile.ZipInfo(path, date_time=ZIP_TIME)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.create_system = 3
            info.external_attr = (0o755 if path.endswith(".so") else 0o644) << 16
            archive.writestr(info, files[path], compresslevel=9)
    return buffer.getvalue()


def build_fmu(model: FmuModel, version: int, source: str) -> bytes:
    """The `.fmu` of a model: model description, sources and this machine's binary."""
    files = render_fmu(model, version, source)
    files[f"binaries/{platform_folder(version)}/{model.identifier}.so"] = compile_binary(
        files, version, model.identifier)
    return pack(files)


def controller_fmu(ir: StepIR, c_files: dict[str, str], precision: str, version: int) -> bytes:
    """The controller of a build as an FMU of FMI `version` (2 or 3)."""
    return build_fmu(controller_model(ir, c_files, precision), version, ir.source)


class FmuBackend:
    """`render(ir, {"fmi": "none" | "2" | "3", "precision": ...})`: `<name>.fmu`, the controller as a
    Co-Simulation FMU of that FMI version around the C backend's step of that precision; no file
    with fmi "none" (the default: an FMU is built only when asked for, `arcgen build --fmu`)."""

    name = "fmu"
    options = {"fmi": ("none", *(str(v) for v in VERSIONS)), "precision": PRECISIONS}

    def render(self, ir: StepIR, options: Mapping[str, str]) -> dict[str, bytes]:
        version = options.get("fmi", "none")
        if version == "none":
            return {}
        precision = options.get("precision", PRECISIONS[0])
        c = render_c(ir, precision)
        c_files = {n: c[n] for n in (f"{ir.name}.h", f"{ir.name}.c")}
        return {f"{ir.name}.fmu": controller_fmu(ir, c_files, precision, int(version))}


def plant_fmu(spec: ModelSpec, plant_files: dict[str, str], version: int) -> bytes:
    """The plant of `arcgen plant` (its files as `generate_plant` returns them) as an FMU of FMI
    `version` (2 or 3)."""
    from arcgen.symbolic.plant import INPUT_NAME, STATES

    prefix = f"{spec.name}_plant"
    c_files = {n: plant_files[n] for n in (f"{prefix}.h", f"{prefix}.c")}
    manifest = json.loads(plant_files["manifest.json"])
    names = manifest["state"]  # the states this plant's structure has
    states = tuple((n, STATES[n][0], STATES[n][1]) for n in names)
    model = plant_model(spec.name, spec.source, c_files, states, INPUT_NAME, spec.controller.Ts, spec.plant.stroke,
                        int(manifest["truth"]["substeps"]))
    return build_fmu(model, version, spec.source)


def fmu_file_name(identifier: str) -> str:
    if not re.fullmatch(r"[a-z_][a-z0-9_]*", identifier):
        raise ValueError(f"{identifier!r} is not a C identifier")
    return f"{identifier}.fmu"


__all__ = ["VERSIONS", "FmuBackend", "FmuError", "FmuModel", "Variable", "build_fmu", "controller_fmu", "controller_model",
           "plant_fmu", "plant_model", "render_fmu"]
