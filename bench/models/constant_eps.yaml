# Held-out style: a press-brake cylinder under constant gains with both epsilon terms (the robust
# part alpha2s2, alpha3s2 beside k2, k3), three parameters adapted, leakage and Coulomb friction.
# Benchmark model (not one of the paper's configurations).
name: constant_eps

plant:
  A1: "78.5 cm^2"
  A2: "40.1 cm^2"
  Vh1: "2.4 L"
  Vh2: "1.4 L"
  kq1: "0.28 in^3/(s*V*psi^0.5)"
  kq2: "0.27 in^3/(s*V*psi^0.5)"
  beta_e: "1.4e9 Pa"
  Ps: "250 bar"
  Pr: "3 bar"
  m: "950 kg"
  b: "1500 N*s/m"
  Fc: "300 N"
  Ctm: "1e-12 m^3/(s*Pa)"
  Cem1: "0.4e-12 m^3/(s*Pa)"
  Cem2: "0.4e-12 m^3/(s*Pa)"
  stroke: ["-0.25 m", "0.25 m"]

scaling:
  Sc3: "3e6 Pa"
  Sc4: "0.08 V"

controller:
  Ts: "1 ms"
  kp: "30 1/s"
  k2: "22 1/s"
  k3: "18 1/s"
  w2: 1.2
  w3: 0.9
  gain_form: constant
  eps2: 0.5
  eps3: 1.0e5
  delta_d: "0.4 m/s^2"
  v_c: "0.01 m/s"
  xv_max: "10 V"
  theta:
    theta1: {min: "3 m/s^2", max: "40 m/s^2", gamma: 0.02}
    theta2: {min: "-3 m/s^2", max: "3 m/s^2", gamma: 0.1}
    theta3: {min: "1 1/s", max: "5 1/s", gamma: 0.003}
    theta4: {min: "0 1/s", max: "4 1/s", gamma: 0}
    theta5: {min: "0 1/s", max: "2 1/s", gamma: 0}
    theta6: {min: "0 1/s", max: "2 1/s", gamma: 0}
