"""`arcgen new --out MODEL.yaml`: a model file from the numbers a cylinder's and a valve's datasheets give.

Asked (as options, or at a prompt when a terminal is attached): bore, rod, stroke, supply pressure,
moving mass and its range, the valve's rated flow (at its rated drop and signal) and bandwidth.
Everything else is a stated rule, written into the file as a comment beside the value:

- areas from bore and rod; the stroke centred on x1 = 0; each chamber's volume at x1 = 0 is half
  its swept volume plus a dead volume (hoses, manifold) of DEAD_FRACTION of the swept volume;
- the flow gains from the rated flow (the datasheet's convention: the rated drop across the valve,
  half per land), the valve's order and bandwidth as `plant.valve`;
- βe nominal NOMINAL_BETA_E with the range BETA_E_RANGE (ARC_SPEC §4's bounds for the paper's
  oil); no friction or leakage in the controller's model (as in the paper's experiment);
- scaling Sc3 = (Ps − Pr)/4 (scaled pressures of order one) and Sc4 so that θ3 = 1 at the
  nominal βe: the law is the same for any scaling once the θ bounds follow it; these make the
  scaled quantities of order one;
- the controller: Ts = 1 ms, the paper's gains kp = k2 = k3 = 19 1/s as a start for `arcgen
  design`, θ from `controller.uncertainty` (the mass range, βe's) with the paper's adaptation
  (θ1 and θ2 adapted, γ 0.01 and 0.08), xv_max the rated signal.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from arcgen.codegen.cnames import NAME_PATTERN
from arcgen.hydraulics.model import ModelError, parse_model
from arcgen.hydraulics.numbers import number_or_quantity
from arcgen.hydraulics.units import UnitError, to_si

DEAD_FRACTION = 0.1
NOMINAL_BETA_E = 2.71e8  # Pa, the paper's identified value
BETA_E_RANGE = (2.0e8, 5.0e8)  # Pa, ARC_SPEC §4
DEFAULT_MASS_RANGE = (0.5, 2.0)  # × the moving mass, when no range is given

# (option, kind, prompt, default text or None when required)
QUESTIONS = (
    ("bore", "length", "piston diameter (e.g. 63 mm)", None),
    ("rod", "length", "rod diameter (e.g. 36 mm)", None),
    ("stroke", "length", "stroke (e.g. 500 mm)", None),
    ("supply", "pressure", "supply pressure Ps (e.g. 200 bar)", None),
    ("return_pressure", "pressure", "return pressure Pr", "0 bar"),
    ("mass", "mass", "moving mass (e.g. 800 kg)", None),
    ("mass_min", "mass", "lightest moving mass the controller must hold", None),
    ("mass_max", "mass", "heaviest moving mass the controller must hold", None),
    ("rated_flow", "flow", "valve rated flow (e.g. 40 l/min)", None),
    ("rated_drop", "pressure", "valve rated pressure drop, across the valve", "70 bar"),
    ("rated_signal", "voltage", "valve rated signal", "10 V"),
    ("valve_bandwidth", "frequency", "valve bandwidth (-3 dB or natural frequency, e.g. 20 Hz)", None),
    ("valve_order", "number", "valve order: 1 (first-order lag) or 2 (second-order)", "1"),
    ("valve_damping", "number", "damping ratio of a second-order valve", "0.7"),
)


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "new", help="write a model file from a cylinder's and a valve's datasheet numbers",
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Values take units (\"63 mm\", \"200 bar\", \"40 l/min\"); a missing value is asked for when a "
               "terminal is attached, else refused in one line.")
    parser.add_argument("--out", type=Path, required=True, metavar="MODEL.yaml", help="the model file to write")
    parser.add_argument("--name", help="the model's name, a C identifier (default: from the file name)")
    for option, _, prompt, default in QUESTIONS:
        parser.add_argument(f"--{option.replace('_', '-')}", dest=option,
                            help=prompt + ("" if default is None else f" (default: {default})"))
    parser.set_defaults(func=run)


def _ask(args: argparse.Namespace, interactive: bool) -> dict[str, float]:
    values: dict[str, float] = {}
    for option, kind, prompt, default in QUESTIONS:
        text = getattr(args, option)
        if text is None and option in ("mass_min", "mass_max") and "mass" in values:
            factor = DEFAULT_MASS_RANGE[0 if option == "mass_min" else 1]
            text = f"{factor * values['mass']!r} kg" if not interactive else None
            default = f"{factor * values['mass']:.4g} kg"
        if option == "valve_damping" and values.get("valve_order") == 1:
            continue
        if text is None and interactive:
            answer = input(f"{prompt}{'' if default is None else f' [{default}]'}: ").strip()
            text = answer or default
        if text is None:
            text = default
        flag = f"--{option.replace('_', '-')}"
        if text is None:
            raise ModelError(f"{flag}: missing ({prompt})")
        try:
            values[option] = to_si(number_or_quantity(text), kind)
        except (UnitError, ValueError) as exc:
            raise ModelError(f"{flag}: {exc}") from None
    return values


def model_text(name: str, v: dict[str, float]) -> str:
    """The model file for the values `v` (SI) of QUESTIONS (module docstring)."""
    for key in ("bore", "stroke", "supply", "mass", "rated_flow", "rated_drop", "rated_signal", "valve_bandwidth"):
        if not v[key] > 0:
            raise ModelError(f"--{key.replace('_', '-')}: must be positive, got {v[key]:g}")
    if not 0 < v["rod"] < v["bore"]:
        raise ModelError(f"--rod: must be positive and below the bore ({v['bore']:g} m), got {v['rod']:g} m")
    if not v["supply"] > v["return_pressure"]:
        raise ModelError("--supply: must be above the return pressure")
    if not 0 < v["mass_min"] <= v["mass"] <= v["mass_max"]:
        raise ModelError(f"--mass-min, --mass-max: need 0 < min <= mass <= max, got {v['mass_min']:g}, "
                         f"{v['mass']:g}, {v['mass_max']:g} kg")
    order = v["valve_order"]
    if order not in (1.0, 2.0):
        raise ModelError(f"--valve-order: must be 1 or 2, got {order:g}")
    a1 = math.pi * v["bore"] ** 2 / 4.0
    a2 = math.pi * (v["bore"] ** 2 - v["rod"] ** 2) / 4.0
    half = v["stroke"] / 2.0
    vh1 = a1 * half + DEAD_FRACTION * a1 * v["stroke"]
    vh2 = a2 * half + DEAD_FRACTION * a2 * v["stroke"]
    kq1 = v["rated_flow"] / (v["rated_signal"] * math.sqrt(v["rated_drop"] / 2.0))
    vh = (vh1 * a2 + vh2 * a1) / (a1 + a2)
    sc3 = (v["supply"] - v["return_pressure"]) / 4.0
    sc4 = vh * math.sqrt(sc3) / (NOMINAL_BETA_E * kq1)
    valve = (f'{{order: 1, bandwidth: "{v["valve_bandwidth"]:.4g} Hz"}}' if order == 1 else
             f'{{order: 2, bandwidth: "{v["valve_bandwidth"]:.4g} Hz", damping: {v["valve_damping"]:.3g}}}')
    return f"""# {name}: written by `arcgen new` from the cylinder's and the valve's datasheet numbers.
# Assumed (arcgen new's rules): dead volume {DEAD_FRACTION:.0%} of each chamber's swept volume; beta_e
# {NOMINAL_BETA_E:.3g} Pa in [{BETA_E_RANGE[0]:.3g}, {BETA_E_RANGE[1]:.3g}] Pa; no friction or leakage in the
# controller's model; the paper's gains as a start: run `arcgen design` next.
name: {name}

plant:
  A1: "{a1 * 1e4:.6g} cm^2"        # bore {v['bore'] * 1e3:.4g} mm
  A2: "{a2 * 1e4:.6g} cm^2"        # rod {v['rod'] * 1e3:.4g} mm
  Vh1: "{vh1 * 1e6:.6g} cm^3"       # half the swept volume + {DEAD_FRACTION:.0%} dead volume (assumed)
  Vh2: "{vh2 * 1e6:.6g} cm^3"
  rated_flow: "{v['rated_flow'] * 6e4:.6g} l/min"
  rated_drop: "{v['rated_drop'] / 1e5:.6g} bar"   # across the valve (half per land)
  rated_signal: "{v['rated_signal']:.6g} V"
  valve: {valve}
  beta_e: "{NOMINAL_BETA_E:.3g} Pa"              # assumed
  Ps: "{v['supply'] / 1e5:.6g} bar"
  Pr: "{v['return_pressure'] / 1e5:.6g} bar"
  m: "{v['mass']:.6g} kg"
  b: 0                            # no friction in the controller's model (as the paper's experiment)
  Fc: 0
  Ctm: 0                          # no leakage in the controller's model
  Cem1: 0
  Cem2: 0
  stroke: ["{-half * 1e3:.6g} mm", "{half * 1e3:.6g} mm"]   # centred on x1 = 0

scaling:                          # numerical only: x3 = P1/Sc3 of order one, theta3 = 1 at the nominal beta_e
  Sc3: "{sc3:.6g} Pa"
  Sc4: "{sc4:.6g} V"

controller:
  Ts: "1 ms"
  kp: "19 1/s"                    # the paper's gains: a start for `arcgen design`
  k2: "19 1/s"
  k3: "19 1/s"
  w2: 1
  w3: 1
  gain_form: constant
  xv_max: "{v['rated_signal']:.6g} V"
  uncertainty:                    # theta bounds and theta0 follow (docs/model-file.md: the parameters)
    m: ["{v['mass_min']:.6g} kg", "{v['mass_max']:.6g} kg"]
    beta_e: ["{BETA_E_RANGE[0]:.3g} Pa", "{BETA_E_RANGE[1]:.3g} Pa"]
"""


def run(args: argparse.Namespace) -> int:
    from arcgen.codegen.files import write_file

    name = args.name or args.out.stem.replace("-", "_").lower()
    if not NAME_PATTERN.match(name):
        raise ModelError(f"--name: {name!r} is not a C identifier in lower case; give --name")
    values = _ask(args, interactive=sys.stdin.isatty())
    text = model_text(name, values)
    parse_model(text, source=args.out.name)  # what is written builds
    write_file(args.out, text)
    print(f"wrote {args.out}; next: arcgen design {args.out} --out {args.out.with_name(args.out.stem + '_designed.yaml')}")
    return 0
