# Gains kp, k2, k3, gamma1, gamma2 chosen by `arcgen tune` (nelder-mead over log-gains, 29 candidate sweeps):
# least p95 RMS tracking error of ARC over 32 draws (seed 1) of the paper experiments with --vary m=uniform(1500,5000) --vary valve_hz=uniform(8,25) --vary kq_scale=uniform(0.95,1.05) (valve as arcgen sim by default),
# no diverged draw and p95 saturated fraction <= 0.1.
# Before: p95 RMS 2.305 mm, 0 diverged, survived 56% (<= 1 mm); after: p95 RMS 1.691 mm, 0 diverged, survived 75%.
# Was: kp = 19, k2 = 19, k3 = 19, gamma1 = 0.01, gamma2 = 0.08.
# Tuned on the rig of `arcgen sim` as it is now (40 Hz filtered difference, PRESSURE_RANGE in the law): 29 sweeps, 283 s.
# Its 32 draws: fast-move p95 saturated fraction 0.066 -> 0.096. All 256 draws of the README's sweep: survived 60.5% -> 71.1%,
# fast-move p95 RMS 2.25 -> 1.66 mm, p95 saturated 0.070 -> 0.112 (over the 0.1 once the 224 draws not tuned on count), and
# 7 of the 128 draws below 3250 kg are lost (6 below 1700 kg at 8.4-13.9 Hz cycle, 1 at 2236 kg, 8 Hz; README, Robustness).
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

scaling:
  Sc3: "2.8085e6 Pa"
  Sc4: "85.88 mV"

controller:
  Ts: "1 ms"                # assumed
  kp: 32.8016036342556
  k2: 14.570865880721753
  k3: 28.51853439306651
  w2: 1
  w3: 1
  gain_form: constant
  v_c: "0.01 m/s"           # assumed
  xv_max: "10 V"            # assumed
  # dp_min defaults to 1 % of Ps - Pr (assumed)
  # pressure_margin defaults to 5 % of Ps - Pr (beyond the paper: status bit 32 outside [Pr, Ps] +- it)
  theta:
    theta1: {min: "0.94873 m/s^2", max: "5.6924 m/s^2", gamma: 0.017218793614419924}   # m in [6000, 1000] kg
    theta2: {min: "-5 m/s^2", max: "5 m/s^2", gamma: 0.03649794801783568}
    theta3: {min: "0.24026 1/s", max: "1.2013 1/s"}                    # beta_e in [1e8, 5e8] Pa
    theta4: {min: "0 1/s", max: "1 1/s"}                               # leakage: not adapted
    theta5: {min: "0 1/s", max: "1 1/s"}
    theta6: {min: "0 1/s", max: "1 1/s"}
