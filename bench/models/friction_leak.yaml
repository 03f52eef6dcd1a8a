# The paper's cylinder with a heavier load, unequal chamber volumes, viscous and Coulomb friction and
# internal and external leakage in the controller's model; constant robust gains. Benchmark model.
name: friction_leak

plant:
  A1: "3.1416 in^2"
  A2: "1.6567 in^2"
  Vh1: "0.5 L"
  Vh2: "0.95 L"
  kq1: "0.1820 in^3/(s*V*psi^0.5)"
  kq2: "0.2 in^3/(s*V*psi^0.5)"
  beta_e: "2.71e8 Pa"
  Ps: "1000 psi"
  Pr: "2 bar"
  m: "1500 kg"
  b: "1500 N*s/m"
  Fc: "400 N"
  Ctm: "3e-12 m^3/(s*Pa)"
  Cem1: "1e-12 m^3/(s*Pa)"
  Cem2: "1.5e-12 m^3/(s*Pa)"
  stroke: ["-0.2 m", "0.2 m"]

scaling:
  Sc3: "2.8085e6 Pa"
  Sc4: "85.88 mV"

controller:
  Ts: "1 ms"
  kp: "19 1/s"
  k2: "19 1/s"
  k3: "19 1/s"
  w2: 1
  w3: 1
  gain_form: constant
  v_c: "0.02 m/s"
  dp_min: "50 kPa"
  xv_max: "8 V"
  theta:
    theta1: {min: "1.14 m/s^2", max: "7.11 m/s^2", gamma: 0.01}   # m in [5000, 800] kg
    theta2: {min: "-5 m/s^2", max: "5 m/s^2", gamma: 0.08}
    theta3: {min: "0.2317 1/s", max: "1.158 1/s", gamma: 0.002}   # beta_e in [1e8, 5e8] Pa
    theta4: {min: "0 1/s", max: "3 1/s"}                          # leakage at its nominal value
    theta5: {min: "0 1/s", max: "1 1/s"}
    theta6: {min: "0 1/s", max: "1.5 1/s"}
