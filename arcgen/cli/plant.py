"""`arcgen plant`: the C simulation plant (1)-(3) of a model file, its true parameters the rig's."""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

from arcgen.cli import UsageError
from arcgen.hydraulics.numbers import NumberError, number
from arcgen.hydraulics.model import load_model, printable


def add_parser(sub: argparse._SubParsersAction) -> None:
    plant = sub.add_parser(
        "plant", help="generate the C simulation plant (1)-(3) of a model file",
        description="Generate <name>_plant.h/.c: the nonlinear cylinder (1)-(3) with the friction and "
                    "servovalve of the simulator's realistic rig (arcgen.hydraulics.plant.PlantConfig), whose true "
                    "parameters differ from the model file's.")
    plant.add_argument("model", type=Path, help="the model file (YAML)")
    plant.add_argument("--out", type=Path, default=Path("generated"), help="output folder (default: generated)")
    plant.add_argument("--nominal", action="store_true",
                       help="true parameters = the model file's, with a 10 Hz valve (default: the realistic rig)")
    plant.add_argument("--set", dest="settings", metavar="NAME=VALUE", action="append", default=[],
                       help="change one numeric true parameter, SI units (the names are listed in the header "
                            "of the generated <name>_plant.h; Fc keeps the ratios of Fs, sigma0 and sigma1 to it unless they are set too)")
    plant.add_argument("--fmu", type=int, choices=(2, 3),
                       help="also write <name>_plant.fmu, a Co-Simulation FMU of this FMI version")
    plant.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """`arcgen plant`: the plant of the model file with its true parameters, into `args.out`."""
    from arcgen.hydraulics.plantgen import build_plant
    from arcgen.hydraulics.plant_symbolic import default_config, nominal_config

    spec = load_model(args.model)
    config = nominal_config(spec) if args.nominal else default_config(spec)
    # the numeric parameters of the rig (arcgen.hydraulics.plant.PlantConfig); the structure stays the default's
    known = sorted(f.name for f in dataclasses.fields(config) if f.type in ("float", "float | None"))
    changes: dict[str, float] = {}
    for text in args.settings:
        name, sep, value = (part.strip() for part in text.partition("="))
        if not sep or name not in known:
            raise UsageError(f"--set {printable(text, 40)}: expected NAME=VALUE with NAME one of {', '.join(known)}")
        try:
            changes[name] = number(value)
        except NumberError as exc:
            raise UsageError(f"--set {name}: {exc}") from None
    if "Fc" in changes:  # Fs, σ0 and σ1 scaled with it unless given, as arcgen sim --rig Fc= (with_coulomb)
        scaled = config.with_coulomb(changes["Fc"])
        changes = {"Fs": scaled.Fs, "sigma0": scaled.sigma0, "sigma1": scaled.sigma1} | changes
    try:
        config = config.replace(**changes)
        config.check()
    except ValueError as exc:
        raise UsageError(f"--set: {exc}") from None
    path = build_plant(spec, args.out, config, fmu=args.fmu)
    n_state = len(json.loads((path / "manifest.json").read_text())["state"])
    print(f"{path}: plant of {spec.source}, RK4 over the {n_state} states")
    return 0
