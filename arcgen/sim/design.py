"""`arcgen design MODEL.yaml --out DESIGNED.yaml`: kp, k2, k3 chosen from the loop's margins.

The gains are chosen to make the tracking as fast as the valve allows at every corner of what the
model leaves unknown (arcgen.sim.loopcheck: θ1 and θ3 at their bounds and θ1 nominal, at rest and
cruising both ways, over the valves asked for), with the phase margin `--phase-margin` (40° by
default) and no growing mode at each.

What "as fast" means. The backstepping design makes each error decay at its own rate: e1 at kp
once z2 = 0, z2 at k2·θ1/θ1min ≥ k2, z3 at k3·θ3/θ3min ≥ k3 (ARC_SPEC §4: the bounds multiply
k2 and k3; with the valve step, z4 at k4). The slowest of kp, k2, k3 (, k4) is the rate the tracking
error is guaranteed at every corner, so the design maximises ω = the least of them: on the ray
where all are ω, bisected in
log ω until the margin at the worst corner is the target (the margins fall as each gain rises,
which the final check confirms). Then the margin left at the corners is used once more, gain by
gain (kp, then k2, then k3), each raised as far as the margins allow: the stiffer loop against
disturbances, at the same guaranteed rate.

How it is fast. The loop of each corner without the law (A, B and M = ∂y/∂x of
arcgen.sim.linear.loop_plant) does not depend on the gains and is computed once; the law is
derived once with kp, k2, k3 as symbols (the same derivation as a build, `arc_law(spec, gains)`)
and evaluated numerically for its ∂xv/∂y at the operating points of each candidate. A candidate
is checked first at the corners that failed before (most fail there), then at all of them.

When no ω of the grid from OMEGA_LOW to OMEGA_HIGH passes, the command refuses in one line naming
the corner. When the corner
that limits is at a θ bound (θ1max or θ3max: there the bounds amplify k2 or k3 by θmax/θmin), the
report says that the bounds, not the gains, are what limits. The designed file is then built and
its generated step checked at every corner: the margins printed are the generated code's.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from arcgen.sim.loopcheck import CornerMargins, CornerPlants, LoopCheck, corners, valves_of
from arcgen.hydraulics.gains import VALVE_GAINS
from arcgen.hydraulics.gains import path as gain_path
from arcgen.hydraulics.model import ModelError, ModelSpec, ValveSpec

DEFAULT_PHASE_MARGIN = 40.0  # degrees
OMEGA_LOW = 1.0  # 1/s: below this the design refuses
OMEGA_HIGH = 2000.0  # 1/s: the bracket's top
TOLERANCE = 0.01  # relative, of the bisection in ω
GRID_POINTS = 24  # log-spaced ω from OMEGA_LOW to OMEGA_HIGH (each step ×1.39)
RAISE_TOLERANCE = 0.03  # relative, of raising one gain
RAISE_LIMIT = 4.0  # a single gain is raised to at most this multiple of ω
GAINS = ("kp", "k2", "k3")
DEFAULT_DAMPINGS = (0.7, 1.0)  # of a second-order valve the model file does not describe


class DesignError(ModelError):
    """No gains reach the target; one line naming the limiting corner. `reachable`: the most phase
    margin the grid reached at every corner (None when every gain leaves a growing mode)."""

    def __init__(self, message: str, reachable: float | None = None) -> None:
        super().__init__(message)
        self.reachable = reachable


@dataclass(frozen=True)
class Design:
    """The chosen gains, the margins at every corner with them, and what limits them."""

    gains: dict[str, float]
    omega: float
    check: LoopCheck
    phase_margin: float
    limiting: CornerMargins
    bounds_limit: str | None  # a sentence when a θ bound's corner limits, else None
    evaluations: int


# the rays of the valve step's gains, (k4/ω[, k5/ω]), by how many there are (none: the paper's law)
VALVE_RAYS = {0: ((),), 1: ((1.0,), (2.0,), (3.0,)), 2: ((1.0, 1.0), (1.0, 3.0), (2.0, 4.0), (3.0, 8.0))}
# faster inner steps, tried in this order when the design on VALVE_RAYS does not settle on the simulated
# rig (arcgen.sim.rigcheck): a larger k4 leaves less of the rate u̇dc cannot see in z4, which the
# adaptation otherwise follows (docs/beyond-the-paper.md)
SETTLING_RAYS = {0: (), 1: ((4.0,), (6.0,)), 2: ((4.0, 12.0), (6.0, 18.0))}


def gain_names(spec: ModelSpec) -> tuple[str, ...]:
    """The gains a design chooses: kp, k2, k3, and the valve step's when it is on: k4, and k5 with a
    second-order valve (its step 4)."""
    if spec.controller.valve_step is None:
        return GAINS
    second = spec.plant.valve is not None and spec.plant.valve.order == 2
    return GAINS + VALVE_GAINS[: 2 if second else 1]


@dataclass(frozen=True)
class _State:
    name: str
    init: np.ndarray


class _Result:
    """The outputs `arcgen.sim.linear.law_linear` reads of a law's step_batch."""

    def __init__(self, values: dict[str, np.ndarray]) -> None:
        self.__dict__.update(values)


class ParametricLaw:
    """The law's unsaturated command and its own states' next values as functions of its input
    arrays and the gains, derived once (the same derivation as a build, `arc_law(spec, gains)`).

    `rates`: adaptation rates gamma<i> to take as gains too. The paper's command does not depend on Γ
    with θ̂ frozen, but the valve step's does: its ẋvd takes θ̂'s unprojected rate Γ·τ (docs/valve_step.md),
    so a search over Γ (`arcgen tune --phase-margin`) must see each candidate's Γ, not the model file's."""

    def __init__(self, spec: ModelSpec, rates: Sequence[str] = ()) -> None:
        import sympy as sp
        from sympy.printing.pycode import PythonCodePrinter

        from arcgen.hydraulics.arc import arc_law, law_gains

        self.gains = gain_names(spec) + tuple(rates)
        symbols = sp.symbols(self.gains, real=True, positive=True)
        law = arc_law(spec, law_gains(spec, dict(zip(self.gains, symbols))))
        step = law.step
        # the arrays as the step takes them; θ̂ (the first state) is frozen in a linearisation, the
        # others (a spool estimate) are the law's own dynamics
        self.input_names = tuple(a.name for a in step.inputs)
        self.entries = {a.name: tuple(str(s) for s in a.symbols) for a in step.inputs}
        self.states = tuple(_State(st.name, np.array(st.init, dtype=float)) for st in step.states)
        arrays = [a.symbols for a in step.inputs]
        targets = {"xv_raw": law.outputs["xv_raw"]}
        for st in step.states[1:]:
            targets[f"{st.name}_next"] = [law.outputs[n] for n in st.next_outputs]
        # the law's named quantities in order, each one Python statement (math functions only): the
        # chain of definitions a build lowers, evaluated as it stands rather than expanded
        printer = PythonCodePrinter({"fully_qualified_modules": True, "standard": "python3"})
        flat = [s for group in arrays for s in group]
        names = {v: f"_v{i}" for i, v in enumerate([*flat, *symbols])}
        lines, known = [], dict(names)
        for i, (symbol, expr) in enumerate([*law.guards.items(), *law.derivation.definitions.items()]):
            known[symbol] = f"_q{i}"
            lines.append(f"    _q{i} = {printer.doprint(expr.xreplace({k: sp.Symbol(v) for k, v in known.items()}))}")

        def text(expr) -> str:
            return printer.doprint(expr.xreplace({k: sp.Symbol(v) for k, v in known.items()}))

        results = ", ".join(f"[{', '.join(text(e) for e in value)}]" if isinstance(value, list) else text(value)
                            for value in targets.values())
        source = (f"def outputs({', '.join(names.values())}):\n" + "\n".join(lines)
                  + f"\n    return ({results},)\n")
        namespace: dict = {"math": math}
        exec(compile(source, f"<{spec.name} outputs(gains)>", "exec"), namespace)  # noqa: S102 - printed by sympy from the law
        self._function = namespace["outputs"]
        self._targets = tuple(targets)
        self.theta0 = np.array(spec.theta0, dtype=float)

    def at(self, gains: dict[str, float]):
        """The law at these gains, with `step_batch(**arrays)` of rows, as arcgen.sim.linear reads it."""
        k = tuple(gains[g] for g in self.gains)
        law = self

        class AtGains:
            input_names, entries, states, theta0 = law.input_names, law.entries, law.states, law.theta0

            @staticmethod
            def step_batch(**arrays: np.ndarray) -> _Result:
                rows = zip(*(np.asarray(arrays[n], dtype=float) for n in law.input_names))
                values = [law._function(*(v for a in row for v in a), *k) for row in rows]
                return _Result({name: np.array([v[i] for v in values], dtype=float)
                                for i, name in enumerate(law._targets)})

        return AtGains


def design_valves(spec: ModelSpec, bandwidth: tuple[float, float] | None, orders: Sequence[int] | None,
                  damping: tuple[float, float] | None) -> tuple[tuple[ValveSpec, ...], bool]:
    """The valves at whose corners the design holds: every combination of the bandwidth range's
    ends, the orders and (order 2) the damping range's ends; by default the model file's valve."""
    declared, given = valves_of(spec)
    base = declared[0]
    bands = sorted(set(bandwidth)) if bandwidth else [base.bandwidth]
    orders = sorted(set(orders)) if orders else [base.order]
    if damping:
        dampings = sorted(set(damping))
    elif base.order == 2:
        dampings = [base.damping]
    else:
        dampings = list(DEFAULT_DAMPINGS)
    valves = []
    for order in orders:
        for hz in bands:
            valves += [ValveSpec(1, hz)] if order == 1 else [ValveSpec(2, hz, z) for z in dampings]
    return tuple(valves), given or bool(bandwidth or orders)


class Search:
    """Margins of candidate gains at the corners, the failing corners first. Its corner plants and the
    law with symbolic gains cost most of a design; one search serves designs for several targets (the
    target is each question's). `evaluations` counts the candidates asked about."""

    def __init__(self, spec: ModelSpec, valves: Sequence[ValveSpec], rates: Sequence[str] = ()) -> None:
        self.spec = spec
        self.plants = CornerPlants(spec, corners(spec, valves))
        self.law = ParametricLaw(spec, rates)
        self.gains = self.law.gains
        self.active: list[int] = []
        self.evaluations = 0

    def rows(self, gains: dict[str, float]) -> list[np.ndarray]:
        return self.plants.law_rows(self.law.at(gains))

    def passes(self, gains: dict[str, float], target: float) -> tuple[bool, int]:
        """(every corner holds the phase margin `target`, the first corner that does not or the worst
        one). The corners that failed before are tried first (the answer does not depend on the order)."""
        self.evaluations += 1
        rows = self.rows(gains)
        order = self.active + [i for i in range(len(self.plants.corners)) if i not in self.active]
        for i in order:  # a growing mode fails at once, before any margin is computed
            if not self.plants.stable(i, rows[i]):
                if i not in self.active:
                    self.active.insert(0, i)
                return False, i
        worst, worst_key = order[0], None
        for i in order:
            result = CornerMargins(self.plants.corners[i], self.plants.margins(i, rows[i]))
            if not result.margins.stable or result.phase_margin < target:
                if i not in self.active:
                    self.active.insert(0, i)
                return False, i
            if worst_key is None or result.badness() > worst_key:
                worst, worst_key = i, result.badness()
        return True, worst

    def table(self, gains: dict[str, float]) -> LoopCheck:
        rows = self.rows(gains)
        return LoopCheck(tuple(CornerMargins(c, self.plants.margins(i, rows[i]))
                               for i, c in enumerate(self.plants.corners)), valve_declared=True)


def _largest(test: Callable[[float], bool], low: float, high: float, tolerance: float = TOLERANCE) -> float:
    """The largest x in [low, high] with test(x) (test(low) holds), to `tolerance`, by bisection in log x."""
    if test(high):
        return high
    while high / low > 1.0 + tolerance:
        middle = math.sqrt(low * high)
        if test(middle):
            low = middle
        else:
            high = middle
    return low


def round_down(value: float) -> float:
    """`value` to 3 significant digits, rounded towards zero (a gain rounded down keeps its margin)."""
    scale = 10.0 ** (math.floor(math.log10(value)) - 2)
    return math.floor(value / scale + 1e-9) * scale


def design(spec: ModelSpec, valves: Sequence[ValveSpec], phase_margin: float = DEFAULT_PHASE_MARGIN,
           progress: Callable[[str], None] = lambda _: None, search: Search | None = None,
           rays: Sequence[tuple[float, ...]] | None = None) -> Design:
    """kp, k2, k3 for `spec` at every corner of `valves` (module docstring); DesignError when even
    ω = OMEGA_LOW does not reach `phase_margin`. `search`: one made for the same spec and valves
    before (a design for another target), else a new one. `rays`: the valve step's rays to search
    (default VALVE_RAYS)."""
    if search is None:
        search = Search(spec, valves)
    asked = search.evaluations

    def passes(gains: dict[str, float]) -> bool:
        return search.passes(gains, phase_margin)[0]

    progress(f"design: {len(search.plants.corners)} corners ({len(valves)} valve(s) × 3 θ1 × 2 θ3 × 3 speeds), "
             f"target phase margin {phase_margin:g}°")

    names = search.gains
    # the valve step's inner gains on rays k4 = r4·ω, k5 = r5·ω (its steps want to be faster than the
    # outer ones); the paper's law has the one ray kp = k2 = k3 = ω
    rays = tuple(VALVE_RAYS[len(names) - len(GAINS)] if rays is None else rays)

    def on_ray(omega: float, ray: tuple[float, ...]) -> dict[str, float]:
        return {**dict.fromkeys(GAINS, omega), **{n: r * omega for n, r in zip(names[len(GAINS):], ray)}}

    # the loop can fail at low gains too (the model-based terms with θ̂ far from a corner's θ need
    # feedback to hold them), so the largest feasible ω is found on a grid, then bisected above it
    grid = [float(w) for w in np.geomspace(OMEGA_LOW, OMEGA_HIGH, GRID_POINTS)]
    tops = []
    for ray in rays:
        top = next((k for k in range(GRID_POINTS - 1, -1, -1) if passes(on_ray(grid[k], ray))), None)
        if top is not None:
            tops.append((top, -rays.index(ray), ray))
    if not tops:  # the best the grid reaches, for the message
        tables = [(search.table(on_ray(w, ray)).worst, w, ray) for ray in rays
                  for w in grid[::2 if len(rays) == 1 else 3]]
        best, omega, ray = min(tables, key=lambda item: item[0].badness())
        raise DesignError(no_design(spec, phase_margin, best, omega, dict(zip(names[len(GAINS):], ray))),
                          best.phase_margin if best.margins.stable else None)
    top, _, ray = max(tops)

    def equal(omega: float) -> bool:
        return passes(on_ray(omega, ray))

    omega = _largest(equal, grid[top], grid[min(top + 1, GRID_POINTS - 1)])
    gains = {n: round_down(v) for n, v in on_ray(omega, ray).items()}
    inner = "".join(f", {n} = {r:g}·ω" for n, r in zip(names[len(GAINS):], ray))
    progress(f"design: kp = k2 = k3 = ω = {gains['kp']:.3g} 1/s{inner} ({search.evaluations - asked} evaluations)")
    for name in names:  # the margin left, gain by gain
        def raised(value: float, name: str = name) -> bool:
            return passes({**gains, name: value})

        gains[name] = round_down(_largest(raised, gains[name], RAISE_LIMIT * gains[name], RAISE_TOLERANCE))
    progress("design: " + ", ".join(f"{n} = {v:.3g}" for n, v in gains.items())
             + f" 1/s after raising each ({search.evaluations - asked} evaluations)")
    check = search.table(gains)
    limiting = check.worst
    return Design(gains=gains, omega=min(gains.values()), check=check, phase_margin=phase_margin,
                  limiting=limiting, bounds_limit=bounds_sentence(spec, limiting), evaluations=search.evaluations - asked)


def no_design(spec: ModelSpec, phase_margin: float, best: CornerMargins, omega: float,
              inner: dict[str, float] | None = None) -> str:
    """The refusal: no gains on the grid's rays reach the target; the most they reach, and where."""
    m = best.margins
    at = "".join(f", {n} = {r * omega:.3g}" for n, r in (inner or {}).items())
    if not m.stable:
        reached = "every gain leaves a growing mode"
        ask = "a faster valve or narrower θ bounds would help"
    else:
        reached = f"the most is {best.phase_margin:.1f}° at kp = k2 = k3 = {omega:.3g}{at} 1/s"
        ask = (f"ask for --phase-margin {math.floor(best.phase_margin)} or less, or narrow the θ bounds"
               if best.phase_margin >= 1.0 else "a faster valve or narrower θ bounds would help")
    return (f"{spec.name}: no gains kp = k2 = k3 from {OMEGA_LOW:g} to {OMEGA_HIGH:g} 1/s reach a {phase_margin:g}° "
            f"phase margin at every corner: {reached}, limited at {best.corner.label()}; {ask}")


def bounds_sentence(spec: ModelSpec, limiting: CornerMargins) -> str | None:
    """What the θ bounds do at the limiting corner, when it is at θ1max or θ3max."""
    t1, t3 = spec.controller.theta[0], spec.controller.theta[2]
    parts = []
    if limiting.corner.theta1 == "max":
        parts.append(f"θ1max/θ1min = {t1.max / t1.min:.2f} (k2 acts {t1.max / t1.min:.2f}× faster there)")
    if limiting.corner.theta3 == "max":
        parts.append(f"θ3max/θ3min = {t3.max / t3.min:.2f} (k3 acts {t3.max / t3.min:.2f}× faster there)")
    if not parts:
        return None
    return ("the θ bounds, not the gains, limit the design: its worst corner is at "
            + " and ".join(parts) + "; a narrower range would allow faster gains")


def designed_model(text: str, source: str, result: Design, valves: Sequence[ValveSpec]) -> str:
    """The model file's text with kp, k2, k3 replaced (each with a comment of the margin reached)."""
    from arcgen.hydraulics.model_text import replace

    worst = result.check.worst
    margin = worst.margins.phase_margin_deg
    reached = "no crossover above 3 Hz" if margin is None else f"worst phase margin {margin:.1f}°"
    comment = f"arcgen design: {reached} at {worst.corner.label()}"
    values = {gain_path(name): (f'"{value:.3g} 1/s"', comment) for name, value in result.gains.items()}
    header = (f"Gains {', '.join(result.gains)} chosen by `arcgen design` for a phase margin of at least {result.phase_margin:g}° "
              f"and no growing mode at {len(result.check.rows)} corners:\n"
              f"θ1 min/nominal/max × θ3 min/max × at rest and ±0.3 m/s × valves "
              f"{'; '.join(v.describe() for v in valves)}.")
    if result.bounds_limit:
        header += "\n" + result.bounds_limit[0].upper() + result.bounds_limit[1:] + "."
    return replace(text, values, header, source)


def parse_range(text: str, kind: str, what: str) -> tuple[float, float]:
    """LO..HI (or one value) with optional units of `kind`; ValueError with one line."""
    from arcgen.hydraulics.numbers import number_or_quantity
    from arcgen.hydraulics.units import UnitError, to_si

    parts = text.split("..")
    if len(parts) > 2 or not all(p.strip() for p in parts):
        raise ValueError(f"{what} {text!r}: expected LO..HI or one value")
    try:
        values = [to_si(number_or_quantity(p), kind) for p in parts]
    except UnitError as exc:
        raise ValueError(f"{what} {text!r}: {exc}") from None
    lo, hi = values[0], values[-1]
    if not 0.0 < lo <= hi:
        raise ValueError(f"{what} {text!r}: needs 0 < LO <= HI")
    return lo, hi
