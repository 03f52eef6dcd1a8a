"""The output-error refinement's simulation (`output_error.simulate`) is the project's plant in the
structure the identification fits: pinned here to (1)-(3) as `arcgen.identify.physics` states them
(the controller's friction law, the constant force F0, the model file's leakage plus the extra
internal one, the valve lag of time constant τ or the second-order valve of ωn = 1/τ, the orifice
law laminar below `LAMINAR` of each sample's Ps − Pr, the structure check's two moduli), integrated
by RK4 on the log's grid with the logged supply held over each sample, the pressures fenced
within 20 % of the span beyond it."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from arcgen.hydraulics.model import load_model
from arcgen.identify import output_error
from arcgen.identify.equation_error import Known
from arcgen.identify.physics import valve_states

SPEC = load_model(Path(__file__).resolve().parents[2] / "examples" / "identify" / "arm.yaml", allow_identify=True)
G = SPEC.plant
SET = {"kq1": 3.4e-8, "kq2": 3.3e-8, "beta_e": 2.6e8, "m": 2300.0, "b": 1200.0, "Fc": 220.0, "tau": 0.011,
       "zeta": 0.6, "F0": 35.0, "Ctm": 2.0e-13}


def _group(dt: float = 2.0e-3, n: int = 60) -> tuple[output_error._Group, list[SimpleNamespace]]:
    """Three windows of one piece, under a swept command and a drooping, rippling supply."""
    t = np.arange(4 * n) * dt
    u = 3.0 * np.sin(2.0 * math.pi * 2.5 * t) + 1.5 * np.sin(2.0 * math.pi * 7.0 * t)
    Ps = G.Ps * (1.0 - 0.05 * t / t[-1]) + 2.0e5 * np.sin(2.0 * math.pi * 9.0 * t)
    Pr = G.Pr + 1.0e5 * (1.0 + np.sin(2.0 * math.pi * 3.0 * t))
    starts = (0, n, 2 * n)
    rows = lambda a: np.array([a[i:i + n] for i in starts])  # noqa: E731
    mid = 0.5 * (G.Ps + G.Pr)
    start = np.array([(0.01, 0.02, 0.9 * mid, 1.1 * mid), (-0.05, -0.03, mid, mid), (0.1, 0.0, 1.2 * mid, 0.8 * mid)])
    zeros = np.zeros((3, n))
    group = output_error._Group(
        dt=dt, substeps=2, t=rows(t), u=rows(u), Ps=rows(Ps), Pr=rows(Pr), x=zeros, P1=zeros, P2=zeros,
        weight=np.ones((3, n)), start=start, pieces=[(0, a) for a in starts], sigma_x=1e-4, sigma_p=1e4)
    return group, [SimpleNamespace(piece=SimpleNamespace(u=u))]


def _reference(group, feats, p: dict, order: int) -> np.ndarray:
    """x1, P1, P2 (3, W, L) of the windows under one set, from the equations as stated."""
    W, L = group.u.shape
    Ctm = G.Ctm + p["Ctm"]
    split = p.get("p_split", math.inf)
    beta_low = p["beta_e"] * p.get("beta_low", 1.0)
    beta_high = p["beta_e"] * p.get("beta_high", 1.0)
    xv0 = [valve_states(feats[i].piece.u, group.dt, p["tau"], p["zeta"] if order == 2 else None) for i, _ in group.pieces]
    s = np.vstack([group.start.T, [r[0][a] for r, (_, a) in zip(xv0, group.pieces)],
                   [r[1][a] for r, (_, a) in zip(xv0, group.pieces)]])
    out = np.empty((3, W, L))
    h = group.dt / group.substeps
    for k in range(L):
        out[:, :, k] = s[[0, 2, 3]]
        if k == L - 1:
            break
        u, Ps, Pr = group.u[:, k], group.Ps[:, k], group.Pr[:, k]
        lam2 = (output_error.LAMINAR * (Ps - Pr)) ** 2

        def root(d):
            return d / (d * d + lam2) ** 0.25

        def f(st):
            x, v, P1, P2, xv, dxv = st
            opening = xv >= 0.0
            q1 = p["kq1"] * xv * root(np.where(opening, Ps - P1, P1 - Pr))
            q2 = p["kq2"] * xv * root(np.where(opening, P2 - Pr, Ps - P2))
            leak = Ctm * (P1 - P2)
            force = G.A1 * P1 - G.A2 * P2 - p["b"] * v - p["Fc"] * np.tanh(v / SPEC.controller.v_c) - p["F0"]
            b1 = np.where(P1 < split, beta_low, beta_high)
            b2 = np.where(P2 < split, beta_low, beta_high)
            if order == 1:
                valve = ((u - xv) / p["tau"], 0.0 * xv)
            else:
                valve = (dxv, (u - xv) / p["tau"] ** 2 - 2.0 * p["zeta"] / p["tau"] * dxv)
            return np.array([v, force / p["m"],
                             b1 / (G.Vh1 + G.A1 * x) * (q1 - G.A1 * v - leak - G.Cem1 * (P1 - Pr)),
                             b2 / (G.Vh2 - G.A2 * x) * (G.A2 * v - q2 + leak - G.Cem2 * (P2 - Pr)), *valve])

        for _ in range(group.substeps):
            k1 = f(s)
            k2 = f(s + 0.5 * h * k1)
            k3 = f(s + 0.5 * h * k2)
            k4 = f(s + h * k3)
            s = s + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            s[2:4] = np.clip(s[2:4], Pr - 0.2 * (Ps - Pr), Ps + 0.2 * (Ps - Pr))  # the fit's fence
    return out


@pytest.mark.parametrize("order", [1, 2])
def test_the_simulation_is_the_stated_model(order: int) -> None:
    group, feats = _group()
    known = Known(G, SPEC.controller.v_c)
    sets = [SET, {**SET, "tau": 0.5 * SET["tau"], "F0": -80.0, "Ctm": 0.0},
            {**SET, "p_split": 0.5 * (G.Ps + G.Pr), "beta_low": 0.7, "beta_high": 1.3}]
    sim = output_error.simulate(group, feats, known, sets, order)
    scale = np.array([1e-3, 1e5, 1e5])[:, None, None]  # 1 mm, 1 bar
    moved = np.abs(sim[0] - sim[0][:, :, :1])
    assert moved[0].max() > 1e-3 and moved[1:].max() > 1e5  # the windows do move and load
    for p, got in zip(sets, sim):
        np.testing.assert_allclose(got / scale, _reference(group, feats, p, order) / scale, rtol=0.0, atol=1e-9)
    # the split with one modulus on both sides, or a split pressure never reached, is the one βe
    same = output_error.simulate(group, feats, known, [{**SET, "p_split": 1e6}, {**SET, "p_split": math.inf,
                                                                                   "beta_high": 2.0}], order)
    np.testing.assert_array_equal(same[0], sim[0])
    np.testing.assert_array_equal(same[1], sim[0])
