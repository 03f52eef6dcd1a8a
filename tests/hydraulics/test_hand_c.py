"""The hand-written C law (bench/hand/hand_arc.c) agrees with the Python reference of ARC_SPEC.md.

The C file is compiled with the project's strict warning set, loaded with ctypes, and evaluated on
random in-bounds operating points and on the pinned safety cases (non-finite inputs, x1 outside the
stroke, pressures outside [Pr, Ps], theta_hat outside its bounds, valve saturation, overflow).

Tolerance: |c - r| <= RTOL * max(|c|, |r|) + ATOL_UNIT * scale, with RTOL = 1e-12.  `scale` is the
size of the operands the quantity is summed from at that point (e.g. |x3| + Ac*|x4| + operands of
alpha2 for z3 = PL - alpha2; see operand_scales).  Two correct orders of evaluation differ by a few
ulp of those operands, which is all that is left of a result when its operands nearly cancel, so the
floor ATOL_UNIT = 1e-14 (about 45 ulp of the operands) only matters under cancellation.  The two
implementations were seen to differ by at most about 10 ulp of the operands.
"""

from __future__ import annotations

import ctypes
import math
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest
from reference.arc_reference import paper_model, reference_step
from support import (
    CONFIGS,
    OUT_KEYS,
    THETA_KEYS,
    _opt,
    edge_points,
    mismatches,
    random_points,
    theorem_model,
    theta_bounds,
)

ROOT = Path(__file__).resolve().parents[2]
HAND_DIR = ROOT / "bench" / "hand"
CFLAGS = [
    "-std=c99",
    "-pedantic",
    "-Wall",
    "-Wextra",
    "-Wshadow",
    "-Wdouble-promotion",
    "-Wfloat-conversion",
    "-Wmissing-prototypes",
    "-Wstrict-prototypes",
    "-Werror",
    "-O2",
]
N_POINTS = 2000

# Exposes the struct sizes so the ctypes mirror below can be checked against the compiler's layout.
SIZES_C = """#include <stddef.h>
#include "hand_arc.h"
size_t hand_arc_model_size(void);
size_t hand_arc_params_size(void);
size_t hand_arc_model_size(void) { return sizeof(hand_arc_model); }
size_t hand_arc_params_size(void) { return sizeof(hand_arc_params); }
"""

D6 = ctypes.c_double * 6


# the doubles of hand_arc_model taken as they are from the model's plant and controller sections
PLANT_FIELDS = ("A1", "A2", "Vh1", "Vh2", "kq1", "kq2", "beta_e", "Ps", "Pr", "m", "b", "Fc", "Ctm", "Cem1", "Cem2")
CONTROLLER_FIELDS = ("Ts", "kp", "k2", "k3", "w2", "w3")


class HandArcModel(ctypes.Structure):
    """Mirror of `hand_arc_model` in hand_arc.h."""

    _fields_ = [
        (n, ctypes.c_double)
        for n in (*PLANT_FIELDS, "stroke_min", "stroke_max", "Sc3", "Sc4", *CONTROLLER_FIELDS)
    ] + [
        ("theorem", ctypes.c_int),
        ("eps2", ctypes.c_double),
        ("eps3", ctypes.c_double),
        ("delta_d", ctypes.c_double),
        ("c_theta3", D6),
        ("v_c", ctypes.c_double),
        ("dp_min", ctypes.c_double),
        ("xv_max", ctypes.c_double),
        ("pressure_margin", ctypes.c_double),
        ("freeze_on_saturation", ctypes.c_int),
        ("theta_init", D6),
        ("theta_min", D6),
        ("theta_max", D6),
        ("gamma", D6),
    ]


def nominal_theta(model: dict[str, Any]) -> list[float]:
    """theta1..theta6 of the plant (Section 1 of ARC_SPEC.md, eq. 6); theta2 = dn = 0 nominally."""
    p, s = model["plant"], model["scaling"]
    vh = (p["Vh1"] * p["A2"] + p["Vh2"] * p["A1"]) / (p["A1"] + p["A2"])
    be = p["beta_e"]
    return [
        s["Sc3"] * p["A1"] / p["m"],
        0.0,
        be * s["Sc4"] * p["kq1"] / (vh * math.sqrt(s["Sc3"])),
        p["Ctm"] * be / vh,
        p["Cem1"] * be / vh,
        p["Cem2"] * be / vh,
    ]


def to_c_model(model: dict[str, Any]) -> HandArcModel:
    """Fill the C model struct from the nested SI dict, applying the documented defaults."""
    p, s, c = model["plant"], model["scaling"], model["controller"]
    m = HandArcModel()
    for k in PLANT_FIELDS:
        setattr(m, k, float(p[k]))
    m.stroke_min, m.stroke_max = (float(v) for v in p["stroke"])
    m.Sc3, m.Sc4 = float(s["Sc3"]), float(s["Sc4"])
    for k in CONTROLLER_FIELDS:
        setattr(m, k, float(c[k]))
    m.theorem = {"constant": 0, "theorem": 1}[c["gain_form"]]
    m.eps2 = _opt(c, "eps2", 0.0)  # absent -> 0 -> no robust term
    m.eps3 = _opt(c, "eps3", 0.0)
    m.delta_d = _opt(c, "delta_d", 0.0)
    m.c_theta3 = D6(*(c.get("c_theta3") or [1.0] * 6))
    m.v_c = _opt(c, "v_c", 0.01)
    m.dp_min = _opt(c, "dp_min", 0.01 * (p["Ps"] - p["Pr"]))
    m.xv_max = _opt(c, "xv_max", 10.0)
    m.pressure_margin = _opt(c, "pressure_margin", 0.05 * (p["Ps"] - p["Pr"]))
    m.freeze_on_saturation = int(bool(c.get("freeze_adaptation_on_saturation", False)))
    th = [c["theta"][k] for k in THETA_KEYS]
    m.theta_init = D6(*(_opt(t, "init", n) for t, n in zip(th, nominal_theta(model))))
    m.theta_min = D6(*(float(t["min"]) for t in th))
    m.theta_max = D6(*(float(t["max"]) for t in th))
    m.gamma = D6(*(_opt(t, "gamma", 0.0) for t in th))
    return m


class HandArc:
    """One configured instance of the C law."""

    def __init__(self, lib: ctypes.CDLL, model: dict[str, Any]) -> None:
        self._lib = lib
        self._model = to_c_model(model)
        self._params = ctypes.create_string_buffer(lib.hand_arc_params_size())
        lib.hand_arc_setup(self._params, ctypes.byref(self._model))

    def step(self, ref: list[float], y: list[float], theta_hat: list[float]) -> dict[str, Any]:
        r, yy, th, out = (
            (ctypes.c_double * 4)(*ref),
            (ctypes.c_double * 4)(*y),
            D6(*theta_hat),
            (ctypes.c_double * 7)(),
        )
        status = self._lib.hand_arc_step(self._params, r, yy, th, out)
        res: dict[str, Any] = dict(zip(OUT_KEYS, out))
        res["theta_next"] = list(th)
        res["status"] = status
        return res


@pytest.fixture(scope="module")
def lib(tmp_path_factory: pytest.TempPathFactory) -> ctypes.CDLL:
    """hand_arc.c built as a shared library with the strict flags."""
    cc = shutil.which("cc")
    if cc is None:
        pytest.skip("no C compiler (cc) on PATH")
    d = tmp_path_factory.mktemp("hand_arc")
    (d / "sizes.c").write_text(SIZES_C)
    so = d / "libhand_arc.so"
    cmd = [
        cc,
        *CFLAGS,
        "-fPIC",
        "-shared",
        "-I",
        str(HAND_DIR),
        str(HAND_DIR / "hand_arc.c"),
        str(d / "sizes.c"),
        "-o",
        str(so),
        "-lm",
    ]
    res = subprocess.run(cmd, capture_output=True, text=True, check=False)
    assert res.returncode == 0, res.stderr
    so_lib = ctypes.CDLL(str(so))
    so_lib.hand_arc_model_size.restype = ctypes.c_size_t
    so_lib.hand_arc_params_size.restype = ctypes.c_size_t
    so_lib.hand_arc_setup.restype = None
    so_lib.hand_arc_setup.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
    so_lib.hand_arc_step.restype = ctypes.c_int
    so_lib.hand_arc_step.argtypes = [ctypes.c_void_p] + [ctypes.POINTER(ctypes.c_double)] * 4
    return so_lib


def check_points(lib: ctypes.CDLL, model: dict[str, Any], pts: list[tuple[list[float], ...]]) -> None:
    law = HandArc(lib, model)
    failures = []
    for ref, y, th in pts:
        c = law.step(ref, y, th)
        r = reference_step(model, ref, y, th)
        bad = mismatches(model, c, r, ref, y, th)
        if bad:
            failures.append(f"ref={ref} y={y} theta_hat={th}: " + "; ".join(bad))
    assert not failures, f"{len(failures)} of {len(pts)} points differ, e.g.\n" + "\n".join(failures[:5])


# --- tests ----------------------------------------------------------------------------------------


def test_ctypes_struct_matches_c_layout(lib: ctypes.CDLL) -> None:
    assert lib.hand_arc_model_size() == ctypes.sizeof(HandArcModel)


@pytest.mark.parametrize("name", list(CONFIGS))
def test_c_matches_reference_on_random_points(lib: ctypes.CDLL, name: str) -> None:
    model = CONFIGS[name]()
    check_points(lib, model, random_points(model, N_POINTS, seed=sum(map(ord, name))))


@pytest.mark.parametrize("name", list(CONFIGS))
def test_c_matches_reference_outside_stroke_pressure_and_theta_bounds(lib: ctypes.CDLL, name: str) -> None:
    """x1 beyond either stroke end (h1, h2 at the end, flag 2), pressures beyond [Pr, Ps] (the dp_min
    floor) and theta_hat beyond its bounds (clamped, flag 8)."""
    model = CONFIGS[name]()
    pts = edge_points(model)
    check_points(lib, model, pts)
    law = HandArc(lib, model)
    ref, y, th = pts[0]
    assert law.step(ref, y, th)["status"] & 10 == 10


def test_status_bits_follow_the_pinned_rules(lib: ctypes.CDLL) -> None:
    model = paper_model()
    law = HandArc(lib, model)
    lo, hi = theta_bounds(model)
    mid = list((lo + hi) / 2)
    y = [0.0, 0.0, 3.0e6, 4.0e6]
    assert law.step([0.0, 0.0, 0.0, 0.0], y, mid)["status"] == 0
    sat = law.step([0.05, 0.0, 0.0, 0.0], y, mid)
    assert sat["status"] == 4 and abs(sat["xv_raw"]) > 10.0 and abs(sat["xv"]) == 10.0
    edge = law.step([0.2, 0.0, 0.0, 0.0], [0.2, 0.0, 3.0e6, 4.0e6], mid)
    assert edge["status"] & 2 == 0  # the stroke ends themselves are inside
    above = list(hi)
    assert law.step([0.0, 0.0, 0.0, 0.0], y, above)["status"] & 8 == 0  # bounds themselves are inside
    ps = model["plant"]["Ps"]
    for bad in ([0.0, 0.0, -1.0e6, 4.0e6], [0.0, 0.0, 3.0e6, 10.0 * ps]):  # implausible: bit 32, theta held
        held = law.step([0.01, 0.0, 0.0, 0.0], bad, mid)
        assert held["status"] & 32 and held["theta_next"] == mid and held["xv"] != 0.0
    assert law.step([0.01, 0.0, 0.0, 0.0], y, mid)["theta_next"] != mid  # in range it adapts


@pytest.mark.parametrize("name", list(CONFIGS))
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_nonfinite_input_zeroes_outputs_and_keeps_theta(lib: ctypes.CDLL, name: str, bad: float) -> None:
    model = CONFIGS[name]()
    law = HandArc(lib, model)
    lo, hi = theta_bounds(model)
    init = list(to_c_model(model).theta_init)
    ref, y, th = random_points(model, 1, seed=3)[0]
    th[0] = hi[0] + 1.0  # an out-of-bounds finite entry is clamped, not reset
    for i in range(14):
        args = [list(ref), list(y), list(th)]
        args[i // 4 if i < 8 else 2][i % 4 if i < 8 else i - 8] = bad
        c = law.step(*args)
        r = reference_step(model, *args)
        assert c["status"] == 1 and r["status"] == 1
        assert all(c[k] == 0.0 for k in OUT_KEYS)
        assert all(float(r[k]) == 0.0 for k in OUT_KEYS)
        expect = [
            init[j] if not math.isfinite(t) else min(max(t, lo[j]), hi[j]) for j, t in enumerate(args[2])
        ]
        assert c["theta_next"] == expect
        assert [float(v) for v in r["theta_next"]] == expect


@pytest.mark.parametrize("name", list(CONFIGS))
def test_overflow_is_a_numeric_fault_with_zero_outputs(lib: ctypes.CDLL, name: str) -> None:
    """Finite but absurd inputs overflow inside the law: flag 16 (with 2 and 8 kept), zeros out,
    theta_hat kept (clamped)."""
    model = CONFIGS[name]()
    law = HandArc(lib, model)
    lo, hi = theta_bounds(model)
    ref, _, th = random_points(model, 1, seed=5)[0]
    th[1] = hi[1] + 1.0
    for y in ([0.0, 1e308, 1e6, 1e6], [1e308, 0.0, 1e6, 1e6], [-0.5, -1e308, 1e6, 1e6]):
        c = law.step(ref, y, th)
        r = reference_step(model, ref, y, th)
        smin, smax = model["plant"]["stroke"]
        stroke = 2 if not smin <= y[0] <= smax else 0
        assert c["status"] == 16 | 8 | stroke == r["status"]
        assert all(c[k] == 0.0 for k in OUT_KEYS)
        clamped = [min(max(t, lo[j]), hi[j]) for j, t in enumerate(th)]
        assert c["theta_next"] == clamped == [float(v) for v in r["theta_next"]]


def test_step_is_reentrant_and_deterministic(lib: ctypes.CDLL) -> None:
    """Two configurations interleaved give the same answers as each run alone."""
    a, b = HandArc(lib, paper_model()), HandArc(lib, theorem_model())
    pa = random_points(paper_model(), 20, seed=11)
    pb = random_points(theorem_model(), 20, seed=12)
    alone = [a.step(*pt) for pt in pa], [b.step(*pt) for pt in pb]
    mixed = [(a.step(*x), b.step(*z)) for x, z in zip(pa, pb)]
    assert [m[0] for m in mixed] == alone[0]
    assert [m[1] for m in mixed] == alone[1]
