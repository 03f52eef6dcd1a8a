"""The controller step's interface: the names, SI units and order of its input arrays.

`step(ref, y, theta_hat)` of ARC_SPEC §2: the reference x1d and its first three time derivatives,
the measurement y = (x1, x2, P1, P2) of (3), and the estimate θ̂ of the six parameters of (5)-(6).
Every size of the step (4, 4 and 6) follows from these three tables: the law (arcgen.hydraulics.arc),
the model file's reader (arcgen.hydraulics.model), the command line (arcgen.cli, where no build is at hand),
the deployment rows (arcgen.targets.mcu.rows) and the tuner's gain names (arcgen.sweep.tune) read
them here. A consumer that has a build reads the same names from its manifest. This module imports
nothing, so that every one of them can. A law with the valve step (docs/valve_step.md) takes the
longer tables below: REF_VALVE, Y_SPOOL (a measured spool) and the state XV_HAT (an estimated one);
with a second-order valve (its step 4) REF_VALVE2 and the two-entry state XV_HAT2.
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

# The valve step (controller.valve_step, beyond the paper; docs/valve_step.md), only its laws: the
# reference gains x1d⁽⁴⁾; a measured spool is one more measurement, xv_meas; an estimated spool is
# a second state, the input array xv_hat (volts of the command it follows), carried from sample to
# sample like θ̂, and its next value the output xv_hat_next. Its one entry is the estimate of the
# spool position xs, xs_hat (an entry named like its array would shadow the array in a generated step).
REF_VALVE: tuple[tuple[str, str], ...] = (*REF, ("ddddx1d", "m/s^4"))
Y_SPOOL: tuple[tuple[str, str], ...] = (*Y, ("xv_meas", "V"))
XV_HAT: tuple[tuple[str, str], ...] = (("xs_hat", "V"),)
XV_HAT_ARRAY = "xv_hat"
XV_HAT_NEXT = ("xv_hat_next",)

REF_VALVE_NAMES = tuple(n for n, _ in REF_VALVE)
Y_SPOOL_NAMES = tuple(n for n, _ in Y_SPOOL)
XV_HAT_NAMES = tuple(n for n, _ in XV_HAT)

# With a second-order valve (plant.valve order 2) the valve step has a fourth step (docs/valve_step.md,
# "Step 4"): the reference gains x1d⁽⁵⁾ as well, and the estimated spool is a state of two entries,
# its position and rate (xs_hat, dxs_hat; next values xv_hat_next, dxv_hat_next). A measured spool
# has no second-order form (a position feedback gives no rate).
REF_VALVE2: tuple[tuple[str, str], ...] = (*REF_VALVE, ("dddddx1d", "m/s^5"))
XV_HAT2: tuple[tuple[str, str], ...] = (*XV_HAT, ("dxs_hat", "V/s"))
XV_HAT2_NEXT = (*XV_HAT_NEXT, "dxv_hat_next")

REF_VALVE2_NAMES = tuple(n for n, _ in REF_VALVE2)
XV_HAT2_NAMES = tuple(n for n, _ in XV_HAT2)
