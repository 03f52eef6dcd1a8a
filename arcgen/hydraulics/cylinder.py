"""The single-rod cylinder in the scaled states of the paper: constants of (4)-(6) and model (6).

Numbers enter as sympy numbers, so that zero constants (no friction, no leakage) drop out of
every expression built from them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import sympy as sp

from arcgen.hydraulics.model import ModelSpec


def number(value: float) -> sp.Expr:
    """A model constant as a sympy number; 0 and ±1 exact, so they simplify away."""
    if value == 0:
        return sp.S.Zero
    if value == 1:
        return sp.S.One
    if value == -1:
        return sp.S.NegativeOne
    return sp.Float(value)


@dataclass(frozen=True)
class ScaledCylinder:
    """Constants of the scaled model (6), ARC_SPEC §1, as sympy numbers."""

    A1: sp.Expr
    A2: sp.Expr
    Vh1: sp.Expr
    Vh2: sp.Expr
    Vh: sp.Expr
    Ac: sp.Expr  # A2/A1
    kqc: sp.Expr  # kq2/kq1
    Abar1: sp.Expr  # A1/(kq1·Sc4·√Sc3)
    Abar2: sp.Expr  # A2/(kq1·Sc4·√Sc3)
    bbar: sp.Expr  # b/(Sc3·A1)
    Fcbar: sp.Expr  # Fc/(Sc3·A1)
    v_c: sp.Expr
    Psbar: sp.Expr  # Ps/Sc3
    Prbar: sp.Expr  # Pr/Sc3
    Sc3: sp.Expr
    Sc4: sp.Expr

    @classmethod
    def from_spec(cls, spec: ModelSpec) -> ScaledCylinder:
        p, s = spec.plant, spec.scaling
        flow_scale = p.kq1 * s.Sc4 * math.sqrt(s.Sc3)
        return cls(
            A1=number(p.A1), A2=number(p.A2), Vh1=number(p.Vh1), Vh2=number(p.Vh2), Vh=number(p.Vh),
            Ac=number(p.A2 / p.A1), kqc=number(p.kq2 / p.kq1),
            Abar1=number(p.A1 / flow_scale), Abar2=number(p.A2 / flow_scale),
            bbar=number(p.b / (s.Sc3 * p.A1)), Fcbar=number(p.Fc / (s.Sc3 * p.A1)),
            v_c=number(spec.controller.v_c),
            Psbar=number(p.Ps / s.Sc3), Prbar=number(p.Pr / s.Sc3),
            Sc3=number(s.Sc3), Sc4=number(s.Sc4),
        )

    def h1(self, x1: sp.Expr) -> sp.Expr:
        """Vh/V1(x1), V1 = Vh1 + A1·x1, as 1/(Vh1/Vh + (A1/Vh)·x1)."""
        return 1 / (self.Vh1 / self.Vh + self.A1 / self.Vh * x1)

    def h2(self, x1: sp.Expr) -> sp.Expr:
        """Vh/V2(x1), V2 = Vh2 − A2·x1, as 1/(Vh2/Vh − (A2/Vh)·x1)."""
        return 1 / (self.Vh2 / self.Vh - self.A2 / self.Vh * x1)

    def friction(self, x2: sp.Expr) -> sp.Expr:
        """F̄fc(x2): smooth Coulomb friction of the controller's model."""
        return self.Fcbar * sp.tanh(x2 / self.v_c)

    def net_force(self, x2: sp.Expr, x3: sp.Expr, x4: sp.Expr) -> sp.Expr:
        """x3 − Ac·x4 − b̄·x2 − F̄fc(x2): the bracket of ẋ2 in (6), multiplied by θ1."""
        return x3 - self.Ac * x4 - self.bbar * x2 - self.friction(x2)

    def flow_pressure_drops(self, x3: sp.Expr, x4: sp.Expr, opening: sp.Expr) -> tuple[sp.Expr, sp.Expr]:
        """ΔP̄1, ΔP̄2 of (5), the branch chosen by `opening` (a condition: u ≥ 0)."""
        dp1 = sp.Piecewise((self.Psbar - x3, opening), (x3 - self.Prbar, True))
        dp2 = sp.Piecewise((x4 - self.Prbar, opening), (self.Psbar - x4, True))
        return dp1, dp2
