# The swing arm of Yao, Bu, Reedy and Chiu with the values the paper identified on its rig left
# to `arcgen identify` (the word `identify`): geometry, pressures, scaling and controller as in
# ../swing_arm.yaml. `arcgen identify arm.yaml LOG.csv ... --out arm_identified.yaml` writes the
# estimates in place; `arcgen build arm_identified.yaml` builds the controller.
name: swing_arm

plant:                      # the controller's model of the cylinder and valve
  A1: "3.1416 in^2"         # head-end area
  A2: "1.6567 in^2"         # rod-end area
  Vh1: "30.48 in^3"         # chamber volumes at x1 = 0 (unequal: the paper moves the origin)
  Vh2: "55.33 in^3"
  kq1: identify             # valve flow gains, from moves at constant speed
  kq2: identify
  beta_e: identify          # from the pressure transients
  Ps: "1000 psi"            # assumed
  Pr: "0 psi"               # assumed (gauge)
  m: identify               # from the force balance in brisk starts and stops
  b: identify               # viscous and Coulomb friction of the controller's model
  Fc: identify
  Ctm: 0                    # no leakage in the controller
  Cem1: 0
  Cem2: 0
  stroke: ["-0.2 m", "0.2 m"]   # assumed

scaling:
  Sc3: "2.8085e6 Pa"
  Sc4: "85.88 mV"

controller:
  Ts: "1 ms"                # assumed
  kp: "19 1/s"
  k2: "19 1/s"
  k3: "19 1/s"
  w2: 1
  w3: 1
  gain_form: constant
  v_c: "0.01 m/s"           # assumed
  xv_max: "10 V"            # assumed
  # dp_min defaults to 1 % of Ps - Pr (assumed)
  theta:
    theta1: {min: "0.94873 m/s^2", max: "5.6924 m/s^2", gamma: 0.01}   # m in [6000, 1000] kg
    theta2: {min: "-5 m/s^2", max: "5 m/s^2", gamma: 0.08}
    theta3: {min: "0.2 1/s", max: "1.5 1/s"}    # beta_e*kq1 within a factor 2 of the paper's
    theta4: {min: "0 1/s", max: "1 1/s"}                               # leakage: not adapted
    theta5: {min: "0 1/s", max: "1 1/s"}
    theta6: {min: "0 1/s", max: "1 1/s"}
