"""The physical single-rod cylinder of the paper, equations (1)-(3), with valve dynamics.

This is the plant the controller is meant for, not the controller's model (6): physical units
(SI, pressures in Pa), its own true parameters (`PlantTruth`, which may differ from the model
file's nominal values), friction and leakage the controller does not know, and a servovalve
with first-order dynamics that the controller neglects.

States s = (x, v, P1, P2, xv_valve): rod position [m], velocity [m/s], head- and rod-end
chamber pressures [Pa], valve spool position expressed as the volts it corresponds to [V].
Input: the valve command xv_cmd [V].

  m·v̇ = A1·P1 − A2·P2 − b·v − Fc·tanh(v/v_f) + d                                       (1)
  V1 = Vh1 + A1·x,  V2 = Vh2 − A2·x
  Ṗ1 = βe/V1·( Q1 − A1·v − Ctm·(P1 − P2) − Cem1·(P1 − Pr))                               (2)
  Ṗ2 = βe/V2·(−Q2 + A2·v + Ctm·(P1 − P2) − Cem2·(P2 − Pr))
  Q1 = kq1·xv·√ΔP1,  Q2 = kq2·xv·√ΔP2,  xv = xv_valve                                    (3), (5)
      xv ≥ 0: ΔP1 = Ps − P1, ΔP2 = P2 − Pr;   xv < 0: ΔP1 = P1 − Pr, ΔP2 = Ps − P2
      (each ΔP taken as max(ΔP, 0): no flow against the pressure drop)
  ẋv_valve = (clamp(xv_cmd, ±xv_max) − xv_valve)/τv,  τv = 1/(2π·valve_hz)

The expressions are sympy over the state and input symbols; they know nothing of any language.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import sympy as sp

from arcgen.model import ModelSpec
from arcgen.symbolic.cylinder import ScaledCylinder, number

STATE_NAMES = ("x", "v", "P1", "P2", "xv_valve")
STATE_UNITS = ("m", "m/s", "Pa", "Pa", "V")
INPUT_NAME = "xv_cmd"


@dataclass(frozen=True)
class PlantTruth:
    """The plant's true parameters, SI: kg, N·s/m, N, m/s, m³/(s·Pa), Pa, m³/(s·V·√Pa), Hz, V.

    `default(spec)` takes the model file's values and changes a few, modestly, to things the
    controller of ARC_SPEC §4 does not know (stated in its docstring).
    """

    mass: float
    b: float
    Fc: float
    v_friction: float  # velocity scale of the tanh Coulomb friction
    d: float  # constant external force on the rod
    Ctm: float
    Cem1: float
    Cem2: float
    beta_e: float
    kq1: float
    kq2: float
    valve_hz: float
    xv_max: float

    @classmethod
    def default(cls, spec: ModelSpec) -> PlantTruth:
        """The model file's plant with these differences (the swing arm's values in brackets):

        - viscous friction b = 1000 N·s/m (model: as in the file, the swing arm's 0), i.e. 100 N
          at 0.1 m/s;
        - Coulomb friction Fc = 200 N (the file's value + 200 N; swing arm: 0), about 1.4 % of
          the 14 kN full-pressure force, smoothed with tanh(v/2 mm/s);
        - internal leakage Ctm = 1e-13 m³/(s·Pa) added (0.02 l/min at 3 MPa);
        - βe 8 % below the file's value (2.49e8 Pa vs 2.71e8 Pa);
        - the servovalve as a 10 Hz first-order lag (the paper's identified bandwidth); the
          controller takes the valve as ideal.

        Mass, flow gains, external leakage and the valve's ±xv_max range are the file's.
        """
        p = spec.plant
        return cls(
            mass=p.m, b=p.b + 1000.0, Fc=p.Fc + 200.0, v_friction=2.0e-3, d=0.0,
            Ctm=p.Ctm + 1.0e-13, Cem1=p.Cem1, Cem2=p.Cem2, beta_e=0.92 * p.beta_e,
            kq1=p.kq1, kq2=p.kq2, valve_hz=10.0, xv_max=spec.controller.xv_max,
        )

    @classmethod
    def nominal(cls, spec: ModelSpec) -> PlantTruth:
        """Exactly the model file's values (friction as tanh(v/v_c)), with the 10 Hz valve."""
        p = spec.plant
        return cls(
            mass=p.m, b=p.b, Fc=p.Fc, v_friction=spec.controller.v_c, d=0.0, Ctm=p.Ctm,
            Cem1=p.Cem1, Cem2=p.Cem2, beta_e=p.beta_e, kq1=p.kq1, kq2=p.kq2, valve_hz=10.0,
            xv_max=spec.controller.xv_max,
        )

    def replace(self, **changes: float) -> PlantTruth:
        """A copy with some fields changed; unknown names raise ValueError."""
        known = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(changes) - known)
        if unknown:
            raise ValueError(f"unknown plant parameter(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
        return dataclasses.replace(self, **{k: float(v) for k, v in changes.items()})

    def check(self) -> None:
        """Raise ValueError unless the values describe a physical plant."""
        for name in ("mass", "v_friction", "beta_e", "kq1", "kq2", "valve_hz", "xv_max"):
            if not getattr(self, name) > 0:
                raise ValueError(f"plant parameter {name} must be positive, got {getattr(self, name):g}")
        for name in ("b", "Fc", "Ctm", "Cem1", "Cem2"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"plant parameter {name} must not be negative, got {getattr(self, name):g}")
        if not math.isfinite(self.d):
            raise ValueError("plant parameter d must be finite")


@dataclass(frozen=True)
class PlantModel:
    """The plant's ODE ṡ = f(s, xv_cmd) and its rest state, symbolic."""

    state: tuple[sp.Symbol, ...]
    command: sp.Symbol
    rhs: tuple[sp.Expr, ...]  # ṡ, in the order of `state`
    x0: sp.Symbol  # position of the rest state
    rest: tuple[sp.Expr, ...]  # the state at rest at x0, over x0
    truth: PlantTruth
    quantities: dict[str, sp.Expr]  # named intermediate terms, for checks and documentation


def plant_model(spec: ModelSpec, truth: PlantTruth | None = None) -> PlantModel:
    """Equations (1)-(3) with first-order valve dynamics, for the geometry of `spec`."""
    truth = PlantTruth.default(spec) if truth is None else truth
    truth.check()
    cyl = ScaledCylinder.from_spec(spec)
    real = {"real": True}
    state = sp.symbols(STATE_NAMES, **real)
    x, v, P1, P2, xv = state
    xv_cmd = sp.Symbol(INPUT_NAME, **real)
    A1, A2 = cyl.A1, cyl.A2
    Ps, Pr = number(spec.plant.Ps), number(spec.plant.Pr)
    t = {f.name: number(getattr(truth, f.name)) for f in dataclasses.fields(truth)}

    # (1): forces on the rod.
    friction = t["b"] * v + t["Fc"] * sp.tanh(v / t["v_friction"])
    force = A1 * P1 - A2 * P2 - friction + t["d"]
    # (3), (5): orifice flows through the spool opening, branch by its sign.
    opening = sp.GreaterThan(xv, 0)
    dp1 = sp.Piecewise((Ps - P1, opening), (P1 - Pr, True))
    dp2 = sp.Piecewise((P2 - Pr, opening), (Ps - P2, True))
    q1 = t["kq1"] * xv * sp.sqrt(sp.Max(dp1, 0))
    q2 = t["kq2"] * xv * sp.sqrt(sp.Max(dp2, 0))
    # (2): chamber pressures.
    v1 = cyl.Vh1 + A1 * x
    v2 = cyl.Vh2 - A2 * x
    cross = t["Ctm"] * (P1 - P2)
    p1_dot = t["beta_e"] / v1 * (q1 - A1 * v - cross - t["Cem1"] * (P1 - Pr))
    p2_dot = t["beta_e"] / v2 * (-q2 + A2 * v + cross - t["Cem2"] * (P2 - Pr))
    # Servovalve: saturated command through a first-order lag.
    xv_max = t["xv_max"]
    command = sp.Min(sp.Max(xv_cmd, -xv_max), xv_max)
    xv_dot = number(2.0 * math.pi * truth.valve_hz) * (command - xv)  # 1/τv = 2π·valve_hz
    rhs = (v, force / t["mass"], p1_dot, p2_dot, xv_dot)

    # At rest at x0, valve centred: force balance A1·P1 − A2·P2 + d = 0 with P1 + P2 = Ps + Pr,
    # the pressures a critically lapped valve settles to at null.
    x0 = sp.Symbol("x0", **real)
    p1_rest = (A2 * (Ps + Pr) - t["d"]) / (A1 + A2)
    p2_rest = (A1 * (Ps + Pr) + t["d"]) / (A1 + A2)
    rest = (x0, sp.S.Zero, p1_rest, p2_rest, sp.S.Zero)
    quantities = {"force": force, "friction": friction, "Q1": q1, "Q2": q2, "V1": v1, "V2": v2,
                  "dP1": dp1, "dP2": dp2, "xv_cmd_sat": command}
    return PlantModel(state=state, command=xv_cmd, rhs=rhs, x0=x0, rest=rest, truth=truth,
                      quantities=quantities)
