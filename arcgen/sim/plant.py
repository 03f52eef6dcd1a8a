"""The true cylinder: equations (1)–(3) with parameters the controller does not know.

State per run (rows of shape (R,)): x1 [m], x2 [m/s], P1, P2 [Pa, the model's pressures, gauge
when Pr = 0], spool position xs [V] and its rate [V/s]. Forces, in (1):
  m·ẍ = A1·P1 − A2·P2 − b·ẋ − F_fc(ẋ) + F_stop + m·(dn + d̃(t)),
  F_fc(v) = (Fc + (Fs − Fc)·exp(−(v/vs)²))·tanh(v/v_smooth)   (Stribeck; Fs = Fc: Coulomb).
Chambers, (2), with the effective bulk modulus β(P) of `bulk_modulus`, and flows (3) through
the spool opening xv = clamp(xs, ±xv_limit). The spool follows the command u as a second-order
lag (ωv, ζv), or xv = u when the valve is ideal.

`PlantConfig.realistic` is the swing arm as simulated for the paper's experiment;
`PlantConfig.ideal` has exactly the structure of the controller's model (6) — constant βe, the
square-root orifice law, tanh Coulomb friction with the controller's v_c, no valve dynamics,
no end stops — with parameter values and a disturbance of one's choosing (Theorem 1).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields

import numpy as np

from arcgen.model import ModelSpec, PlantParams

P_ATM = 101325.0  # Pa: absolute pressure = gauge + P_ATM
P_VAPOUR = 2.0e3  # Pa absolute: the oil cavitates below this; chamber pressures stop there
POLYTROPIC = 1.4  # entrained air compresses adiabatically
STOP_STIFFNESS = 1.0e8  # N/m, end stops of the realistic cylinder
STOP_DAMPING_RATIO = 0.7


@dataclass(frozen=True)
class PlantConfig:
    """True parameters of one run; SI units (N·s/m, N, m³/(s·Pa), Pa, m³/(s·V·√Pa), Hz, V).

    Numerical fields may differ between the runs of one batch; the structural choices
    (`valve_hz` None or not, `air_fraction` zero or not, `p_laminar` zero or not, `end_stops`)
    must be the same.
    """

    mass: float
    b: float = 0.0
    Fc: float = 0.0
    Fs: float = 0.0
    v_stribeck: float = 0.01
    v_smooth: float = 1.0e-3
    Ctm: float = 0.0
    Cem1: float = 0.0
    Cem2: float = 0.0
    beta_e: float = 2.71e8
    air_fraction: float = 0.0
    kq1: float = 0.0
    kq2: float = 0.0
    p_laminar: float = 0.0
    valve_hz: float | None = None
    valve_damping: float = 0.7
    valve_order: int = 2
    xv_limit: float = 10.0
    end_stops: bool = False
    dn: float = 0.0
    disturbance: float = 0.0
    disturbance_hz: float = 0.0
    substeps: int = 4

    @classmethod
    def realistic(cls, spec: ModelSpec, mass: float) -> PlantConfig:
        """The simulated swing arm: every value here is an assumption stated in the report.

        Friction: Stribeck with Fc = 300 N, Fs = 450 N (vs = 10 mm/s) and b = 2000 N·s/m
        (about 2 %, 3 % and 4–6 % of the 14 kN full-pressure force); internal leakage
        Ctm = 2e-13 m³/(s·Pa) (0.06 l/min at 5 MPa), external 1e-14; oil and hoses 2.4e8 Pa
        (11 % below the nominal βe) with 1 % entrained air at atmospheric pressure; a laminar
        orifice region below 10 kPa; the servovalve as a 10 Hz, ζ = 0.7 second-order lag with the
        spool travel limited to the ±10 V command range; flow gains as identified (nominal).
        """
        return cls(
            mass=mass, b=2000.0, Fc=300.0, Fs=450.0, v_stribeck=0.01, v_smooth=1.0e-3,
            Ctm=2.0e-13, Cem1=1.0e-14, Cem2=1.0e-14, beta_e=2.4e8, air_fraction=0.01,
            kq1=spec.plant.kq1, kq2=spec.plant.kq2, p_laminar=1.0e4, valve_hz=10.0,
            valve_damping=0.7, xv_limit=spec.controller.xv_max, end_stops=True, substeps=4,
        )

    @classmethod
    def ideal(
        cls,
        spec: ModelSpec,
        mass: float | None = None,
        beta_e: float | None = None,
        dn: float = 0.0,
        disturbance: float = 0.0,
        disturbance_hz: float = 0.0,
        substeps: int = 4,
    ) -> PlantConfig:
        """A plant with exactly the structure of (6): only the parameter values may differ.

        Friction, leakage and flow gains are the model's (b, Fc·tanh(x2/v_c), Ctm, Cem1, Cem2,
        kq1, kq2); `mass` and `beta_e` default to the model's; `dn` is θ2 and the disturbance
        d̃(t) = disturbance·sin(2π·disturbance_hz·t) [m/s²] (|d̃| ≤ δd needs disturbance ≤ δd).
        """
        p = spec.plant
        return cls(
            mass=p.m if mass is None else mass, b=p.b, Fc=p.Fc, Fs=p.Fc, v_smooth=spec.controller.v_c,
            Ctm=p.Ctm, Cem1=p.Cem1, Cem2=p.Cem2, beta_e=p.beta_e if beta_e is None else beta_e,
            kq1=p.kq1, kq2=p.kq2, xv_limit=spec.controller.xv_max, dn=dn, disturbance=disturbance,
            disturbance_hz=disturbance_hz, substeps=substeps,
        )

    def describe(self) -> dict[str, object]:
        """All fields, for reports and cache keys."""
        return asdict(self)


STRUCTURAL = ("valve_hz", "air_fraction", "p_laminar", "end_stops")


class Plant:
    """R runs of the cylinder advanced together; `geometry` is the cylinder of the model file."""

    def __init__(self, geometry: PlantParams, configs: Sequence[PlantConfig]) -> None:
        if not configs:
            raise ValueError("no plant configurations")
        for name in STRUCTURAL:
            kinds = {_structure(getattr(c, name)) for c in configs}
            if len(kinds) > 1:
                raise ValueError(f"runs of one batch must agree on whether {name} is used")
        for name in ("substeps", "valve_order"):
            if len({getattr(c, name) for c in configs}) > 1:
                raise ValueError(f"runs of one batch must use the same {name}")
        first = configs[0]
        self.geometry = geometry
        self.n = len(configs)
        self.substeps = first.substeps
        self.ideal_valve = first.valve_hz is None
        self.first_order_valve = first.valve_order == 1
        self.constant_beta = first.air_fraction == 0.0
        self.sqrt_orifice = first.p_laminar == 0.0
        self.end_stops = first.end_stops
        self.disturbed = any(c.disturbance != 0.0 for c in configs)
        col = {f.name: np.array([float(getattr(c, f.name) or 0.0) for c in configs])
               for f in fields(PlantConfig) if f.name not in ("end_stops", "substeps", "valve_order")}
        self.mass = col["mass"]
        self.inv_mass = 1.0 / col["mass"]
        self.b, self.Fc = col["b"], col["Fc"]
        self.Fs_extra = col["Fs"] - col["Fc"]
        self.inv_vstribeck = 1.0 / col["v_stribeck"]
        self.inv_vsmooth = 1.0 / col["v_smooth"]
        self.Ctm, self.Cem1, self.Cem2 = col["Ctm"], col["Cem1"], col["Cem2"]
        self.beta = col["beta_e"]
        self.air = col["air_fraction"]
        self.kq1, self.kq2 = col["kq1"], col["kq2"]
        self.p_lam2 = col["p_laminar"] ** 2
        wv = 2.0 * math.pi * col["valve_hz"]
        self.wv = wv
        self.wv2 = wv * wv
        self.two_zeta_wv = 2.0 * col["valve_damping"] * wv
        self.xv_limit = col["xv_limit"]
        self.dn = col["dn"]
        self.dist = col["disturbance"]
        self.dist_w = 2.0 * math.pi * col["disturbance_hz"]
        self.stop_k = STOP_STIFFNESS
        self.stop_c = 2.0 * STOP_DAMPING_RATIO * np.sqrt(STOP_STIFFNESS * col["mass"])

    def initial_state(self, x0: np.ndarray) -> np.ndarray:
        """At rest at x0 with the valve centred and the piston forces balanced: P1·A1 = P2·A2,
        P1 + P2 = Ps + Pr (the pressures a critically lapped valve settles to at null)."""
        g = self.geometry
        x0 = np.broadcast_to(np.asarray(x0, dtype=float), (self.n,))
        p2 = g.Pr + (g.Ps - g.Pr) * g.A1 / (g.A1 + g.A2)
        p1 = g.A2 * p2 / g.A1
        state = np.zeros((6, self.n))
        state[0] = x0
        state[2] = p1
        state[3] = p2
        return state

    def bulk_modulus(self, p: np.ndarray) -> np.ndarray:
        """Effective bulk modulus of oil (βe, hoses included) with entrained air.

        Air of volume fraction ε0 at atmospheric pressure compresses polytropically, so its
        fraction at absolute pressure Pa is ε = ε0·(P_ATM/Pa)^(1/κ), and the mixture's modulus is
        β = βe·(1 + ε)/(1 + ε·βe/(κ·Pa)): βe at high pressure, falling towards κ·Pa near vacuum.
        """
        pa = p + P_ATM
        eps = self.air * (P_ATM / pa) ** (1.0 / POLYTROPIC)
        return self.beta * (1.0 + eps) / (1.0 + eps * self.beta / (POLYTROPIC * pa))

    def _root(self, dp: np.ndarray) -> np.ndarray:
        """√ΔP of (3); with a laminar region, ΔP/(ΔP² + p_lam²)^¼ (smooth, odd: reverse flow)."""
        if self.sqrt_orifice:
            return np.sqrt(np.maximum(dp, 0.0))
        return dp / np.sqrt(np.sqrt(dp * dp + self.p_lam2))

    def derivative(self, t: float, s: np.ndarray, u: np.ndarray) -> np.ndarray:
        """ds/dt of the state (6, R) under the valve command u [V] (equations (1)–(3))."""
        g = self.geometry
        x1, x2, p1, p2, xs, dxs = s
        out = np.empty_like(s)
        if self.ideal_valve:
            xv = u
            out[4] = 0.0
            out[5] = 0.0
        elif self.first_order_valve:
            xv = np.clip(xs, -self.xv_limit, self.xv_limit)
            out[4] = self.wv * (u - xs)
            out[5] = 0.0
        else:
            xv = np.clip(xs, -self.xv_limit, self.xv_limit)
            out[4] = dxs
            out[5] = self.wv2 * (u - xs) - self.two_zeta_wv * dxs
        opening = xv >= 0.0
        q1 = self.kq1 * xv * self._root(np.where(opening, g.Ps - p1, p1 - g.Pr))
        q2 = self.kq2 * xv * self._root(np.where(opening, p2 - g.Pr, g.Ps - p2))
        stribeck = self.Fc + self.Fs_extra * np.exp(-np.square(x2 * self.inv_vstribeck))
        force = g.A1 * p1 - g.A2 * p2 - self.b * x2 - stribeck * np.tanh(x2 * self.inv_vsmooth)
        if self.end_stops:
            lo, hi = g.stroke
            depth = np.minimum(x1 - lo, 0.0) + np.maximum(x1 - hi, 0.0)
            force -= np.where(depth != 0.0, self.stop_k * depth + self.stop_c * x2, 0.0)
        acc = force * self.inv_mass + self.dn
        if self.disturbed:
            acc += self.dist * np.sin(self.dist_w * t)
        cross = self.Ctm * (p1 - p2)
        v1 = g.Vh1 + g.A1 * x1
        v2 = g.Vh2 - g.A2 * x1
        if self.constant_beta:
            b1 = b2 = self.beta
        else:
            b1, b2 = self.bulk_modulus(p1), self.bulk_modulus(p2)
        out[0] = x2
        out[1] = acc
        out[2] = b1 / v1 * (q1 - g.A1 * x2 - cross - self.Cem1 * (p1 - g.Pr))
        out[3] = b2 / v2 * (-q2 + g.A2 * x2 + cross - self.Cem2 * (p2 - g.Pr))
        return out

    def advance(self, t: float, s: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
        """The state after dt with u held (zero-order hold): `substeps` classical RK4 steps."""
        h = dt / self.substeps
        f = self.derivative
        for i in range(self.substeps):
            ti = t + i * h
            k1 = f(ti, s, u)
            k2 = f(ti + h / 2, s + (h / 2) * k1, u)
            k3 = f(ti + h / 2, s + (h / 2) * k2, u)
            k4 = f(ti + h, s + h * k3, u)
            s = s + (h / 6) * (k1 + 2.0 * (k2 + k3) + k4)
            if not self.constant_beta:
                np.maximum(s[2:4], P_VAPOUR - P_ATM, out=s[2:4])
        return s


def _structure(value: object) -> bool:
    """Whether a structural option is switched on."""
    return value is not None and value is not False and value != 0.0

