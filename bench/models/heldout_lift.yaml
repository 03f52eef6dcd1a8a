# Held-out style: a lifting cylinder under Theorem 1's gains without epsilon terms (k2s1, k3s1
# carry the robust part, delta_d > 0), all six parameters adapted with non-uniform c_theta3,
# leakage and Coulomb friction. Benchmark model (not one of the paper's configurations).
name: heldout_lift

plant:
  A1: "50 cm^2"
  A2: "19.6 cm^2"
  Vh1: "1.6 L"
  Vh2: "0.8 L"
  kq1: "2.5e-8 m^3/(s*V*Pa^0.5)"
  kq2: "2.2e-8 m^3/(s*V*Pa^0.5)"
  beta_e: "1.5e9 Pa"
  Ps: "160 bar"
  Pr: "5 bar"
  m: "900 kg"
  b: "1200 N*s/m"
  Fc: "350 N"
  Ctm: "3e-12 m^3/(s*Pa)"
  Cem1: "1e-12 m^3/(s*Pa)"
  Cem2: "2e-12 m^3/(s*Pa)"
  stroke: ["-0.25 m", "0.25 m"]

scaling:
  Sc3: "5e6 Pa"
  Sc4: "0.2 V"

controller:
  Ts: "1 ms"
  kp: "20 1/s"
  k2: "15 1/s"
  k3: "25 1/s"
  w2: 1.2
  w3: 0.6
  gain_form: theorem
  delta_d: "0.3 m/s^2"
  c_theta3: [0.5, 1.5, 0.8, 2.0, 1.2, 0.6]
  v_c: "0.01 m/s"
  xv_max: "8 V"
  theta:
    theta1: {min: "10 m/s^2", max: "60 m/s^2", gamma: 0.015}
    theta2: {min: "-2 m/s^2", max: "2 m/s^2", gamma: 0.08}
    theta3: {min: "1.5 1/s", max: "8 1/s", gamma: 0.003}
    theta4: {min: "0 1/s", max: "8 1/s", gamma: 0.01}
    theta5: {min: "0 1/s", max: "4 1/s", gamma: 0.02}
    theta6: {min: "0 1/s", max: "4 1/s", gamma: 0.02}
