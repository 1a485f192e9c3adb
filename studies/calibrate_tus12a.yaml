# TUS12a-type depressurisation (seed paper, Figure 9, where the dry friction was tuned by hand to 0.5 and 1):
# the tank over one branch of the U is discharged through an orifice; the column oscillates and damps.
# Dry friction and the discharge coefficient of the orifice are fitted to the tank pressure and the lidar.
#   flpee calibrate studies/calibrate_tus12a.yaml --out results/calibrate_tus12a
# Record: tests/data/calib_tus12a_run1.csv (synthetic; truth dry 0.5 N, Cd 0.65).  The gauge's zero offset is
# removed in preprocessing over the last 3 s (the tank is open to the ambient: true gauge pressure 0); the
# lidar's offset and float artefact are part of the measurement model.
name: tus12a_dry_cd
description: dry friction and discharge coefficient from a depressurisation record
engine: ../models/rigs/tus12a_tank_u.yaml
records:
  - file: ../tests/data/calib_tus12a_run1.csv
    preprocess:
      - remove_offset: {channel: p_tank, window: [12 s, 15 s], value: 0 kPa}
channels:
  p_tank: {}
  lidar: {offset: estimate, float_sink: estimate}
parameters:
  columns.main.friction.dry_force: {initial: 0.8 N, lower: 0 N, upper: 5 N}
  valves.discharge.discharge_coefficient: {initial: 0.5, lower: 0.05, upper: 1}
