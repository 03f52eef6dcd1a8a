# Gains kp, k2, k3, gamma1, gamma2 chosen by `arcgen tune` (nelder-mead over log-gains, 132 candidate sweeps, converged):
# least p95 RMS tracking error of ARC over 12 draws covering the first 256 (seed 1; draws 1, 7, 14, 17, 82, 127, 161, 170, 186, 222, 224, 230) of the paper experiments with --vary m=uniform(1500,5000) --vary valve_hz=uniform(8,25) --vary kq_scale=uniform(0.95,1.05) (valve as arcgen sim by default),
# no diverged draw and p95 saturated fraction <= 0.1.
# Before: p95 RMS 3.233 mm, 0 diverged, survived 42% (<= 1 mm); after: p95 RMS 1.542 mm, 0 diverged, survived 33%.
# Over the first 256 draws (the 12 tuned on among them): p95 RMS 1.446 mm, 0 diverged, p95 saturated 0.0846, survived 74%; it holds there.
# Was: kp = 19, k2 = 19, k3 = 19, gamma1 = 0.01, gamma2 = 0.08.
# Made by: arcgen tune examples/swing_arm.yaml --experiment paper --draws 12 --vary "m=uniform(1500,5000)" --vary "valve_hz=uniform(8,25)" --vary "kq_scale=uniform(0.95,1.05)" --max-saturation 0.1 --out examples/tune/swing_arm_tuned.yaml (docs/robustness.md, Robustness: `arcgen tune`).
# The swing arm of Yao, Bu, Reedy and Chiu (ARC_SPEC §4), in the paper's own units.
# Values marked "assumed" are not in the paper; see ARC_SPEC §4.
name: swing_arm

plant:                      # the controller's model of the cylinder and valve
  A1: "3.1416 in^2"         # head-end area
  A2: "1.6567 in^2"         # rod-end area
  Vh1: "30.48 in^3"         # chamber volumes at x1 = 0 (unequal: the paper moves the origin)
  Vh2: "55.33 in^3"
  kq1: "0.1820 in^3/(s*V*psi^0.5)"
  kq2: "0.1886 in^3/(s*V*psi^0.5)"
  beta_e: "2.71e8 Pa"
  Ps: "1500 psi"            # assumed (ARC_SPEC §4; 1200-2000 psi is the plausible range)
  Pr: "0 psi"               # assumed (gauge)
  m: "2200 kg"              # the arm without load
  b: 0                      # no viscous or Coulomb friction in the controller (as in the paper)
  Fc: 0
  Ctm: 0                    # no leakage in the controller
  Cem1: 0
  Cem2: 0
  stroke: ["-0.2 m", "0.2 m"]   # assumed
  valve: {order: 1, bandwidth: "10 Hz"}   # the paper: "a bandwidth around 10Hz" (neglected by the law)

scaling:
  Sc3: "2.8085e6 Pa"
  Sc4: "85.88 mV"

controller:
  Ts: "1 ms"                # assumed
  kp: "14.15 1/s"  # arcgen tune
  k2: "12.24 1/s"  # arcgen tune
  k3: "274.2 1/s"  # arcgen tune
  w2: 1
  w3: 1
  gain_form: constant
  v_c: "0.01 m/s"           # assumed
  xv_max: "10 V"            # assumed
  # dp_min defaults to 1 % of Ps - Pr (assumed)
  # pressure_margin defaults to 5 % of Ps - Pr (beyond the paper: status bit 32 outside [Pr, Ps] +- it)
  theta:
    theta1: {min: "0.94873 m/s^2", max: "5.6924 m/s^2", gamma: 0.005637}  # arcgen tune
    theta2: {min: "-5 m/s^2", max: "5 m/s^2", gamma: 0.02356}  # arcgen tune
    theta3: {min: "0.48052 1/s", max: "1.2013 1/s"}                    # beta_e in [2e8, 5e8] Pa
    theta4: {min: "0 1/s", max: "1 1/s"}                               # leakage: not adapted
    theta5: {min: "0 1/s", max: "1 1/s"}
    theta6: {min: "0 1/s", max: "1 1/s"}
