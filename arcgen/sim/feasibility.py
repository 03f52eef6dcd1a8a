"""Can this valve make this rig follow this reference at all? A bound that no controller enters (over a
sweep's draws: arcgen.sweep.feasibility).

For a true rig (`PlantConfig` and the cylinder `PlantParams`) and a reference (x1d, ẋ1d, ẍ1d of
`Trajectory.evaluate`), along the reference:

- the force the chambers must produce, from the load equation (1) of `arcgen.hydraulics.plant`
  with the plant's own friction (`Plant.friction` at steady sliding, LuGre's bristles settled:
  żf = 0, zf = sign(v)·g(v)/σ0, so F_f = g(v)·sign(v) + b·v):
      F(t) = m·ẍd + F_f(ẋd) − F_load − m·(dn + d̃(t))      [= A1·P1 − A2·P2]
- the valve opening that makes that force at that speed with steady, incompressible flow, from
  the flows (3) with Q1 = A1·ẋ, Q2 = A2·ẋ and C = A1³/kq1² + A2³/kq2²:
      ẋd ≥ 0 (xv ≥ 0: Q1 = kq1·xv·√(Ps − P1), Q2 = kq2·xv·√(P2 − Pr)):
          xv = ẋd·√(C/(A1·Ps − A2·Pr − F)),   infeasible where A1·Ps − A2·Pr − F ≤ 0
      ẋd < 0 (xv < 0: Q1 = kq1·xv·√(P1 − Pr), Q2 = kq2·xv·√(Ps − P2)):
          xv = ẋd·√(C/(F − A1·Pr + A2·Ps)),   infeasible where F − A1·Pr + A2·Ps ≤ 0
  (A1·Ps − A2·Pr and A1·Pr − A2·Ps are the stall forces of each direction);
- the force the fully open valve makes at speed v, and the speed it allows under a force F:
      F_max(v) = A1·Ps − A2·Pr − C·v²/xv_full²   (v ≥ 0),   v_max(F) = xv_full·√((A1·Ps − A2·Pr − F)/C)
      F_min(v) = A1·Pr − A2·Ps + C·v²/xv_full²   (v ≤ 0),   v_max(F) = xv_full·√((F − A1·Pr + A2·Ps)/C)
  where xv_full is the largest opening the spool reaches: the command limit xv_max (the law clamps
  its command to it) when that is below the spool's travel xv_limit and the valve is ideal or of
  first order (a lag of a command within ±xv_max stays within it); xv_limit for a second-order
  valve, whose spool overshoots its command up to its travel.

The reference is followable exactly at t when |xv(t)| ≤ xv_full, i.e. |ẋd| ≤ v_max(F(t)). Where it
is not, the error bound is the lag of the best follower: a cylinder that is on the reference while
the valve can supply it; that, from the moment it cannot, pushes with the valve fully open,
m·v̇ = F_max(v) − F_f(v) + F_load + m·(dn + d̃) (its own acceleration limit at its own speed: once it
lags, it no longer accelerates as the reference does, so neither F(t) nor v_max(F(t)) is its own;
integrating |ẋd| − v_max(F(t)) instead over-states the lag, since a cylinder at v_max(F(t)) still
accelerates at ẍd and so moves past it: over the sweep's fast moves that integral reaches 12.5 mm
where the best follower, itself a steady-flow cylinder until it catches up, lags 4.95 mm at most);
and that rejoins the reference the instant it catches up, braking taken as unbounded (a throttled
meter-out can brake with any force). Its lag e_lb(t) ≥ 0
is a lower bound on |x1 − x1d| of any cylinder that starts on the reference at rest, is on it where
the reference begins to outrun it and does not lead it; the RMS of e_lb over the experiment's
sampling grid (t = k·Ts, k = 0 … round(duration/Ts), the loop's) bounds that run's RMS error. A
controller that anticipates, leaving early or lagging on purpose earlier to carry speed into the
outrun, could trade a smaller lag there for error elsewhere: the least RMS over all trajectories is
an optimal-control problem this module does not solve.

Assumptions and what each does to the bound:
- steady, incompressible flow. The oil's compressibility lets the piston outrun the orifices for a
  while: a chamber of largest volume V whose pressure falls over its whole span [Pr, Ps] gives up
  V·∫dP/β(P), so the piston may move that over A ahead of its steady flow (`compressibility_slack`:
  on the realistic swing arm 19 mm through the head end and 45 mm through the rod end with βe alone,
  24 and 55 mm with its entrained air). That worst case is larger than every lag bounded here, so a
  bound that subtracts it is zero throughout; it is not subtracted, and the bound is one of the
  incompressible rig. How much the compressible plant actually gains: `open_loop_check` pushes the
  numpy `Plant` fully open from the steady state at the first outrun of the fast move and finds it
  4.6–4.7 mm ahead of the steady follower after 0.4 s (3.5 t and 5 t; the follower travels 0.12 m),
  the size of the lags themselves. So on the compressible rig the bound is an estimate that the
  closed loop's measured errors check (tests/sim/test_feasibility.py: ARC's and DRC's fast-move RMS
  are several times the bound on heavy draws), and a verdict "beyond the limit" would need the slack's
  margin; "within the limit" (all the sweep's draws, see docs/beyond-the-paper.md) only gets stronger
  with it, since the slack can only lower the bound;
- the valve's own lag is left out by default: the spool at the full opening at once can only be
  faster than the real one (the bound stays a lower bound). `valve_lag=True` keeps a first-order
  valve's lag, the plant's own valve model, exactly (on the reference the spool's command
  xv + ẋv/ωv must stay within the full opening, and from where it does not the spool opens towards
  it at ωv): on the sweep's first-order valves (8–25 Hz) it raises the bound by about 5 %. A
  second-order valve's lag is always left out;
- leakage and the orifices' laminar region are left out: the laminar root ΔP/(ΔP² + p_lam²)^¼ is
  below √ΔP (less flow: left out, the bound stays lower), and the leakage of the realistic rig is
  Ctm·(P1 − P2) ≤ 2e-13·Ps ≈ 2e-6 m³/s, 0.35 % of the head-end flow at 0.3 m/s (mostly slowing an
  extension; its effect on the bound is below that share of it);
- friction at its steady sliding value (LuGre's bristles settle within σ0's pre-sliding travel,
  ~0.2 mm, a ms at these speeds); end stops are not reached by these references.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from arcgen.hydraulics.model import ModelSpec, PlantParams
from arcgen.hydraulics.plant import STATE_SIZE, Plant, PlantConfig
from arcgen.sim.trajectory import Trajectory

def full_opening(config: PlantConfig, xv_max: float) -> float:
    """The largest spool opening [V] of the rig under a law that clamps its command to ±xv_max
    (module docstring): min(xv_max, xv_limit) for an ideal or first-order valve, xv_limit for a
    second-order one."""
    if config.valve_hz is not None and config.valve_order == 2:
        return float(config.xv_limit)
    return float(min(xv_max, config.xv_limit))


@dataclass(frozen=True)
class Rigs:
    """R true rigs (one structure) as columns: the plant's own friction and the steady-flow constants."""

    geometry: PlantParams
    configs: tuple[PlantConfig, ...]
    xv_full: np.ndarray  # (R,) V
    plant: Plant

    @classmethod
    def of(cls, geometry: PlantParams, configs: Sequence[PlantConfig], xv_max: float) -> Rigs:
        return cls(geometry, tuple(configs), np.array([full_opening(c, xv_max) for c in configs]),
                   Plant(geometry, list(configs)))

    @property
    def mass(self) -> np.ndarray:
        return 1.0 / self.plant.inv_mass

    @property
    def C(self) -> np.ndarray:
        """A1³/kq1² + A2³/kq2² [N·s²/(m²·V²)·V²]: F = stall − C·(v/xv)² at steady flow."""
        g, kq = self.geometry, self.plant.kq
        return g.A1 ** 3 / kq[0] ** 2 + g.A2 ** 3 / kq[1] ** 2

    @property
    def push_stall(self) -> np.ndarray:
        """A1·Ps − A2·Pr [N]: the largest force towards +x1 (at rest, valve open)."""
        return self.geometry.A1 * self.plant.Ps - self.geometry.A2 * self.plant.Pr

    @property
    def pull_stall(self) -> np.ndarray:
        """A1·Pr − A2·Ps [N]: the largest force towards −x1 (negative)."""
        return self.geometry.A1 * self.plant.Pr - self.geometry.A2 * self.plant.Ps

    def friction(self, v: np.ndarray) -> np.ndarray:
        """The plant's friction F_f at steady sliding speed v (shape (..., R)): `Plant.friction` with
        the LuGre bristles settled (żf = 0)."""
        p = self.plant
        v = np.asarray(v, dtype=float)
        s: list[np.ndarray | None] = [None] * STATE_SIZE  # the rows `Plant.friction` reads: v and zf
        s[1] = np.broadcast_to(v, np.broadcast_shapes(v.shape, (p.n,)))
        if p.lugre:
            r = v * p.inv_vstribeck
            g = p.Fc + p.Fs_extra * np.exp(-r * r)
            s[6] = np.sign(v) * g / p.sigma0
        return p.friction(s)[0]

    def external(self, t: np.ndarray) -> np.ndarray:
        """F_load + m·(dn + d̃(t)) [N] (..., R): the forces on the rod other than the chambers' and friction."""
        p = self.plant
        t = np.asarray(t, dtype=float)[..., None]
        return p.load_force + self.mass * (p.dn + p.dist * np.sin(p.dist_w * t))

    def force_needed(self, t: np.ndarray, ref: np.ndarray) -> np.ndarray:
        """F(t) = m·ẍd + F_f(ẋd) − F_load − m·(dn + d̃) [N], (N, R), of a reference (N, ≥3)."""
        return self.mass * ref[:, 2:3] + self.friction(ref[:, 1:2]) - self.external(t)

    def opening_needed(self, v: np.ndarray, force: np.ndarray) -> np.ndarray:
        """The signed steady-state opening [V] that moves at v against `force` (module docstring);
        ±inf where the force is beyond that direction's stall force."""
        v = np.asarray(v, dtype=float)
        head = np.where(v >= 0.0, self.push_stall - force, force - self.pull_stall)
        with np.errstate(divide="ignore", invalid="ignore"):
            xv = v * np.sqrt(self.C / np.where(head > 0.0, head, np.nan))
        return np.where(head > 0.0, xv, np.where(v >= 0.0, np.inf, -np.inf))

    def speed_limit(self, force: np.ndarray, direction: np.ndarray) -> np.ndarray:
        """v_max [m/s] ≥ 0 of the fully open valve under `force`, towards sign(direction) (+: ≥ 0)."""
        head = np.where(direction >= 0.0, self.push_stall - force, force - self.pull_stall)
        return self.xv_full * np.sqrt(np.maximum(head, 0.0) / self.C)

    @property
    def valve_rate(self) -> np.ndarray:
        """(R,) ωv [1/s] of a first-order valve (its spool: ẋv = ωv·(u − xv)); inf for an ideal valve
        and for a second-order one (whose lag the bound leaves out)."""
        p = self.plant
        if p.ideal_valve or not p.first_order_valve:
            return np.full(p.n, np.inf)
        return p.wv

    def push(self, t: float, v: np.ndarray, direction: np.ndarray, opening: np.ndarray | None = None) -> np.ndarray:
        """ẍ [m/s²] of the cylinder at v with the valve open by |opening| (default: fully) towards
        `direction` (±1): the largest (+) or smallest (−) acceleration of steady flow; a speed against
        the push is braked at once (the caller clamps it to 0)."""
        head = self.C * (v / (self.xv_full if opening is None else np.abs(opening))) ** 2
        force = np.where(direction > 0.0, self.push_stall - head, self.pull_stall + head)
        return (force - self.friction(v) + self.external(np.asarray(t))) * self.plant.inv_mass


@dataclass(frozen=True)
class Bound:
    """The feasibility of one reference on R rigs, on the experiment's sampling grid (N samples)."""

    t: np.ndarray  # (N,) s
    force: np.ndarray  # (N, R) N: F(t) along the reference
    opening: np.ndarray  # (N, R) V: the steady opening it needs (±inf: beyond stall)
    speed_limit: np.ndarray  # (N, R) m/s: v_max(F(t)) in the reference's direction
    xv_full: np.ndarray  # (R,) V
    lag: np.ndarray  # (N, R) m: the best follower's lag e_lb ≥ 0

    @property
    def infeasible(self) -> np.ndarray:
        """(N, R): samples where the reference needs more than the full opening."""
        return np.abs(self.opening) > self.xv_full * (1.0 + 1e-12)

    @property
    def rms_mm(self) -> np.ndarray:
        """(R,) the RMS of the lag bound over the run's samples [mm]: a lower bound of its RMS error."""
        return np.sqrt(np.mean(self.lag ** 2, axis=0)) * 1e3

    @property
    def max_mm(self) -> np.ndarray:
        return np.max(self.lag, axis=0) * 1e3


def bound(rigs: Rigs, trajectory: Trajectory, dt: float, substeps: int = 4, valve_lag: bool = False) -> Bound:
    """F(t), the opening it needs, v_max(F(t)) and the best follower's lag (module docstring) of
    `trajectory` on every rig, on the grid k·dt (k = 0 … round(duration/dt)); the follower is
    integrated by RK4 at dt/substeps. `valve_lag`: with a first-order valve's own lag (`_follower_lag`)."""
    n = round(trajectory.duration / dt) + 1
    t = np.arange(n) * dt
    ref = trajectory.evaluate(t)
    force = rigs.force_needed(t, ref)
    speed = np.broadcast_to(ref[:, 1:2], force.shape)
    opening = rigs.opening_needed(speed, force)
    limit = rigs.speed_limit(force, np.where(speed >= 0.0, 1.0, -1.0))
    # nowhere near the limit on the sample grid (5 % to spare for what falls between samples): no lag
    near = np.abs(speed) > 0.95 * limit
    if valve_lag:
        finite = np.where(np.isfinite(opening), opening, 0.0)
        near |= np.abs(finite + np.gradient(finite, dt, axis=0) / rigs.valve_rate) > 0.9 * rigs.xv_full
    lag = _follower_lag(rigs, trajectory, t, substeps, valve_lag) if near.any() else np.zeros(force.shape)
    return Bound(t, force, opening, limit, rigs.xv_full, lag)


def _follower_lag(rigs: Rigs, trajectory: Trajectory, t: np.ndarray, substeps: int,
                  valve_lag: bool = False) -> np.ndarray:
    """The best follower's lag |x_f − x1d| at the samples t, (N, R).

    `valve_lag`: a first-order spool (ẋv = ωv·(u − xv), |u| ≤ xv_full) must also keep up with the
    opening the reference needs, xv(t): on the reference its command u = xv + ẋv/ωv stays within
    ±xv_full, and from where it would not the follower pushes with its spool opening towards full
    from xv(t) (xv_full + (xv(t) − xv_full)·exp(−ωv·τ)) instead of fully open at once. The spool
    itself is of the steady-flow model: the plant's first-order valve exactly."""
    dt = t[1] - t[0] if len(t) > 1 else 1.0
    h = dt / substeps
    fine = np.arange((len(t) - 1) * substeps + 1) * h
    ref = trajectory.evaluate(fine)
    xd, vd = ref[:, 0], ref[:, 1]
    force = rigs.force_needed(fine, ref)
    direction = np.where(vd >= 0.0, 1.0, -1.0)[:, None]
    # the reference outruns the valve where its speed is beyond v_max(F) in its direction
    outrun = (vd[:, None] != 0.0) & (np.abs(vd)[:, None] > rigs.speed_limit(force, direction) * (1.0 + 1e-12))
    rate = rigs.valve_rate if valve_lag else np.full(len(rigs.configs), np.inf)
    needed = np.zeros(force.shape)
    if np.isfinite(rate).any():
        opening = rigs.opening_needed(np.broadcast_to(vd[:, None], force.shape), force)
        needed = np.clip(np.where(np.isfinite(opening), opening, 0.0), -rigs.xv_full, rigs.xv_full)
        command = needed + np.gradient(needed, h, axis=0) / rate
        outrun |= (vd[:, None] != 0.0) & (np.abs(command) > rigs.xv_full * (1.0 + 1e-12))
    any_outrun = np.flatnonzero(outrun.any(axis=1))
    r = len(rigs.configs)
    lag = np.zeros((len(fine), r))
    lagging = np.zeros(r, dtype=bool)
    x = np.zeros(r)
    v = np.zeros(r)
    side = np.zeros(r)  # the push's direction while lagging
    spool = np.zeros(r)  # the follower's spool opening at the start of the step (valve_lag)
    k = 0
    while k < len(fine) - 1:
        if not lagging.any():
            later = any_outrun[any_outrun >= k]
            if not len(later):
                break
            k = int(later[0])
        start = outrun[k] & ~lagging
        x[start], v[start], side[start] = xd[k], vd[k], direction[k, 0]
        spool[start] = needed[k, start]
        lagging |= start
        target = side * rigs.xv_full

        def acc(ti: float, vi: np.ndarray, tau: float) -> np.ndarray:
            opening = np.where(np.isfinite(rate), target + (spool - target) * np.exp(-np.minimum(rate, 1e300) * tau), target)
            opening = np.where(np.abs(opening) > 1e-9 * rigs.xv_full, opening, 1e-9 * rigs.xv_full)
            return rigs.push(ti, np.where(side * vi < 0.0, 0.0, vi), side, opening)

        v0 = np.where(side * v < 0.0, 0.0, v)
        k1 = acc(fine[k], v0, 0.0)
        k2 = acc(fine[k] + h / 2, v0 + h / 2 * k1, h / 2)
        k3 = acc(fine[k] + h / 2, v0 + h / 2 * k2, h / 2)
        k4 = acc(fine[k] + h, v0 + h * k3, h)
        spool = target + (spool - target) * np.exp(-rate * h)
        x_new = x + h * (v0 + h / 6 * (k1 + k2 + k3))
        v_new = v0 + h / 6 * (k1 + 2 * (k2 + k3) + k4)
        x, v = np.where(lagging, x_new, x), np.where(lagging, v_new, v)
        k += 1
        behind = side * (xd[k] - x)
        caught = lagging & (behind <= 0.0)
        lagging &= ~caught
        lag[k] = np.where(lagging, behind, 0.0)
    return lag[::substeps]


def compressibility_slack(geometry: PlantParams, config: PlantConfig) -> tuple[float, float]:
    """The displacement [m] each chamber's stored oil allows beyond steady flow, head end and rod end:
    V_max·∫_{Pr}^{Ps} dP/β(P) / A with the plant's bulk modulus (entrained air included) and the
    chamber's largest volume over the stroke."""
    plant = Plant(geometry, [config])
    p = np.linspace(plant.Pr[0], plant.Ps[0], 2001)
    inv = 1.0 / plant.bulk_modulus(p)
    stored = float(np.sum((inv[1:] + inv[:-1]) / 2.0 * np.diff(p)))  # ∫dP/β, trapezoids
    lo, hi = geometry.stroke
    v1, v2 = geometry.Vh1 + geometry.A1 * hi, geometry.Vh2 - geometry.A2 * lo
    return v1 * stored / geometry.A1, v2 * stored / geometry.A2


def open_loop_check(spec: ModelSpec, config: PlantConfig, trajectory: Trajectory, duration: float = 0.4
                    ) -> tuple[float, float]:
    """How far the compressible plant itself outruns the steady follower: from the first sample where
    the reference outruns the valve, the numpy `Plant` (valve at the full opening, spool already
    there, pressures at their steady values) and the steady follower pushed from the same state, for
    `duration` s. Returns (the largest lead of the plant over the follower [m], the follower's travel
    over that time [m])."""
    dt = spec.controller.Ts
    rigs = Rigs.of(spec.plant, [config], spec.controller.xv_max)
    b = bound(rigs, trajectory, dt)
    out = np.flatnonzero(b.infeasible[:, 0] & (b.t > 0))
    if not len(out):
        return 0.0, 0.0
    t0 = b.t[out[0]]
    xd, vd, ad = trajectory.evaluate(np.array([t0]))[0, :3]
    side = 1.0 if vd >= 0 else -1.0
    xv = side * rigs.xv_full
    plant = Plant(spec.plant, [dataclasses.replace(config, valve_hz=None, end_stops=False)])
    g = spec.plant
    q = (abs(vd) / xv) ** 2
    s = np.zeros((STATE_SIZE, 1))
    s[0], s[1] = xd, vd
    if side > 0:  # the steady pressures of the push at vd
        s[2] = plant.Ps - q * (g.A1 / plant.kq[0]) ** 2
        s[3] = plant.Pr + q * (g.A2 / plant.kq[1]) ** 2
    else:
        s[2] = plant.Pr + q * (g.A1 / plant.kq[0]) ** 2
        s[3] = plant.Ps - q * (g.A2 / plant.kq[1]) ** 2
    if plant.lugre:
        r = vd * plant.inv_vstribeck
        s[6] = side * (plant.Fc + plant.Fs_extra * np.exp(-r * r)) / plant.sigma0
    x_f, v_f = xd, vd
    h = dt / 4
    lead, steps = 0.0, round(duration / dt)
    for k in range(steps):
        s = plant.advance(t0 + k * dt, s, np.array([xv]), dt)
        for i in range(4):
            a = rigs.push(t0 + k * dt + i * h, np.array([v_f]), np.array([side]))[0]
            x_f, v_f = x_f + h * v_f + h * h / 2 * a, v_f + h * a
        lead = max(lead, side * (float(s[0, 0]) - x_f))
    return lead, abs(x_f - xd)


def threshold_mass(spec: ModelSpec, config: PlantConfig, trajectory: Trajectory, low: float = 100.0,
                   high: float = 1.0e5, tol: float = 0.1) -> float:
    """The least mass [kg] of `config`'s rig at which `trajectory` needs more than the full opening
    somewhere on its sampling grid (bisection to `tol`; inf if not even at `high`)."""
    def infeasible(m: float) -> bool:
        rigs = Rigs.of(spec.plant, [dataclasses.replace(config, mass=m)], spec.controller.xv_max)
        n = round(trajectory.duration / spec.controller.Ts) + 1
        t = np.arange(n) * spec.controller.Ts
        ref = trajectory.evaluate(t)
        return bool(np.any(np.abs(rigs.opening_needed(ref[:, 1:2], rigs.force_needed(t, ref))) > rigs.xv_full))

    if not infeasible(high):
        return float("inf")
    while high - low > tol:
        mid = (low + high) / 2.0
        low, high = (low, mid) if infeasible(mid) else (mid, high)
    return high
