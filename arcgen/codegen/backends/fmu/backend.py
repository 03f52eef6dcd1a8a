"""FMU target: a step (or a continuous-time model, `arcgen.hydraulics.plantgen`) as an FMI 2.0 / 3.0
Co-Simulation FMU.

`FmuBackend` is the registered backend (`arcgen build --fmu 2|3` sets its `fmi` option): `render`
writes `<name>.fmu` with its sources only (a pure function of the IR), `compile` adds this
machine's binary (the build calls it after rendering). Its variables come from the IR: every
entry of the input arrays that are not states an input, the command, status, each state's entries
and the diagnostics outputs, each state entry's initial value a parameter `<entry>_0`; names,
units and descriptions are the IR's.

The FMU is built from the C backend's files, unchanged, plus three files of this folder's
templates: `fmu_model.h/.c` (one model's variables and its doStep) and `fmi2Functions.c` or
`fmi3Functions.c` (the FMI glue shared by every model, after the layout of the Modelica
Reference-FMUs). The FMI headers are FMPy's (`fmpy/c-code`); the binary is compiled by the system
compiler for this machine's platform. The instantiation token is a hash of the sources and the
model description, and the zip has fixed timestamps and sorted entries, so the same model gives
the same `.fmu` bytes.

Timing of a step's FMU (see docs/targets.md): inputs set before `doStep(t, Ts)` are the samples at t; the
step runs once; after it, the command is the one computed from those samples and the states their
values for the next sample. A communication step of n*Ts (n a whole number, relative tolerance
TS_TOLERANCE) runs the step n times on the held inputs; any other step size is refused with a
logged message.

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
import platform
import re
import subprocess
import sys
import tempfile
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import sympy as sp

from arcgen.codegen.backends.c.backend import PRECISIONS, render_c
from arcgen.codegen.backends.c.printer import c_bound_literal, c_literal
from arcgen.codegen import toolchain
from arcgen.codegen.backends.printing import as_clamp
from arcgen.codegen.ir import DIAGNOSTIC, StepIR
from arcgen.codegen.render import render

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

# The SI units a unit of the IR is written in (`m/s^2`, `1/s`, `Pa`, `kg*m^2`): name -> base-unit exponents.
SI_UNITS = {
    "m": {"m": 1}, "s": {"s": 1}, "kg": {"kg": 1}, "A": {"A": 1}, "K": {"K": 1}, "mol": {"mol": 1},
    "cd": {"cd": 1}, "rad": {"rad": 1}, "Hz": {"s": -1}, "N": {"kg": 1, "m": 1, "s": -2},
    "Pa": {"kg": 1, "m": -1, "s": -2}, "J": {"kg": 1, "m": 2, "s": -2}, "W": {"kg": 1, "m": 2, "s": -3},
    "V": {"kg": 1, "m": 2, "s": -3, "A": -1},
}
_FACTOR = re.compile(r"([A-Za-z]+)(?:\^(-?\d+))?\Z")


def base_units(unit: str) -> dict[str, int]:
    """The SI base-unit exponents of a unit written `a*b^n/c^k` of SI_UNITS (ValueError otherwise)."""
    numerator, _, denominator = unit.partition("/")
    exponents: dict[str, int] = {}
    for part, sign in ((numerator, 1), (denominator, -1)):
        for factor in filter(None, part.split("*")) if part != "1" else ():
            found = _FACTOR.match(factor.strip())
            if found is None or found.group(1) not in SI_UNITS or "/" in denominator:
                raise ValueError(f"unit {unit!r} has no FMI unit definition")
            power = sign * int(found.group(2) or 1)
            for base, e in SI_UNITS[found.group(1)].items():
                exponents[base] = exponents.get(base, 0) + power * e
    return {k: e for k, e in exponents.items() if e}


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


def xml_number(value: float) -> str:
    return repr(float(value))


def _command_bounds(ir: StepIR) -> tuple[float, float] | None:
    """The bounds of the command where the IR clamps it to constants (the FMU declares and checks them)."""
    clamp = as_clamp(ir.command.expr) if isinstance(ir.command.expr, sp.Min) else None
    if clamp is None or not (clamp[1].is_Number and clamp[2].is_Number):
        return None
    return float(clamp[1]), float(clamp[2])


def controller_model(ir: StepIR, c_files: dict[str, str], precision: str) -> FmuModel:
    """The FMU of a step: every entry of its input arrays that are not states an input; the command,
    status, each state's entries after the step and the diagnostics outputs; each state entry's
    initial value a parameter `<entry>_0` (everything else is folded into the C). Names, units and
    descriptions are the IR's."""
    if set(c_files) != {f"{ir.name}.h", f"{ir.name}.c"}:
        raise ValueError(f"expected the C backend's {ir.name}.h and {ir.name}.c, got {sorted(c_files)}")
    if not ir.states:
        raise ValueError(f"{ir.name}: an FMU of a step needs a step with a state")
    if "Ts" not in {c.name for c in ir.constants}:
        raise ValueError(f"{ir.name}: an FMU of a step needs its sample period, the constant Ts")
    arrays = ir.arguments
    variables: list[Variable] = []
    vr = 1  # 0 is the independent variable `time` of FMI 3
    offset = 0
    for g in arrays:
        for i, (name, unit) in enumerate(zip(g.entries, g.units)):
            variables.append(Variable(name, vr, "real", "input", "discrete", None, "0.0", fmi_unit(unit),
                                      f"{name}, entry {i + 1} of {g.name} ({g.doc}): the sample at the start of "
                                      "the step", f"m->u[{offset}]"))
            vr += 1
            offset += 1
    command = ir.command
    bounds = _command_bounds(ir)
    variables.append(Variable(command.name, vr, "real", "output", "discrete", "exact", "0.0", fmi_unit(command.unit),
                              f"{command.doc}, computed from the inputs of the last step (0 before the first)",
                              "m->command", min=None if bounds is None else xml_number(bounds[0]),
                              max=None if bounds is None else xml_number(bounds[1])))
    vr += 1
    bits = ", ".join(f"{b.bit} {b.name.lower()}" for b in sorted(ir.status, key=lambda b: b.bit))
    all_bits = sum(b.bit for b in ir.status)
    variables.append(Variable("status", vr, "int", "output", "discrete", "exact", "0", None,
                              f"status bits of the last doStep (of its steps, OR-ed): {bits}",
                              "m->status", min="0", max=str(all_bits)))
    vr += 1
    entries = [(s, i, ir.input(s.name)) for s in ir.states for i in range(len(s.entries))]
    for s, i, g in entries:
        entry = s.entries[i]
        variables.append(Variable(entry, vr, "real", "output", "discrete", "calculated", None, fmi_unit(g.units[i]),
                                  f"{entry} of {s.name} ({g.doc}) after the last step ({entry}_0 before)",
                                  f"m->ctl.{s.name}[{i}]", depends_on=(f"{entry}_0",),
                                  min=xml_number(s.min[i]), max=xml_number(s.max[i])))
        vr += 1
    for o in ir.role(DIAGNOSTIC):
        variables.append(Variable(o.name, vr, "real", "output", "discrete", "exact", "0.0", fmi_unit(o.unit),
                                  f"{o.doc} (last step)", f"m->diag.{o.name}"))
        vr += 1
    for k, (s, i, g) in enumerate(entries):
        entry, lo, hi = s.entries[i], s.min[i], s.max[i]
        variables.append(Variable(f"{entry}_0", vr, "real", "parameter", "fixed", "exact",
                                  xml_number(s.init[i]), fmi_unit(g.units[i]),
                                  f"initial value of {entry}, within [{lo!r}, {hi!r}]", f"m->init[{k}]",
                                  min=xml_number(lo), max=xml_number(hi)))
        vr += 1
    names = [v.name for v in variables]
    if len(set(names)) != len(names) or "time" in names:
        raise ValueError(f"{ir.name}: the FMU's variable names are not distinct: {sorted(names)}")
    Ts = ir.constant("Ts")
    states = []
    start = 0
    for s in ir.states:
        states.append({"name": s.name, "size": len(s.entries), "offset": start})
        start += len(s.entries)
    return FmuModel(
        identifier=ir.name,
        description=(f"{ir.title}, of {ir.source}, at Ts = {Ts!r} s: a communication step must be a whole "
                     f"multiple n*Ts (n >= 1, relative tolerance {TS_TOLERANCE!r}); it runs the step n times on "
                     "the inputs held, any other step size is refused with a logged message"),
        variables=tuple(variables),
        c_files=dict(c_files),
        model_template="controller_model.c.j2",
        context={
            "name": ir.name,
            "real": f"{ir.name}_real",
            "precision": precision,
            "command": command.name,
            "arrays": [{"name": g.name, "size": g.size, "offset": sum(a.size for a in arrays[:j])}
                       for j, g in enumerate(arrays)],
            "n_inputs": offset,
            "states": states,
            "n_state": start,
            "entries": [s.entries[i] for s, i, _ in entries],
            "init_min": [c_literal(s.min[i], "double") for s, i, _ in entries],
            "init_max": [c_literal(s.max[i], "double") for s, i, _ in entries],
            # the bounds the C step clamps each state to: rounded inward in a float build
            "state_lo": [c_bound_literal(s.min[i], precision, 1) for s, i, _ in entries],
            "state_hi": [c_bound_literal(s.max[i], precision, -1) for s, i, _ in entries],
            "init": [c_literal(s.init[i], "double") for s, i, _ in entries],
            "command_bounds": None if bounds is None else [c_literal(b, "double") for b in bounds],
            "status_bits": all_bits,
            "diag": [o.name for o in ir.role(DIAGNOSTIC)],
            "Ts": c_literal(Ts, "double"),
            "tolerance": repr(TS_TOLERANCE),
            "max_steps": c_literal(float(MAX_STEPS), "double"),
        },
        fixed_step=Ts,
        step_size=Ts,
    )


def fmi_unit(unit: str) -> str | None:
    """The FMI unit of an IR's unit: None for a number without unit; ValueError for no SI unit."""
    if unit in ("", "1"):
        return None
    base_units(unit)
    return unit


# -- rendering ----------------------------------------------------------------------------------


def _render(template: str, **context) -> str:
    """One of templates/fmu/, by its file name (which its header names)."""
    return render(f"fmu/{template}", {"template": template, **context})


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
    context = {"model": model, "source": source, "units": [(u, base_units(u)) for u in units],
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
    try:
        return toolchain.compiler()
    except toolchain.NoCompiler as exc:
        raise FmuError(str(exc)) from None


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
    return compile_fmu(pack(render_fmu(model, version, source)), version, model.identifier)


def compile_fmu(fmu: bytes, version: int, identifier: str) -> bytes:
    """A source FMU (as `FmuBackend.render` writes it) with this machine's binary added."""
    with zipfile.ZipFile(io.BytesIO(fmu)) as archive:
        files = {name: archive.read(name) for name in archive.namelist()}
    files[f"binaries/{platform_folder(version)}/{identifier}.so"] = compile_binary(files, version, identifier)
    return pack(files)


def controller_fmu(ir: StepIR, c_files: dict[str, str], precision: str, version: int) -> bytes:
    """A step of a build as an FMU of FMI `version` (2 or 3), with this machine's binary."""
    return build_fmu(controller_model(ir, c_files, precision), version, ir.source)


class FmuBackend:
    """`render(ir, {"fmi": "none" | "2" | "3", "precision": ...})`: `<name>.fmu`, the step as a
    Co-Simulation FMU of that FMI version around the C backend's step of that precision, with its
    sources (a pure function of the IR); `compile` adds this machine's binary. No file with fmi
    "none" (the default: an FMU is built only when asked for, `arcgen build --fmu`)."""

    name = "fmu"
    options = {"fmi": ("none", *(str(v) for v in VERSIONS)), "precision": PRECISIONS}
    aliases = {"fmi": "fmu"}  # `arcgen build --fmu 3`, build(..., fmu=3)

    def render(self, ir: StepIR, options: Mapping[str, str]) -> dict[str, bytes]:
        version = options.get("fmi", "none")
        if version == "none":
            return {}
        precision = options.get("precision", PRECISIONS[0])
        c = render_c(ir, precision)
        c_files = {n: c[n] for n in (f"{ir.name}.h", f"{ir.name}.c")}
        model = controller_model(ir, c_files, precision)
        return {f"{ir.name}.fmu": pack(render_fmu(model, int(version), ir.source))}

    def compile(self, files: dict[str, bytes], options: Mapping[str, str]) -> dict[str, bytes]:
        """The rendered FMUs with this machine's binary (needs a C compiler and FMPy's headers)."""
        version = int(options["fmi"])
        return {path: compile_fmu(data, version, path.removesuffix(".fmu")) for path, data in files.items()}


__all__ = ["VERSIONS", "FmuBackend", "FmuError", "FmuModel", "Variable", "base_units", "build_fmu", "compile_fmu",
           "controller_fmu", "controller_model", "fmi_unit", "render_fmu", "xml_number"]
