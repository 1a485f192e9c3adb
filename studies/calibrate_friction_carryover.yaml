# Friction carry-over (issue 17, docs/friction.md): the multiplier of the laminar oscillatory wall law
# fitted to a free decay of the 40 mm open U-tube (L = 0.883 m) computed from the EXACT laminar solution
# (dominant root of the characteristic equation with the Womersley pipe impedance, plus 0.1 mm noise:
# studies/data/friction_carryover_u40.csv, written by studies/friction_carryover.py --record).
#   flpee calibrate studies/calibrate_friction_carryover.yaml --out results/friction_carryover
#   python studies/friction_carryover.py       # the fit, then the prediction at 30 mm, L = 0.70 m
# With the fitted multiplier the model predicts the exact decrement of the 30 mm rig within 2 %
# (tests/test_friction_carryover.py; figures in docs/friction.md).
name: friction_carryover_u40
description: wall-friction multiplier of the oscillatory law from an exact-solution record of the 40 mm U-tube
engine: data/friction_carryover_u.yaml
records:
  - file: data/friction_carryover_u40.csv
channels:
  lidar: {}
parameters:
  columns.u.friction.wall_multiplier: {initial: 2, lower: 0.1, upper: 10}
  columns.u.initial.displacement: {initial: -50 mm, lower: -150 mm, upper: 150 mm}
  columns.u.initial.velocity: {initial: 0 m/s, lower: -1 m/s, upper: 1 m/s}
estimator:
  interval: 0.1 s
