# Same as calibrate_tus12a.yaml on the record made with the paper's other dry-friction value (1 N): the two
# values of Figure 9 are told apart by hundreds of standard errors.
name: tus12a_dry1_cd
description: dry friction and discharge coefficient from a depressurisation record (dry friction 1 N)
engine: ../models/rigs/tus12a_tank_u.yaml
records:
  - file: ../tests/data/calib_tus12a_dry1.csv
    preprocess:
      - remove_offset: {channel: p_tank, window: [12 s, 15 s], value: 0 kPa}
channels:
  p_tank: {}
  lidar: {offset: estimate, float_sink: estimate}
parameters:
  columns.main.friction.dry_force: {initial: 0.5 N, lower: 0 N, upper: 5 N}
  valves.discharge.discharge_coefficient: {initial: 0.5, lower: 0.05, upper: 1}
