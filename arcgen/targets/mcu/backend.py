"""Cortex-M target: the float step of a build on Cortex-M4F and Cortex-M7, run under QEMU.

`examples/mcu/` cross-compiles the C backend's float files, unchanged, with the project's strict
warning flags and -Werror, links them with a harness (`mcu_main.c`) against picolibc, and runs the
image under QEMU (`mps2-an386` = Cortex-M4, `mps2-an500` = Cortex-M7) with semihosting. This module
is the host side of that run: it renders the input rows for the harness (`mcu_rows.h`, float bit
patterns) with the step's interface (read from the build's IR: the harness has no array sizes or
names of its own), computes what the host float build gives for them, and checks the run: every
row's command, status and every state entry (each state carried from its initial value) must equal
the host's bit for bit. It also reports per step the flash of the step object
(`arm-none-eabi-size`), its stack (`-fstack-usage`), the instructions executed (SysTick under
`-icount shift=0`) and that the object holds no double-precision instruction and no call of a
soft-float double routine (`__aeabi_d*`).
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from arcgen.codegen.ir import StepIR
from arcgen.codegen.render import render

INSTALL_HINT = "apt-get install gcc-arm-none-eabi picolibc-arm-none-eabi qemu-system-arm"
CROSS = "arm-none-eabi-"
TOOLS = (f"{CROSS}gcc", f"{CROSS}size", f"{CROSS}objdump", f"{CROSS}nm", "qemu-system-arm")
EXPECTED = "expected.txt"
RUN = "run.txt"
REPORT = "report.json"


@dataclass(frozen=True)
class Core:
    """A Cortex-M core: its compiler flags, the QEMU board that models it, and a part it ships in
    (for the time estimate only)."""

    key: str
    title: str
    flags: tuple[str, ...]
    machine: str
    part: str
    clock_hz: float
    div_cycles: int  # VDIV.F32 / VSQRT.F32 cycles (the other FPU instructions take about one)


CORES = {
    "m4": Core("m4", "Cortex-M4F", ("-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard"),
               "mps2-an386", "STM32F407", 168e6, 14),
    "m7": Core("m7", "Cortex-M7", ("-mcpu=cortex-m7", "-mthumb", "-mfpu=fpv5-d16", "-mfloat-abi=hard"),
               "mps2-an500", "STM32F746", 216e6, 14),
}


class McuError(RuntimeError):
    """A Cortex-M run that failed or disagrees with the host; the message is one line."""


def missing_tools() -> list[str]:
    """The tools of the cross toolchain, QEMU and picolibc that this machine lacks."""
    missing = [tool for tool in TOOLS if shutil.which(tool) is None]
    if f"{CROSS}gcc" not in missing:
        found = subprocess.run([f"{CROSS}gcc", "-print-file-name=picolibc.specs"], capture_output=True,
                               text=True).stdout.strip()
        if not Path(found).is_absolute():
            missing.append("picolibc (picolibc.specs)")
    return missing


# -- the rows and what the host computes for them ----------------------------------------------


def float_bits(values) -> list[str]:
    """The IEEE single bit patterns of `values` (rounded to float as a C cast does), as hex."""
    return [f"0x{int(b):08x}" for b in np.asarray(values, dtype=np.float32).view(np.uint32).ravel()]


def plain_arrays(ir: StepIR) -> list[dict]:
    """The step's input arrays that are not states, in the IR's order, as the rows hold them: name,
    size, entries and the column of the first entry."""
    arrays, offset = [], 0
    for g in ir.arguments:
        arrays.append({"name": g.name, "size": g.size, "entries": list(g.entries), "offset": offset})
        offset += g.size
    return arrays


def row_columns(ir: StepIR) -> list[str]:
    """The columns of a row: every entry of the input arrays that are not states, in the IR's order."""
    return [e for g in ir.arguments for e in g.entries]


def render_rows(ir: StepIR, rows: np.ndarray) -> dict[str, bytes]:
    """`mcu_rows.h`: the rows as float bit patterns, and the step's interface for the harness: the
    struct of its input arrays, the row's unpacking into it, a call of the step (and of an empty
    step of the same signature) on it, and every state entry in order."""
    columns = row_columns(ir)
    if rows.ndim != 2 or rows.shape[1] != len(columns):
        raise ValueError(f"rows must be (N, {len(columns)}): {', '.join(columns)}")
    NAME = ir.name.upper()
    states, offset = [], 0
    for st in ir.states:
        states.append({"name": st.name, "size": len(st.entries), "entries": list(st.entries), "offset": offset,
                       "macro": f"{NAME}_N_{st.base.upper()}"})
        offset += len(st.entries)
    text = render("mcu/mcu_rows.h.j2", dict(
        template="mcu_rows.h.j2", name=ir.name, NAME=NAME, source=ir.source, columns=columns,
        arrays=plain_arrays(ir), states=states, n_state=offset, command=ir.command.name,
        rows=[float_bits(row) for row in rows]))
    return {"mcu_rows.h": text.encode()}


def host_results(build_dir: Path, rows: np.ndarray) -> list[str]:
    """One line per row, `command status state-entries...` as float bit patterns: the host float
    build with every state carried from its initial value, as the harness runs it."""
    import arcgen

    step = arcgen.load(build_dir, backend="c")
    if step.manifest["precision"] != "float":
        raise McuError(f"{build_dir}: the Cortex-M target runs the float build (arcgen build --precision float)")
    states = step.initial_states()
    plain = [n for n in step.input_names if n not in states]
    widths = [step.sizes[n] for n in plain]
    if rows.ndim != 2 or rows.shape[1] != sum(widths):
        raise McuError(f"{build_dir}: the rows have {rows.shape[-1]} columns, the step's "
                       f"{', '.join(plain)} {sum(widths)}")
    bounds = np.cumsum([0, *widths])
    command = step.interface.command
    lines = []
    for row in rows:
        arrays = {n: row[a:b] for n, a, b in zip(plain, bounds[:-1], bounds[1:])}
        r = step.step(**arrays, **states)
        states = step.next_states(r)
        entries = np.concatenate([states[s.name] for s in step.states])
        lines.append(" ".join([float_bits([getattr(r, command)])[0][2:], str(r.status),
                               *(b[2:] for b in float_bits(entries))]))
    return lines


def result_fields(build: Path, name: str) -> dict:
    """What each word of a result line is, from the build's IR (`<name>/<name>.ir.json`): the
    command's name, the state entries (`array[i]` in order) and the non-finite-input status bit."""
    file = build / name / f"{name}.ir.json"
    try:
        ir = json.loads(file.read_text())
        states = ir["states"] if "states" in ir else [ir["state"]]
        return {
            "command": next(o["name"] for o in ir["outputs"] if o["role"] == "command"),
            "states": [s["name"] for s in states],
            "state_entries": [f"{s['name']}[{i}]" for s in states for i in range(len(s["entries"]))],
            "nonfinite_bit": next(b["bit"] for b in ir["status"] if b["kind"] == "nonfinite_input"),
        }
    except (OSError, ValueError, KeyError, TypeError, StopIteration) as exc:
        raise McuError(f"{file}: not the IR of the run's build ({exc})") from None


# -- reading a run --------------------------------------------------------------------------------


@dataclass(frozen=True)
class Run:
    cal_nops: int
    cal_ticks: int
    repeat: int
    results: list[str]  # "command status state-entries..." per row, as host_results
    ticks: list[tuple[int, int]]  # (MCU_REPEAT steps, the empty loop) per row

    def instructions(self) -> list[float]:
        """Instructions per step of each row (the step's call and body)."""
        per_tick = self.cal_nops / self.cal_ticks
        return [(step - empty) * per_tick / self.repeat for step, empty in self.ticks]


def parse_run(text: str, source: str = "run") -> Run:
    """The harness's output (see examples/mcu/mcu_main.c)."""
    cal = None
    results, ticks, done = [], [], None
    for number, line in enumerate(text.splitlines(), 1):
        words = line.split()
        if not words:
            continue
        if words[0] == "cal" and len(words) == 4:
            cal = tuple(int(w) for w in words[1:])
        elif words[0] == "row" and len(words) >= 6:
            if int(words[1]) != len(results):
                raise McuError(f"{source}:{number}: row {words[1]} out of order")
            results.append(" ".join(words[2:-2]))
            ticks.append((int(words[-2]), int(words[-1])))
        elif words[0] == "done" and len(words) == 2:
            done = int(words[1])
        else:
            raise McuError(f"{source}:{number}: unexpected output {line[:60]!r}")
    if cal is None or done is None or done != len(results):
        raise McuError(f"{source}: the run did not finish (no calibration or no 'done' line)")
    if cal[1] <= 0:
        raise McuError(f"{source}: SysTick did not count (is QEMU running with -icount?)")
    return Run(cal_nops=cal[0], cal_ticks=cal[1], repeat=cal[2], results=results, ticks=ticks)


# -- the step object ------------------------------------------------------------------------------


def object_figures(obj: Path, name: str) -> dict:
    """Flash and stack of the step object, and the double-precision code in it (which must be none)."""
    size = subprocess.run([f"{CROSS}size", "-A", str(obj)], capture_output=True, text=True, check=True).stdout
    sections = {}
    for line in size.splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[0].startswith(".") and parts[1].isdigit():
            sections[parts[0]] = int(parts[1])
    flash = sum(v for k, v in sections.items() if k.startswith((".text", ".rodata", ".data")))
    ram = sum(v for k, v in sections.items() if k.startswith((".data", ".bss")))
    stack = {}
    su = obj.with_suffix(".su")
    for line in su.read_text().splitlines():
        where, nbytes, _kind = line.split("\t")
        stack[where.rsplit(":", 1)[-1]] = int(nbytes)
    step = f"{name}_step"
    if step not in stack:
        raise McuError(f"{su}: no stack figure for {step}")
    others = [v for k, v in stack.items() if k != step]
    disassembly = subprocess.run([f"{CROSS}objdump", "-d", "--no-show-raw-insn", str(obj)], capture_output=True,
                                 text=True, check=True).stdout
    instructions = [line.split("\t", 2)[1:] for line in disassembly.splitlines() if re.match(r"\s+[0-9a-f]+:\t", line)]
    mnemonics = [parts[0].strip() for parts in instructions if parts]
    doubles = sorted({m for m in mnemonics if ".f64" in m or m.endswith(".f64")})
    undefined = [line.split()[-1] for line in subprocess.run([f"{CROSS}nm", "-u", str(obj)], capture_output=True,
                                                             text=True, check=True).stdout.splitlines() if line.strip()]
    soft_double = sorted(s for s in undefined if s.startswith("__aeabi_d") or s in ("sqrt", "fabs", "tanh", "exp", "pow", "log", "cbrt", "sin", "cos"))
    return {
        "flash_bytes": flash,
        "ram_bytes": ram,
        "sections": sections,
        "stack_bytes": stack[step] + (max(others) if others else 0),
        "stack_step_frame": stack[step],
        "double_instructions": doubles,
        "soft_double_calls": soft_double,
        "undefined": sorted(set(undefined)),
        "static_div_sqrt": sum(1 for m in mnemonics if m.startswith(("vdiv", "vsqrt"))),
        "static_instructions": len(mnemonics),
    }


# -- the check ------------------------------------------------------------------------------------


def check(build: Path, cores: list[str], name: str) -> dict:
    """Compare each core's run with the host and gather the figures; McuError on any difference."""
    expected = (build / EXPECTED).read_text().splitlines()
    fields = result_fields(build, name)
    words = [fields["command"], "status", *fields["state_entries"]]
    report: dict = {"rows": len(expected), "command": fields["command"], "states": fields["states"],
                    "result_words": words, "cores": {}}
    for key in cores:
        core = CORES[key]
        run_file = build / key / RUN
        run = parse_run(run_file.read_text(), str(run_file))
        if len(run.results) != len(expected):
            raise McuError(f"{run_file}: {len(run.results)} rows, the host has {len(expected)}")
        for i, (got, want) in enumerate(zip(run.results, expected)):
            if got != want:
                differ = [w for w, a, b in zip(words, got.split(), want.split()) if a != b]
                raise McuError(f"{core.title} row {i}: target '{got}' differs from host '{want}' "
                               f"in {', '.join(differ) or 'length'} ({' '.join(words)})")
        figures = object_figures(build / key / f"{name}.o", name)
        image = subprocess.run([f"{CROSS}nm", str(build / key / "mcu.elf")], capture_output=True, text=True,
                               check=True).stdout.split()
        figures["soft_double_calls"] += sorted({s for s in image if s.startswith("__aeabi_d")})
        if figures["double_instructions"] or figures["soft_double_calls"]:
            # the library functions the step object calls: one of them may compute in double
            calls = [s for s in figures["undefined"] if not s.startswith("__aeabi_")]
            raise McuError(f"{core.title}: double-precision code in the float step: "
                           f"{figures['double_instructions'] + figures['soft_double_calls']}"
                           + (f" (the step object calls {', '.join(calls)})" if calls else ""))
        counts = run.instructions()
        status = [int(r.split()[1]) for r in expected]
        bit = fields["nonfinite_bit"]
        regular = [c for c, s in zip(counts, status) if not s & bit]
        nonfinite = [c for c, s in zip(counts, status) if s & bit]
        worst = max(regular)
        cycles = worst + (core.div_cycles - 1) * figures["static_div_sqrt"]
        report["cores"][key] = {
            "core": core.title,
            "qemu": core.machine,
            "rows_equal_to_host": len(expected),
            **{k: v for k, v in figures.items() if k not in ("sections", "undefined")},
            "instructions_per_step_max": round(worst, 1),
            "instructions_per_step_mean": round(float(np.mean(regular)), 1),
            "instructions_per_step_nonfinite_input": round(max(nonfinite), 1) if nonfinite else None,
            "estimate_part": core.part,
            "estimate_clock_mhz": core.clock_hz / 1e6,
            "estimate_cycles": round(cycles),
            "estimate_us": round(cycles / core.clock_hz * 1e6, 2),
        }
    (build / REPORT).write_text(json.dumps(report, indent=1, sort_keys=True) + "\n")
    return report


def format_report(report: dict) -> str:
    lines = [f"{report['rows']} rows, {report['command']}, status and {' and '.join(report['states'])} "
             "equal to the host float build bit for bit"]
    for c in report["cores"].values():
        lines.append(
            f"{c['core']} ({c['qemu']}): step flash {c['flash_bytes']} B, stack {c['stack_bytes']} B, "
            f"{c['instructions_per_step_max']:.0f} instructions per step (mean {c['instructions_per_step_mean']:.0f}"
            + ("" if c["instructions_per_step_nonfinite_input"] is None else
               f", {c['instructions_per_step_nonfinite_input']:.0f} on a non-finite input")
            + "), no double-precision code; "
            f"about {c['estimate_us']:.2f} us at {c['estimate_clock_mhz']:.0f} MHz ({c['estimate_part']}, "
            f"{c['static_div_sqrt']} divisions/square roots at {CORES_BY_TITLE[c['core']].div_cycles} cycles)")
    return "\n".join(lines)


CORES_BY_TITLE = {c.title: c for c in CORES.values()}
