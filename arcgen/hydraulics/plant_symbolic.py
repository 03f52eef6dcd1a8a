"""The physical single-rod cylinder of the paper, equations (1)-(3), as sympy: the generated plant.

This is the plant the controller is meant for, not the controller's model (6). Its true
parameters are the rig's `arcgen.hydraulics.plant.PlantConfig`, the one parameter class that the numpy
plant `arcgen.hydraulics.plant.Plant` takes too, and its physics is that plant's, term for term:

  m·v̇ = A1·P1 − A2·P2 − F_f + F_stop + F_load + m·dn                                    (1)
      F_f "smooth": b·v + g(v)·tanh(v/v_smooth);  "lugre": σ0·zf + σ1·żf + b·v,
      żf = v − σ0·|v|·zf/g(v),  g(v) = Fc + (Fs − Fc)·exp(−(v/vs)²) (Stribeck)
      F_stop = −(K·δ + c·v) beyond an end of the stroke by δ (when `end_stops`)
  Ṗ1 = β(P1)/V1·( Q1 − A1·v − Ctm·(P1 − P2) − Cem1·(P1 − Pr)),  V1 = Vh1 + A1·x        (2)
  Ṗ2 = β(P2)/V2·(−Q2 + A2·v + Ctm·(P1 − P2) − Cem2·(P2 − Pr)),  V2 = Vh2 − A2·x
      β(P) = βe with no entrained air, else `Plant.bulk_modulus`'s mixture law
  Q1 = kq1·xv·r(ΔP1),  Q2 = kq2·xv·r(ΔP2)                                                (3), (5)
      xv ≥ 0: ΔP1 = Ps − P1, ΔP2 = P2 − Pr;  xv < 0: ΔP1 = P1 − Pr, ΔP2 = Ps − P2
      r(ΔP) = √max(ΔP, 0), or ΔP/(ΔP² + p_lam²)^¼ with a laminar region
  valve: xv = clamp(u) (ideal), or ẋv = ωv·(clamp(u) − xv) (first order), or
      ẍs = ωv²·(clamp(u) − xs) − 2ζv·ωv·ẋs, xv = clamp(xs) (second order); clamp to ±xv_limit

The states are those of the numpy plant that the structure uses (`arcgen.hydraulics.plant.STATES`,
each one's row in the numpy plant's (7, R) state): x, v, P1, P2, then xv_valve (a valve with
dynamics), dxv_valve (second order), zf (LuGre). Where the two differ, on purpose:
- the time-varying disturbance d̃(t) of `PlantConfig.ideal` needs the time, which the generated
  plant does not take: a config with `disturbance` ≠ 0 is refused;
- the generated plant clamps the command u to ±xv_limit (a C caller may pass anything); the numpy
  plant's callers pass commands within it;
- `substeps` is the caller's (hal_sim.c's HAL_SIM_SUBSTEPS, the FMU's `substeps` parameter).
The pressure floor of the entrained-air model (the oil cavitates at P_VAPOUR) is applied after
every RK4 step by the C step, as the numpy plant does after every substep.

The expressions are sympy over the state and input symbols; they know nothing of any language.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import sympy as sp

from arcgen.hydraulics.model import ModelSpec
from arcgen.hydraulics.plant import (P_ATM, P_VAPOUR, POLYTROPIC, STATES, STOP_DAMPING_RATIO, STOP_STIFFNESS,
                                     PlantConfig, valve_fields)
from arcgen.hydraulics.cylinder import ScaledCylinder, number

INPUT_NAME = "xv_cmd"


def state_names(config: PlantConfig) -> tuple[str, ...]:
    """The states of the generated plant of `config`, in order."""
    names = ["x", "v", "P1", "P2"]
    if config.valve_hz is not None:
        names.append("xv_valve")
        if config.valve_order == 2:
            names.append("dxv_valve")
    if config.friction == "lugre":
        names.append("zf")
    return tuple(names)


def default_config(spec: ModelSpec) -> PlantConfig:
    """The rig of `arcgen plant` without --nominal: `arcgen sim`'s realistic rig at the model's mass,
    with the model file's `plant.valve` when it gives one."""
    return PlantConfig.realistic(spec, spec.plant.m)


def nominal_config(spec: ModelSpec) -> PlantConfig:
    """Exactly the model file's values (the structure of (6)), with its `plant.valve` (the paper's
    10 Hz first-order valve when it gives none)."""
    return PlantConfig.ideal(spec).replace(**{"valve_hz": 10.0, **valve_fields(spec.plant.valve)})


@dataclass(frozen=True)
class PlantModel:
    """The plant's ODE ṡ = f(s, xv_cmd) and its rest state, symbolic."""

    names: tuple[str, ...]  # the states, see STATES
    state: tuple[sp.Symbol, ...]
    command: sp.Symbol
    rhs: tuple[sp.Expr, ...]  # ṡ, in the order of `state`
    x0: sp.Symbol  # position of the rest state
    rest: tuple[sp.Expr, ...]  # the state at rest at x0, over x0
    config: PlantConfig
    Ps: float  # the true supply and return pressures [Pa]
    Pr: float
    pressure_floor: float | None  # [Pa]: P1, P2 kept at or above it after each step (entrained air)
    quantities: dict[str, sp.Expr]  # named intermediate terms, for checks and documentation

    @property
    def units(self) -> tuple[str, ...]:
        return tuple(STATES[n][0] for n in self.names)

    @property
    def docs(self) -> tuple[str, ...]:
        return tuple(STATES[n][1] for n in self.names)


def plant_model(spec: ModelSpec, config: PlantConfig | None = None) -> PlantModel:
    """Equations (1)-(3) with the valve and friction of `config`, for the geometry of `spec`."""
    c = default_config(spec) if config is None else config
    c.check()
    if c.disturbance != 0.0:
        raise ValueError("plant parameter disturbance must be 0: the generated plant has no time input "
                         "for d(t) (use the constant dn or load_force)")
    cyl = ScaledCylinder.from_spec(spec)
    real = {"real": True}
    names = state_names(c)
    state = sp.symbols(names, **real)
    s = dict(zip(names, state))
    x, v, P1, P2 = s["x"], s["v"], s["P1"], s["P2"]
    u = sp.Symbol(INPUT_NAME, **real)
    A1, A2 = cyl.A1, cyl.A2
    ps = spec.plant.Ps if c.Ps is None else c.Ps
    pr = spec.plant.Pr if c.Pr is None else c.Pr
    Ps, Pr = number(ps), number(pr)
    n = number
    rates: dict[str, sp.Expr] = {"x": v}

    # The valve: the opening xv the flows see, and the spool's own rates.
    limit = n(c.xv_limit)
    command = sp.Min(sp.Max(u, -limit), limit)
    if c.valve_hz is None:
        xv = command
    else:
        wv = n(2.0 * math.pi * c.valve_hz)
        if c.valve_order == 1:
            xv = s["xv_valve"]
            rates["xv_valve"] = wv * (command - xv)
        else:
            xs, dxs = s["xv_valve"], s["dxv_valve"]
            xv = sp.Min(sp.Max(xs, -limit), limit)
            rates["xv_valve"] = dxs
            rates["dxv_valve"] = n((2.0 * math.pi * c.valve_hz) ** 2) * (command - xs) \
                - n(2.0 * c.valve_damping * 2.0 * math.pi * c.valve_hz) * dxs

    # (1): friction, end stops and the load.
    r = v * n(1.0 / c.v_stribeck)
    stribeck = n(c.Fc) + n(c.Fs - c.Fc) * sp.exp(-r * r)
    if c.friction == "lugre":
        zf = s["zf"]
        dz = v - n(c.sigma0) * sp.Abs(v) * zf / stribeck
        rates["zf"] = dz
        friction = n(c.sigma0) * zf + n(c.sigma1) * dz + n(c.b) * v
    else:
        friction = n(c.b) * v + stribeck * sp.tanh(v * n(1.0 / c.v_smooth if c.v_smooth > 0 else 1.0))
    force = A1 * P1 - A2 * P2 - friction + n(c.load_force)
    if c.end_stops:
        lo, hi = (n(e) for e in spec.plant.stroke)
        depth = sp.Min(x - lo, 0) + sp.Max(x - hi, 0)
        stop_c = n(2.0 * STOP_DAMPING_RATIO * math.sqrt(STOP_STIFFNESS * c.mass))
        force -= sp.Piecewise((0, sp.Eq(depth, 0)), (n(STOP_STIFFNESS) * depth + stop_c * v, True))
    rates["v"] = force / n(c.mass) + n(c.dn)

    # (3), (5): orifice flows through the spool opening, branch by its sign.
    opening = sp.GreaterThan(xv, 0)
    dp1 = sp.Piecewise((Ps - P1, opening), (P1 - Pr, True))
    dp2 = sp.Piecewise((P2 - Pr, opening), (Ps - P2, True))

    def root(dp: sp.Expr) -> sp.Expr:
        if c.p_laminar == 0.0:
            return sp.sqrt(sp.Max(dp, 0))
        return dp / sp.sqrt(sp.sqrt(dp * dp + n(c.p_laminar**2)))

    q1 = n(c.kq1) * xv * root(dp1)
    q2 = n(c.kq2) * xv * root(dp2)

    # (2): chamber pressures, with the bulk modulus of the oil and its entrained air.
    def beta(p: sp.Expr) -> sp.Expr:
        if c.air_fraction == 0.0:
            return n(c.beta_e)
        pa = p + n(P_ATM)
        eps = n(c.air_fraction) * (n(P_ATM) / pa) ** n(1.0 / POLYTROPIC)
        return n(c.beta_e) * (1 + eps) / (1 + eps * n(c.beta_e / POLYTROPIC) / pa)

    v1 = cyl.Vh1 + A1 * x
    v2 = cyl.Vh2 - A2 * x
    cross = n(c.Ctm) * (P1 - P2)
    rates["P1"] = beta(P1) / v1 * (q1 - A1 * v - cross - n(c.Cem1) * (P1 - Pr))
    rates["P2"] = beta(P2) / v2 * (-q2 + A2 * v + cross - n(c.Cem2) * (P2 - Pr))
    rhs = tuple(rates[name] for name in names)

    # At rest at x0, valve centred: force balance A1·P1 − A2·P2 + F_load = 0 with P1 + P2 = Ps + Pr,
    # the pressures a critically lapped valve settles to at null (the numpy plant's initial_state).
    x0 = sp.Symbol("x0", **real)
    load = n(c.load_force)
    rest_values = {"x": x0, "P1": (A2 * (Ps + Pr) - load) / (A1 + A2), "P2": (A1 * (Ps + Pr) + load) / (A1 + A2)}
    rest = tuple(rest_values.get(name, sp.S.Zero) for name in names)
    quantities = {"force": force, "friction": friction, "Q1": q1, "Q2": q2, "V1": v1, "V2": v2,
                  "dP1": dp1, "dP2": dp2, "xv_cmd_sat": command, "xv": xv}
    return PlantModel(names=names, state=state, command=u, rhs=rhs, x0=x0, rest=rest, config=c, Ps=ps, Pr=pr,
                      pressure_floor=None if c.air_fraction == 0.0 else P_VAPOUR - P_ATM, quantities=quantities)
