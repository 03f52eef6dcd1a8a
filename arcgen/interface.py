"""The controller step's interface: the names, SI units and order of its input arrays.

`step(ref, y, theta_hat)` of ARC_SPEC §2: the reference x1d and its first three time derivatives,
the measurement y = (x1, x2, P1, P2) of (3), and the estimate θ̂ of the six parameters of (5)-(6).
Every size of the step (4, 4 and 6) follows from these three tables: the law (arcgen.symbolic.arc),
the model file's reader (arcgen.model), the command line (arcgen.cli, where no build is at hand),
the deployment rows (arcgen.backends.mcu.rows) and the tuner's gain names (arcgen.sweep.tune) read
them here. A consumer that has a build reads the same names from its manifest. This module imports
nothing, so that every one of them can.
"""

from __future__ import annotations

REF: tuple[tuple[str, str], ...] = (("x1d", "m"), ("dx1d", "m/s"), ("ddx1d", "m/s^2"), ("dddx1d", "m/s^3"))
Y: tuple[tuple[str, str], ...] = (("x1", "m"), ("x2", "m/s"), ("P1", "Pa"), ("P2", "Pa"))
# θ1, θ2 enter ẋ2 of (3) (accelerations); θ3..θ6 enter the scaled pressure rates (rates).
THETA: tuple[tuple[str, str], ...] = tuple(
    (f"theta{i}", unit) for i, unit in enumerate(("m/s^2", "m/s^2", "1/s", "1/s", "1/s", "1/s"), 1))

REF_NAMES = tuple(n for n, _ in REF)
Y_NAMES = tuple(n for n, _ in Y)
THETA_NAMES = tuple(n for n, _ in THETA)
