"""`make figures`: every figure and simulated number README.md and docs/*.md quote, regenerated.

Runs the `arcgen` commands the pages describe (in build/figures/, one folder per step), writes the
figures into docs/figures/*.png and the numbers into docs/figures/numbers.json (each with the
command that produced it), prints each step and its CPU seconds (user + sys of the commands), and
ends by comparing every number a page quotes (the QUOTES table below) with the regenerated one:
a mismatch is printed and the exit status is 1.

    .venv/bin/python docs/figures.py             # every step, then the comparison
    .venv/bin/python docs/figures.py --only new  # some steps (the others' numbers kept from the JSON)
    .venv/bin/python docs/figures.py --compare   # the comparison only

QUOTES links a page's text to keys of numbers.json: each `{}` in the quoted text stands for a
number as numbers.json prints it (its "text"). A CPU time has a relative tolerance (the machine is
shared): its quote must be within it; every other number must be quoted with the same digits.
tests/project/test_docs_numbers.py checks the committed JSON against the pages the same way.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import re
import resource
import shlex
import shutil
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FIGURES = ROOT / "docs" / "figures"
NUMBERS = FIGURES / "numbers.json"
WORK = ROOT / "build" / "figures"
ARCGEN = ROOT / ".venv" / "bin" / "arcgen"
CPU_TOLERANCE = 0.35  # relative: a CPU time quoted within 35 % of the regenerated one agrees

NEW_CYLINDER = ["--bore", "63 mm", "--rod", "36 mm", "--stroke", "500 mm", "--supply", "200 bar",
                "--mass", "800 kg", "--rated-flow", "40 l/min", "--valve-bandwidth", "20 Hz"]
PAPER_DRAWS = ["--vary", "m=uniform(1500,5000)", "--vary", "valve_hz=uniform(8,25)",
               "--vary", "kq_scale=uniform(0.95,1.05)"]
SECOND_ORDER_DRAWS = ["--vary", "valve_order=choice(2)", "--vary", "valve_damping=uniform(0.7,1.0)"]
BOTH_ORDER_DRAWS = ["--vary", "valve_order=choice(1,2)", "--vary", "valve_damping=uniform(0.7,1.0)"]

# (page, quoted text with {} for each number, the key of numbers.json of each {})
QUOTES: list[tuple[str, str, str | tuple[str, ...]]] = [
    # README section 3: the cylinder of `arcgen new`
    ("README.md", "designs for\nthe most every corner holds, {}°", "new.design.target_deg"),
    ("README.md", "kp = {}, k2 = k3", "new.design.kp"),
    ("README.md", "k2 = k3 = {} 1/s", "new.design.k2"),
    ("README.md", "the valve step below ({}° on this cylinder)", "new.valve_step.target_deg"),
    ("README.md", "On this rig ARC ({} mm RMS on the slow move)", "new.sim.slow.ARC.rms_mm"),
    ("README.md", "beats the vendor-tuned PID ({} mm)", "new.sim.slow.PID.rms_mm"),
    ("README.md", "not the least-RMS PID ({} mm)", "new.sim.slow.PID_best.rms_mm"),
    ("README.md", "took\n{} s of CPU together", "new.cpu.total_s"),
    ("README.md", "(new {} s,", "new.cpu.new_s"),
    ("README.md", "design {} s,", "new.cpu.design_s"),
    ("README.md", "sim {} s, of which", "new.cpu.sim_s"),
    ("README.md", "of which {} s\ntune its two PIDs", "new.cpu.tunings_s"),
    ("README.md", "(`docs/figures.py`, about {} minutes of CPU)", "figures.cpu_min"),
    # docs/design.md: the loop check of the swing arm
    ("docs/design.md", "phase margin {}° at 9.2 Hz", "swing.check.worst_deg"),
    ("docs/design.md", "keep +{}° (θ3min corner, at rest)", "swing.check.nominal_theta3min_deg"),
    ("docs/design.md", "and +{}° (θ3max)", "swing.check.nominal_theta3max_deg"),
    ("docs/design.md", "valve makes the worst corner {}° (θ1max, θ3min, at rest)", "swing.check2.worst_deg"),
    ("docs/design.md", "has +{}° at rest with the first-order valve", "swing.rig.first.pm_deg"),
    ("docs/design.md", "against +{}° at the check's", "swing.check.nominal_theta3min_deg"),
    ("docs/design.md", "limit, +{}° (ζ", "swing.rig.second.pm_deg"),
    ("docs/design.md", "(ζ {}); at 1500 kg", "swing.rig.second.zeta"),
    ("docs/design.md", "at 1500 kg {}° (ζ", "swing.rig.second_1500.pm_deg"),
    ("docs/design.md", "(ζ {}). (With the 40 Hz", "swing.rig.second_1500.zeta"),
    # docs/design.md: the design table (ARC on the rig, RMS slow / loaded / fast (fast max), mm)
    ("docs/design.md", "| 19, 19, 19 | {}°, growing: θ1max θ3min at rest | first-order 10 Hz | {} / {} / {} ({}) |",
     ("swing.check.worst_deg", "swing.paper1.slow_mm", "swing.paper1.loaded_mm", "swing.paper1.fast_mm", "swing.paper1.fast_max_mm")),
    ("docs/design.md", "| 19, 19, 19 | {}°, growing: θ1max θ3min at rest | second-order 15 Hz, ζ 1 | {} / {} / {} ({}) |",
     ("swing.check2.worst_deg", "swing.paper2.slow_mm", "swing.paper2.loaded_mm", "swing.paper2.fast_mm", "swing.paper2.fast_max_mm")),
    ("docs/design.md", "| first-order 10 Hz, 40° | refused: the most is {}° (at {} 1/s) |",
     ("design.spec1_40.most_deg", "design.spec1_40.most_at")),
    ("docs/design.md", "| first-order 10 Hz, 25° | {}, {}, {} | +{}° θ1max θ3max at rest | first-order 10 Hz | "
     "{} / {} / {} ({}) |", ("design.spec1_25.kp", "design.spec1_25.k2", "design.spec1_25.k3",
                               "design.spec1_25.worst_deg", "design.spec1_25.slow_mm", "design.spec1_25.loaded_mm", "design.spec1_25.fast_mm", "design.spec1_25.fast_max_mm")),
    ("docs/design.md", "| narrower | first-order 10 Hz, 40° | {}, {}, {} | +{}° θ1max θ3max at rest | first-order 10 Hz | "
     "{} / {} / {} ({}) |", ("design.narrow1_40.kp", "design.narrow1_40.k2", "design.narrow1_40.k3",
                               "design.narrow1_40.worst_deg", "design.narrow1_40.slow_mm", "design.narrow1_40.loaded_mm", "design.narrow1_40.fast_mm", "design.narrow1_40.fast_max_mm")),
    ("docs/design.md", "| second-order 15 Hz ζ 1, 40° | refused: the most is {}° |", "design.narrow2_40.most_deg"),
    ("docs/design.md", "| narrower | second-order 15 Hz ζ 1, 30° | {}, {}, {} | +{}° θ1max θ3max at rest | "
     "second-order 15 Hz, ζ 1 | {} / {} / {} ({}) |",
     ("design.narrow2_30.kp", "design.narrow2_30.k2", "design.narrow2_30.k3", "design.narrow2_30.worst_deg",
      "design.narrow2_30.slow_mm", "design.narrow2_30.loaded_mm", "design.narrow2_30.fast_mm", "design.narrow2_30.fast_max_mm")),
    ("docs/design.md", "| both orders, 8–25 Hz, ζ 0.7–1, 20° | refused: the most is {}° |", "design.narrow_both_20.most_deg"),
    ("README.md", "the valve step holds all of them ({}°)", "vs.design2.worst_whole_deg"),
    ("docs/beyond-the-paper.md", "the valve step holds every corner ({}° at", "vs.design2.worst_whole_deg"),
    # docs/beyond-the-paper.md: tuned for survival with a margin, θ bounds narrowed to the sweep's
    ("docs/beyond-the-paper.md", "(159 candidate sweeps, converged, {} s of CPU)", "surv.vs.tune_cpu_s"),
    ("docs/beyond-the-paper.md", "gets kp {}, k2 {}, k3 {}, k4 {}, γ1 {}, γ2 {} 1/s, holds {}° at every corner",
     ("surv.vs.kp", "surv.vs.k2", "surv.vs.k3", "surv.vs.k4", "surv.vs.gamma1", "surv.vs.gamma2", "surv.vs.worst_deg")),
    ("docs/beyond-the-paper.md", "and survives {} % of the 256 first-order draws ({}; p95 RMS of the fast\nmove {} mm, "
     "p95 saturated {})", ("sweep.surv.vs.ARC.survival_pct", "sweep.surv.vs.ARC.survived", "sweep.surv.vs.ARC.fast_p95_mm",
                            "sweep.surv.vs.ARC.fast_sat_p95")),
    ("docs/beyond-the-paper.md", "its slow, loaded and fast moves are {}, {} and {} mm RMS",
     ("surv.vs.slow_mm", "surv.vs.loaded_mm", "surv.vs.fast_mm")),
    ("docs/beyond-the-paper.md", "holds {}° and survives {} % ({} draws; its fast move's p95 {} mm)",
     ("surv.paper.worst_deg", "sweep.surv.paper.ARC.survival_pct", "sweep.surv.paper.ARC.survived",
      "sweep.surv.paper.ARC.fast_p95_mm")),
    ("README.md", "and tuned for survival with 30° held at every corner it survives {} % of\n  the robustness sweep's",
     "sweep.surv.vs.ARC.survival_pct"),
    ("README.md", "(the paper's law tuned alike {} %)", "sweep.surv.paper.ARC.survival_pct"),
    # docs/beyond-the-paper.md: the DAQ's pressure-aided observer with the second-order valve
    ("README.md", "pressure-aided velocity observer (`controller.velocity_observer`) at {}× the paper's gains",
     "obs.gain_ratio"),
    ("docs/beyond-the-paper.md", "the paper's at kp = k2 = k3 = {}\n1/s", "obs.paper2.kp"),
    ("docs/beyond-the-paper.md", "the valve step at kp {}, k2 {}, k3 {}, k4 {}, k5 {} 1/s ({}× the paper's gains; the\n"
     "generated code's own check +{}°)",
     ("obs.vs2.kp", "obs.vs2.k2", "obs.vs2.k3", "obs.vs2.k4", "obs.vs2.k5", "obs.gain_ratio", "obs.vs2.worst_deg")),
    ("docs/beyond-the-paper.md", "step's fast move is {} mm RMS against the paper law's {} mm ({}×) and its slow move {} mm\n"
     "against {} mm ({}×)", ("obs.vs2.fast_mm", "obs.paper2.fast_mm", "obs.fast_ratio", "obs.vs2.slow_mm",
                           "obs.paper2.slow_mm", "obs.slow_ratio")),
    ("docs/beyond-the-paper.md", "improves by {} % (first order) and {} % (second order)",
     ("vs.fast_gain1_pct", "vs.fast_gain2_pct")),
    # docs/benchmarks.md: the swing arm's arcgen sim, and the new cylinder's PID_best
    ("docs/benchmarks.md", "PID_best: slow {} / {} / {} / {} mm, slow with 4000 kg {} / {} / {} / {} mm, fast\n{} / {} / {} / "
     "{} mm; ARC's final error on the slow move {} mm (DRC {} mm), ARC's max\non the fast move {} mm ({} % of the samples "
     "saturated), the vendor PID's max error while cruising\non the fast move {} mm",
     tuple(f"swing.sim.{e}.{c}.rms_mm" for e in ("slow", "slow_loaded", "fast") for c in ("ARC", "DRC", "PID", "PID_best"))
     + ("swing.sim.slow.ARC.final_mm", "swing.sim.slow.DRC.final_mm", "swing.sim.fast.ARC.max_mm",
        "swing.sim.fast.ARC.sat_pct", "swing.sim.fast.PID.cruise_max_mm")),
    ("docs/benchmarks.md", "rest the rig's loop has +{}° of phase margin (crossover {} Hz)",
     ("swing.rig.first.pm_deg", "swing.rig.first.crossover_hz")),
    ("docs/benchmarks.md", "PID_best\n{} mm RMS on its slow move", "new.sim.slow.PID_best.rms_mm"),
    # docs/beyond-the-paper.md: the freeze table and the valve step
    ("docs/beyond-the-paper.md", "| 1500 psi (default) | off | {} % | {} | {} | {} | {} |",
     ("freeze.1500.off.sat_pct", "freeze.1500.off.rms_mm", "freeze.1500.off.max_mm", "freeze.1500.off.final_mm", "freeze.1500.off.theta2_peak")),
    ("docs/beyond-the-paper.md", "| 1500 psi (default) | on | {} % | {} | {} | {} | {} |",
     ("freeze.1500.on.sat_pct", "freeze.1500.on.rms_mm", "freeze.1500.on.max_mm", "freeze.1500.on.final_mm", "freeze.1500.on.theta2_peak")),
    ("docs/beyond-the-paper.md", "| 1000 psi | off | {} % | {} | {} | {} | {} |",
     ("freeze.1000.off.sat_pct", "freeze.1000.off.rms_mm", "freeze.1000.off.max_mm", "freeze.1000.off.final_mm", "freeze.1000.off.theta2_peak")),
    ("docs/beyond-the-paper.md", "| 1000 psi | on | {} % | {} | {} | {} | {} |",
     ("freeze.1000.on.sat_pct", "freeze.1000.on.rms_mm", "freeze.1000.on.max_mm", "freeze.1000.on.final_mm", "freeze.1000.on.theta2_peak")),
    ("docs/beyond-the-paper.md", "(ARC {} and {} mm RMS at 1500 psi, {} and\n{} mm at 1000 psi)",
     ("freeze.1500.off.slow_mm", "freeze.1500.off.loaded_mm", "freeze.1000.off.slow_mm", "freeze.1000.off.loaded_mm")),
    ("docs/beyond-the-paper.md", "freezing changes nothing that matters (+{} % and +{} % RMS)",
     ("freeze.1500.rms_change_pct", "freeze.1000.rms_change_pct")),
    ("docs/beyond-the-paper.md", "| the paper's 19, 19, 19 | {}° | {} | {} | {} ({}) |",
     ("swing.check.worst_deg", "swing.paper1.slow_mm", "swing.paper1.loaded_mm", "swing.paper1.fast_mm", "swing.paper1.fast_max_mm")),
    ("docs/beyond-the-paper.md", "| designed at 25° (none at 40°): {}, {}, {} | +{}° | {} | {} | {} |",
     ("design.spec1_25.kp", "design.spec1_25.k2", "design.spec1_25.k3", "design.spec1_25.worst_deg",
      "design.spec1_25.slow_mm", "design.spec1_25.loaded_mm", "design.spec1_25.fast_mm")),
    ("docs/beyond-the-paper.md", "| the paper's + k4 = 60 | +{}° | {} | {} | {} ({}) |",
     ("vs.k60.worst_deg", "vs.k60.slow_mm", "vs.k60.loaded_mm", "vs.k60.fast_mm", "vs.k60.fast_max_mm")),
    ("docs/beyond-the-paper.md", "| designed at 40°: {}, {}, {}, k4 {} | +{}° | {} | {} | {} ({}) |",
     ("vs.design1.kp", "vs.design1.k2", "vs.design1.k3", "vs.design1.k4", "vs.design1.worst_deg", "vs.design1.slow_mm", "vs.design1.loaded_mm", "vs.design1.fast_mm", "vs.design1.fast_max_mm")),
    ("docs/beyond-the-paper.md", "| the paper's (no gains hold every corner) | growing mode | {} | {} | {} ({}) |",
     ("swing.paper2.slow_mm", "swing.paper2.loaded_mm", "swing.paper2.fast_mm", "swing.paper2.fast_max_mm")),
    ("docs/beyond-the-paper.md", "| designed at 15°: {}, {}, {}, k4 {}, k5 {} | +{}° | {} | {} | {} ({}) |",
     ("vs.design2.kp", "vs.design2.k2", "vs.design2.k3", "vs.design2.k4", "vs.design2.k5", "vs.design2.worst_deg",
      "vs.design2.slow_mm", "vs.design2.loaded_mm", "vs.design2.fast_mm", "vs.design2.fast_max_mm")),
    ("docs/beyond-the-paper.md", "Cost: the step is {} operations after CSE against {} ({} for a second-order valve)",
     ("vs.ops", "swing.ops", "vs2.ops")),
    ("docs/beyond-the-paper.md", "step survives {} % of the draws against the paper's law's {} % with first-order valves "
     "(slow p95\n{} against {} mm, but fast p95 {} against {} mm: its command saturates on {} % of a heavy\nrig's fast "
     "move, p95), and {} % against {} % with second-order ones",
     ("sweep.vs1.ARC.survival_pct", "sweep.first.ARC.survival_pct", "sweep.vs1.ARC.slow_p95_mm",
      "sweep.first.ARC.slow_p95_mm", "sweep.vs1.ARC.fast_p95_mm", "sweep.first.ARC.fast_p95_mm",
      "sweep.vs1.ARC.fast_sat_p95_pct", "sweep.vs2.ARC.survival_pct", "sweep.second.ARC.survival_pct")),
    ("docs/beyond-the-paper.md", "--controllers ARC`, about {} s of CPU each", "sweep.vs1.cpu_s"),
    # docs/identify.md: the held-out rig, the variants, the coverage
    ("docs/identify.md", "kq {} / {} %, βe {} ± {} %,\nm {} ± {} % (the interval misses), a second-order valve at {} Hz with "
     "ζ {}, leakage {}.", ("identify.all.kq1", "identify.all.kq2", "identify.all.beta_e", "identify.all.beta_e_2sigma",
                          "identify.all.m", "identify.all.m_2sigma", "identify.all.valve_hz",
                          "identify.all.valve_damping", "identify.all.leakage")),
    ("docs/identify.md", "structure\ncheck (the truth outside), is {} ± {} % with it",
     ("identify.plant.beta_e", "identify.plant.beta_e_2sigma")),
    ("docs/identify.md", "(±5.9 → ±{} %, ±13.2 → ±{} %,\n±9.6 → ±{} %; the noise variant's ±{} % and the held-out rig's "
     "±{} % are unchanged)", ("identify.valve.beta_e_2sigma", "identify.leakage.beta_e_2sigma",
                              "identify.clock.beta_e_2sigma", "identify.noise.beta_e_2sigma", "identify.all.beta_e_2sigma")),
    ("docs/identify.md", "(seeds 11-30): kq1, kq2, m, βe {} %,\nb, Fc {} %; on 10 with a second-order valve (seeds 11-20) "
     "{} %. The valve order is right on {} of\n{} first-order and {} of {} second-order rigs",
     ("identify.coverage.first.kq_m_beta_pct", "identify.coverage.first.b_Fc_pct", "identify.coverage.second.all_pct",
      "identify.coverage.first.order_right", "identify.coverage.first.rigs", "identify.coverage.second.order_right",
      "identify.coverage.second.rigs")),
    # docs/robustness.md: the sweeps
    ("docs/robustness.md", "ARC survives {} % of the draws, DRC {} %,\nPID none. p95 RMS slow / slow with the payload / "
     "fast: ARC {} / {} / {} mm, DRC {} /\n{} / {} mm, PID {} / {} / {} mm; the fast move's p95 saturated fraction {}.",
     ("sweep.first.ARC.survival_pct", "sweep.first.DRC.survival_pct", "sweep.first.ARC.slow_p95_mm",
      "sweep.first.ARC.loaded_p95_mm", "sweep.first.ARC.fast_p95_mm", "sweep.first.DRC.slow_p95_mm",
      "sweep.first.DRC.loaded_p95_mm", "sweep.first.DRC.fast_p95_mm", "sweep.first.PID.slow_p95_mm",
      "sweep.first.PID.loaded_p95_mm", "sweep.first.PID.fast_p95_mm", "sweep.first.ARC.fast_sat_p95")),
    ("docs/robustness.md", "±5 % kq; {} s of CPU on the compiled loop in one process", "sweep.both.cpu_s"),
    ("docs/robustness.md", "with the paper's gains ARC survives\n{} % of the draws (DRC {} %); p95 RMS {} mm slow, {} mm "
     "with the payload, {} mm fast\n(p95 saturated {}). The light half keeps: below 3250 kg {} of {} first-order draws "
     "and {} of {}\nsecond-order ones survive; above it {} of {}, all on the fast move",
     ("sweep.both.ARC.survival_pct", "sweep.both.DRC.survival_pct", "sweep.both.ARC.slow_p95_mm",
      "sweep.both.ARC.loaded_p95_mm", "sweep.both.ARC.fast_p95_mm", "sweep.both.ARC.fast_sat_p95",
      "sweep.both.light1.survived", "sweep.both.light1.draws", "sweep.both.light2.survived",
      "sweep.both.light2.draws", "sweep.both.heavy.survived", "sweep.both.heavy.draws")),
    ("docs/robustness.md", "({} of the 256 fast runs over 1 mm; {} slow runs over 1 mm",
     ("sweep.both.fast_over_1mm", "sweep.both.slow_over_1mm")),
    ("docs/robustness.md", "survives {} % of these draws ({} s on the compiled loop),\nbut its p95 RMS is {} mm slow and "
     "{} mm fast with p95 saturated fractions of {} and {}",
     ("sweep.tuned.ARC.survival_pct", "sweep.tuned.cpu_s", "sweep.tuned.ARC.slow_p95_mm", "sweep.tuned.ARC.fast_p95_mm",
      "sweep.tuned.ARC.slow_sat_p95", "sweep.tuned.ARC.fast_sat_p95")),
    ("docs/robustness.md", "--max-saturation 0.1` (seed 1; the {} draws covering the first {} and the validation",
     ("tune.draws", "tune.pick_from")),
    ("docs/robustness.md", "converged after {} candidate sweeps in {} s of CPU in one process", ("tune.evaluations",
                                                                                         "tune.cpu_s")),
    ("docs/robustness.md", "on kp {}, k2 {}, k3 {}, γ1 {}, γ2 {} (the paper's 19, 19, 19, 0.01, 0.08): over its {} "
     "draws p95 RMS {} → {} mm and survival {} → {} %",
     ("tune.kp", "tune.k2", "tune.k3", "tune.gamma1", "tune.gamma2", "tune.draws", "tune.before.p95_mm",
      "tune.after.p95_mm", "tune.before.survival_pct", "tune.after.survival_pct")),
    ("docs/robustness.md", "Over all 256 draws those gains hold the limits they were tuned to: {} diverged and a p95 "
     "saturated fraction of {} (limit 0.1), the worst experiment's p95 RMS {} mm (the paper's gains {} mm on the fast "
     "move) and {} % of the draws survive (the paper's gains {} %)",
     ("tune.validation.diverged", "tune.validation.saturated_p95", "tune.validation.p95_mm",
      "sweep.first.ARC.fast_p95_mm", "tune.validation.survival_pct", "sweep.first.ARC.survival_pct")),
    ("docs/robustness.md", "survive {} of 64 draws (p95\nRMS {} mm slow, {} mm fast, none diverged, {} s)",
     ("sweep.narrow.ARC.survived", "sweep.narrow.ARC.slow_p95_mm", "sweep.narrow.ARC.fast_p95_mm",
      "sweep.narrow.cpu_s")),
    ("docs/robustness.md", "`make figures` runs them, the numbers above) the paper sweep\ntakes {} s and the both-orders "
     "sweep {} s.", ("sweep.first.cpu_s", "sweep.both.cpu_s")),
]


def cpu_of_children() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def cpu() -> float:
    """CPU seconds (user + sys) of this process and the commands it ran."""
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime + cpu_of_children()


class Steps:
    """The numbers as they are regenerated, the commands that produced them, the CPU they took."""

    def __init__(self, numbers: dict) -> None:
        self.numbers = numbers
        self.command = ""

    def arcgen(self, args: list[str], cwd: Path, env: dict | None = None, refusal: bool = False
               ) -> tuple[str, float]:
        """Run `arcgen ARGS` in `cwd`; its output (stdout + stderr) and its CPU seconds. A failure stops here
        (a refusal, exit 1 or 2 with one line, too unless `refusal`)."""
        shown = "arcgen " + " ".join(shlex.quote(str(a)) for a in args)
        self.command = f"{shown}  (in {cwd.relative_to(ROOT)})"
        before = cpu_of_children()
        for _ in range(2):  # a command killed by a signal (a compiled loop rebuilt under it) is run once more
            done = subprocess.run([str(ARCGEN), *map(str, args)], cwd=cwd, capture_output=True, text=True,
                                  env={**os.environ, **(env or {})})
            if done.returncode >= 0:
                break
            print(f"figures: {self.command} killed by signal {-done.returncode}; once more", flush=True)
        cpu = cpu_of_children() - before
        if done.returncode != 0 and not (refusal and done.returncode in (1, 2)):
            raise SystemExit(f"figures: {self.command} failed (exit {done.returncode}):\n{done.stdout}{done.stderr}")
        return done.stdout + done.stderr, cpu

    def python(self, script: str, args: list[str]) -> tuple[str, float]:
        """Run `.venv/bin/python SCRIPT ARGS` (a script of the repository) from the repository's root."""
        self.command = " ".join([".venv/bin/python", script, *map(shlex.quote, args)])
        before = cpu_of_children()
        done = subprocess.run([str(ROOT / ".venv" / "bin" / "python"), script, *args], cwd=ROOT, capture_output=True,
                              text=True)
        cpu = cpu_of_children() - before
        if done.returncode != 0:
            raise SystemExit(f"figures: {self.command} failed (exit {done.returncode}):\n{done.stdout}{done.stderr}")
        return done.stdout + done.stderr, cpu

    def put(self, key: str, value: float, fmt: str, command: str | None = None, tolerance: float | None = None
            ) -> None:
        value = int(round(value)) if fmt == "d" else float(value)
        entry = {"value": value, "text": format(value, fmt), "format": fmt, "command": command or self.command}
        if tolerance is not None:
            entry["tolerance"] = tolerance
        self.numbers[key] = entry


def fresh(name: str) -> Path:
    folder = WORK / name
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    return folder


def number(pattern: str, text: str, group: int = 1) -> float:
    """The number of the first match of `pattern` (a regular expression) in `text`; a miss stops here."""
    found = re.search(pattern, text)
    if found is None:
        raise SystemExit(f"figures: {pattern!r} not in the output:\n{text}")
    return float(found.group(group).replace("−", "-"))


def figure(source: Path, name: str) -> None:
    FIGURES.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(source, FIGURES / name)


SWING = (ROOT / "examples" / "swing_arm.yaml").read_text(encoding="utf-8")
VALVE1 = 'valve: {order: 1, bandwidth: "10 Hz"}'
VALVE2 = 'valve: {order: 2, bandwidth: "15 Hz", damping: 1}'
NARROW_THETA = (
    ('theta1: {min: "0.94873 m/s^2", max: "5.6924 m/s^2", gamma: 0.01}   # m in [6000, 1000] kg',
     'theta1: {min: "1.1385 m/s^2", max: "3.7949 m/s^2", gamma: 0.01}   # m in [5000, 1500] kg'),
    ('theta3: {min: "0.48052 1/s", max: "1.2013 1/s"}                    # beta_e in [2e8, 5e8] Pa',
     'theta3: {min: "0.48052 1/s", max: "0.84091 1/s"}                   # beta_e in [2e8, 3.5e8] Pa'),
)


def swing_variant(folder: Path, name: str, *, second_order: bool = False, narrow: bool = False,
                  valve_step: str | None = None, controller: str = "", ps: str | None = None) -> Path:
    """A copy of the swing arm's model file with the changes the pages name."""
    text = SWING
    if second_order:
        text = text.replace(VALVE1, VALVE2)
    if narrow:
        for old, new in NARROW_THETA:
            text = text.replace(old, new)
    if valve_step:
        controller += f"  valve_step: {valve_step}\n"
    if controller:
        text = text.replace("controller:\n", "controller:\n" + controller, 1)
    if ps:
        text = text.replace('Ps: "1500 psi"', f'Ps: "{ps}"')
    path = folder / name
    path.write_text(text, encoding="utf-8")
    return path


WORST = r"worst of \d+ corners: phase margin ([-+]?[\d.]+)°"


def design(steps: Steps, key: str, model: Path, folder: Path, extra: list[str] = ()) -> tuple[Path, str]:
    """`arcgen design` into KEY.yaml: its gains, its generated code's worst corner (or, refused, the most
    it says)."""
    out = folder / f"{key}.yaml"
    text, cpu = steps.arcgen(["design", model.name, "--out", out.name, *extra], folder, refusal=True)
    if out.exists():
        line = next(x for x in text.splitlines() if "(were" in x)
        for name, value in re.findall(r"(k[p2-5]) = ([\d.]+) 1/s", line.split("(were")[0]):
            steps.put(f"{key}.{name}", float(value), "g")
        steps.put(f"{key}.worst_deg", number(r"generated code of .*" + WORST, text), ".1f")
        steps.put(f"{key}.worst_whole_deg", steps.numbers[f"{key}.worst_deg"]["value"], ".0f")
    most = re.search(r"the most is ([\d.]+)°( at kp = k2 = k3 = ([\d.]+))?", text)
    if most:
        steps.put(f"{key}.most_deg", float(most.group(1)), ".1f")
        if most.group(3):
            steps.put(f"{key}.most_at", float(most.group(3)), "g")
    target = re.search(r"designed for ([\d.]+)°", text)  # without --phase-margin, the most every corner holds
    if target:
        steps.put(f"{key}.target_deg", float(target.group(1)), "g")
    steps.put(f"{key}.cpu_s", cpu, ".0f", tolerance=CPU_TOLERANCE)
    return out, text


def sim(steps: Steps, key: str | None, model: Path, folder: Path, extra: list[str] = (),
        controllers: str = "ARC", out: str | None = None) -> tuple[dict, Path, str]:
    """`arcgen sim MODEL --experiment paper --backend c`: its metrics (ARC's RMS and fast max kept under key)."""
    out = folder / (out or f"sim_{key or model.stem}".replace(".", "_"))
    text, _ = steps.arcgen(["sim", model.name, "--experiment", "paper", "--backend", "c", "--controllers",
                            controllers, "--quiet", "--out", out.name, *extra], folder)
    if not (out / "metrics.json").exists():
        raise SystemExit(f"figures: {steps.command} failed:\n{text}")
    metrics = json.loads((out / "metrics.json").read_text())
    if key:
        arc = {e: metrics[e]["ARC"] for e in ("slow", "slow_loaded", "fast")}
        for name, experiment, metric in (("slow", "slow", "rms"), ("loaded", "slow_loaded", "rms"),
                                         ("fast", "fast", "rms"), ("fast_max", "fast", "max_abs")):
            value = arc[experiment][f"{metric}_error_mm"]
            steps.put(f"{key}.{name}_mm", value, sig3(value))
    return metrics, out, (out / "report.md").read_text(encoding="utf-8")


def sig3(value: float) -> str:
    """The format of a simulated error: three significant digits, trailing zeros kept (0.130, 8.78, 74.0, 130);
    three decimals below 1 (0.072)."""
    size = abs(value)
    return ".3f" if size < 1 else ".2f" if size < 10 else ".1f" if size < 100 else ".0f"


def rig_margin(report: str) -> tuple[float, float]:
    """The report's linearised loop of the rig at rest: (phase margin, damping ratio of its mode)."""
    row = re.search(r"\| at rest, x1 = 0 \| [^|]+ \| ([-+][\d.]+)° \| [^|]+ \| [^|]+ \| ([-+][\d.]+) \|", report)
    if row is None:
        raise SystemExit("figures: no margins at rest in the report")
    return float(row.group(1)), float(row.group(2))


# --- the steps ------------------------------------------------------------------------------------------------


def step_new(steps: Steps) -> None:
    """README section 3: `arcgen new`, `design`, `sim` of the walkthrough's cylinder, and its valve step."""
    folder = fresh("new")
    env = {"ARCGEN_CACHE_DIR": str(folder / "user-cache")}  # a first run: the two PID tunings included
    _, cpu_new = steps.arcgen(["new", "--out", "my_arm.yaml", *NEW_CYLINDER], folder, env)
    steps.put("new.cpu.new_s", cpu_new, ".0f", tolerance=1.0)
    out, text = design(steps, "new.design", folder / "my_arm.yaml", folder)  # into new.design.yaml
    cpu_design = steps.numbers["new.design.cpu_s"]["value"]
    steps.put("new.cpu.design_s", cpu_design, ".0f", tolerance=CPU_TOLERANCE)
    args = ["sim", out.name, "--experiment", "paper", "--backend", "c", "--quiet"]
    text, cpu_sim = steps.arcgen([*args, "--out", "sim"], folder, env)
    sim_command = steps.command
    metrics = json.loads((folder / "sim" / "metrics.json").read_text())
    for controller in ("ARC", "PID", "PID_best"):
        steps.put(f"new.sim.slow.{controller}.rms_mm", metrics["slow"][controller]["rms_error_mm"], ".2g",
                  sim_command)
    _, cpu_again = steps.arcgen([*args, "--out", "sim_again"], folder, env)  # the tunings from the user cache
    steps.put("new.cpu.sim_s", cpu_sim, ".0f", sim_command, tolerance=CPU_TOLERANCE)
    steps.put("new.cpu.tunings_s", cpu_sim - cpu_again, ".0f", f"{sim_command}, less the same again (cached)",
              tolerance=CPU_TOLERANCE)
    steps.put("new.cpu.total_s", cpu_new + cpu_design + cpu_sim, ".0f", "the three commands above",
              tolerance=CPU_TOLERANCE)
    figure(folder / "sim" / "errors_slow.png", "new_cylinder_errors_slow.png")
    # the valve step on the same cylinder
    model = folder / "my_arm_valve_step.yaml"
    model.write_text((folder / "my_arm.yaml").read_text().replace(
        "controller:\n", 'controller:\n  valve_step: {k4: "60 1/s"}\n', 1))
    design(steps, "new.valve_step", model, folder)


def step_loop_check(steps: Steps) -> None:
    """docs/design.md: the loop check of the swing arm's build, both valves; the rig's own margins."""
    folder = fresh("loop_check")
    shutil.copyfile(ROOT / "examples" / "swing_arm.yaml", folder / "swing_arm.yaml")
    text, _ = steps.arcgen(["build", "swing_arm.yaml", "--out", "build", "--margins"], folder)
    steps.put("swing.check.worst_deg", number(WORST, text), ".1f")
    steps.put("swing.ops", number(r"(\d+) ops \(", text), "d")
    steps.put("swing.check.nominal_theta3min_deg",
              number(r"θ1 nominal, θ3 min, at rest, first-order 10 Hz\s+[\d.]+ Hz\s+([-+][\d.]+)°", text), ".1f")
    steps.put("swing.check.nominal_theta3max_deg",
              number(r"θ1 nominal, θ3 max, at rest, first-order 10 Hz\s+[\d.]+ Hz\s+([-+][\d.]+)°", text), ".1f")
    model = swing_variant(folder, "swing_arm_second_order.yaml", second_order=True)
    text, _ = steps.arcgen(["build", model.name, "--out", "build2", "--margins"], folder)
    steps.put("swing.check2.worst_deg", number(WORST, text), ".1f")
    # the rig's own linearised loop (arcgen sim's report), the paper's gains
    metrics, out, report = sim(steps, "swing.paper1", folder / "swing_arm.yaml", folder,
                               controllers="ARC,DRC,PID,PID_best")  # the committed PID tunings: none tuned here
    for experiment in ("slow", "slow_loaded", "fast"):
        for controller in ("ARC", "DRC", "PID", "PID_best"):
            value = metrics[experiment][controller]["rms_error_mm"]
            steps.put(f"swing.sim.{experiment}.{controller}.rms_mm", value, sig3(value))
    for controller in ("ARC", "DRC"):
        steps.put(f"swing.sim.slow.{controller}.final_mm", metrics["slow"][controller]["final_error_mm"], ".3f")
    steps.put("swing.sim.fast.ARC.max_mm", metrics["fast"]["ARC"]["max_abs_error_mm"], ".1f")
    steps.put("swing.sim.fast.ARC.sat_pct", 100 * metrics["fast"]["ARC"]["saturated_fraction"], ".1f")
    steps.put("swing.sim.fast.PID.cruise_max_mm", metrics["fast"]["PID"]["cruise_max_error_mm"], ".1f")
    pm, _ = rig_margin(report)
    steps.put("swing.rig.first.pm_deg", pm, ".1f")
    steps.put("swing.rig.first.crossover_hz", number(r"\| at rest, x1 = 0 \| ([\d.]+) Hz", report), ".1f")
    swing_bode(folder, FIGURES / "swing_arm_loop_bode.png")
    _, out, report = sim(steps, "swing.paper2", folder / "swing_arm.yaml", folder, ["--valve", "second-order"])
    pm, zeta = rig_margin(report)
    steps.put("swing.rig.second.pm_deg", pm, ".1f")
    steps.put("swing.rig.second.zeta", zeta, ".3f")
    # the same rig at 1500 kg (arcgen sim --rig changes the rig of the runs, not the report's linearised loop)
    pm, zeta = rig_margin_at(model, 1500.0, folder)
    steps.put("swing.rig.second_1500.pm_deg", pm, ".1f", "arcgen.sim.linear.loop_margins: the generated step of "
              "swing_arm_second_order.yaml on PlantConfig.realistic(spec, 1500 kg), at rest")
    steps.put("swing.rig.second_1500.zeta", zeta, ".3f", steps.numbers["swing.rig.second_1500.pm_deg"]["command"])


def rig_margin_at(model: Path, mass: float, folder: Path) -> tuple[float, float]:
    """The simulated rig's linearised loop at rest with the true mass `mass` (the report's table, in-process)."""
    from arcgen.hydraulics.model import load_model
    from arcgen.hydraulics.plant import PlantConfig
    from arcgen.sim.controllers import generated_step
    from arcgen.sim.linear import loop_margins
    from arcgen.sim.sensors import SensorConfig

    spec = load_model(model)
    step = generated_step(spec, folder / f"build_{model.stem}", "c")
    found = loop_margins(step, spec.plant, PlantConfig.realistic(spec, mass), SensorConfig.rig(spec),
                         spec.controller.Ts)
    return found.phase_margin_deg, found.mode_damping


def swing_bode(folder: Path, path: Path) -> None:
    """The Bode plot of docs/design.md: the swing arm's loop with the paper's gains, on the simulated rig at rest
    and at the loop check's worst corner (the report's loop_bode.png, drawn by arcgen.sim.figures.loop_bode)."""
    from arcgen.hydraulics.model import load_model
    from arcgen.hydraulics.plant import PlantConfig
    from arcgen.sim.controllers import generated_step
    from arcgen.sim.figures import loop_bode
    from arcgen.sim.linear import linearise
    from arcgen.sim.loopcheck import DELAY_SAMPLES, check_step, corner_rig
    from arcgen.sim.sensors import SensorConfig

    spec = load_model(ROOT / "examples" / "swing_arm.yaml")
    step = generated_step(spec, folder / "bode_build", "c")
    ts, sensors = spec.controller.Ts, SensorConfig.rig(spec)
    worst = check_step(spec, step).worst.corner
    FIGURES.mkdir(parents=True, exist_ok=True)
    loop_bode([(f"the simulated rig at rest, {spec.plant.m:g} kg",
                linearise(step, spec.plant, PlantConfig.realistic(spec, spec.plant.m), sensors, ts)),
               (f"the loop check's worst corner ({worst.label()})",
                linearise(step, spec.plant, corner_rig(spec, worst), sensors, ts, worst.speed, DELAY_SAMPLES))],
              ts, path, "swing_arm, the paper's gains: the return ratio L at the valve command")


def peak_theta2(folder: Path) -> float:
    with open(folder / "traces_fast_ARC.csv", newline="") as f:
        return max(abs(float(row["theta2_m_per_s2"])) for row in csv.DictReader(f))


def step_freeze(steps: Steps) -> None:
    """docs/beyond-the-paper.md: adaptation frozen under saturation, at 1500 and 1000 psi."""
    folder = fresh("freeze")
    for psi in ("1500", "1000"):
        for freeze in ("off", "on"):
            model = swing_variant(folder, f"swing_arm_{psi}psi_{freeze}.yaml", ps=f"{psi} psi",
                                  controller="  freeze_adaptation_on_saturation: true\n" if freeze == "on" else "")
            metrics, out, _ = sim(steps, None, model, folder, ["--save-traces"])
            fast, slow = metrics["fast"]["ARC"], metrics
            key = f"freeze.{psi}.{freeze}"
            steps.put(f"{key}.sat_pct", 100 * fast["saturated_fraction"], ".2f")
            steps.put(f"{key}.rms_mm", fast["rms_error_mm"], ".3f")
            steps.put(f"{key}.max_mm", fast["max_abs_error_mm"], ".3f")
            steps.put(f"{key}.final_mm", fast["final_error_mm"], ".3f")
            steps.put(f"{key}.theta2_peak", peak_theta2(out), ".3f")
            steps.put(f"{key}.slow_mm", slow["slow"]["ARC"]["rms_error_mm"], ".3f")
            steps.put(f"{key}.loaded_mm", slow["slow_loaded"]["ARC"]["rms_error_mm"], ".3f")
        off, on = (steps.numbers[f"freeze.{psi}.{f}.rms_mm"]["value"] for f in ("off", "on"))
        steps.put(f"freeze.{psi}.rms_change_pct", 100 * (on / off - 1), ".1f", "the fast move's RMS, on against off")


def step_designs(steps: Steps) -> None:
    """docs/design.md's table and docs/beyond-the-paper.md's valve step: designs and their ARC on the rig."""
    folder = fresh("designs")
    spec = swing_variant(folder, "spec.yaml")
    spec2 = swing_variant(folder, "spec2.yaml", second_order=True)
    narrow = swing_variant(folder, "narrow.yaml", narrow=True)
    narrow2 = swing_variant(folder, "narrow2.yaml", narrow=True, second_order=True)
    design(steps, "design.spec1_40", spec, folder, ["--phase-margin", "40"])
    out, _ = design(steps, "design.spec1_25", spec, folder, ["--phase-margin", "25"])
    sim(steps, "design.spec1_25", out, folder)
    design(steps, "design.spec2_40", spec2, folder, ["--phase-margin", "40"])
    out, _ = design(steps, "design.narrow1_40", narrow, folder, ["--phase-margin", "40"])
    sim(steps, "design.narrow1_40", out, folder)
    design(steps, "design.narrow2_40", narrow2, folder, ["--phase-margin", "40"])
    out, _ = design(steps, "design.narrow2_30", narrow2, folder, ["--phase-margin", "30"])
    sim(steps, "design.narrow2_30", out, folder)
    design(steps, "design.narrow_both_20", narrow, folder, ["--phase-margin", "20", "--valve-bandwidth", "8..25",
                                                             "--valve-order", "1,2", "--valve-damping", "0.7..1"])
    # the valve step on the swing arm
    vs = swing_variant(folder, "vs.yaml", valve_step='{k4: "60 1/s"}')
    text, _ = steps.arcgen(["build", vs.name, "--out", "build_vs"], folder)
    steps.put("vs.k60.worst_deg", number(WORST, text), ".1f")
    steps.put("vs.ops", number(r"(\d+) ops \(", text), "d")
    sim(steps, "vs.k60", vs, folder)
    out, _ = design(steps, "vs.design1", vs, folder, ["--phase-margin", "40"])
    sim(steps, "vs.design1", out, folder)
    vs2 = swing_variant(folder, "vs2.yaml", second_order=True, valve_step='{k4: "60 1/s", k5: "150 1/s"}')
    text, _ = steps.arcgen(["build", vs2.name, "--out", "build_vs2"], folder)
    steps.put("vs2.ops", number(r"(\d+) ops \(", text), "d")
    out, _ = design(steps, "vs.design2", vs2, folder, ["--phase-margin", "15"])
    sim(steps, "vs.design2", out, folder)
    for order, paper in (("1", "swing.paper1"), ("2", "swing.paper2")):  # from the loop_check step
        if f"{paper}.fast_mm" in steps.numbers:
            law = "vs.design1" if order == "1" else "vs.design2"
            gain = 100 * (1 - steps.numbers[f"{law}.fast_mm"]["value"] / steps.numbers[f"{paper}.fast_mm"]["value"])
            steps.put(f"vs.fast_gain{order}_pct", gain, ".0f", f"1 − {law}.fast_mm / {paper}.fast_mm")


def step_observer(steps: Steps) -> None:
    """docs/beyond-the-paper.md: the DAQ's pressure-aided observer (controller.velocity_observer) with the
    second-order 15 Hz valve: the paper's law and the valve step each designed for 40°, then simulated."""
    folder = fresh("observer")
    observer = '  velocity_observer: "40 Hz"\n'
    for key, valve_step in (("obs.paper2", None), ("obs.vs2", '{k4: "60 1/s", k5: "150 1/s"}')):
        model = swing_variant(folder, key.replace(".", "_") + "_model.yaml", second_order=True,
                              valve_step=valve_step, controller=observer)
        out, _ = design(steps, key, model, folder, ["--phase-margin", "40"])
        sim(steps, key, out, folder)
    paper, vs = (steps.numbers[f"obs.{law}.kp"]["value"] for law in ("paper2", "vs2"))
    steps.put("obs.gain_ratio", vs / paper, ".1f", "obs.vs2.kp / obs.paper2.kp")
    for move in ("fast", "slow"):
        paper, vs = (steps.numbers[f"obs.{law}.{move}_mm"]["value"] for law in ("paper2", "vs2"))
        steps.put(f"obs.{move}_ratio", vs / paper, ".2g", f"obs.vs2.{move}_mm / obs.paper2.{move}_mm")


def sweep(steps: Steps, key: str, model: Path, folder: Path, draws: int, vary: list[str], controllers: str
          ) -> list[dict]:
    """`arcgen sweep`: survival (no divergence, the worst experiment's RMS ≤ 1 mm) and p95s per controller."""
    out = folder / key.replace(".", "_")
    text, cpu = steps.arcgen(["sweep", model.name, "--experiment", "paper", "--draws", str(draws), *vary,
                              "--controllers", controllers, "--scheduler", "synchronous", "--out", out.name], folder)
    if not (out / "summary.json").exists():
        raise SystemExit(f"figures: {steps.command} failed:\n{text}")
    steps.put(f"sweep.{key}.cpu_s", cpu, ".1f", tolerance=CPU_TOLERANCE)
    summary = json.loads((out / "summary.json").read_text())
    with open(out / "runs.csv", newline="") as f:
        runs = list(csv.DictReader(f))
    for controller in controllers.split(","):
        mine = [r for r in runs if r["controller"] == controller]
        survived = sum(survives(mine, d) for d in {r["draw"] for r in mine})
        base = f"sweep.{key}.{controller}"
        steps.put(f"{base}.survived", survived, "d")
        steps.put(f"{base}.survival_pct", 100 * survived / draws, ".1f")
        for name, experiment in (("slow", "slow"), ("loaded", "slow_loaded"), ("fast", "fast")):
            p95 = summary[experiment][controller]["rms_error_mm"]["p95"]
            steps.put(f"{base}.{name}_p95_mm", p95, sig3(p95))
        for name, experiment in (("slow", "slow"), ("fast", "fast")):
            saturated = summary[experiment][controller]["saturated_fraction"]["p95"]
            steps.put(f"{base}.{name}_sat_p95", saturated, ".2g")
            steps.put(f"{base}.{name}_sat_p95_pct", 100 * saturated, ".0f")
    return runs


def survives(runs: list[dict], draw: str) -> bool:
    mine = [r for r in runs if r["draw"] == draw]
    return all(r["diverged"] == "0" for r in mine) and max(float(r["rms_error_mm"]) for r in mine) <= 1.0


def step_sweeps(steps: Steps) -> None:
    """docs/robustness.md and docs/beyond-the-paper.md: the 256-draw sweeps and the map."""
    folder = fresh("sweeps")
    model = swing_variant(folder, "swing_arm.yaml")
    sweep(steps, "first", model, folder, 256, PAPER_DRAWS, "ARC,DRC,PID")
    runs = sweep(steps, "both", model, folder, 256, PAPER_DRAWS + BOTH_ORDER_DRAWS, "ARC,DRC")
    figure(folder / "both" / "robustness_map.png", "robustness_map.png")
    arc = [r for r in runs if r["controller"] == "ARC"]
    draws = {r["draw"]: r for r in arc}
    for name, light, order in (("light1", True, "1"), ("light2", True, "2"), ("heavy", False, None)):
        chosen = [d for d, r in draws.items() if (float(r["m"]) < 3250) == light
                  and (order is None or str(int(float(r["valve_order"]))) == order)]
        steps.put(f"sweep.both.{name}.draws", len(chosen), "d")
        steps.put(f"sweep.both.{name}.survived", sum(survives(arc, d) for d in chosen), "d")
    for experiment in ("fast", "slow"):
        over = sum(1 for r in arc if r["experiment"] == experiment and float(r["rms_error_mm"]) > 1.0)
        steps.put(f"sweep.both.{experiment}_over_1mm", over, "d")
    shutil.copyfile(ROOT / "examples" / "tune" / "swing_arm_tuned.yaml", folder / "swing_arm_tuned.yaml")
    sweep(steps, "tuned", folder / "swing_arm_tuned.yaml", folder, 256, PAPER_DRAWS + BOTH_ORDER_DRAWS, "ARC")
    sweep(steps, "second", model, folder, 256, PAPER_DRAWS + SECOND_ORDER_DRAWS, "ARC")
    designs = WORK / "designs"
    for key, name, draws, vary in (("narrow", "design.narrow1_40.yaml", 64, PAPER_DRAWS),
                                   ("vs1", "vs.design1.yaml", 256, PAPER_DRAWS),
                                   ("vs2", "vs.design2.yaml", 256, PAPER_DRAWS + SECOND_ORDER_DRAWS)):
        if not (designs / name).exists():
            raise SystemExit(f"figures: the sweeps need the designs step first ({designs / name})")
        shutil.copyfile(designs / name, folder / name)
        sweep(steps, key, folder / name, folder, draws, vary, "ARC")


def step_tune(steps: Steps) -> None:
    """docs/robustness.md: `arcgen tune` of the swing arm on 12 draws covering the paper sweep's first 256,
    validated on those 256; and whether examples/tune/swing_arm_tuned.yaml is this command's output."""
    folder = fresh("tune")
    model = swing_variant(folder, "swing_arm.yaml")
    _, cpu = steps.arcgen(["tune", model.name, "--experiment", "paper", "--draws", "12", *PAPER_DRAWS,
                           "--max-saturation", "0.1", "--validate-draws", "256", "--scheduler", "synchronous",
                           "--quiet", "--out", "tuned.yaml"], folder)
    report = json.loads((folder / "tuned.tune.json").read_text())
    steps.put("tune.cpu_s", cpu, ".0f", tolerance=CPU_TOLERANCE)
    steps.put("tune.evaluations", report["evaluations"], "d")
    steps.put("tune.converged", int(report["converged"]), "d")
    steps.put("tune.draws", len(report["draws"]), "d")
    steps.put("tune.pick_from", report["pick_from"], "d")
    for name, value in report["gains_after"].items():
        steps.put(f"tune.{name}", value, ".4g")
    for when in ("before", "after"):
        steps.put(f"tune.{when}.p95_mm", report[when]["score"]["p95_rms_mm"], ".4g")
        steps.put(f"tune.{when}.survival_pct", 100 * report[when]["score"]["survived"], ".0f")
    held = report["validation"]
    steps.put("tune.validation.survival_pct", 100 * held["survived"], ".1f")
    steps.put("tune.validation.p95_mm", held["p95_rms_mm"], ".2f")
    steps.put("tune.validation.saturated_p95", held["p95_saturated"], ".3g")
    steps.put("tune.validation.diverged", held["diverged"], "d")

    def values(text: str) -> list[str]:  # the model file without its comment lines: the gains and the rest
        return [line for line in text.splitlines() if not line.lstrip().startswith("#")]

    example = ROOT / "examples" / "tune" / "swing_arm_tuned.yaml"
    same = values(example.read_text(encoding="utf-8")) == values((folder / "tuned.yaml").read_text(encoding="utf-8"))
    steps.put("tune.example_same", int(same), "d", f"{steps.command}, its tuned.yaml against {example.relative_to(ROOT)}")
    if not same:
        print(f"figures: {example.relative_to(ROOT)} is not the output of {steps.command}: rerun it with "
              f"--out {example.relative_to(ROOT)}", flush=True)


def step_survival(steps: Steps) -> None:
    """docs/beyond-the-paper.md: `arcgen tune --objective survival --phase-margin 30` of the valve step
    (k4 tuned too) and of the paper's law, with θ bounds narrowed to the sweep's masses and bulk
    moduli, each from its design; then the 256 first-order draws of the paper sweep."""
    folder = fresh("survival")
    for key, valve_step, target, gains in (("surv.vs", '{k4: "60 1/s"}', "40", "kp,k2,k3,k4,gamma1,gamma2"),
                                           ("surv.paper", None, "30", "kp,k2,k3,gamma1,gamma2")):
        model = swing_variant(folder, key.replace(".", "_") + "_model.yaml", narrow=True, valve_step=valve_step)
        designed, _ = design(steps, f"{key}.design", model, folder, ["--phase-margin", target])
        tuned = folder / f"{key}.yaml"
        text, cpu = steps.arcgen(["tune", designed.name, "--experiment", "paper", "--draws", "20", *PAPER_DRAWS,
                                  "--tune", gains, "--max-saturation", "0.1", "--objective", "survival",
                                  "--phase-margin", "30", "--validate-draws", "0", "--scheduler", "synchronous",
                                  "--quiet", "--out", tuned.name], folder)
        report = json.loads(tuned.with_suffix(".tune.json").read_text())
        steps.put(f"{key}.tune_cpu_s", cpu, ".0f", tolerance=CPU_TOLERANCE)
        steps.put(f"{key}.evaluations", report["evaluations"], "d")
        steps.put(f"{key}.converged", int(report["converged"]), "d")
        steps.put(f"{key}.worst_deg", report["phase_margin"]["after_deg"], ".1f")
        for name, value in report["gains_after"].items():
            steps.put(f"{key}.{name}", value, ".4g")
        sweep(steps, key, tuned, folder, 256, PAPER_DRAWS, "ARC")
        sim(steps, key, tuned, folder)


WRITTEN = r"{}\s+equation error\s+\S+ %, written\s+([-+][\d.]+) ± ([\d.]+) %"


def step_identify(steps: Steps) -> None:
    """docs/identify.md: the held-out rig and its variants identified, and the intervals' coverage."""
    text, _ = steps.python("examples/identify/variants.py", ["all", "plant", "valve", "leakage", "clock", "noise"])
    blocks = dict(re.findall(r"(?ms)^\[([^\]]+)\][^\n]*\n(.*?)(?=^\[|\Z)", text))
    names = {"valve+noise+leakage+clock+plant": "all", "plant": "plant", "valve": "valve", "leakage": "leakage",
             "clock": "clock", "noise": "noise"}
    for block, name in names.items():
        if block not in blocks:
            raise SystemExit(f"figures: no [{block}] in the output of {steps.command}:\n{text}")
        for parameter in ("kq1", "kq2", "beta_e", "m"):
            found = re.search(WRITTEN.format(parameter), blocks[block])
            steps.put(f"identify.{name}.{parameter}", float(found.group(1)), "+.1f")
            steps.put(f"identify.{name}.{parameter}_2sigma", float(found.group(2)), ".1f")
    held_out = blocks["valve+noise+leakage+clock+plant"]
    valve = re.search(r"valve: order (\d), ([\d.]+) Hz, damping ([\d.]+)", held_out)
    steps.put("identify.all.valve_hz", float(valve.group(2)), ".1f")
    steps.put("identify.all.valve_damping", float(valve.group(3)), ".2f")
    steps.put("identify.all.leakage", number(r"leakage beyond the model file's: (\S+) ±", held_out), ".3g")
    for key, args, rigs in (("first", ["11", "20"], 20), ("second", ["11", "10", "--second-order"], 10)):
        text, _ = steps.python("examples/identify/coverage.py", args)
        line = re.search(r"coverage of ±2σ: (.*)", text).group(1)
        covered = {name: float(value) for name, value in re.findall(r"(\w+) ([\d.]+) %", line)}
        for group, parameters in (("kq_m_beta", ("kq1", "kq2", "m", "beta_e")), ("b_Fc", ("b", "Fc")),
                                  ("all", ("kq1", "kq2", "m", "beta_e", "b", "Fc"))):
            values = {covered[p] for p in parameters}
            steps.put(f"identify.coverage.{key}.{group}_pct", values.pop() if len(values) == 1 else -1.0, ".0f",
                      f"{steps.command} (-1: the parameters' coverages differ)")
        right = re.search(r"valve order right in (\d+)/(\d+)", text)
        steps.put(f"identify.coverage.{key}.order_right", int(right.group(1)), "d")
        steps.put(f"identify.coverage.{key}.rigs", int(right.group(2)), "d")
        if int(right.group(2)) != rigs:
            raise SystemExit(f"figures: {steps.command} identified {right.group(2)} rigs, not {rigs}")


STEPS: dict[str, Callable[[Steps], None]] = {
    "new": step_new, "loop_check": step_loop_check, "freeze": step_freeze, "designs": step_designs,
    "observer": step_observer, "survival": step_survival, "sweeps": step_sweeps, "tune": step_tune,
    "identify": step_identify,
}


# --- the comparison -------------------------------------------------------------------------------------------

NUMBER = r"([−+-]?\d[\d.]*(?:e[−+-]?\d+)?)"


def keys_of(key: str | tuple[str, ...]) -> tuple[str, ...]:
    return (key,) if isinstance(key, str) else tuple(key)


def quoted_pattern(quoted: str) -> re.Pattern:
    """The quoted text with each {} a number: whitespace matches any whitespace (a page's line breaks)."""
    def loose(s: str) -> str:
        return r"\s+".join(re.escape(part) for part in re.split(r"\s+", s))
    return re.compile(NUMBER.join(loose(part) for part in quoted.split("{}")))


def quoted_numbers(page_text: str, quoted: str) -> tuple[str, ...] | None:
    """The numbers the page has where the quote has {}, or None when the page does not have the quote."""
    found = quoted_pattern(quoted).search(page_text)
    return None if found is None else found.groups()


def agrees(text: str, entry: dict) -> bool:
    """A quoted number agrees with numbers.json's: the same printed digits (a CPU time: within its tolerance)."""
    text = text.replace("−", "-")
    if "tolerance" in entry:
        return abs(float(text) - entry["value"]) <= entry["tolerance"] * max(abs(entry["value"]), 1.0)
    return text == entry["text"]


def mismatches(numbers: dict, root: Path = ROOT) -> list[str]:
    """Every quote of QUOTES that its page does not have, or has with another number than numbers.json."""
    problems = []
    pages: dict[str, str] = {}
    for page, quoted, key in QUOTES:
        text = pages.setdefault(page, (root / page).read_text(encoding="utf-8"))
        keys = keys_of(key)
        missing = [k for k in keys if k not in numbers]
        found = quoted_numbers(text, quoted)
        if missing:
            problems.append(f"{page}: {quoted!r}: no {', '.join(missing)} in {NUMBERS.name}")
            continue
        regenerated = quoted.format(*(numbers[k]["text"] for k in keys))
        if found is None:
            problems.append(f"{page}: {quoted!r} not on the page (regenerated: {regenerated!r})")
        elif not all(agrees(f, numbers[k]) for f, k in zip(found, keys)):
            problems.append(f"{page}: {quoted.format(*found)!r} but regenerated {regenerated!r} ("
                            + "; ".join(f"{k}: {numbers[k]['command']}" for f, k in zip(found, keys)
                                        if not agrees(f, numbers[k])) + ")")
    return problems


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--only", nargs="+", choices=list(STEPS), help="run these steps only")
    parser.add_argument("--compare", action="store_true", help="compare the committed numbers with the pages only")
    args = parser.parse_args(argv)
    numbers = json.loads(NUMBERS.read_text()) if NUMBERS.exists() else {}
    if not args.compare:
        if not args.only:
            numbers = {}  # every step: no number kept from an earlier run
        steps = Steps(numbers)
        chosen = args.only or list(STEPS)
        total = 0.0
        for k, name in enumerate(chosen, 1):
            print(f"[{k}/{len(chosen)}] {name}: {STEPS[name].__doc__.splitlines()[0]}", flush=True)
            start, wall = cpu(), time.monotonic()
            STEPS[name](steps)
            used = cpu() - start
            total += used
            print(f"[{k}/{len(chosen)}] {name}: {used:.1f} s CPU ({time.monotonic() - wall:.0f} s wall)", flush=True)
            FIGURES.mkdir(parents=True, exist_ok=True)
            NUMBERS.write_text(json.dumps(dict(sorted(numbers.items())), indent=1, ensure_ascii=False) + "\n",
                               encoding="utf-8")
        if not args.only:
            steps.put("figures.cpu_min", total / 60, ".0f", "make figures (every step)", tolerance=CPU_TOLERANCE)
            NUMBERS.write_text(json.dumps(dict(sorted(numbers.items())), indent=1, ensure_ascii=False) + "\n",
                               encoding="utf-8")
        print(f"figures: {total:.1f} s CPU in all; wrote {NUMBERS.relative_to(ROOT)} ({len(numbers)} numbers) and "
              f"{len(list(FIGURES.glob('*.png')))} figures in {FIGURES.relative_to(ROOT)}")
    problems = mismatches(numbers)
    for problem in problems:
        print(f"mismatch: {problem}")
    print(f"figures: {len(QUOTES) - len(problems)} of {len(QUOTES)} quoted numbers agree")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
