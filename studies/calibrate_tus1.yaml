# TUS1-type free oscillation (seed paper, Figure 8): dry and viscous friction of the column fitted to two
# release records at once (shared friction, per-record release heights).
#   flpee calibrate studies/calibrate_tus1.yaml --out results/calibrate_tus1
# The records are synthetic (tests/data/calib_tus1_run*.csv, truth: dry 0.02 N, viscous 0.1 N s/m); the lidar
# has a sensor offset and the float artefact (it sinks slightly at the bottom of the stroke), both estimated.
name: tus1_dry_viscous
description: dry + viscous friction of an open U-tube from two free-oscillation records
engine: ../models/rigs/tus1_open_u.yaml
records:
  - file: ../tests/data/calib_tus1_run1.csv
  - file: ../tests/data/calib_tus1_run2.csv
channels:
  lidar: {offset: estimate, float_sink: estimate}
parameters:
  columns.main.friction.dry_force: {initial: 0.05 N, lower: 0 N, upper: 1 N}
  columns.main.friction.viscous_coefficient: {initial: 0.3 N*s/m, lower: 0 N*s/m, upper: 5 N*s/m}
  # the release height of each run: its nominal value from the record's metadata (set:) as initial guess
  columns.main.initial.displacement: {initial: record, lower: -200 mm, upper: 0 mm, per_record: true}
estimator:
  interval: 0.1 s
