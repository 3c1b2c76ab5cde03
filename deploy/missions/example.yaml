# Demo mission: a 600 m square field, 8 targets, 4 vehicles launched from the south-west
# corner, one no-fly zone (a building block, kept 15 m clear) and one threat (a crowded
# area that may be crossed at a price). Positions are metres east/north of the origin.
# The format is described in docs/MISSION.md.
name: example
revision: 1
origin: {lat: 40.85, lon: 14.27, alt: 12.0}
altitude_m: 60.0

roi: [[0, 0], [600, 0], [600, 600], [0, 600]]

targets:
  - {id: gate,      position: [200, 150], p_e: 2.0e-3}
  - {id: depot,     position: [150, 320], p_e: 1.0e-3}
  - {id: pier,      position: [120, 480], p_e: 1.0e-3}
  - {id: tower,     position: [330, 520], p_e: [[0, 1.0e-3], [300, 4.0e-3]]}   # busier after 5 min
  - {id: yard,      position: [480, 420], p_e: 1.5e-3}
  - {id: north-end, position: [540, 560], p_e: 5.0e-4}
  - {id: market,    position: [500, 130], p_e: 2.0e-3, cost: {kind: linear, c: 0.05}}   # inside the threat
  - {id: bridge,    position: [420, 300], p_e: 1.0e-3}

no_fly_zones:
  - {id: block-a, polygon: [[250, 220], [380, 240], [400, 330], [310, 390], [240, 320]]}
nfz_margin_m: 15.0

threats:
  - {id: crowd, polygon: [[420, 60], [560, 60], [560, 200], [420, 200]], penalty: 0.005}

vehicles:
  - {id: 1, home: [30, 30]}
  - {id: 2, home: [60, 30]}
  - {id: 3, home: [30, 60]}
  - {id: 4, home: [60, 60]}

v0: 15.0        # m/s cruise speed
step_s: 1.0     # one planning step is one second
t_obs: 2.0      # seconds spent observing a target
t_w: 60.0       # planning window: about (targets / vehicles) legs, so itineraries do not claim every target
epoch_s: 2.0    # the fleet renegotiates every 2 s
beta: 0.8

dsa: {p: 0.3, n_neg: 3, round_timeout_s: 0.2}
planner: {rank: rate}   # utility per step: 14% lower mean ECI than the paper's total on this mission (docs/MODEL.md)
fuel: {capacity: 100.0, burn_per_m: 0.002, f_min: 10.0}   # 50 km of range, 5 km reserve
goal: {kind: min_eci}
