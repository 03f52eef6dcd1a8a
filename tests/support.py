"""What the comparisons against the hand-written reference share: model configurations, random
operating points and the tolerance rule.

Tolerance: |a - r| <= RTOL * max(|a|, |r|) + ATOL_UNIT * scale, with RTOL = 1e-12.  `scale` is the
size of the operands the quantity is summed from at that point (e.g. |x3| + Ac*|x4| + operands of
alpha2 for z3 = PL - alpha2; see operand_scales).  Two correct orders of evaluation differ by a few
ulp of those operands, which is all that is left of a result when its operands nearly cancel, so the
floor ATOL_UNIT = 1e-14 (about 45 ulp of the operands) only matters under cancellation.
"""

from __future__ import annotations

import copy
import ctypes
import math
import shutil
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from arcgen.codegen.backends.c.backend import render_c
from reference.arc_reference import paper_model

RTOL = 1e-12
ATOL_UNIT = 1e-14
OUT_KEYS = ("xv", "xv_raw", "e1", "z2", "z3", "alpha2", "alpha3")
THETA_KEYS = tuple(f"theta{i}" for i in range(1, 7))



CC = shutil.which("cc") or shutil.which("gcc")


def compile_toy_c(ir: Any, precision: str, folder: Path) -> tuple[ctypes.CDLL, str]:
    """Render a lowered toy step's C (step and batch shim) into folder, compile it with strict flags as a
    shared library and load it; returns the library and the step's C text. Skips without a C compiler."""
    if CC is None:
        pytest.skip("no C compiler: apt-get install gcc")
    for path, text in render_c(ir, precision).items():
        (folder / path).write_text(text)
    lib = folder / f"{ir.name}.so"
    subprocess.run([CC, "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-shared", "-fPIC", "-o", str(lib),
                    str(folder / f"{ir.name}.c"), str(folder / f"{ir.name}_batch.c"), "-lm"], check=True)
    return ctypes.CDLL(str(lib)), (folder / f"{ir.name}.c").read_text()


def _opt(table: dict[str, Any], key: str, default: float) -> float:
    """table[key] as a float, or the default when it is absent or None."""
    value = table.get(key)
    return default if value is None else float(value)


# --- configurations --------------------------------------------------------------------------------


def theorem_model() -> dict[str, Any]:
    """Theorem 1 gains, both epsilon terms, delta_d > 0, all six parameters adapted, adaptation
    frozen while the command saturates."""
    m = copy.deepcopy(paper_model())
    m["name"] = "theorem_all_adapted"
    c = m["controller"]
    c.update(
        gain_form="theorem",
        eps2=5.0,
        eps3=1.0e6,
        delta_d=0.3,
        w2=2.0,
        w3=0.5,
        c_theta3=[1.0, 0.5, 2.0, 1.5, 0.8, 1.2],
        freeze_adaptation_on_saturation=True,
    )
    th = c["theta"]
    for k, g in zip(THETA_KEYS, (0.02, 0.1, 0.005, 0.03, 0.04, 0.05)):
        th[k]["gamma"] = g
    for k in ("theta4", "theta5", "theta6"):
        th[k].update(min=0.0, max=0.5, init=0.1)
    return m


def friction_leak_model() -> dict[str, Any]:
    """Unequal volumes and flow gains, viscous + Coulomb friction, internal and external leakage."""
    m = copy.deepcopy(paper_model())
    m["name"] = "friction_leakage"
    p = m["plant"]
    p.update(
        Vh1=6.0e-4,
        Vh2=9.5e-4,
        kq2=1.2 * p["kq1"],
        b=1500.0,
        Fc=400.0,
        Ctm=2.0e-12,
        Cem1=1.0e-12,
        Cem2=1.5e-12,
        Pr=2.0e5,
    )
    c = m["controller"]
    c.update(gain_form="constant", eps3=1.0e6, v_c=0.02, dp_min=5.0e4, xv_max=8.0, pressure_margin=3.0e5)
    vh = (p["Vh1"] * p["A2"] + p["Vh2"] * p["A1"]) / (p["A1"] + p["A2"])
    th = c["theta"]
    th["theta3"]["gamma"] = 0.002
    for k, coef in (("theta4", p["Ctm"]), ("theta5", p["Cem1"]), ("theta6", p["Cem2"])):
        nom = coef * p["beta_e"] / vh
        th[k].update(init=nom, min=0.0, max=4.0 * nom)
    return m


def theorem_plain_model() -> dict[str, Any]:
    """Theorem 1 gains without epsilon terms (k2s1, k3s1 carry the whole robust part)."""
    m = copy.deepcopy(paper_model())
    m["name"] = "theorem_plain"
    m["controller"]["gain_form"] = "theorem"
    return m


CONFIGS = {f.__name__: f for f in (paper_model, theorem_model, friction_leak_model, theorem_plain_model)}


def theta_bounds(model: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    th = model["controller"]["theta"]
    return np.array([th[k]["min"] for k in THETA_KEYS]), np.array([th[k]["max"] for k in THETA_KEYS])


def random_points(model: dict[str, Any], n: int, seed: int) -> list[tuple[list[float], ...]]:
    """Physically sensible operating points: x1 in the stroke, |x2| <= 0.5 m/s, pressures in
    [Pr, Ps], the reference within a few mm / cm/s of the state, theta_hat within its bounds."""
    rng = np.random.default_rng(seed)
    p = model["plant"]
    smin, smax = p["stroke"]
    lo, hi = theta_bounds(model)
    pts = []
    for _ in range(n):
        x1 = rng.uniform(smin, smax)
        x2 = rng.uniform(-0.5, 0.5)
        y = [x1, x2, rng.uniform(p["Pr"], p["Ps"]), rng.uniform(p["Pr"], p["Ps"])]
        ref = [
            x1 + rng.normal(0.0, 0.005),
            x2 + rng.normal(0.0, 0.02),
            rng.uniform(-3.0, 3.0),
            rng.uniform(-30.0, 30.0),
        ]
        pts.append((ref, y, list(rng.uniform(lo, hi))))
    return pts


def edge_points(model: dict[str, Any]) -> list[tuple[list[float], ...]]:
    """x1 beyond either stroke end, pressures beyond [Pr, Ps] (by less than the pressure margin, and
    by far more: PRESSURE_RANGE), theta_hat beyond its bounds."""
    p = model["plant"]
    smin, smax = p["stroke"]
    lo, hi = theta_bounds(model)
    pts = []
    for i, (ref, y, th) in enumerate(random_points(model, 300, seed=7)):
        if i % 2 == 0:
            y[0] = smax + 0.05 if i % 4 == 0 else smin - 0.05
            ref[0] = y[0] - 0.003
        if i % 7 == 0:
            y[2:] = (p["Ps"] + 2.0e5, p["Pr"] - 2.0e5) if i % 14 == 0 else (p["Pr"] - 1.0e5, p["Ps"] + 1.0e5)
        if i % 11 == 0:
            far = 0.3 * (p["Ps"] - p["Pr"])
            y[2 + (i // 11) % 2] = p["Ps"] + far if (i // 22) % 2 == 0 else p["Pr"] - far
        if i % 3 != 2:
            k = i % 6
            th[k] = hi[k] + 0.5 * (hi[k] - lo[k]) if i % 5 < 2 else lo[k] - 0.5 * (hi[k] - lo[k])
        pts.append((ref, y, th))
    return pts


# --- comparison -----------------------------------------------------------------------------------


def operand_scales(
    model: dict[str, Any], ref: list[float], y: list[float], theta_hat: list[float], r: dict[str, Any]
) -> dict[str, float]:
    """Size of the operands each output is summed from, at this point (see the module docstring).

    Built from the inputs and the reference's internals: e.g. z3 = PL - alpha2 gets
    |x3| + Ac*|x4| + (operands of alpha2), and alpha3 = alpha3a - K*z3 gets
    (operands of alpha3a) + |K|*(operands of z3).  Zero on the fault paths, whose outputs must match
    exactly.
    """
    names = [*OUT_KEYS, *(f"theta_next{i}" for i in range(6))]
    if r["status"] & 17:
        return dict.fromkeys(names, 0.0)
    p, sc, c = model["plant"], model["scaling"], model["controller"]
    lo, hi = theta_bounds(model)
    th = np.clip(theta_hat, lo, hi)
    gamma = [_opt(c["theta"][k], "gamma", 0.0) for k in THETA_KEYS]
    ac, kp, w23 = p["A2"] / p["A1"], c["kp"], c["w2"] / c["w3"]
    x1d, dx1d, ddx1d, dddx1d = ref
    x1, x2 = y[0], y[1]
    x3, x4 = y[2] / sc["Sc3"], y[3] / sc["Sc3"]
    bx2 = p["b"] / (sc["Sc3"] * p["A1"]) * x2
    ffc = p["Fc"] / (sc["Sc3"] * p["A1"]) * math.tanh(x2 / _opt(c, "v_c", 0.01))
    q, z2, z3, d2, phi3 = r["phi2"][0], r["z2"], r["z3"], r["dalpha2_dx2"], r["phi3"]

    s_e1 = abs(x1) + abs(x1d)
    s_z2 = abs(x2) + abs(dx1d) + kp * s_e1
    s_q = (abs(ddx1d) + kp * abs(x2 - dx1d) + abs(th[1])) / th[0]
    s_a2 = abs(bx2) + abs(ffc) + s_q + abs(bx2 + ffc + q - r["alpha2"])  # the last is |G*z2|
    s_load = abs(x3) + ac * abs(x4) + abs(bx2) + abs(ffc)
    s_z3 = abs(x3) + ac * abs(x4) + s_a2
    s_adot = (
        abs(r["dalpha2_dx1"] * x2)
        + abs(d2) * (th[0] * s_load + abs(th[1]))
        + sum(abs(d * v) for d, v in zip(r["dalpha2_dref"], (dx1d, ddx1d, dddx1d)))
    )
    flow = abs(r["alpha3a"] - phi3[2])  # (A1bar*h1 + A2bar*Ac*h2)*|x2|
    s_a3a = w23 * abs(z2) * th[0] + th[2] * flow + sum(abs(t * f) for t, f in zip(th[3:], phi3[3:])) + s_adot
    s_a3a /= th[2]
    gain3 = (r["alpha3a"] - r["alpha3"]) / z3 if z3 != 0.0 else 0.0  # alpha3 = alpha3a - gain3*z3
    s_a3 = s_a3a + abs(gain3) * s_z3
    s_xv = s_a3 * sc["Sc4"] / (r["h1"] * r["g3"] + ac * r["h2"] * r["g4"])
    s_phi3 = [w23 * abs(z2) + abs(d2) * s_load, abs(d2), s_a3a + flow, *(abs(f) for f in phi3[3:])]
    s_phi2z2 = [abs(q * z2), abs(z2), 0.0, 0.0, 0.0, 0.0]
    s_theta = [
        abs(th[i])
        + c["Ts"] * gamma[i] * (c["w2"] * s_phi2z2[i] + c["w3"] * (abs(phi3[i]) * s_z3 + abs(z3) * s_phi3[i]))
        for i in range(6)
    ]
    scales = {"xv": s_xv, "xv_raw": s_xv, "e1": s_e1, "z2": s_z2, "z3": s_z3, "alpha2": s_a2, "alpha3": s_a3}
    scales.update({f"theta_next{i}": v for i, v in enumerate(s_theta)})
    return scales


def close(a: float, b: float, scale: float) -> bool:
    return abs(a - b) <= RTOL * max(abs(a), abs(b)) + ATOL_UNIT * scale


def mismatches(
    model: dict[str, Any],
    c: dict[str, Any],
    r: dict[str, Any],
    ref: list[float],
    y: list[float],
    theta_hat: list[float],
) -> list[str]:
    """Human-readable list of disagreements between a result `c` and the reference `r`."""
    bad = []
    if c["status"] != r["status"]:
        bad.append(f"status got={c['status']} ref={r['status']}")
    scales = operand_scales(model, ref, y, theta_hat, r)
    for k in OUT_KEYS:
        if not close(c[k], float(r[k]), scales[k]):
            bad.append(f"{k} got={c[k]!r} ref={r[k]!r}")
    for i, (a, b) in enumerate(zip(c["theta_next"], r["theta_next"])):
        if not close(a, float(b), scales[f"theta_next{i}"]):
            bad.append(f"theta_next[{i}] got={a!r} ref={b!r}")
    return bad




# --- model files ------------------------------------------------------------------------------

# Units a model file may use instead of SI, with their size in SI (the value is divided by it).
UNIT_STYLE = {
    "A1": ("in^2", 0.0254**2), "A2": ("cm^2", 1e-4), "Vh1": ("in^3", 0.0254**3), "Vh2": ("L", 1e-3),
    "kq1": ("in^3/(s*V*psi^0.5)", 0.0254**3 / 6894.757293168361**0.5),
    "kq2": ("mm^3/(ms*mV*bar^0.5)", 1e-9 / 1e-3 / 1e-3 / 1e5**0.5),
    "beta_e": ("MPa", 1e6), "Ps": ("psi", 6894.757293168361), "Pr": ("bar", 1e5), "m": ("lb", 0.45359237),
    "b": ("N*s/mm", 1e3), "Fc": ("kN", 1e3), "Ctm": ("mm^3/(s*bar)", 1e-9 / 1e5),
    "Cem1": ("L/(min*bar)", 1e-3 / 60 / 1e5), "Cem2": ("m^3/(s*Pa)", 1.0),
    "stroke": ("mm", 1e-3), "Sc3": ("bar", 1e5), "Sc4": ("mV", 1e-3), "Ts": ("ms", 1e-3), "kp": ("Hz", 1.0),
    "k2": ("1/s", 1.0), "k3": ("1/min", 1 / 60), "delta_d": ("mm/s^2", 1e-3), "v_c": ("mm/s", 1e-3),
    "dp_min": ("kPa", 1e3), "xv_max": ("mV", 1e-3), "pressure_margin": ("bar", 1e5),
}
THETA_UNITS = ("m/s^2", "cm/s^2", "1/s", "1/ms", "1/s", "1/s")


def _with_unit(key: str, value: float, units: bool, unit_table: dict = UNIT_STYLE) -> Any:
    if not units or key not in unit_table:
        return float(value)
    unit, size = unit_table[key]
    return f"{float(value) / size!r} {unit}"


def to_yaml(model: dict[str, Any], units: bool = False) -> str:
    """A model file for the nested SI dict: plain SI numbers, or (units=True) quantities in other
    units, so that both spellings of one model can be built and compared."""
    import yaml

    p, s, c = model["plant"], model["scaling"], model["controller"]
    plant = {k: _with_unit(k, v, units) for k, v in p.items() if k != "stroke"}
    plant["stroke"] = [_with_unit("stroke", v, units) for v in p["stroke"]]
    controller: dict[str, Any] = {}
    for key, value in c.items():
        if key == "theta":
            continue
        if key == "gain_form" or isinstance(value, bool):
            controller[key] = value
        elif key == "c_theta3":
            controller[key] = [float(v) for v in value]
        elif value is not None:
            controller[key] = _with_unit(key, value, units)
    theta_units = {f"theta{i + 1}": (u, {"cm/s^2": 1e-2, "1/ms": 1e3}.get(u, 1.0)) for i, u in enumerate(THETA_UNITS)}
    controller["theta"] = {
        name: {k: (float(v) if k == "gamma" else _with_unit(name, v, units, theta_units)) for k, v in entry.items()}
        for name, entry in c["theta"].items()
    }
    doc = {"name": model["name"], "plant": plant,
           "scaling": {k: _with_unit(k, v, units) for k, v in s.items()}, "controller": controller}
    return yaml.safe_dump(doc, sort_keys=False)
