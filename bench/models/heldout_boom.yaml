# Held-out style: an excavator boom cylinder under Theorem 1's gains, both epsilon terms, all six
# parameters adapted with non-uniform c_theta3, leakage and Coulomb friction. Benchmark model (not
# one of the paper's configurations); the geometry and units differ from every committed example.
name: heldout_boom

plant:
  A1: "12.57 in^2"
  A2: "7.07 in^2"
  Vh1: "180 in^3"
  Vh2: "110 in^3"
  kq1: "0.35 in^3/(s*V*psi^0.5)"
  kq2: "0.33 in^3/(s*V*psi^0.5)"
  beta_e: "200000 psi"
  Ps: "3000 psi"
  Pr: "50 psi"
  m: "1800 kg"
  b: "2500 N*s/m"
  Fc: "600 N"
  Ctm: "1.5e-12 m^3/(s*Pa)"
  Cem1: "0.5e-12 m^3/(s*Pa)"
  Cem2: "0.8e-12 m^3/(s*Pa)"
  stroke: ["-12 in", "12 in"]

scaling:
  Sc3: "2e6 Pa"
  Sc4: "0.05 V"

controller:
  Ts: "0.5 ms"
  kp: "15 1/s"
  k2: "25 1/s"
  k3: "30 1/s"
  w2: 0.7
  w3: 1.3
  gain_form: theorem
  eps2: 1.0
  eps3: 2.0e5
  delta_d: "0.8 m/s^2"
  c_theta3: [2.0, 0.7, 1.3, 0.4, 2.5, 0.9]
  v_c: "0.015 m/s"
  xv_max: "10 V"
  theta:
    theta1: {min: "4 m/s^2", max: "20 m/s^2", gamma: 0.03}
    theta2: {min: "-4 m/s^2", max: "4 m/s^2", gamma: 0.06}
    theta3: {min: "0.8 1/s", max: "6 1/s", gamma: 0.004}
    theta4: {min: "0 1/s", max: "6 1/s", gamma: 0.015}
    theta5: {min: "0 1/s", max: "3 1/s", gamma: 0.025}
    theta6: {min: "0 1/s", max: "3 1/s", gamma: 0.02}
