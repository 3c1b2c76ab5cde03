# The reference experiment of the paper's section 5.3 (Table 5-1), one fixed draw.
#
# 20 targets with coordinates U(0, 40): numpy.random.default_rng(0).uniform(0, 40, size=(20, 2)),
# row i is target t<i+1>, rounded to the millimetre. 4 vehicles, speed 1 per step, P_E = 1e-4
# per step with the unit (constant) cost, t_w = 60, DSA p = 0.3, N_neg = 3, beta = 0.8,
# t_OBS = 1; no fuel, threat or no-fly-zone constraints. The paper does not say where the
# vehicles start: all four start at the ROI centre (20, 20). Units are abstract here: read
# metres and seconds, so v0 = 1 m/s with step_s = 1 s is one unit per step.
name: paper-5.3
revision: 1
origin: {lat: 40.85, lon: 14.27, alt: 0.0}
altitude_m: 50.0
roi: [[0, 0], [40, 0], [40, 40], [0, 40]]
targets:
  - {id: t01, position: [25.478, 10.791], p_e: 1.0e-4, cost: {kind: constant, c: 1.0}}
  - {id: t02, position: [1.639, 0.661], p_e: 1.0e-4, cost: {kind: constant, c: 1.0}}
  - {id: t03, position: [32.531, 36.510], p_e: 1.0e-4, cost: {kind: constant, c: 1.0}}
  - {id: t04, position: [24.265, 29.180], p_e: 1.0e-4, cost: {kind: constant, c: 1.0}}
  - {id: t05, position: [21.745, 37.403], p_e: 1.0e-4, cost: {kind: constant, c: 1.0}}
  - {id: t06, position: [32.634, 0.110], p_e: 1.0e-4, cost: {kind: constant, c: 1.0}}
  - {id: t07, position: [34.296, 1.343], p_e: 1.0e-4, cost: {kind: constant, c: 1.0}}
  - {id: t08, position: [29.186, 7.026], p_e: 1.0e-4, cost: {kind: constant, c: 1.0}}
  - {id: t09, position: [34.527, 21.658], p_e: 1.0e-4, cost: {kind: constant, c: 1.0}}
  - {id: t10, position: [11.988, 16.907], p_e: 1.0e-4, cost: {kind: constant, c: 1.0}}
  - {id: t11, position: [1.133, 4.971], p_e: 1.0e-4, cost: {kind: constant, c: 1.0}}
  - {id: t12, position: [26.825, 25.888], p_e: 1.0e-4, cost: {kind: constant, c: 1.0}}
  - {id: t13, position: [24.615, 15.347], p_e: 1.0e-4, cost: {kind: constant, c: 1.0}}
  - {id: t14, position: [39.888, 39.233], p_e: 1.0e-4, cost: {kind: constant, c: 1.0}}
  - {id: t15, position: [27.422, 26.018], p_e: 1.0e-4, cost: {kind: constant, c: 1.0}}
  - {id: t16, position: [27.538, 15.557], p_e: 1.0e-4, cost: {kind: constant, c: 1.0}}
  - {id: t17, position: [5.404, 28.860], p_e: 1.0e-4, cost: {kind: constant, c: 1.0}}
  - {id: t18, position: [21.014, 12.410], p_e: 1.0e-4, cost: {kind: constant, c: 1.0}}
  - {id: t19, position: [19.433, 35.580], p_e: 1.0e-4, cost: {kind: constant, c: 1.0}}
  - {id: t20, position: [37.362, 14.312], p_e: 1.0e-4, cost: {kind: constant, c: 1.0}}
vehicles:
  - {id: 1, home: [20, 20]}
  - {id: 2, home: [20, 20]}
  - {id: 3, home: [20, 20]}
  - {id: 4, home: [20, 20]}
v0: 1.0
step_s: 1.0
t_obs: 1.0
t_w: 60.0
epoch_s: 1.0
beta: 0.8
dsa: {p: 0.3, n_neg: 3, round_timeout_s: 0.2}
fuel: {capacity: 100.0, burn_per_m: 0.0, f_min: 0.0}   # burn_per_m 0: no fuel constraint
goal: {kind: min_eci}
