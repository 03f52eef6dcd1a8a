# A press cylinder under Theorem 1's gains: both epsilon terms, a disturbance bound delta_d > 0 and
# all six parameters adapted. Benchmark model (not one of the paper's configurations).
name: theorem_eps

plant:
  A1: "40 cm^2"
  A2: "25 cm^2"
  Vh1: "0.6 L"
  Vh2: "0.75 L"
  kq1: "0.2 in^3/(s*V*psi^0.5)"
  kq2: "0.21 in^3/(s*V*psi^0.5)"
  beta_e: "1.2e9 Pa"
  Ps: "210 bar"
  Pr: "2 bar"
  m: "500 kg"
  b: "800 N*s/m"
  Fc: "150 N"
  Ctm: "2e-12 m^3/(s*Pa)"
  Cem1: "1e-12 m^3/(s*Pa)"
  Cem2: "1e-12 m^3/(s*Pa)"
  stroke: ["-0.14 m", "0.15 m"]

scaling:
  Sc3: "1e6 Pa"
  Sc4: "0.1 V"

controller:
  Ts: "1 ms"
  kp: "25 1/s"
  k2: "20 1/s"
  k3: "20 1/s"
  w2: 1.5
  w3: 0.8
  gain_form: theorem
  eps2: 2.0
  eps3: 5.0e5
  delta_d: "0.5 m/s^2"
  c_theta3: [1.0, 0.5, 2.0, 1.0, 1.5, 1.5]
  v_c: "0.02 m/s"
  xv_max: "10 V"
  theta:
    theta1: {min: "2 m/s^2", max: "16 m/s^2", gamma: 0.02}      # m in [2000, 250] kg
    theta2: {min: "-3 m/s^2", max: "3 m/s^2", gamma: 0.1}
    theta3: {min: "2.85 1/s", max: "11.4 1/s", gamma: 0.005}    # beta_e in [0.5e9, 2e9] Pa
    theta4: {min: "0 1/s", max: "10 1/s", gamma: 0.02}
    theta5: {min: "0 1/s", max: "5 1/s", gamma: 0.03}
    theta6: {min: "0 1/s", max: "5 1/s", gamma: 0.03}
