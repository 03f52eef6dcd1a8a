"""The true cylinder: equations (1)–(3) with parameters the controller does not know.

State per run, rows of shape (R,) stacked as (7, R): x1 [m], x2 [m/s], P1, P2 [Pa, the model's
pressures, gauge when Pr = 0], spool position xs [V], its rate [V/s] (second-order valve only),
and the friction's bristle deflection zf [m] (LuGre only). Load, (1):
  m·ẍ = A1·P1 − A2·P2 − F_f + F_stop + F_load + m·(dn + d̃(t)),
with F_load a constant external force on the rod (a force-level disturbance, N: a preload) and
dn, d̃ acceleration-level ones (the controller's own θ2 = dn of (6) and its d̃ of (7)),
with the friction F_f either
  - "smooth": b·v + g(v)·tanh(v/v_smooth), a static law without stiction (the controller's own
    model when Fs = Fc and v_smooth = v_c), or
  - "lugre": the LuGre model, which has true stiction and pre-sliding:
    żf = v − σ0·|v|·zf/g(v),  F_f = σ0·zf + σ1·żf + b·v,
where g(v) = Fc + (Fs − Fc)·exp(−(v/vs)²) is the Stribeck curve. Chambers, (2), with the
effective bulk modulus β(P) of `Plant.bulk_modulus`, and flows (3) through the spool opening
xv = clamp(xs, ±xv_limit), between the run's own supply Ps and return Pr (by default the model
file's). The spool follows the command u as a first-order lag (bandwidth ωv)
or a second-order one (ωv, ζv), or xv = u when the valve is ideal.

Two options of `Plant` itself, for the output-error simulation of `arcgen identify` (which steps
this plant through logged windows; neither changes a default run): the supply and return pressures
may change from step to step (`advance(..., supply=(Ps, Pr))`, e.g. a log's measured pressures),
with a laminar region that follows them (`laminar_share`: p_lam = laminar_share·(Ps − Pr)); and the
bulk modulus may be piecewise constant in the chamber pressure (`beta_split`: one modulus below a
split pressure, another above it, a model-structure check's alternative to the one βe).

`PlantConfig.realistic` is the swing arm as simulated for the paper's experiment;
`PlantConfig.ideal` has exactly the structure of the controller's model (6) — constant βe, the
square-root orifice law, the controller's friction model, no valve dynamics, no end stops — with
parameter values and a disturbance of one's choosing (Theorem 1).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields

import numpy as np

from arcgen.hydraulics.model import ModelSpec, PlantParams, ValveSpec

P_ATM = 101325.0  # Pa: absolute pressure = gauge + P_ATM
P_VAPOUR = 2.0e3  # Pa absolute: the oil cavitates below this; chamber pressures stop there
POLYTROPIC = 1.4  # entrained air compresses adiabatically
STOP_STIFFNESS = 1.0e8  # N/m, end stops of the realistic cylinder
STOP_DAMPING_RATIO = 0.7
FRICTION_MODELS = ("smooth", "lugre")
STATE_SIZE = 7
# Every state of the plant (the generated plant has those its structure uses): unit, meaning, and its row in the numpy plant's state.
STATES: dict[str, tuple[str, str, int]] = {
    "x": ("m", "rod position (head-end chamber grows with x)", 0),
    "v": ("m/s", "rod velocity", 1),
    "P1": ("Pa", "head-end chamber pressure", 2),
    "P2": ("Pa", "rod-end chamber pressure", 3),
    "xv_valve": ("V", "valve spool position, in the volts of the command it follows", 4),
    "dxv_valve": ("V/s", "valve spool velocity (second-order valve)", 5),
    "zf": ("m", "bristle deflection of the LuGre friction", 6),
}
STATE_ROWS = {name: row for name, (_, _, row) in STATES.items()}


@dataclass(frozen=True)
class PlantConfig:
    """True parameters of one run, SI units (each field's in `UNITS` and beside it). The one
    parameter class of the simulated plant: the numpy `Plant` here and the sympy plant of
    `arcgen plant` (arcgen.hydraulics.plant_symbolic, whose C runs the DAQ example) both take it.

    Numerical fields may differ between the runs of one batch; the structural choices
    (`friction`, `valve_order`, `substeps`, and whether `valve_hz`, `air_fraction`,
    `p_laminar`, `end_stops` are used) must be the same. `Ps`, `Pr` are the true supply and
    return pressures (None: the model file's); `load_force` [N] is a constant external force on
    the rod, positive towards +x1 (a force-level disturbance); `dn` and `disturbance` [m/s²] are
    acceleration-level ones.
    """

    mass: float  # kg: the moving mass
    friction: str = "smooth"  # FRICTION_MODELS
    b: float = 0.0  # N·s/m: viscous friction
    Fc: float = 0.0  # N: Coulomb friction
    Fs: float = 0.0  # N: static (breakaway) friction of the Stribeck curve g(v)
    v_stribeck: float = 0.01  # m/s: Stribeck velocity vs
    v_smooth: float = 1.0e-3  # m/s: velocity scale of tanh in the "smooth" friction
    sigma0: float = 0.0  # N/m: LuGre bristle stiffness
    sigma1: float = 0.0  # N·s/m: LuGre bristle damping
    Ctm: float = 0.0  # m³/(s·Pa): internal leakage
    Cem1: float = 0.0  # m³/(s·Pa): external leakage of the head-end chamber
    Cem2: float = 0.0  # m³/(s·Pa): external leakage of the rod-end chamber
    beta_e: float = 2.71e8  # Pa: bulk modulus of oil and hoses
    air_fraction: float = 0.0  # 1: entrained air at atmospheric pressure, by volume
    kq1: float = 0.0  # m³/(s·V·√Pa): flow gain into the head end
    kq2: float = 0.0  # m³/(s·V·√Pa): flow gain out of the rod end
    p_laminar: float = 0.0  # Pa: pressure drop below which the orifice flow is laminar (0: never)
    valve_hz: float | None = None  # Hz: servovalve bandwidth (None: ideal valve, xv = u)
    valve_damping: float = 0.7  # 1: damping ratio of the second-order valve
    valve_order: int = 1  # 1 or 2
    xv_limit: float = 10.0  # V: spool travel, in the volts of the command
    end_stops: bool = False  # stiff end stops at the ends of the stroke
    dn: float = 0.0  # m/s²: constant acceleration-level disturbance (θ2 of (6))
    load_force: float = 0.0  # N: constant external force on the rod, + towards +x1
    disturbance: float = 0.0  # m/s²: amplitude of d̃(t) = disturbance·sin(2π·disturbance_hz·t)
    disturbance_hz: float = 0.0  # Hz
    substeps: int = 4  # RK4 steps per sample (integration, not physics)
    Ps: float | None = None  # Pa: true supply pressure (None: the model file's)
    Pr: float | None = None  # Pa: true return pressure (None: the model file's)

    def __post_init__(self) -> None:
        if self.friction not in FRICTION_MODELS:
            raise ValueError(f"friction must be one of {', '.join(FRICTION_MODELS)}, got {self.friction!r}")
        if self.friction == "lugre" and min(self.Fc, self.Fs, self.sigma0) <= 0.0:
            raise ValueError("LuGre friction needs Fc, Fs and sigma0 > 0")
        if self.valve_order not in (1, 2):
            raise ValueError(f"valve_order must be 1 or 2, got {self.valve_order}")

    @classmethod
    def realistic(cls, spec: ModelSpec, mass: float) -> PlantConfig:
        """The simulated swing arm: every value here is an assumption stated in the report.

        Supply and return as in the model file (ARC_SPEC §4: 1500 psi, 0). Friction (LuGre):
        viscous b = 2000 N·s/m, Coulomb Fc = 300 N, breakaway Fs = 400 N (stiction 1.33·Fc,
        within the 1.2–1.5 usual for cylinder seals), Stribeck velocity 10 mm/s, bristle
        stiffness σ0 = 2e6 N/m (200 µm of pre-sliding at breakaway), σ1 = 2000 N·s/m.
        Leakage: internal Ctm = 2e-13 m³/(s·Pa) (0.06 l/min at 5 MPa), external 1e-14.
        Bulk modulus: oil and hoses 2.4e8 Pa (11 % below the nominal βe) with 1 % entrained air
        at atmospheric pressure. Orifices: laminar below 10 kPa. Servovalve: the paper's
        "bandwidth around 10 Hz" (one number from a dynamic test) as the one model it determines,
        a first-order lag with its −3 dB frequency at 10 Hz (τ = 15.9 ms; −45° at 10 Hz, −72° at
        30 Hz); a model file's `plant.valve` replaces it (the rig has the valve its model declares).
        Spool travel limited to the ±10 V command range; flow gains as identified (the nominal
        kq1, kq2). No external load force (the swing joint moves in a horizontal plane).
        """
        return cls(
            mass=mass, friction="lugre", b=2000.0, Fc=300.0, Fs=400.0, v_stribeck=0.01,
            sigma0=2.0e6, sigma1=2.0e3, Ctm=2.0e-13, Cem1=1.0e-14, Cem2=1.0e-14, beta_e=2.4e8,
            air_fraction=0.01, kq1=spec.plant.kq1, kq2=spec.plant.kq2, p_laminar=1.0e4,
            valve_hz=10.0, valve_damping=1.0, valve_order=1, xv_limit=spec.controller.xv_max,
            end_stops=True, substeps=3,
        ).replace(**valve_fields(spec.plant.valve))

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

        Friction, leakage and flow gains are the model's (b·x2 + Fc·tanh(x2/v_c), Ctm, Cem1,
        Cem2, kq1, kq2); `mass` and `beta_e` default to the model's; `dn` is θ2 and the
        disturbance d̃(t) = disturbance·sin(2π·disturbance_hz·t) [m/s²] (|d̃| ≤ δd needs
        disturbance ≤ δd).
        """
        p = spec.plant
        return cls(
            mass=p.m if mass is None else mass, friction="smooth", b=p.b, Fc=p.Fc, Fs=p.Fc,
            v_smooth=spec.controller.v_c, Ctm=p.Ctm, Cem1=p.Cem1, Cem2=p.Cem2,
            beta_e=p.beta_e if beta_e is None else beta_e, kq1=p.kq1, kq2=p.kq2,
            xv_limit=spec.controller.xv_max, dn=dn, disturbance=disturbance,
            disturbance_hz=disturbance_hz, substeps=substeps,
        )

    def replace(self, **changes: object) -> PlantConfig:
        """A copy with some fields changed; unknown names raise ValueError."""
        known = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - known)
        if unknown:
            raise ValueError(f"unknown plant parameter(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
        return dataclasses.replace(self, **changes)

    def with_coulomb(self, Fc: float) -> PlantConfig:
        """A copy whose friction is scaled to the Coulomb force `Fc`: the breakaway Fs and the LuGre
        bristles' stiffness σ0 and damping σ1 keep their ratios to Fc (a seal with less friction is
        the same seal under less normal force: the pre-sliding displacement Fc/σ0 and the bristles'
        time constant σ1/σ0 stay the rig's). Scaling Fc alone would make the bristle state ż =
        v − σ0·|v|·z/g(v) stiffer in proportion: at Fc = 1 N its rate σ0·|v|/g reaches 10⁵ 1/s at
        0.1 m/s, beyond any RK4 step of the sample. Viscous b is not friction of the contact's load
        and stays. From a rig without Coulomb friction (Fc = 0) only Fs = Fc is set."""
        if not self.Fc > 0.0:
            return self.replace(Fc=Fc, Fs=Fc)
        ratio = Fc / self.Fc
        return self.replace(Fc=Fc, Fs=self.Fs * ratio, sigma0=self.sigma0 * ratio, sigma1=self.sigma1 * ratio)

    def check(self) -> None:
        """Raise ValueError (one line, naming the field) unless the values describe a physical rig.
        A field that is not a number (a symbol of the compiled loop's parametric plant) is not checked."""
        def value(name: str) -> float | None:
            v = getattr(self, name)
            return v if isinstance(v, (int, float)) else None

        for name in ("mass", "beta_e", "kq1", "kq2", "xv_limit", "v_stribeck"):
            if value(name) is not None and not value(name) > 0:
                raise ValueError(f"plant parameter {name} must be positive, got {value(name):g}")
        if value("valve_hz") is not None and not value("valve_hz") > 0:
            raise ValueError(f"plant parameter valve_hz must be positive, got {value('valve_hz'):g}")
        for name in ("b", "Fc", "Fs", "v_smooth", "sigma0", "sigma1", "Ctm", "Cem1", "Cem2", "air_fraction",
                     "p_laminar", "valve_damping"):
            if value(name) is not None and not value(name) >= 0:
                raise ValueError(f"plant parameter {name} must not be negative, got {value(name):g}")
        for name in ("dn", "load_force", "disturbance", "disturbance_hz"):
            if value(name) is not None and not math.isfinite(value(name)):
                raise ValueError(f"plant parameter {name} must be finite")
        if value("Ps") is not None and value("Pr") is not None and not self.Ps > self.Pr:
            raise ValueError("plant parameter Ps must be above Pr")

    def describe(self) -> dict[str, object]:
        """All fields, for reports and cache keys; `Ps`, `Pr` and `load_force` only when set, so
        that the keys of results computed before they existed stay valid."""
        out = asdict(self)
        for name in OPTIONAL_FIELDS:
            if out[name] in (None, 0.0):
                del out[name]
        return out


def valve_fields(valve: ValveSpec | None) -> dict[str, object]:
    """The PlantConfig fields of a model file's `plant.valve` ({} when it gives none)."""
    if valve is None:
        return {}
    fields_ = {"valve_order": valve.order, "valve_hz": valve.bandwidth}
    if valve.order == 2:
        fields_["valve_damping"] = valve.damping
    return fields_


# The unit of each field of PlantConfig ("" for a choice or a count).
UNITS: dict[str, str] = {
    "mass": "kg", "friction": "", "b": "N*s/m", "Fc": "N", "Fs": "N", "v_stribeck": "m/s", "v_smooth": "m/s",
    "sigma0": "N/m", "sigma1": "N*s/m", "Ctm": "m^3/(s*Pa)", "Cem1": "m^3/(s*Pa)", "Cem2": "m^3/(s*Pa)",
    "beta_e": "Pa", "air_fraction": "1", "kq1": "m^3/(s*V*Pa^0.5)", "kq2": "m^3/(s*V*Pa^0.5)", "p_laminar": "Pa",
    "valve_hz": "Hz", "valve_damping": "1", "valve_order": "", "xv_limit": "V", "end_stops": "", "dn": "m/s^2",
    "load_force": "N", "disturbance": "m/s^2", "disturbance_hz": "Hz", "substeps": "", "Ps": "Pa", "Pr": "Pa",
}
OPTIONAL_FIELDS = ("Ps", "Pr", "load_force")
STRUCTURAL = ("friction", "valve_order", "substeps")
SWITCHES = ("valve_hz", "air_fraction", "p_laminar", "end_stops")
NOT_NUMERIC = STRUCTURAL + ("end_stops", "Ps", "Pr")


class Plant:
    """R runs of the cylinder advanced together; `geometry` is the cylinder of the model file.

    Options (keyword only; None, the default, leaves the configs' physics as it is):
    - `laminar_share`: the orifices' laminar region as a share of each run's pressure span,
      p_lam = laminar_share·(Ps − Pr) (of each step's supply when `advance` is given one), in
      place of the configs' `p_laminar`; 0 is the square-root law.
    - `beta_split` = (p_split, beta_below, beta_above) [Pa], each a number or one value a run: the
      effective bulk modulus of a chamber is beta_below while its pressure is below p_split and
      beta_above from there on, in place of the configs' constant `beta_e` (p_split = inf:
      beta_below throughout). It is a second constant-modulus model, not the air model: the
      configs must have no entrained air (`air_fraction` = 0).
    """

    def __init__(self, geometry: PlantParams, configs: Sequence[PlantConfig], *,
                 laminar_share: float | None = None,
                 beta_split: tuple[object, object, object] | None = None) -> None:
        if not configs:
            raise ValueError("no plant configurations")
        for name in STRUCTURAL:
            if len({getattr(c, name) for c in configs}) > 1:
                raise ValueError(f"runs of one batch must use the same {name}")
        for name in SWITCHES:
            if len({getattr(c, name) not in (None, False, 0.0) for c in configs}) > 1:
                raise ValueError(f"runs of one batch must agree on whether {name} is used")
        first = configs[0]
        g = geometry
        self.geometry = geometry
        self.n = len(configs)
        self.substeps = first.substeps
        self.lugre = first.friction == "lugre"
        self.ideal_valve = first.valve_hz is None
        self.first_order_valve = first.valve_order == 1
        self.constant_beta = first.air_fraction == 0.0
        self.sqrt_orifice = first.p_laminar == 0.0
        self.end_stops = first.end_stops
        self.disturbed = any(c.disturbance != 0.0 for c in configs)
        col = {f.name: np.array([float(getattr(c, f.name) or 0.0) for c in configs])
               for f in fields(PlantConfig) if f.name not in NOT_NUMERIC}
        self.inv_mass = 1.0 / col["mass"]
        self.b, self.Fc = col["b"], col["Fc"]
        self.Fs_extra = col["Fs"] - col["Fc"]
        self.inv_vstribeck = 1.0 / col["v_stribeck"]
        self.inv_vsmooth = 1.0 / np.where(col["v_smooth"] > 0, col["v_smooth"], 1.0)
        self.sigma0, self.sigma1 = col["sigma0"], col["sigma1"]
        self.Ctm = col["Ctm"]
        # Chamber quantities stacked as (2, R): row 0 the head end, row 1 the rod end.
        self.Cem = np.stack((col["Cem1"], col["Cem2"]))
        self.kq = np.stack((col["kq1"], col["kq2"]))
        self.area = np.array([[g.A1], [g.A2]])
        self.flow_sign = np.array([[1.0], [-1.0]])  # (2): Q1 enters chamber 1, Q2 leaves chamber 2
        self.vh = np.array([[g.Vh1], [g.Vh2]])
        self.rod_end = np.array([[False], [True]])
        self.beta = col["beta_e"]
        self.air = col["air_fraction"]
        self.p_lam2 = col["p_laminar"] ** 2
        wv = 2.0 * math.pi * col["valve_hz"]
        self.wv = wv
        self.wv2 = wv * wv
        self.two_zeta_wv = 2.0 * col["valve_damping"] * wv
        self.xv_limit = col["xv_limit"]
        self.dn = col["dn"]
        self.load_force = col["load_force"]
        self.Ps = np.array([g.Ps if c.Ps is None else float(c.Ps) for c in configs])
        self.Pr = np.array([g.Pr if c.Pr is None else float(c.Pr) for c in configs])
        if np.any(self.Ps <= self.Pr):
            raise ValueError("the supply pressure Ps must be above the return pressure Pr")
        self.dist = col["disturbance"]
        self.dist_w = 2.0 * math.pi * col["disturbance_hz"]
        self.stop_c = 2.0 * STOP_DAMPING_RATIO * np.sqrt(STOP_STIFFNESS * col["mass"])
        self.laminar_share = laminar_share
        if laminar_share is not None:
            if not laminar_share >= 0.0:
                raise ValueError(f"laminar_share must not be negative, got {laminar_share:g}")
            self.sqrt_orifice = laminar_share == 0.0
            self.p_lam2 = (laminar_share * (self.Ps - self.Pr)) ** 2
        self.beta_split = None
        if beta_split is not None:
            if not self.constant_beta:
                raise ValueError("beta_split replaces a constant beta_e: the runs must have no entrained air")
            split, below, above = (np.broadcast_to(np.asarray(a, dtype=float), (self.n,)) for a in beta_split)
            if not (np.all(below > 0.0) and np.all(above > 0.0)):
                raise ValueError("the bulk moduli of beta_split must be positive")
            self.beta_split = (split, below, above)

    def initial_state(self, x0: np.ndarray) -> np.ndarray:
        """At rest at x0 with the valve centred and the forces balanced: A1·P1 − A2·P2 + F_load = 0
        and P1 + P2 = Ps + Pr (the pressures a critically lapped valve settles to at null)."""
        g = self.geometry
        total = self.Ps + self.Pr
        state = np.zeros((STATE_SIZE, self.n))
        state[0] = np.broadcast_to(np.asarray(x0, dtype=float), (self.n,))
        state[2] = (g.A2 * total - self.load_force) / (g.A1 + g.A2)
        state[3] = (g.A1 * total + self.load_force) / (g.A1 + g.A2)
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

    def _root(self, dp: np.ndarray, p_lam2: np.ndarray | None = None) -> np.ndarray:
        """√ΔP of (3); with a laminar region, ΔP/(ΔP² + p_lam²)^¼ (smooth, odd: reverse flow).
        `p_lam2`: p_lam² of this step's supply (None: the runs' own)."""
        if self.sqrt_orifice:
            return np.sqrt(np.maximum(dp, 0.0))
        return dp / np.sqrt(np.sqrt(dp * dp + (self.p_lam2 if p_lam2 is None else p_lam2)))

    def _supply(self, supply: tuple[object, object] | None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Ps, Pr and p_lam² (None: the runs' own) of one step: the runs' own, or `supply`."""
        if supply is None:
            return self.Ps, self.Pr, None
        Ps, Pr = (np.asarray(a, dtype=float) for a in supply)
        if self.laminar_share is None or self.sqrt_orifice:
            return Ps, Pr, None
        return Ps, Pr, (self.laminar_share * (Ps - Pr)) ** 2

    def friction(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Friction force F_f of the states (7, R) and the bristle rate żf (0 for "smooth")."""
        v = s[1]
        r = v * self.inv_vstribeck
        stribeck = self.Fc + self.Fs_extra * np.exp(-r * r)
        if not self.lugre:
            return self.b * v + stribeck * np.tanh(v * self.inv_vsmooth), np.zeros_like(v)
        zf = s[6]
        dz = v - self.sigma0 * np.abs(v) * zf / stribeck
        return self.sigma0 * zf + self.sigma1 * dz + self.b * v, dz

    def derivative(self, t: float, s: np.ndarray, u: np.ndarray,
                   supply: tuple[object, object] | None = None) -> np.ndarray:
        """ds/dt of the states (7, R) under the valve command u [V] (equations (1)–(3)).

        `supply` = (Ps, Pr) [Pa], each a number or one value a run: this instant's supply and
        return pressures in place of the runs' own (in the orifice flows (3), the external leakage
        and, with `laminar_share`, the laminar region); they must keep Ps > Pr."""
        return self._derivative(t, s, u, self._supply(supply))

    def _derivative(self, t: float, s: np.ndarray, u: np.ndarray,
                    supply: tuple[np.ndarray, np.ndarray, np.ndarray | None]) -> np.ndarray:
        Ps, Pr, p_lam2 = supply
        g = self.geometry
        x1, x2 = s[0], s[1]
        p = s[2:4]
        out = np.empty_like(s)
        if self.ideal_valve:
            xv = u
            out[4:6] = 0.0
        elif self.first_order_valve:
            xv = s[4]  # a first-order lag of a command within ±xv_limit stays within it
            out[4] = self.wv * (u - xv)
            out[5] = 0.0
        else:
            xs, dxs = s[4], s[5]
            xv = np.minimum(np.maximum(xs, -self.xv_limit), self.xv_limit)
            out[4] = dxs
            out[5] = self.wv2 * (u - xs) - self.two_zeta_wv * dxs
        # (3): for xv ≥ 0 chamber 1 sees Ps − P1 and chamber 2 P2 − Pr; for xv < 0 the reverse.
        from_supply = (xv >= 0.0) != self.rod_end
        q = self.kq * xv * self._root(np.where(from_supply, Ps - p, p - Pr), p_lam2)
        friction, out[6] = self.friction(s)
        force = g.A1 * p[0] - g.A2 * p[1] - friction + self.load_force
        if self.end_stops:
            lo, hi = g.stroke
            if x1.min() < lo or x1.max() > hi:
                depth = np.minimum(x1 - lo, 0.0) + np.maximum(x1 - hi, 0.0)
                force -= np.where(depth != 0.0, STOP_STIFFNESS * depth + self.stop_c * x2, 0.0)
        acc = force * self.inv_mass + self.dn
        if self.disturbed:
            acc += self.dist * np.sin(self.dist_w * t)
        # (2): V1 = Vh1 + A1·x1, V2 = Vh2 − A2·x1; ±(Q − A·ẋ − Ctm·(P1 − P2)) − Cem·(P − Pr)
        volume = self.vh + self.flow_sign * self.area * x1
        net = self.flow_sign * (q - self.area * x2 - self.Ctm * (p[0] - p[1])) - self.Cem * (p - Pr)
        if self.beta_split is not None:
            split, below, above = self.beta_split
            beta = np.where(p < split, below, above)
        else:
            beta = self.beta if self.constant_beta else self.bulk_modulus(p)
        out[0] = x2
        out[1] = acc
        out[2:4] = beta / volume * net
        return out

    def advance(self, t: float, s: np.ndarray, u: np.ndarray, dt: float,
                supply: tuple[object, object] | None = None) -> np.ndarray:
        """The state after dt with u held (zero-order hold): `substeps` classical RK4 steps.
        `supply` = (Ps, Pr), held over dt like u: see `derivative`."""
        h = dt / self.substeps
        step = self._supply(supply)
        for i in range(self.substeps):
            ti = t + i * h
            k1 = self._derivative(ti, s, u, step)
            k2 = self._derivative(ti + h / 2, s + (h / 2) * k1, u, step)
            k3 = self._derivative(ti + h / 2, s + (h / 2) * k2, u, step)
            k4 = self._derivative(ti + h, s + h * k3, u, step)
            s = s + (h / 6) * (k1 + 2.0 * (k2 + k3) + k4)
            if not self.constant_beta:
                np.maximum(s[2:4], P_VAPOUR - P_ATM, out=s[2:4])
        return s
