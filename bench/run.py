"""`make bench`: build time, op counts and step timings of arcgen's output, against CasADi's generated C
of the same law (bench/casadi_arc.py) and the hand-written C (bench/hand).

All C implementations are compiled with the same compiler and flags, each as its own translation unit,
linked into one harness (bench/harness.c) and timed in the same process (thread CPU time), interleaved,
the fastest of many short rounds, over a fixed array of random operating points.  Everything built goes to bench/.build/.
The valve step (`controller.valve_step`, first- and second-order valve) against the paper's law: the three
generated steps linked into one harness of their own (bench/valve_harness.c), timed the same way, each law's
state carried from step to step.
Prints a table; asserts nothing.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import casadi_arc
import numpy as np

from arcgen.codegen import toolchain
from arcgen.hydraulics.pipeline import build
from arcgen.hydraulics.model import ModelSpec, load_model
from arcgen.runtime import load

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "bench"
BUILD = BENCH / ".build"
MODELS = [ROOT / "examples" / "swing_arm.yaml", *sorted((BENCH / "models").glob("*.yaml"))]

N_POINTS = 4096  # a power of two (the harness cycles through them with a mask)
ROUNDS = 201  # short rounds, the fastest counts: robust on a shared machine
STEPS = 8192
PY_POINTS = 2000
PY_ROUNDS = 3
BATCH_ROWS = 10_000
BATCH_ROUNDS = 5
BASE_FLAGS = ["-std=c99"]
FLAG_SETS = {"-O2": ["-O2"], "-O3 -march=native": ["-O3", "-march=native"]}
IMPLS = ("generated", "generated_float", "casadi", "hand")

GEN_ADAPTOR = """\
#include "{name}.h"

int {symbol}(const void *ref, const void *y, const void *theta, void *out);

int {symbol}(const void *ref, const void *y, const void *theta, void *out)
{{
    const {name}_real *t = theta;
    {name}_real *o = out;
    {name}_state s;
    {name}_diag d;
    int i, status;
    for (i = 0; i < 6; ++i)
        s.theta_hat[i] = t[i];
    status = {name}_step(&s, ref, y, &o[0], &d);
    o[1] = d.xv_raw;
    o[2] = d.e1;
    o[3] = d.z2;
    o[4] = d.z3;
    o[5] = d.alpha2;
    o[6] = d.alpha3;
    for (i = 0; i < 6; ++i)
        o[7 + i] = s.theta_hat[i];
    return status;
}}
"""

CASADI_ADAPTOR = """\
#include "{fn}.h"

int bench_casadi(const void *ref, const void *y, const void *theta, void *out);

int bench_casadi(const void *ref, const void *y, const void *theta, void *out)
{{
    casadi_real *o = out, status, w[{fn}_SZ_W + 1];
    casadi_int iw[{fn}_SZ_IW + 1];
    const casadi_real *arg[3];
    casadi_real *res[9];
    int i;
    arg[0] = ref;
    arg[1] = y;
    arg[2] = theta;
    for (i = 0; i < 8; ++i)
        res[i] = o + i;
    res[8] = &status;
    {fn}(arg, res, iw, w, 0);
    return (int)status;
}}
"""

HAND_ADAPTOR = """\
#include "hand_arc.h"

void bench_hand_init(void);
int bench_hand(const void *ref, const void *y, const void *theta, void *out);

static const hand_arc_model model = {{
{fields}
}};
static hand_arc_params params;

void bench_hand_init(void)
{{
    hand_arc_setup(&params, &model);
}}

int bench_hand(const void *ref, const void *y, const void *theta, void *out)
{{
    const double *t = theta;
    double *o = out, th[6];
    int i, status;
    for (i = 0; i < 6; ++i)
        th[i] = t[i];
    status = hand_arc_step(&params, ref, y, th, o);
    for (i = 0; i < 6; ++i)
        o[7 + i] = th[i];
    return status;
}}
"""


def hand_model_fields(spec: ModelSpec) -> str:
    """The initializer of `hand_arc_model` (bench/hand/hand_arc.h) for a model, in field order."""
    p, s, c = spec.plant, spec.scaling, spec.controller

    def arr(values: tuple[float, ...] | list[float]) -> str:
        return "{" + ", ".join(repr(float(v)) for v in values) + "}"

    values = [
        p.A1, p.A2, p.Vh1, p.Vh2, p.kq1, p.kq2, p.beta_e, p.Ps, p.Pr, p.m, p.b, p.Fc, p.Ctm, p.Cem1, p.Cem2,
        p.stroke[0], p.stroke[1], s.Sc3, s.Sc4, c.Ts, c.kp, c.k2, c.k3, c.w2, c.w3,
    ]
    fields = [repr(float(v)) for v in values]
    fields.append("1" if c.gain_form == "theorem" else "0")
    fields += [repr(float(c.eps2 or 0.0)), repr(float(c.eps3 or 0.0)), repr(float(c.delta_d)), arr(c.c_theta3),
               repr(float(c.v_c)), repr(float(c.dp_min)), repr(float(c.xv_max)), repr(float(c.pressure_margin)),
               "1" if c.freeze_adaptation_on_saturation else "0"]
    fields += [arr([getattr(t, key) for t in c.theta]) for key in ("init", "min", "max", "gamma")]
    return ",\n".join(f"    {f}" for f in fields)


def operating_points(spec: ModelSpec, n: int, seed: int) -> np.ndarray:
    """n rows of (ref[4], y[4], theta_hat[6]): x1 in the stroke, |x2| <= 0.5 m/s, pressures in
    [Pr, Ps], the reference within a few mm and cm/s of the state, theta_hat within its bounds."""
    rng = np.random.default_rng(seed)
    p = spec.plant
    lo = np.array([t.min for t in spec.controller.theta])
    hi = np.array([t.max for t in spec.controller.theta])
    x1 = rng.uniform(*p.stroke, n)
    x2 = rng.uniform(-0.5, 0.5, n)
    ref = np.column_stack([x1 + rng.normal(0.0, 0.005, n), x2 + rng.normal(0.0, 0.02, n),
                           rng.uniform(-3.0, 3.0, n), rng.uniform(-30.0, 30.0, n)])
    y = np.column_stack([x1, x2, rng.uniform(p.Pr, p.Ps, n), rng.uniform(p.Pr, p.Ps, n)])
    return np.column_stack([ref, y, rng.uniform(lo, hi, (n, 6))])


def compiler() -> list[str]:
    try:
        return toolchain.compiler()
    except toolchain.NoCompiler as exc:
        sys.exit(f"bench: {exc}")


def compile_object(cc: list[str], flags: list[str], source: Path, obj: Path, extra: list[str]) -> float:
    """Compile one translation unit; returns the wall time of the compiler."""
    t0 = time.perf_counter()
    res = subprocess.run([*cc, *BASE_FLAGS, *flags, *extra, "-c", str(source), "-o", str(obj)],
                         capture_output=True, text=True, check=False)
    elapsed = time.perf_counter() - t0
    if res.returncode != 0:
        sys.exit(f"bench: compiling {source} failed:\n{res.stderr}")
    return elapsed


COLD_GENERATE = """\
import json, sys
from arcgen.hydraulics.pipeline import generate
from arcgen.hydraulics.model import load_model
ir, _, seconds = generate(load_model(sys.argv[1]), "double")
print(json.dumps({**seconds, "ops_before_cse": ir.ops_before_cse, "ops_after_cse": ir.ops_after_cse}))
"""


def cold_generate(path: Path) -> dict[str, float]:
    """`arcgen.hydraulics.pipeline.generate` of one model in a fresh interpreter, as `arcgen build` runs it: its stage
    times and op counts, independent of what was derived before in this process."""
    res = subprocess.run([sys.executable, "-c", COLD_GENERATE, str(path)], capture_output=True, text=True,
                         check=False)
    if res.returncode != 0:
        sys.exit(f"bench: generating {path} failed:\n{res.stderr}")
    return json.loads(res.stdout)


def best_of(fn: Callable[[], float], rounds: int) -> float:
    """Median of `rounds` calls of a timing function."""
    return statistics.median(fn() for _ in range(rounds))


class ModelBench:
    """Everything measured for one model file."""

    def __init__(self, path: Path, cc: list[str]) -> None:
        self.path = path
        self.spec = load_model(path)
        self.name = self.spec.name
        self.cc = cc
        self.dir = BUILD / self.name
        BUILD.mkdir(parents=True, exist_ok=True)
        (BUILD / ".gitignore").write_text("# build output of bench/run.py\n*\n")
        if self.dir.exists():
            shutil.rmtree(self.dir)
        self.dir.mkdir(parents=True)
        self.row: dict[str, object] = {}

    # -- builds -----------------------------------------------------------------------------------
    def build_all(self) -> None:
        cold = cold_generate(self.path)
        for stage in ("derive", "cse", "render"):
            self.row[f"{stage} s"] = cold[stage]
        self.row["ops before CSE"] = cold["ops_before_cse"]
        self.row["ops after CSE"] = cold["ops_after_cse"]
        self.gen_double = build(self.spec, self.dir / "double", "double").path
        self.gen_float = build(self.spec, self.dir / "float", "float").path
        t0 = time.perf_counter()
        self.casadi_c, f = casadi_arc.generate_c(self.spec, self.dir / "casadi")
        self.row["casadi SX+codegen s"] = time.perf_counter() - t0
        self.casadi_fn = f.name()
        self.row["casadi instructions"] = f.n_instructions()
        adaptors = self.dir / "adaptors"
        adaptors.mkdir()
        (adaptors / "gen_double.c").write_text(GEN_ADAPTOR.format(name=self.name, symbol="bench_gen_double"))
        (adaptors / "gen_float.c").write_text(GEN_ADAPTOR.format(name=self.name, symbol="bench_gen_float"))
        (adaptors / "casadi.c").write_text(CASADI_ADAPTOR.format(fn=self.casadi_fn))
        (adaptors / "hand.c").write_text(HAND_ADAPTOR.format(fields=hand_model_fields(self.spec)))
        self.adaptors = adaptors
        points = operating_points(self.spec, N_POINTS, seed=sum(map(ord, self.name)))
        self.points_file = self.dir / "points.bin"
        points.astype("<f8").tofile(self.points_file)
        self.points = points

    def harness(self, label: str, flags: list[str]) -> Path:
        """Compile every translation unit with `flags` and link the harness."""
        out = self.dir / label.replace(" ", "").replace("-", "_").strip("_")
        out.mkdir()
        n = self.name
        rename = [f"-D{n}_step={n}_float_step", f"-D{n}_init={n}_float_init"]
        hand = BENCH / "hand"
        units = [
            ("gen_double_step", self.gen_double / f"{n}.c", []),
            ("gen_double", self.adaptors / "gen_double.c", ["-I", str(self.gen_double)]),
            ("gen_float_step", self.gen_float / f"{n}.c", rename),
            ("gen_float", self.adaptors / "gen_float.c", ["-I", str(self.gen_float), *rename]),
            ("casadi_step", self.casadi_c, []),
            ("casadi", self.adaptors / "casadi.c", ["-I", str(self.casadi_c.parent)]),
            ("hand_step", hand / "hand_arc.c", []),
            ("hand", self.adaptors / "hand.c", ["-I", str(hand)]),
            ("harness", BENCH / "harness.c", []),
        ]
        objects = []
        for unit, source, extra in units:
            obj = out / f"{unit}.o"
            elapsed = compile_object(self.cc, flags, source, obj, extra)
            if unit == "gen_double_step" and label == "-O2":
                self.row["compile s"] = elapsed
            objects.append(str(obj))
        exe = out / "harness"
        res = subprocess.run([*self.cc, *flags, *objects, "-o", str(exe), "-lm"],
                             capture_output=True, text=True, check=False)
        if res.returncode != 0:
            sys.exit(f"bench: linking the harness failed:\n{res.stderr}")
        return exe

    # -- measurements -----------------------------------------------------------------------------
    def time_c(self) -> None:
        for label, flags in FLAG_SETS.items():
            exe = self.harness(label, flags)
            res = subprocess.run([str(exe), str(self.points_file), str(ROUNDS), str(STEPS)],
                                 capture_output=True, text=True, check=False)
            if res.returncode != 0:
                sys.exit(f"bench: the harness failed:\n{res.stderr}")
            for line in res.stdout.splitlines():
                kind, impl, *values = line.split()
                if kind == "time":
                    median, lo, _ = map(float, values)
                    self.row[f"{impl} ns {label}"] = lo
                    self.row[f"{impl} spread {label}"] = (median - lo) / lo
                elif kind == "check" and label == "-O2":
                    self.row[f"{impl} max|dxv| V"] = float(values[0])
                    self.row[f"{impl} status diffs"] = int(values[1])
            gen, cas, hand = (self.row[f"{i} ns {label}"] for i in ("generated", "casadi", "hand"))
            self.row[f"generated/hand {label}"] = gen / hand
            self.row[f"generated/casadi {label}"] = gen / cas
            self.row[f"float/casadi {label}"] = self.row[f"generated_float ns {label}"] / cas
            self.row[f"hand/casadi {label}"] = hand / cas

    def time_python(self) -> None:
        module = load(self.gen_double, "python").module
        step, step_batch = module.step, module.step_batch
        rows = [(tuple(p[:4]), tuple(p[4:8]), tuple(p[8:])) for p in self.points[:PY_POINTS].tolist()]

        def scalar() -> float:
            t0 = time.perf_counter()
            for ref, y, th in rows:
                step(ref, y, th)
            return (time.perf_counter() - t0) / len(rows)

        self.row["python us/step"] = best_of(scalar, PY_ROUNDS) * 1e6
        reps = math.ceil(BATCH_ROWS / N_POINTS)
        batch = np.tile(self.points, (reps, 1))[:BATCH_ROWS]
        ref, y, th = batch[:, :4].copy(), batch[:, 4:8].copy(), batch[:, 8:].copy()

        def vectorised() -> float:
            t0 = time.perf_counter()
            step_batch(ref, y, th)
            return time.perf_counter() - t0

        self.row["step_batch steps/s"] = BATCH_ROWS / best_of(vectorised, BATCH_ROUNDS)


    def time_runtime(self) -> None:
        """`arcgen.load(...)`: µs per scalar `step` (validation and the result included) and rows/s of
        `step_batch`, for both backends, on the same points."""
        rows = [(tuple(p[:4]), tuple(p[4:8]), tuple(p[8:])) for p in self.points[:PY_POINTS].tolist()]
        reps = math.ceil(BATCH_ROWS / N_POINTS)
        batch = np.tile(self.points, (reps, 1))[:BATCH_ROWS]
        ref, y, th = batch[:, :4].copy(), batch[:, 4:8].copy(), batch[:, 8:].copy()
        for backend in ("python", "c"):
            function = load(self.gen_double, backend)

            def scalar() -> float:
                t0 = time.perf_counter()
                for r, m, t in rows:
                    function.step(r, m, t)
                return (time.perf_counter() - t0) / len(rows)

            def vectorised() -> float:
                t0 = time.perf_counter()
                function.step_batch(ref, y, th)
                return time.perf_counter() - t0

            self.row[f"load({backend}).step us/call"] = best_of(scalar, PY_ROUNDS) * 1e6
            self.row[f"load({backend}).step_batch rows/s"] = BATCH_ROWS / best_of(vectorised, BATCH_ROUNDS)


SECTIONS: list[tuple[str, list[str]]] = [
    ("build (arcgen.hydraulics.pipeline.generate in a fresh interpreter; cc -O2 -c of the generated step)",
     ["derive s", "cse s", "render s", "compile s", "ops before CSE", "ops after CSE",
      "casadi SX+codegen s", "casadi instructions"]),
    *(
        (f"C ns/step, {label} (fastest of {ROUNDS} x {STEPS} steps, {N_POINTS} points)",
         [*(f"{i} ns {label}" for i in IMPLS), f"generated/hand {label}", f"generated/casadi {label}",
          f"float/casadi {label}",
          f"hand/casadi {label}", *(f"{i} spread {label}" for i in IMPLS)])
        for label in FLAG_SETS
    ),
    ("Python (generated module, called directly)", ["python us/step", "step_batch steps/s"]),
    (f"arcgen.load(build, backend): scalar step (median of {PY_ROUNDS} x {PY_POINTS} calls), "
     f"step_batch of {BATCH_ROWS} rows",
     [*(f"load({b}).step us/call" for b in ("python", "c")),
      *(f"load({b}).step_batch rows/s" for b in ("python", "c"))]),
    ("agreement with the generated double step over all points (xv, status bits)",
     [*(f"{i} max|dxv| V" for i in IMPLS[1:]), *(f"{i} status diffs" for i in IMPLS[1:])]),
]


def fmt(value: object) -> str:
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if value == 0.0:
            return "0"
        if abs(value) >= 1e5 or abs(value) < 1e-3:
            return f"{value:.3g}"
        return f"{value:.4g}" if abs(value) < 10 else f"{value:.1f}"
    return str(value)


def print_table(benches: list[ModelBench]) -> None:
    names = [b.name for b in benches]
    width = max(len(k) for _, keys in SECTIONS for k in keys) + 2
    col = max(14, *(len(n) + 2 for n in names))
    print(f"{'':{width}}" + "".join(f"{n:>{col}}" for n in names))
    for title, keys in SECTIONS:
        print(f"-- {title}")
        for key in keys:
            print(f"{key:{width}}" + "".join(f"{fmt(b.row.get(key, '-')):>{col}}" for b in benches))


# The valve step (docs/valve_step.md) against the paper's law: the swing arm with `controller.valve_step`
# on, first order and second order, as tests/targets/test_mcu.py's `valve_step_model` writes them.
VALVE_DIR = BUILD / "valve_step"
VALVE_LAWS = {  # harness name: (step name, valve order or None for the paper's law)
    "paper": ("swing_arm", None),
    "valve_step": ("valve_arm", 1),
    "valve_step_order2": ("valve_arm2", 2),
}
VALVE_GAINS = {1: '{k4: "60 1/s"}', 2: '{k4: "60 1/s", k5: "150 1/s"}'}
VALVE_ORDER2 = '  valve: {order: 2, bandwidth: "25 Hz", damping: 0.8}'


def valve_step_model(name: str, order: int) -> Path:
    """The swing arm with the valve step of `order` under `name`, written to VALVE_DIR."""
    import re

    text = MODELS[0].read_text()
    text = (text.replace("\ncontroller:\n", f"\ncontroller:\n  valve_step: {VALVE_GAINS[order]}\n")
            .replace("name: swing_arm\n", f"name: {name}\n"))
    if order == 2:
        text = re.sub(r"^  valve: \{order: 1, .*$", VALVE_ORDER2, text, flags=re.M)
    model = VALVE_DIR / f"{name}.yaml"
    model.write_text(text)
    return model


def valve_points(spec: ModelSpec, n: int, seed: int) -> np.ndarray:
    """n rows of (ref[6], y[4]): x1 within ±0.15 m, x2 within ±0.2 m/s, the reference within a few mm
    and cm/s of the state, its higher derivatives bounded (±1 m/s², ±10 m/s³, ±100 m/s⁴, ±1000 m/s⁵);
    P2 in 3.8..6 MPa and P1 the load pressure of the reference's acceleration within 10 % (P1*A1 - P2*A2
    = m*ddx1d), both within 2..6 MPa: rows a loop near its reference sees, not mostly saturated ones."""
    rng = np.random.default_rng(seed)
    p = spec.plant
    x1 = rng.uniform(-0.15, 0.15, n)
    x2 = rng.uniform(-0.2, 0.2, n)
    ddx1d = rng.uniform(-1.0, 1.0, n)
    ref = np.column_stack([x1 + rng.normal(0.0, 0.005, n), x2 + rng.normal(0.0, 0.02, n), ddx1d,
                           *(rng.uniform(-a, a, n) for a in (10.0, 100.0, 1000.0))])
    p2 = rng.uniform(3.8e6, 6e6, n)
    p1 = np.clip((p2 * p.A2 + p.m * ddx1d * rng.normal(1.0, 0.1, n)) / p.A1, 2e6, 6e6)
    return np.column_stack([ref, x1, x2, p1, p2])


def print_valve_step(cc: list[str]) -> None:
    """ns per step of the generated double C step of the paper's law and of the valve step (first and
    second order), one harness (bench/valve_harness.c) linking the three step objects, each law's
    state carried from step to step; per flag set, and the ops after CSE of each build."""
    if VALVE_DIR.exists():
        shutil.rmtree(VALVE_DIR)
    VALVE_DIR.mkdir(parents=True)
    steps: dict[str, Path] = {}
    ops: dict[str, object] = {}
    for law, (name, order) in VALVE_LAWS.items():
        model = MODELS[0] if order is None else valve_step_model(name, order)
        steps[law] = build(load_model(model), VALVE_DIR / "build", "double").path
        ops[law] = json.loads((steps[law] / "manifest.json").read_text())["ops_after_cse"]
    points_file = VALVE_DIR / "points.bin"
    valve_points(load_model(MODELS[0]), N_POINTS, seed=sum(map(ord, "valve_step"))).astype("<f8").tofile(points_file)
    include = [arg for path in steps.values() for arg in ("-I", str(path))]
    ns: dict[str, dict[str, float]] = {}
    spread: dict[str, dict[str, float]] = {}
    status: dict[str, list[float]] = {}
    for label, flags in FLAG_SETS.items():
        out = VALVE_DIR / label.replace(" ", "").replace("-", "_").strip("_")
        out.mkdir()
        objects = []
        units = [*((path / f"{VALVE_LAWS[law][0]}.c", []) for law, path in steps.items()),
                 (BENCH / "valve_harness.c", include)]
        for source, extra in units:
            obj = out / f"{source.stem}.o"
            compile_object(cc, flags, source, obj, extra)
            objects.append(str(obj))
        exe = out / "valve_harness"
        res = subprocess.run([*cc, *flags, *objects, "-o", str(exe), "-lm"], capture_output=True, text=True,
                             check=False)
        if res.returncode != 0:
            sys.exit(f"bench: linking the valve-step harness failed:\n{res.stderr}")
        res = subprocess.run([str(exe), str(points_file), str(ROUNDS), str(STEPS)], capture_output=True,
                             text=True, check=False)
        if res.returncode != 0:
            sys.exit(f"bench: the valve-step harness failed:\n{res.stderr}")
        ns[label], spread[label] = {}, {}
        for line in res.stdout.splitlines():
            kind, law, *values = line.split()
            if kind == "time":
                median, lo, _ = map(float, values)
                ns[label][law], spread[label][law] = lo, (median - lo) / lo
            elif kind == "check" and label == "-O2":
                status[law] = [float(v) for v in values]
    laws = list(VALVE_LAWS)
    heads = ["paper", "valve o1", "valve o2", "o1/paper", "o2/paper"]
    col, width = 11, 32
    print(f"-- valve step against the paper's law: generated double C ns/step, fastest of {ROUNDS} x {STEPS} steps, "
          f"{N_POINTS} points, each law's state carried from step to step (o1, o2: valve_step with a first-order "
          "and a second-order valve)")
    print(f"{'':{width}}" + "".join(f"{h:>{col}}" for h in heads))
    for label in FLAG_SETS:
        row = [ns[label][law] for law in laws] + [ns[label][law] / ns[label]["paper"] for law in laws[1:]]
        print(f"{'ns/step ' + label:{width}}" + "".join(f"{fmt(v):>{col}}" for v in row))
        print(f"{'spread ' + label:{width}}" + "".join(f"{fmt(spread[label][law]):>{col}}" for law in laws))
    row = [ops[law] for law in laws] + [ops[law] / ops["paper"] for law in laws[1:]]
    print(f"{'ops after CSE':{width}}" + "".join(f"{fmt(v):>{col}}" for v in row))
    for i, what in enumerate(("xv saturated", "theta clamped", "pressure range", "fault")):
        print(f"{'share of steps: ' + what:{width}}"
              + "".join(f"{fmt(status.get(law, ['-'] * 4)[i]):>{col}}" for law in laws))


def main() -> None:
    cc = compiler()
    version = subprocess.run([*cc, "--version"], capture_output=True, text=True, check=False).stdout
    print(f"compiler: {' '.join(cc)} ({version.splitlines()[0] if version else '?'}); base flags "
          f"{' '.join(BASE_FLAGS)}; models: {', '.join(str(m.relative_to(ROOT)) for m in MODELS)}")
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs; C times are thread CPU time, the "
          "fastest round; spread = (median - fastest)/fastest of the rounds: a large spread means other work "
          "shared the machine, rerun for stable numbers")
    benches = []
    for path in MODELS:
        bench = ModelBench(path, cc)
        bench.build_all()
        bench.time_c()
        bench.time_python()
        bench.time_runtime()
        benches.append(bench)
    print_table(benches)
    print_valve_step(cc)
    print_loops()
    print_commands()


def cpu_seconds() -> float:
    """User + sys CPU seconds of this process and its finished children."""
    import resource

    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def print_loops() -> None:
    """Run-steps (runs × samples) per CPU second of one process (one core) of the numpy loop and of the
    compiled loop: the 9 runs of the paper experiments (ARC, DRC, PID) and a sweep-like batch (draws
    of mass, valve and flow gain on the fast move, ARC), the same runs for both loops."""
    import dataclasses

    from arcgen.sim import compiled
    from arcgen.sim.closed_loop import Run, simulate
    from arcgen.sim.controllers import AdaptiveController, drc_variant, generated_step
    from arcgen.sim.experiments import fast_move, paper_experiments
    from arcgen.sim.pid import PIVF, PIVFGains
    from arcgen.hydraulics.plant import PlantConfig
    from arcgen.sim.rig import true_rig
    from arcgen.sim.sensors import SensorConfig
    from arcgen.sweep.draws import draws, parse_varies

    spec = load_model(MODELS[0])
    dt = spec.controller.Ts
    arc = generated_step(spec, BUILD / "loop", "c")
    drc = generated_step(drc_variant(spec), BUILD / "loop", "c")
    gains = PIVFGains(SGP=139.3, SGI=2402.3, SGV=4.71, SGVF=31.5, SGAF=0.29)
    rig = PlantConfig.realistic(spec, spec.plant.m)
    sensors = SensorConfig.rig()
    paper = [Run(e.name, c, e.trajectory, dataclasses.replace(rig, mass=e.mass), e.seed)
             for e in paper_experiments(spec, 1) for c in ("ARC", "DRC", "PID")]
    varies = parse_varies(["m=uniform(1500,5000)", "valve_hz=uniform(8,25)", "kq_scale=uniform(0.95,1.05)"])
    sweep = [Run("fast", "ARC", fast_move(spec), true_rig(rig, spec.plant, d.as_dict(), spec.plant.m), d.noise_seed)
             for d in draws(1, 64, varies)]
    cases = {"paper, 9 runs": (paper, lambda: {"ARC": AdaptiveController(arc), "DRC": AdaptiveController(drc),
                                                "PID": PIVF([gains] * 3, dt)}),
             "fast move, 64 drawn rigs": (sweep, lambda: {"ARC": AdaptiveController(arc)})}
    print("-- closed loop: run-steps (runs × samples) per CPU second of one process (one core); the compiled "
          "loop's library compiled before timing")
    for title, (runs, make) in cases.items():
        steps = sum(round(r.trajectory.duration / dt) + 1 for r in runs)
        plans = compiled.plans_of(make())
        compiled.run_compiled(spec, runs, plans, sensors, dt)  # compile, and warm the plant's derivation
        rates = {}
        for loop in ("numpy", "compiled"):
            start = cpu_seconds()
            if loop == "numpy":
                simulate(runs, make(), spec.plant, sensors, dt)
            else:
                compiled.run_compiled(spec, runs, plans, sensors, dt)
            seconds = cpu_seconds() - start
            rates[loop] = steps / seconds
            print(f"{title:<28} {loop:<9} {steps:>9} run-steps {seconds:8.2f} CPU s {rates[loop]:10.3g} run-steps/s")
        print(f"{title:<28} compiled / numpy {rates['compiled'] / rates['numpy']:.1f}x")


# The commands whose cost a user waits for, in CPU seconds of the whole process (user + sys, children
# included: the number that does not move with the machine's load the way wall time does).
SWEEP_ARGS = ["sweep", "examples/swing_arm.yaml", "--experiment", "paper", "--draws", "256", "--vary",
              "m=uniform(1500,5000)", "--vary", "valve_hz=uniform(8,25)", "--vary", "kq_scale=uniform(0.95,1.05)",
              "--quiet", "--out", str(BUILD / "sweep")]
SIM_ARGS = ["sim", "examples/swing_arm.yaml", "--experiment", "paper", "--backend", "c", "--controllers",
            "ARC,DRC,PID", "--quiet", "--out", str(BUILD / "sim")]
# The sweep twice on a cache folder of its own (ARCGEN_CACHE_DIR: the compiled libraries, the derived
# laws and loop, the unit conversions): cold, the folder empty as for a user's first sweep; warm,
# the folder as the cold sweep left it. The other commands use the user's cache as they find it.
SWEEP_COLD = "arcgen sweep, 256 draws (2304 runs), cold"
SWEEP_WARM = "arcgen sweep, 256 draws (2304 runs), warm"
COMMANDS = [
    ("arcgen --version", ["--version"]),
    ("arcgen sim, paper, ARC,DRC,PID (9 runs)", SIM_ARGS),
    ("arcgen sim, the same, --loop numpy", [*SIM_ARGS, "--loop", "numpy"]),
    (SWEEP_COLD, SWEEP_ARGS),
    (SWEEP_WARM, SWEEP_ARGS),
    ("arcgen build (with the loop check)", ["build", "examples/swing_arm.yaml", "--out", str(BUILD / "cmd")]),
    ("arcgen design, 18 corners, 25°", ["design", "examples/swing_arm.yaml", "--out", str(BUILD / "designed.yaml"),
                                        "--phase-margin", "25", "--quiet"]),
    ("arcgen design, 18 corners, refused at 40°", ["design", "examples/swing_arm.yaml", "--out",
                                                   str(BUILD / "refused.yaml"), "--quiet"]),
]


def print_commands() -> None:
    """Each of COMMANDS once, its CPU seconds and wall seconds (the sweep cold and warm: SWEEP_COLD)."""
    import resource
    import tempfile

    arcgen = shutil.which("arcgen", path=str(Path(sys.executable).parent)) or "arcgen"
    print("-- commands (CPU s = user + sys of the process and its children; wall s for reference)")
    cpu = {}
    sweep_cache = tempfile.TemporaryDirectory(prefix="arcgen-bench-cache-")
    for title, args in COMMANDS:
        env = None
        if title in (SWEEP_COLD, SWEEP_WARM):
            env = {**os.environ, "ARCGEN_CACHE_DIR": str(Path(sweep_cache.name) / "cache")}
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.perf_counter()
        done = subprocess.run([arcgen, *args], cwd=ROOT, capture_output=True, text=True, check=False, env=env)
        wall = time.perf_counter() - start
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu[title] = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
        print(f"{title:<44} {cpu[title]:7.2f} CPU s {wall:8.2f} wall s   exit {done.returncode}")
    sweep_cache.cleanup()
    sim, sweep = cpu[COMMANDS[1][0]], cpu[SWEEP_WARM]
    print(f"the 256-draw sweep (warm) costs {sweep / sim:.1f}x the 9-run sim in CPU seconds (2304 runs against 9: "
          f"{2304 / 9:.0f}x the runs); cold {cpu[SWEEP_COLD]:.2f} CPU s, warm {sweep:.2f}")


if __name__ == "__main__":
    main()
