"""The equation-error mass is not biased: every term of the force balance, the acceleration
included, passes one filter (`signals.Filter`).

The earlier Savitzky-Golay filters smoothed the force with one kernel and took the acceleration
with another of the same window, whose gain is lower above a few hertz (at 5 Hz, 0.98 against
0.83 for the 0.1 s cubic): the hydraulic resonance of these rigs (about 5 Hz) then made the force
look larger than m·ẍ, and the equation-error mass came out 6-9 % high on every rig of
`identify_rig` (here, on three of its logs: +10 % on the base rig, +11 % with a 30 Hz second-order valve) and more
on rigs with brisker motion. Now within 3 %.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from identify_rig import record, short_programs, truth, variant_rig

from arcgen.identify.equation_error import Known, force_fit
from arcgen.identify.logs import Log
from arcgen.identify.segments import FLOW_FILTER, FORCE_FILTER, features
from arcgen.identify.signals import pieces
from arcgen.hydraulics.model import load_model

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "examples" / "identify" / "arm.yaml"


@pytest.mark.parametrize("flt", [FLOW_FILTER, FORCE_FILTER], ids=["flow", "force"])
@pytest.mark.parametrize("hz", [2.0, 5.0, 10.0, 20.0])
def test_a_signal_its_derivative_and_its_second_derivative_see_the_same_filter(flt, hz):
    dt = 1.0e-3
    t = np.arange(2000) * dt
    w = 2.0 * math.pi * hz
    x = np.sin(w * t) + np.cos(0.3 * w * t + 1.0)
    inner = slice(200, 1800)
    basis = np.stack([f(v * t[inner]) for v in (w, 0.3 * w) for f in (np.sin, np.cos)], axis=1)
    gains = []
    for deriv in (0, 1, 2):
        c = np.linalg.lstsq(basis, flt.smooth(x, dt, deriv)[inner], rcond=None)[0]
        gains.append(math.hypot(c[0], c[1]) / w**deriv)
    assert 0.01 < gains[0] <= 1.0 + 1e-6
    rel = (w * dt) ** 2 / 6.0 + 1e-3  # the central differences' own error
    assert gains[1] == pytest.approx(gains[0], rel=rel) and gains[2] == pytest.approx(gains[0], rel=rel), gains


@pytest.fixture(scope="module")
def rigs():
    """The base rig and the one with a second-order valve: three logs each, as features."""
    spec = load_model(MODEL, allow_identify=True)
    plant = spec.plant
    out = {}
    for changes in ((), ("valve",)):
        rig, _ = variant_rig(changes)
        programs = [p for p in short_programs() if p.name in ("medium", "fast", "pulses")]
        feats = []
        for p, c in zip(programs, record(rig, plant, programs)):
            log = Log(name=p.name, t=c["t"], u=c["u"], x1=c["x1"], P1=c["P1"], P2=c["P2"])
            feats += [features(piece, plant) for piece in pieces(log, plant.Ps, plant.Pr)]
        out["second_order_valve" if changes else "base"] = (rig, feats)
    return spec, out


@pytest.mark.parametrize("name", ["base", "second_order_valve"])
def test_the_equation_error_mass_is_within_3_percent_on_rigs_where_it_was_biased_high(name, rigs):
    spec, found = rigs
    rig, feats = found[name]
    m = force_fit(feats, Known(spec.plant, spec.controller.v_c)).estimates["m"].value
    assert abs(m / truth(rig)["m"] - 1.0) <= 0.03, m / truth(rig)["m"] - 1.0
